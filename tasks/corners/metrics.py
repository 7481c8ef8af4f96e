"""How good a corner stream is: event-rate reduction, feature-track share (FT), and -- on the simulator's
polygon scenes -- precision, recall and localisation error against the exact corners.

Definitions (also in docs/corners.md):

- reduction_pct = 100 * (1 - corners / events).
- FT (feature-track share): the share of corner events lying on a feature track. A corner event c is on
  a track when the corner events around it form a space-time *oblique cylinder* through c: fit the
  track's image velocity v through c by least squares over the corner events within +-``window_us``
  and ``outer_px`` of the moving axis x(t) = x_c + v (t - t_c) (three refits, starting from v = 0 over
  a quarter of the window and doubling it), then count the corner events within ``inner_px`` (3 px) of
  the axis ("inner") and within ``inner_px``..``outer_px`` (3..5 px, "outer"). c is on a track when
  inner >= ``min_inner`` (30) and outer <= ``max_ratio`` (25 %) * inner: many corner events along one
  thin line in space-time, little clutter around it. (Our reconstruction of the procedure of Mueggler
  et al. 2017, whose exact text we could not retrieve: the thresholds are theirs, the fitting is ours.)
- On scenes with exact corners (``truth.nearest_corner``): an event's *corner distance* is the distance
  from its pixel centre to the nearest visible true corner at its time.
  precision@r = share of corner events with corner distance <= r;
  recall@r = share of the *true-corner events* (all input events with corner distance <= r, i.e. the
  events a perfect detector would keep) that the detector kept;
  coverage@r = share of (true corner, 10 ms bin) pairs, among those with at least one true-corner event,
  that got at least one corner event within r (does the detector find the corner at all, at that time);
  dist_px = median corner distance of the corner events that lie within the larger radius.
"""
from __future__ import annotations

import numba
import numpy as np


def reduction_pct(n_events: int, n_corners: int) -> float:
    return float("nan") if n_events == 0 else 100.0 * (1.0 - n_corners / n_events)


@numba.njit(cache=True)
def _ft_kernel(t, x, y, window_us, inner, outer, min_inner, max_ratio, on_track):
    n = t.shape[0]
    lo = 0
    hi = 0
    r_in2 = inner * inner
    r_out2 = outer * outer
    for i in range(n):
        ti = t[i]
        while lo < n and t[lo] < ti - window_us:
            lo += 1
        while hi < n and t[hi] <= ti + window_us:
            hi += 1
        xi = x[i]
        yi = y[i]
        vx = 0.0
        vy = 0.0
        w = window_us / 4.0
        for it in range(3):  # refit the axis velocity through c, widening the time window
            sxt = 0.0
            syt = 0.0
            stt = 0.0
            for j in range(lo, hi):
                dt = float(t[j] - ti)
                if dt < -w or dt > w:
                    continue
                ex = x[j] - xi - vx * dt
                ey = y[j] - yi - vy * dt
                if ex * ex + ey * ey <= r_out2:
                    sxt += (x[j] - xi) * dt
                    syt += (y[j] - yi) * dt
                    stt += dt * dt
            if stt > 0.0:
                vx = sxt / stt
                vy = syt / stt
            w = min(2.0 * w, float(window_us))
        n_in = 0
        n_out = 0
        for j in range(lo, hi):
            dt = float(t[j] - ti)
            ex = x[j] - xi - vx * dt
            ey = y[j] - yi - vy * dt
            d2 = ex * ex + ey * ey
            if d2 <= r_in2:
                n_in += 1
            elif d2 <= r_out2:
                n_out += 1
        on_track[i] = n_in >= min_inner and n_out <= max_ratio * n_in
    return 0


CELL_PX = 8   # grid cell of the near-linear FT kernel (px)


@numba.njit(cache=True, nogil=True)
def _cells(ti, xi, yi, vx, vy, w, outer, ncx, ncy, cells):
    """The grid cells (ids into ``cells``) that the band of +-outer px around the axis x(t) = xi + v (t - ti),
    |t - ti| <= w, can reach: every corner the exact test could count lies in one of them. Returns how many."""
    x0 = xi + min(vx * -w, vx * w) - outer
    x1 = xi + max(vx * -w, vx * w) + outer
    y0 = yi + min(vy * -w, vy * w) - outer
    y1 = yi + max(vy * -w, vy * w) + outer
    cx0 = max(0, int(np.floor(x0 / CELL_PX)))
    cx1 = min(ncx - 1, int(np.floor(x1 / CELL_PX)))
    cy0 = max(0, int(np.floor(y0 / CELL_PX)))
    cy1 = min(ncy - 1, int(np.floor(y1 / CELL_PX)))
    half = CELL_PX * 0.7072 + outer          # a cell's centre to its corner, plus the band
    vv = vx * vx + vy * vy
    k = 0
    for cy in range(cy0, cy1 + 1):
        for cx in range(cx0, cx1 + 1):
            px = (cx + 0.5) * CELL_PX - xi   # nearest point of the axis segment to the cell's centre
            py = (cy + 0.5) * CELL_PX - yi
            s = 0.0
            if vv > 0.0:
                s = max(-w, min(w, (px * vx + py * vy) / vv))
            dx = px - vx * s
            dy = py - vy * s
            if dx * dx + dy * dy <= half * half and k < cells.shape[0]:
                cells[k] = cy * ncx + cx
                k += 1
    return k


@numba.njit(cache=True, nogil=True)
def _slice(t, cell_start, cell_idx, c, lo_t):
    """(first entry of cell c with t >= lo_t, end of the cell); entries are time-ordered."""
    lo = cell_start[c]
    hi = cell_start[c + 1]
    end = hi
    while lo < hi:
        m = (lo + hi) >> 1
        if t[cell_idx[m]] < lo_t:
            lo = m + 1
        else:
            hi = m
    return lo, end


@numba.njit(cache=True, nogil=True)
def _ft_one(i, t, x, y, window_us, inner, outer, min_inner, max_ratio, cell_start, cell_idx, ncx, ncy, cells):
    """The FT test of corner i, visiting only the cells its band can reach. The least-squares sums are of
    integers, accumulated as int64: exact, so the visiting order does not matter and the result is the
    direct kernel's (whose float64 sums of the same integers are exact below 2**53)."""
    ti = t[i]
    xi = x[i]
    yi = y[i]
    r_in2 = inner * inner
    r_out2 = outer * outer
    vx = 0.0
    vy = 0.0
    w = window_us / 4.0
    for it in range(3):
        wf = np.floor(w)                    # integer times: |dt| <= w  <=>  |dt| <= floor(w)
        nc = _cells(ti, xi, yi, vx, vy, wf, outer, ncx, ncy, cells)
        sxt = np.int64(0)
        syt = np.int64(0)
        stt = np.int64(0)
        for q in range(nc):
            a, b = _slice(t, cell_start, cell_idx, cells[q], ti - np.int64(wf))
            for e in range(a, b):
                j = cell_idx[e]
                d = t[j] - ti
                if d > wf:
                    break
                dt = float(d)
                ex = x[j] - xi - vx * dt
                ey = y[j] - yi - vy * dt
                if ex * ex + ey * ey <= r_out2:
                    sxt += np.int64(x[j] - xi) * d
                    syt += np.int64(y[j] - yi) * d
                    stt += d * d
        if stt > 0:
            vx = float(sxt) / float(stt)
            vy = float(syt) / float(stt)
        w = min(2.0 * w, float(window_us))
    wf = np.floor(window_us)
    nc = _cells(ti, xi, yi, vx, vy, wf, outer, ncx, ncy, cells)
    n_in = 0
    n_out = 0
    for q in range(nc):
        a, b = _slice(t, cell_start, cell_idx, cells[q], ti - np.int64(wf))
        for e in range(a, b):
            j = cell_idx[e]
            d = t[j] - ti
            if d > wf:
                break
            dt = float(d)
            ex = x[j] - xi - vx * dt
            ey = y[j] - yi - vy * dt
            d2 = ex * ex + ey * ey
            if d2 <= r_in2:
                n_in += 1
            elif d2 <= r_out2:
                n_out += 1
    return n_in >= min_inner and n_out <= max_ratio * n_in


@numba.njit(cache=True, nogil=True)
def _ft_grid_kernel(t, x, y, window_us, inner, outer, min_inner, max_ratio, cell_start, cell_idx, ncx, ncy,
                    on_track, start, stop, cells):
    for i in range(start, stop):
        on_track[i] = _ft_one(i, t, x, y, window_us, inner, outer, min_inner, max_ratio, cell_start, cell_idx,
                              ncx, ncy, cells)
    return stop


def feature_track_mask(corners, window_us: int = 100_000, inner_px: float = 3.0, outer_px: float = 5.0,
                       min_inner: int = 30, max_ratio: float = 0.25, progress=None) -> np.ndarray:
    """Per corner event: does it lie on a feature track (see the module docstring)?

    Cost: near-linear. The corners are binned into 8 px cells (each cell's list time-ordered); a corner's
    test visits only the cells that the band of ``outer_px`` around its moving axis crosses, and within them
    the +-window slice found by bisection, then runs the exact arithmetic of the direct kernel on those
    candidates in time order, so the mask is the one ``_ft_kernel`` (O(N K): every corner within +-window,
    anywhere in the image) gives (``tests/test_corners.py`` checks both agree). ``progress``: a callable
    taking the number of corners done (a tqdm ``update``)."""
    out = np.zeros(len(corners), np.bool_)
    if not len(corners):
        return out
    order = None
    t = np.asarray(corners["t"], np.int64)
    if np.any(t[1:] < t[:-1]):
        order = np.argsort(t, kind="stable")
        corners = corners[order]
    t = np.ascontiguousarray(corners["t"], np.int64)
    xs, ys = corners["x"].astype(np.float64), corners["y"].astype(np.float64)
    ncx = int(xs.max()) // CELL_PX + 1
    ncy = int(ys.max()) // CELL_PX + 1
    cell = (ys.astype(np.int64) // CELL_PX) * ncx + xs.astype(np.int64) // CELL_PX
    cell_idx = np.argsort(cell, kind="stable").astype(np.int64)     # per cell, in time order
    cell_start = np.zeros(ncx * ncy + 1, np.int64)
    np.cumsum(np.bincount(cell, minlength=ncx * ncy), out=cell_start[1:])
    res = np.zeros(len(corners), np.bool_)
    cells = np.empty(ncx * ncy, np.int64)   # scratch: the cells of one corner's band (reused)
    step = 1 << 14
    for i in range(0, len(corners), step):
        stop = min(len(corners), i + step)
        _ft_grid_kernel(t, xs, ys, float(window_us), float(inner_px), float(outer_px), int(min_inner),
                        float(max_ratio), cell_start, cell_idx, ncx, ncy, res, i, stop, cells)
        if progress is not None:
            progress(stop - i)
    if order is None:
        return res
    out[order] = res
    return out


def _feature_track_mask_direct(corners, window_us=100_000, inner_px=3.0, outer_px=5.0, min_inner=30,
                               max_ratio=0.25):
    """The O(N K) definition, kept as the reference the grid kernel is tested against."""
    order = np.argsort(corners["t"], kind="stable")
    c = corners[order]
    res = np.zeros(len(c), np.bool_)
    _ft_kernel(np.ascontiguousarray(c["t"], np.int64), c["x"].astype(np.float64), c["y"].astype(np.float64),
               float(window_us), float(inner_px), float(outer_px), int(min_inner), float(max_ratio), res)
    out = np.zeros(len(c), np.bool_)
    out[order] = res
    return out


def ft_pct(corners, **kw) -> float:
    """Share (%) of corner events on feature tracks (nan without corners)."""
    if len(corners) == 0:
        return float("nan")
    return 100.0 * float(feature_track_mask(corners, **kw).mean())


def truth_scores(events, mask, dist, ids, radii=(2.0, 3.5), bin_us: int = 10_000) -> dict:
    """Precision / recall / coverage (%) at each radius and the median localisation error.

    ``dist``, ``ids``: each input event's distance to (and id of) the nearest visible true corner
    (``truth.nearest_corner(events)``); ``mask``: the detector's corner mask over the same events.
    """
    mask = np.asarray(mask, bool)
    dist = np.asarray(dist, np.float64)
    out = {}
    n_det = int(mask.sum())
    d_det = dist[mask]
    t_bin = (events["t"] - (events["t"][0] if len(events) else 0)) // bin_us
    for r in radii:
        key = f"{r:g}"
        near = dist <= r
        out[f"precision_pct@{key}"] = 100.0 * float((d_det <= r).mean()) if n_det else float("nan")
        out[f"recall_pct@{key}"] = 100.0 * float(mask[near].mean()) if near.any() else float("nan")
        if near.any():
            pairs = np.unique(np.stack([ids[near], t_bin[near]], 1), axis=0)
            hit = np.unique(np.stack([ids[near & mask], t_bin[near & mask]], 1), axis=0)
            out[f"coverage_pct@{key}"] = 100.0 * len(hit) / len(pairs)
        else:
            out[f"coverage_pct@{key}"] = float("nan")
    rmax = max(radii)
    close = d_det[d_det <= rmax]
    out["dist_px"] = float(np.median(close)) if len(close) else float("nan")
    return out
