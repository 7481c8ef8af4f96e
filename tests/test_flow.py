"""Flow baselines (plane fitting with lifetime, Benosman 2014, event Lucas-Kanade), lifetime images and
the measures: against analytic edges and hand-built time surfaces, and pieces == whole."""
import numpy as np
import pytest

from encoders import scenes
from encoders.errors import TimeOrderError
from encoders.events import make_events
from encoders.simulator import get_sensor
from tasks.flow import (FLOW_DTYPE, Benosman, LucasKanade, PlaneFit, SpikingFlow, apply_thinning, flow_scores,
                        has_flow, lifetime_scores, make_estimator, render_lifetime)
from tasks.flow.lifetime import edge_sharpness, lifetime_figure, window_frame
from tasks.flow.metrics import flow_errors, truth_mask

ESTIMATORS = ["planefit", "planefit7", "benosman", "lk", "snn"]


@pytest.fixture(scope="module")
def bars_small():
    s = scenes.get("bars", width=96, height=72, duration=0.15, n_bars=3, speed=120.0, seed=2)
    ev = s.events(seed=1, sensor=get_sensor("davis240", width=None, height=None)).read().events   # its noise
    return s, ev


def _plane_events(vx, vy, w=24, h=20, t0=10_000, noise=None, rng=None):
    """Every pixel fires once, at the time a straight edge moving at (vx, vy) px/s reaches its centre:
    a perfect time-surface plane (the edge normal is along the velocity)."""
    ys, xs = np.mgrid[0:h, 0:w]
    sp2 = vx * vx + vy * vy
    t = t0 + 1e6 * (xs * vx + ys * vy) / sp2
    t = t - t.min() + t0
    if noise is not None:
        t = t + noise(rng, t.shape)
    order = np.argsort(t.ravel(), kind="stable")
    return make_events(np.round(t.ravel()[order]).astype(np.int64), xs.ravel()[order], ys.ravel()[order],
                       np.ones(w * h, np.int64))


@pytest.mark.parametrize("name", ESTIMATORS)
def test_pieces_equal_whole(name, bars_small):
    s, ev = bars_small
    whole = make_estimator(name, s.width, s.height).process(ev)
    est = make_estimator(name, s.width, s.height)
    rng = np.random.default_rng(0)
    cuts = np.sort(rng.choice(np.arange(1, len(ev)), 25, replace=False))
    # a cut inside a run of events sharing one microsecond as well
    same = np.flatnonzero(ev["t"][1:] == ev["t"][:-1])
    if same.size:
        cuts = np.unique(np.concatenate([cuts, same[:3] + 1]))
    parts = np.concatenate([est.process(c) for c in np.split(ev, cuts)])
    for f in FLOW_DTYPE.names:                        # field by field: NaN (no flow) equals NaN
        np.testing.assert_array_equal(parts[f], whole[f])
    assert est.events_in == len(ev) and est.flows_out == int(has_flow(whole).sum())
    assert has_flow(whole).mean() > 0.2


@pytest.mark.parametrize("vx,vy", [(100.0, 0.0), (0.0, -60.0), (80.0, 80.0), (-150.0, 50.0)])
@pytest.mark.parametrize("name", ["planefit", "planefit7", "benosman", "snn"])
def test_plane_fits_recover_a_planar_time_surface(name, vx, vy):
    ev = _plane_events(vx, vy)
    fl = make_estimator(name, 24, 20).process(ev)
    ok = has_flow(fl)
    assert ok.mean() > 0.6
    sp = np.hypot(vx, vy)
    err = np.hypot(fl["vx"][ok] - vx, fl["vy"][ok] - vy)
    # exact times up to 0.5 us rounding (the spiking read-out: its time bands, about +-5 %)
    tol = 0.08 if name == "snn" else 0.01
    assert np.median(err) < tol * sp
    np.testing.assert_allclose(np.median(fl["lifetime"][ok]), 1.0 / sp, rtol=tol)


def test_ransac_ignores_outlier_pixels():
    # a planar surface with 15 % of the pixels at random times: RANSAC keeps the plane
    rng = np.random.default_rng(3)

    def noise(r, shape):
        out = np.zeros(shape)
        bad = r.random(shape) < 0.15
        out[bad] = r.uniform(-20_000, 20_000, bad.sum())
        return out
    ev = _plane_events(100.0, 30.0, noise=noise, rng=rng)
    for name in ("planefit", "planefit7"):
        fl = make_estimator(name, 24, 20).process(ev)
        ok = has_flow(fl)
        err = np.hypot(fl["vx"][ok] - 100.0, fl["vy"][ok] - 30.0)
        assert np.median(err) < 2.0 and ok.mean() > 0.4


def test_isolated_events_are_noise():
    rng = np.random.default_rng(1)
    n = 300
    ev = make_events(np.sort(rng.integers(0, 3_000_000, n)), rng.integers(0, 200, n), rng.integers(0, 150, n),
                     rng.integers(0, 2, n))
    for name in ("planefit", "planefit7", "benosman", "snn"):
        fl = make_estimator(name, 200, 150).process(ev)
        assert not has_flow(fl).any()
        assert (fl["lifetime"] == 0).all()


def test_edge_speed_and_lifetime_on_a_simulated_edge():
    # one vertical edge at 100 px/s through the simulator: every method finds the direction and nearly
    # every lifetime is within 10 ms of 1 / speed = 10 ms (the thesis: > 90 %). Measured median speeds:
    # planefit 109, snn 111, benosman 133, lk 112 px/s - each pixel fires ~6 events while the edge
    # crosses it (log steps of 0.2 over a 4:1 contrast), so the newest events lie on a slightly steeper
    # surface than the edge's arrival times
    s = scenes.get("edge", width=64, height=24, duration=0.5, speed=100.0)
    ev = s.events().read().events
    tr = {"flow": np.tile([100.0, 0.0], (len(ev), 1)), "lifetime": np.full(len(ev), 0.01)}
    for name in ESTIMATORS:
        fl = make_estimator(name, 64, 24).process(ev)
        sc = flow_scores(fl, tr["flow"], tr["lifetime"])
        assert sc["angular_error_median_deg"] < 10, name
        med = np.median(fl["vx"][has_flow(fl)])
        lo, hi = {"benosman": (95, 145), "lk": (50, 200)}.get(name, (95, 120))
        assert lo < med < hi, name
        if name != "lk":
            assert sc["lifetime_within_10ms_pct"] > 90, name


def test_thinning_cuts_the_lifetime_of_the_pixel_behind(bars_small):
    s, ev = bars_small
    fl = PlaneFit(s.width, s.height).process(ev)
    cut = fl["cuts"] >= 0
    assert cut.mean() > 0.03
    src, k = np.flatnonzero(cut), fl["cuts"][cut]
    assert np.all(k < src)                                   # only earlier events are cut
    # the cut event is at a neighbouring pixel against the flow, of the same polarity
    dx = ev["x"][k].astype(int) - ev["x"][src].astype(int)
    dy = ev["y"][k].astype(int) - ev["y"][src].astype(int)
    assert np.all(np.maximum(abs(dx), abs(dy)) == 1) and np.all(ev["p"][k] == ev["p"][src])
    assert np.all(dx * fl["vx"][src] + dy * fl["vy"][src] < 0)
    tau = apply_thinning(fl, ev["t"])
    assert np.all(tau <= fl["lifetime"] + 1e-9)
    np.testing.assert_allclose(tau[k], np.minimum(fl["lifetime"][k], (ev["t"][src] - ev["t"][k]) * 1e-6),
                               rtol=1e-6, atol=1e-9)
    off = PlaneFit(s.width, s.height, thin=False).process(ev)
    assert (off["cuts"] == -1).all()
    np.testing.assert_array_equal(off["vx"], fl["vx"])        # thinning changes lifetimes only


def test_lifetime_image_is_sharper_than_fixed_windows(bars_small):
    s, ev = bars_small
    fl = PlaneFit(s.width, s.height).process(ev)
    tau = apply_thinning(fl, ev["t"])
    t = int(ev["t"][len(ev) // 2])
    life = render_lifetime(ev, tau, t, s.width, s.height)
    w30 = np.sign(window_frame(ev, t, 30_000, s.width, s.height))
    assert (life != 0).sum() > 50
    assert edge_sharpness(life) < edge_sharpness(w30)
    fig = lifetime_figure(ev, tau, t, s.width, s.height, title="bars")
    assert fig.ndim == 3 and fig.shape[2] == 3 and fig.dtype == np.uint8


def test_render_lifetime_by_hand():
    ev = make_events([0, 100, 200, 250], [1, 1, 2, 0], [0, 0, 1, 1], [1, 0, 1, 1])
    tau = np.array([1e-3, 50e-6, 0.0, 1e-3])
    img = render_lifetime(ev, tau, 120, 3, 2)
    np.testing.assert_array_equal(img, [[0, -1, 0], [0, 0, 0]])          # the latest alive event: OFF
    img = render_lifetime(ev, tau, 160, 3, 2)
    np.testing.assert_array_equal(img, [[0, 1, 0], [0, 0, 0]])           # it died at 150 us: the ON shows
    img = render_lifetime(ev, tau, 260, 3, 2)
    np.testing.assert_array_equal(img, [[0, 1, 0], [1, 0, 0]])           # zero lifetime: never drawn
    assert render_lifetime(ev, tau, 2000, 3, 2).sum() == 0
    with pytest.raises(ValueError, match="tau has shape"):
        render_lifetime(ev, tau[:2], 0, 3, 2)
    with pytest.raises(ValueError, match="outside"):
        render_lifetime(ev, tau, 0, 2, 2)
    assert render_lifetime(ev, tau, 120).shape == (2, 3)               # size from the events


def test_bad_input_and_parameters():
    ev = make_events([10, 5], [0, 1], [0, 0], [1, 1])
    for name in ("planefit", "benosman", "lk", "snn"):
        with pytest.raises(TimeOrderError):
            make_estimator(name, 4, 4).process(ev)
        with pytest.raises(ValueError, match="outside"):
            make_estimator(name, 4, 4).process(make_events([1], [9], [0], [1]))
        est = make_estimator(name, 4, 4)
        est.process(make_events([10], [0], [0], [1]))
        with pytest.raises(TimeOrderError):
            est.process(make_events([9], [0], [0], [1]))        # chunks must not go back in time
        assert len(est.process(make_events([], [], [], []))) == 0
    with pytest.raises(ValueError, match="odd"):
        PlaneFit(10, 10, n=4)
    with pytest.raises(ValueError):
        PlaneFit(10, 10, eps=1.5)
    with pytest.raises(ValueError):
        Benosman(10, 10, min_points=2)
    with pytest.raises(ValueError):
        LucasKanade(10, 10, tau_s=0)
    with pytest.raises(ValueError, match="thresholds"):
        SpikingFlow(10, 10, thresholds_us=(10, 5, 20))
    with pytest.raises(ValueError, match="unknown flow method"):
        make_estimator("horn", 10, 10)
    with pytest.raises(ValueError, match="sensor size"):
        PlaneFit(None, 10)


def test_metrics_by_hand():
    fl = np.zeros(4, FLOW_DTYPE)
    fl["vx"] = [10.0, 0.0, np.nan, 100.0]
    fl["vy"] = [0.0, 10.0, np.nan, 0.0]
    fl["lifetime"] = [0.1, 0.1, 0.0, 0.0101]
    truth = np.array([[10.0, 0.0], [10.0, 0.0], [5.0, 5.0], [100.0, 100.0]])
    sc = flow_scores(fl, truth, true_lifetime=[0.1, 0.1005, 0.2, 0.02])
    assert sc["flows"] == 3 and sc["scored"] == 3 and sc["density_pct"] == 75.0
    ee = np.array([0.0, np.sqrt(200.0), 100.0])
    assert sc["aee"] == pytest.approx(ee.mean())
    assert sc["aee_1px"] == pytest.approx(np.mean(ee / np.array([10.0, 10.0, np.hypot(100, 100)])))
    assert sc["angular_error_deg"] == pytest.approx(np.mean([0.0, 90.0, 45.0]))
    # outliers: EE over 1/32 s > 3 px and > 5 % of the true displacement: only the last one (3.1 px)
    assert sc["outlier_pct"] == pytest.approx(100.0 / 3)
    # lifetimes (events with a lifetime > 0: three): errors 0, 0.5 ms, 9.9 ms
    assert sc["lifetime_scored"] == 3
    assert sc["lifetime_within_1ms_pct"] == pytest.approx(200.0 / 3)
    assert sc["lifetime_within_10ms_pct"] == pytest.approx(100.0)
    ls = lifetime_scores([0.0, 0.05], [0.01, 0.01])
    assert ls["lifetime_scored"] == 1 and ls["lifetime_within_10ms_pct"] == 0.0
    e = flow_errors([1.0], [0.0], np.array([[0.0, 0.0]]))
    assert np.isnan(e["rel"][0]) and np.isnan(e["angle"][0])
    m = truth_mask(np.array([[10.0, 0.0], [0.5, 0.0], [np.nan, 0.0], [10.0, 0.0]]),
                   np.array([[10.0, 0.0], [0.5, 0.0], [0.0, 0.0], [0.5, 0.0]]))
    np.testing.assert_array_equal(m, [True, False, False, False])


def test_keep_newest_is_a_stable_sort_by_age():
    """The window's newer half (the plane fit's and the spiking read-out's selection) against numpy's stable
    sort: the ``keep`` largest ``dts``, ties to the earlier points, returned in the window's order."""
    from tasks.flow._planes import keep_newest
    rng = np.random.default_rng(3)
    for trial in range(300):
        n = int(rng.integers(1, 49))
        keep = int(rng.integers(1, 30))
        ages = rng.integers(0, [5, 50, 100_000][trial % 3], n)          # many ties, few ties
        dxs, dys = rng.integers(-3, 4, n).astype(float), rng.integers(-3, 4, n).astype(float)
        dts = -ages.astype(float)
        order = np.argsort(ages, kind="stable")[:keep]
        want = np.sort(order)                                             # back to raster order
        bx, by, bt = dxs.copy(), dys.copy(), dts.copy()
        m = keep_newest(n, keep, bx, by, bt, ages.astype(np.int64).copy())
        assert m == min(n, keep)
        np.testing.assert_array_equal(bt[:m], dts[want])
        np.testing.assert_array_equal(bx[:m], dxs[want])
        np.testing.assert_array_equal(by[:m], dys[want])


def test_ransac_pruning_keeps_the_best_draw():
    """Abandoning draws that cannot reach ``min_inliers`` returns the same plane as the exhaustive search
    whenever that plane is accepted, and leaves the generator where the exhaustive search does."""
    from tasks.flow._planes import new_rng_state, ransac_through_origin
    rng = np.random.default_rng(4)
    accepted = 0
    for trial in range(400):
        n = int(rng.integers(2, 25))
        dxs, dys = rng.integers(-3, 4, n).astype(float), rng.integers(-3, 4, n).astype(float)
        dts = -(300.0 * dxs + 120.0 * dys) - 1500.0
        bad = rng.random(n) < rng.random()                                # a random share of outliers
        dts[bad] = -rng.uniform(0, 20_000, bad.sum())
        min_in = int(rng.integers(1, n + 2))
        r0, r1 = new_rng_state(trial), new_rng_state(trial)
        full = ransac_through_origin(n, dxs, dys, dts, 8, 400.0, r0, 0)
        pruned = ransac_through_origin(n, dxs, dys, dts, 8, 400.0, r1, min_in)
        assert r0[0] == r1[0]
        assert (full[0] >= min_in) == (pruned[0] >= min_in)
        if full[0] >= min_in:
            accepted += 1
            assert full == pruned
    assert accepted > 50
