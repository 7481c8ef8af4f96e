"""Corner baselines (eFAST, Arc*, event Harris) and the metrics, on hand-built configurations whose
answer follows from the papers' definitions, and against literal re-statements of the authors' code."""
import cv2
import numpy as np
import pytest

import encoders
from conftest import data_file
from encoders import make_events
from tasks.corners import (ArcStar, EFast, Harris, detect_arc, detect_efast, detect_harris,
                           feature_track_mask, ft_pct, reduction_pct, truth_scores)

C3 = [(0, 3), (1, 3), (2, 2), (3, 1), (3, 0), (3, -1), (2, -2), (1, -3),
      (0, -3), (-1, -3), (-2, -2), (-3, -1), (-3, 0), (-3, 1), (-2, 2), (-1, 3)]
C4 = [(0, 4), (1, 4), (2, 3), (3, 2), (4, 1), (4, 0), (4, -1), (3, -2), (2, -3), (1, -4),
      (0, -4), (-1, -4), (-2, -3), (-3, -2), (-4, -1), (-4, 0), (-4, 1), (-3, 2), (-2, 3), (-1, 4)]
W, H = 40, 30


def ev(rows):
    """events from (t, x, y, p) rows (already time-ordered)"""
    a = np.array(rows, dtype=np.int64).reshape(-1, 4)
    return make_events(a[:, 0], a[:, 1], a[:, 2], a[:, 3])


def wedge(cx, cy, p=1, t_old=1_000, t_new=5_000, quadrant=(-1, -1)):
    """Every circle pixel fires at t_old; those strictly inside one quadrant fire again at t_new (the
    region a corner moving diagonally has just swept); then the centre fires. Returns the events."""
    sx, sy = quadrant
    pts = sorted(set(C3) | set(C4))
    rows = [(t_old, cx + dx, cy + dy, p) for dx, dy in pts]
    new = [(dx, dy) for dx, dy in pts if dx * sx > 0 and dy * sy > 0]
    rows += [(t_new + i, cx + dx, cy + dy, p) for i, (dx, dy) in enumerate(new)]
    rows.append((t_new + 100, cx, cy, p))
    return ev(rows)


# ---- eFAST ------------------------------------------------------------------------------------------

def test_efast_wedge_is_a_corner():
    # the quadrant dx<0, dy<0 holds 3 contiguous pixels of the 16-circle and 4 of the 20-circle: in 3..6, 4..8
    e = wedge(20, 15)
    m = detect_efast(e, W, H)
    assert m[-1]
    assert m.sum() == 1  # the circle pixels themselves are not corners


def test_efast_straight_edge_is_not_a_corner():
    # a vertical edge moving right through the centre: pixel age grows with distance left of the edge,
    # nothing right of it has fired. The newest pixels are the two crossings (0, +-r): never one arc.
    cx, cy = 20, 15
    pts = sorted(set(C3) | set(C4), key=lambda d: d[0])
    rows = [(1_000 + 100 * (dx + 4), cx + dx, cy + dy, 1) for dx, dy in pts if dx <= 0]
    rows.sort()
    rows.append((2_000, cx, cy, 1))
    assert not detect_efast(ev(rows), W, H)[-1]


def test_efast_arc_too_long_is_not_a_corner():
    # a half-plane sweep: 7 of 16 / 9 of 20 newest pixels -> arcs longer than 6 / 8
    cx, cy = 20, 15
    pts = sorted(set(C3) | set(C4))
    rows = [(1_000, cx + dx, cy + dy, 1) for dx, dy in pts]
    rows += [(5_000, cx + dx, cy + dy, 1) for dx, dy in pts if dy < 0]
    rows.append((6_000, cx, cy, 1))
    assert not detect_efast(ev(rows), W, H)[-1]


def test_efast_border():
    # corners need the 4-px margin: centre at x = 4 is tested, x = 3 never; same at the far side
    assert detect_efast(wedge(4, 15), W, H)[-1]
    assert detect_efast(wedge(W - 5, 15), W, H)[-1]
    for cx, cy in ((3, 15), (W - 4, 15), (20, 3), (20, H - 4)):
        e = wedge(cx, cy)
        e = e[(e["x"] < W) & (e["y"] < H)]
        assert not detect_efast(e, W, H).any()


def test_efast_polarities_are_independent():
    e = wedge(20, 15, p=1)
    assert detect_efast(e, W, H)[-1]
    off_centre = e.copy()
    off_centre["p"][-1] = 0  # the centre event is OFF: the OFF surface is empty
    assert not detect_efast(off_centre, W, H)[-1]
    # newer OFF events on the ON wedge's "old" pixels change nothing for the ON centre
    noise = [(5_050, 20 + dx, 15 + dy, 0) for dx, dy in C3[:8]]
    rows = [tuple(int(v) for v in r) for r in e[:-1].tolist()] + noise + [tuple(int(v) for v in e[-1].tolist())]
    rows.sort(key=lambda r: r[0])
    assert detect_efast(ev(rows), W, H)[-1]


def _ref_is_feature(sae, x, y, w, h):
    """rpg_corner_events FastDetector::isFeature, restated literally (SAE already updated)."""
    if x < 4 or x >= w - 4 or y < 4 or y >= h - 4:
        return False
    for circle, lo, hi in ((C3, 3, 6), (C4, 4, 8)):
        n = len(circle)
        v = [sae[y + dy, x + dx] for dx, dy in circle]
        found = False
        for i in range(n):
            for s in range(lo, hi + 1):
                if v[i] < v[(i - 1) % n] or v[(i + s - 1) % n] < v[(i + s) % n]:
                    continue
                m = min(v[(i + j) % n] for j in range(s))
                if all(v[(i + j) % n] < m for j in range(s, n)):
                    found = True
                    break
            if found:
                break
        if not found:
            return False
    return True


def sector_sweeps(seed, n_trials=400, w=14, h=13, grid=1):
    """Random corner-like and edge-like configurations: every circle pixel fires, then those in a random
    angular sector fire again (jittered, times rounded to ``grid`` us to make ties), then the centre;
    plus random noise events. A mix of corners, near misses and ties."""
    rng = np.random.default_rng(seed)
    pts = sorted(set(C3) | set(C4))
    ang = np.array([np.arctan2(dy, dx) for dx, dy in pts])
    rows = []
    for k in range(n_trials):
        t0 = k * 20_000
        cx, cy = rng.integers(3, w - 3), rng.integers(3, h - 3)
        p = int(rng.integers(0, 2))
        a0, span = rng.uniform(-np.pi, np.pi), rng.uniform(0.3, 3.5)
        inside = ((ang - a0) % (2 * np.pi)) < span
        for (dx, dy), new in zip(pts, inside):
            rows.append((t0 + rng.integers(0, 3000), cx + dx, cy + dy, p))
            if new:
                rows.append((t0 + 5000 + rng.integers(0, 3000), cx + dx, cy + dy, p))
        for _ in range(5):
            rows.append((t0 + rng.integers(0, 9000), rng.integers(0, w), rng.integers(0, h), rng.integers(0, 2)))
        rows.append((t0 + 9500, cx, cy, p))
    a = np.array(rows, np.int64)
    a[:, 0] = a[:, 0] // grid * grid
    a = a[(a[:, 1] >= 0) & (a[:, 1] < w) & (a[:, 2] >= 0) & (a[:, 2] < h)]
    a = a[np.argsort(a[:, 0], kind="stable")]
    return make_events(a[:, 0], a[:, 1], a[:, 2], a[:, 3]), w, h


@pytest.mark.parametrize("grid", [1, 1000])  # distinct timestamps, and many ties
def test_efast_matches_reference_code(grid):
    e, w, h = sector_sweeps(grid, grid=grid)
    sae = np.full((2, h, w), -(1 << 62), np.int64)
    want = np.zeros(len(e), bool)
    for k, (tk, xk, yk, pk) in enumerate(e.tolist()):
        sae[pk, yk, xk] = tk
        want[k] = _ref_is_feature(sae[pk], xk, yk, w, h)
    got = detect_efast(e, w, h)
    assert want.sum() > 30 and (~want).sum() > 1000
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("cls", [EFast, ArcStar, Harris])
def test_chunks_give_the_same_answer(cls):
    rng = np.random.default_rng(7)
    n = 20_000
    e = make_events(np.sort(rng.integers(0, 2_000_000, n)), rng.integers(0, W, n), rng.integers(0, H, n),
                    rng.integers(0, 2, n))
    whole = cls(W, H).process(e)
    det = cls(W, H)
    parts = np.concatenate([det.process(c) for c in np.array_split(e, 7)])
    np.testing.assert_array_equal(parts, whole)
    assert det.events_in == n and det.corners_out == whole.sum()


def test_events_outside_the_sensor_are_ignored():
    e = wedge(20, 15)
    bad = ev([(0, W + 3, 2, 1), (1, 2, H, 0)])
    for f in (detect_efast, detect_arc, detect_harris):
        assert not f(bad, W, H).any()
    assert detect_efast(np.concatenate([bad, e]), W, H)[-1]


# ---- Arc* -------------------------------------------------------------------------------------------

def _ref_arc_valid(v, lo, hi):
    """arc_star_ros ArcStarDetector::isCorner, one circle, restated literally."""
    n = len(v)
    right = int(np.argmax(v))  # first maximum, as the strict '>' scan
    seg = v[right]
    left, right = (right - 1) % n, (right + 1) % n
    lv, rv = v[left], v[right]
    lmin, rmin = lv, rv
    it = 1
    while it < lo:
        if rv > lv:
            seg = min(seg, rmin)
            right = (right + 1) % n
            rv = v[right]
            rmin = min(rmin, rv)
        else:
            seg = min(seg, lmin)
            left = (left - 1) % n
            lv = v[left]
            lmin = min(lmin, lv)
        it += 1
    size = lo
    while it < n:
        if rv > lv:
            if rv >= seg:
                size = it + 1
                seg = min(seg, rmin)
            right = (right + 1) % n
            rv = v[right]
            rmin = min(rmin, rv)
        else:
            if lv >= seg:
                size = it + 1
                seg = min(seg, lmin)
            left = (left - 1) % n
            lv = v[left]
            lmin = min(lmin, lv)
        it += 1
    return size <= hi or (n - hi <= size <= n - lo)


@pytest.mark.parametrize("grid", [1, 1000])
def test_arcstar_matches_reference_code(grid):
    e, w, h = sector_sweeps(10 + grid, grid=grid)
    e["t"] *= 10  # spread the trials beyond the 50 ms filter
    n = len(e)
    never = -(1 << 62)
    sae = np.full((2, h, w), never, np.int64)
    latest = np.full((2, h, w), never, np.int64)
    want = np.zeros(n, bool)
    for k, (tk, xk, yk, pk) in enumerate(e.tolist()):
        last, last_inv = latest[pk, yk, xk], latest[1 - pk, yk, xk]
        latest[pk, yk, xk] = tk
        if not (tk > last + 50_000 or last_inv > last):
            continue
        sae[pk, yk, xk] = tk
        if xk < 4 or xk >= w - 4 or yk < 4 or yk >= h - 4:
            continue
        want[k] = all(_ref_arc_valid([sae[pk, yk + dy, xk + dx] for dx, dy in c], lo, hi)
                      for c, lo, hi in ((C3, 3, 6), (C4, 4, 8)))
    got = detect_arc(e, w, h)
    assert want.sum() > 10
    np.testing.assert_array_equal(got, want)


def test_arcstar_wedge_and_majority_corner():
    # (the sweep comes 99 ms after the first events: Arc*'s filter keeps a pixel's second event only
    # when it comes more than 50 ms after its first)
    assert not detect_arc(wedge(20, 15, t_new=5_000), W, H)[-1]
    assert detect_arc(wedge(20, 15, t_new=100_000), W, H)[-1]
    # the inverted wedge: all but the quadrant newest -> 13 of 16 / 16 of 20 newest, a "majority" corner
    # Arc* accepts (n - 6 <= 13 <= n - 3, 20 - 8 <= 16 <= 20 - 4) and eFAST does not (the newest
    # pixels share one timestamp, so no short arc is strictly newer than the rest)
    cx, cy = 20, 15
    pts = sorted(set(C3) | set(C4))
    rows = [(1_000, cx + dx, cy + dy, 1) for dx, dy in pts]
    rows += [(100_000, cx + dx, cy + dy, 1) for dx, dy in pts if not (dx < 0 and dy < 0)]
    rows.append((100_500, cx, cy, 1))
    e = ev(rows)
    assert detect_arc(e, W, H)[-1]
    assert not detect_efast(e, W, H)[-1]


def test_arcstar_filter():
    e = wedge(20, 15, t_new=100_000)
    again = ev([(int(e["t"][-1]) + 10_000, 20, 15, 1)])        # same pixel, same polarity, 10 ms later
    det = ArcStar(W, H)
    assert det.process(e)[-1]
    assert not det.process(again)[0]                          # filtered: within 50 ms
    det2 = ArcStar(W, H)
    det2.process(e)
    flip = ev([(int(e["t"][-1]) + 5_000, 20, 15, 0)])          # the other polarity fired in between
    det2.process(flip)
    assert det2.process(again)[0]


# ---- Harris -----------------------------------------------------------------------------------------

def _cv2_harris_score(patch):
    """det - 0.04 tr^2 of the Gaussian-weighted (sigma 1, 5x5, normalised) structure tensor of the 5x5
    'valid' Sobel-5 derivatives of a 9x9 binary patch (cv2 kernels, scaled by their max, 12)."""
    kx, ky = cv2.getDerivKernels(1, 0, 5)
    gx = (ky @ kx.T) / 12.0              # d/dx (columns), smoothing along rows
    p = patch.astype(np.float64)
    dx = cv2.filter2D(p, -1, gx, borderType=cv2.BORDER_CONSTANT)[2:7, 2:7]
    dy = cv2.filter2D(p, -1, gx.T, borderType=cv2.BORDER_CONSTANT)[2:7, 2:7]
    g = cv2.getGaussianKernel(5, 1.0)
    g = g @ g.T
    g /= g.sum()
    a, b, d = (g * dx * dx).sum(), (g * dx * dy).sum(), (g * dy * dy).sum()
    return a * d - b * b - 0.04 * (a + d) ** 2


def _harris_events(cx, cy, newest):
    """Old events fill the 9x9 window, then the 25 `newest` (offsets, centre last)."""
    rows = [(1_000 + i, cx + dx, cy + dy, 1) for i, (dx, dy) in
            enumerate((dx, dy) for dy in range(-4, 5) for dx in range(-4, 5))]
    rows += [(10_000 + i, cx + dx, cy + dy, 1) for i, (dx, dy) in enumerate(newest)]
    return ev(rows)


def test_harris_corner_and_edge():
    cx, cy = 20, 15
    block = [(dx, dy) for dy in range(-4, 1) for dx in range(-4, 1) if (dx, dy) != (0, 0)] + [(0, 0)]
    band = [(dx, dy) for dy in range(-4, 5) for dx in (-2, -1, 0) if (dx, dy) != (0, 0)][:24] + [(0, 0)]
    for newest, want in ((block, True), (band, False)):
        assert len(newest) == 25
        patch = np.zeros((9, 9))
        for dx, dy in newest:
            patch[dy + 4, dx + 4] = 1
        expected = _cv2_harris_score(patch) > 8.0
        assert expected == want
        assert detect_harris(_harris_events(cx, cy, newest), W, H)[-1] == want


def test_harris_needs_a_full_queue():
    # the corner block with one pixel left out: 24 distinct pixels fired around the centre, the queue
    # is not full, no score, no corner; the 25th makes it a corner
    block = [(dx, dy) for dy in range(-4, 1) for dx in range(-4, 1) if (dx, dy) != (0, 0)]
    rows = [(10_000 + i, 20 + dx, 15 + dy, 1) for i, (dx, dy) in enumerate(block[1:])]
    assert not detect_harris(ev(rows + [(20_000, 20, 15, 1)]), W, H)[-1]
    rows.insert(0, (9_000, 20 + block[0][0], 15 + block[0][1], 1))
    assert detect_harris(ev(rows + [(20_000, 20, 15, 1)]), W, H)[-1]


# ---- metrics ----------------------------------------------------------------------------------------

def test_reduction():
    assert reduction_pct(1000, 50) == pytest.approx(95.0)
    assert np.isnan(reduction_pct(0, 0))


def _corner_events(t, x, y):
    return make_events(np.asarray(t, np.int64), np.rint(x), np.rint(y), np.ones(len(t)))


def test_ft_straight_track_scatter_and_clutter():
    t = np.linspace(0, 150_000, 60).astype(np.int64)
    track = _corner_events(t, 20 + t * 1e-4, 30 - t * 0.5e-4)     # 10 px/s right, 5 px/s up
    assert ft_pct(track) == pytest.approx(100.0)
    rng = np.random.default_rng(0)
    scatter = _corner_events(np.sort(rng.integers(0, 150_000, 60)), rng.uniform(0, 200, 60), rng.uniform(0, 200, 60))
    assert ft_pct(scatter) == 0.0
    # the same track with as many events again in the 3.5..5 px annulus: outer/inner = 100 % > 25 %
    ang = rng.uniform(0, 2 * np.pi, 60)
    ring = _corner_events(t, 20 + t * 1e-4 + 4.2 * np.cos(ang), 30 - t * 0.5e-4 + 4.2 * np.sin(ang))
    both = np.sort(np.concatenate([track, ring]), order="t")
    assert feature_track_mask(both).sum() == 0
    # the order of the corner events does not matter
    shuffled = track[np.random.default_rng(1).permutation(len(track))]
    assert feature_track_mask(shuffled).all()
    # too few events for a track (29 < 30 inner)
    assert ft_pct(track[::3][:29]) == 0.0


def test_ft_grid_kernel_gives_the_direct_definition():
    """The near-linear FT kernel (cells + time slices) returns exactly the O(N K) definition's mask, on
    the eFAST corners of a real recording and on moving tracks with clutter."""
    from tasks.corners.metrics import _feature_track_mask_direct
    rec = encoders.read(data_file("inivation/davis240c_translboxes_imu.aedat"))
    ev = rec.events[:60_000]
    corners = ev[detect_efast(ev, rec.width, rec.height)]
    assert len(corners) > 2000
    np.testing.assert_array_equal(feature_track_mask(corners), _feature_track_mask_direct(corners))
    rng = np.random.default_rng(2)
    t = np.sort(rng.integers(0, 400_000, 6000))
    fast = _corner_events(t, 10 + t * 1e-3 + rng.normal(0, 1, len(t)), 50 + rng.normal(0, 1, len(t)))  # 1000 px/s
    clutter = _corner_events(np.sort(rng.integers(0, 400_000, 3000)), rng.uniform(0, 450, 3000), rng.uniform(0, 99, 3000))
    both = np.sort(np.concatenate([fast, clutter]), order="t")
    got = feature_track_mask(both)
    np.testing.assert_array_equal(got, _feature_track_mask_direct(both))
    assert 0 < got.sum() < len(both)


def test_truth_scores_by_hand():
    events = make_events(np.arange(6) * 1000, np.zeros(6), np.zeros(6), np.ones(6))
    dist = np.array([0.5, 1.5, 3.0, 10.0, 0.2, 2.5])
    ids = np.array([0, 0, 1, 1, 0, 1])
    mask = np.array([True, False, True, True, False, False])
    s = truth_scores(events, mask, dist, ids, radii=(2.0, 3.5))
    assert s["precision_pct@2"] == pytest.approx(100 / 3)      # 0.5 of (0.5, 3.0, 10)
    assert s["precision_pct@3.5"] == pytest.approx(200 / 3)    # 0.5, 3.0
    assert s["recall_pct@2"] == pytest.approx(100 / 3)         # near(2): 0.5 1.5 0.2 -> one kept
    assert s["recall_pct@3.5"] == pytest.approx(40.0)          # near: 0.5 1.5 3.0 0.2 2.5 -> two kept
    assert s["coverage_pct@3.5"] == pytest.approx(100.0)       # (id0, bin0) and (id1, bin0) both hit
    assert s["dist_px"] == pytest.approx(1.75)                 # median of 0.5, 3.0
