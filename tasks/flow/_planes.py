"""numba helpers shared by the plane-fitting estimators: the neighbourhood of an event on the Surface of
Active Events, plane fits ``t = a x + b y + c`` and the step from a plane to flow and lifetime.

Coordinates are relative to the event (``dx, dy`` in px) and times relative to it (``dt = t_i - t_e`` in us,
<= 0 for past events), so the plane's gradient ``g = (a, b)`` is in us/px: the time the edge takes to move
one pixel along x and y. An edge moving with normal velocity ``v`` gives ``g = v / |v|^2``, so
``v = g / |g|^2`` (px/us) and the lifetime ``|g|`` (us) - the thesis' ``sqrt(n1^2 + n2^2) / n3`` for the plane
normal ``n = (-a, -b, 1)``.
"""
from __future__ import annotations

import math

import numba
import numpy as np

US = 1e-6


@numba.njit(cache=True, inline="always")
def gather(sae, pol, ex, ey, t, radius, max_age, dxs, dys, dts):
    """The past events of the (2 radius + 1)^2 window around (ex, ey) on polarity plane ``pol`` of ``sae``
    (the event's own pixel excluded), at most ``max_age`` us old; returns their number, with offsets and
    relative times (<= 0) in ``dxs, dys, dts``."""
    h, w = sae.shape[1], sae.shape[2]
    n = 0
    if radius <= ex < w - radius and radius <= ey < h - radius:    # interior: no bounds to check
        for dy in range(-radius, radius + 1):
            row = sae[pol, ey + dy]
            for dx in range(-radius, radius + 1):
                age = t - row[ex + dx]
                if age <= max_age and (dx != 0 or dy != 0):
                    dxs[n] = dx
                    dys[n] = dy
                    dts[n] = -float(age)
                    n += 1
        return n
    for dy in range(-radius, radius + 1):
        yy = ey + dy
        if yy < 0 or yy >= h:
            continue
        for dx in range(-radius, radius + 1):
            xx = ex + dx
            if xx < 0 or xx >= w or (dx == 0 and dy == 0):
                continue
            age = t - sae[pol, yy, xx]
            if age <= max_age:
                dxs[n] = dx
                dys[n] = dy
                dts[n] = -float(age)
                n += 1
    return n


@numba.njit(cache=True, inline="always")
def count_at_most(key, n, c):
    """How many of ``key[:n]`` are <= ``c`` (branch-free: the compiler vectorises it)."""
    m = 0
    for i in range(n):
        m += key[i] <= c
    return m


@numba.njit(cache=True, inline="always")
def keep_newest(n, keep, dxs, dys, dts, key):
    """Keep the ``keep`` newest (largest ``dts``) of the ``n`` points, compacted to the front in the
    window's raster order; ties at the cut go to the earlier points in raster order. Returns the number
    kept, min(n, keep). ``key[:n]``: integers (int64) that order the points as ``-dts`` does (the age in
    us for the plane fit, the band index for the spiking read-out), filled by the caller.

    The cut (the ``keep``-th smallest key) is found by bisection on the key's value, each step one
    branch-free count over the window - about 4x faster than the quickselect it replaced on a 7 x 7 window,
    with the same points kept (``benchmarks/bench_flow.py --only speed``; ``tests/test_flow.py``)."""
    if n <= keep:
        return n
    lo = key[0]
    hi = key[0]
    for i in range(1, n):
        lo = min(lo, key[i])
        hi = max(hi, key[i])
    lo -= 1                               # count(<= lo) < keep <= count(<= hi) = n
    while hi - lo > 1:
        mid = lo + (hi - lo) // 2
        if count_at_most(key, n, mid) >= keep:
            hi = mid
        else:
            lo = mid
    cut = hi                              # the keep-th smallest key
    ties = keep - count_at_most(key, n, cut - 1)   # points at the cut that still fit
    m = 0
    for i in range(n):
        kv = key[i]
        if kv < cut or (kv == cut and ties > 0):
            if kv == cut:
                ties -= 1
            dxs[m], dys[m], dts[m] = dxs[i], dys[i], dts[i]
            m += 1
    return m


@numba.njit(cache=True, inline="always")
def inlier_band(n, dts, mu, mu_rel):
    """The RANSAC inlier distance (us) for ``n`` kept points: ``mu``, or ``mu_rel`` times their mean age
    (``-dts``) where that is larger - slow edges jitter more in absolute time."""
    if mu_rel <= 0.0 or n <= 0:
        return mu
    age = 0.0
    for m in range(n):
        age -= dts[m]
    return max(mu, mu_rel * age / n)


@numba.njit(cache=True, inline="always")
def ransac_through_origin(n, dxs, dys, dts, iterations, mu_k, rng, min_inliers=0):
    """RANSAC over planes ``t = a x + b y`` through the event (the origin) and 2 of the ``n`` points drawn
    from ``rng`` (seeded xorshift); a point is an inlier within ``mu_k`` us. Returns ``(inliers, a, b)`` of
    the best draw, the event counted; a draw every point agrees with ends the search. ``n >= 2``.

    ``min_inliers``: the caller rejects a best draw with fewer inliers, so a draw is abandoned as soon as
    it can no longer reach ``max(best + 1, min_inliers)``: the same draws are taken (same generator state)
    and the same best draw is returned whenever it has ``min_inliers`` or more (below that, the returned
    count is only known to be under ``min_inliers``). Most events of a noisy recording fail, and their
    draws stop early (``benchmarks/bench_flow.py --only speed``)."""
    best_in = 0
    ba = bb = 0.0
    for _ in range(iterations):
        i = random_below(rng, n)
        j = random_below(rng, n - 1)
        if j >= i:
            j += 1
        det = dxs[i] * dys[j] - dxs[j] * dys[i]
        if det == 0.0:
            continue
        a = (dts[i] * dys[j] - dts[j] * dys[i]) / det
        b = (dxs[i] * dts[j] - dxs[j] * dts[i]) / det
        need = max(best_in + 1, min_inliers)   # what this draw must reach to matter
        cnt = 1
        for m in range(n):
            if abs(dts[m] - a * dxs[m] - b * dys[m]) <= mu_k:
                cnt += 1
            elif cnt + (n - 1 - m) < need:       # even if every remaining point agreed
                break
        if cnt > best_in:
            best_in, ba, bb = cnt, a, b
            if cnt > n:             # every point agrees: no better plane to find
                break
    return best_in, ba, bb


@numba.njit(cache=True, inline="always")
def mark_inliers_and_origin(n, dxs, dys, dts, a, b, mu_k, use):
    """``use[m]`` for the ``n`` points within ``mu_k`` of the plane ``(a, b)``; appends the event itself
    (the origin) as point ``n``, used. The least-squares fit then runs over ``n + 1`` points."""
    for m in range(n):
        use[m] = abs(dts[m] - a * dxs[m] - b * dys[m]) <= mu_k
    dxs[n] = 0.0
    dys[n] = 0.0
    dts[n] = 0.0
    use[n] = True


@numba.njit(cache=True, inline="always")
def fit_plane(n, dxs, dys, dts, use, lam, ga, gb, res):
    """Least squares ``t = a x + b y + c`` over the points ``i < n`` with ``use[i]``, plus ``lam * |(a, b) -
    (ga, gb)|^2`` (a prior on the gradient; lam = 0: plain least squares). Writes (a, b, c) into ``res``;
    returns False when the system is singular (fewer than 3 non-collinear points and no prior)."""
    sxx = sxy = syy = sx = sy = s1 = sxt = syt = st = 0.0
    for i in range(n):
        if use[i]:
            x, y, v = dxs[i], dys[i], dts[i]
            sxx += x * x
            sxy += x * y
            syy += y * y
            sx += x
            sy += y
            s1 += 1.0
            sxt += x * v
            syt += y * v
            st += v
    sxx += lam
    syy += lam
    sxt += lam * ga
    syt += lam * gb
    # Cramer's rule on the symmetric 3x3 normal equations [[sxx sxy sx] [sxy syy sy] [sx sy s1]]
    c00 = syy * s1 - sy * sy
    c01 = sy * sx - sxy * s1
    c02 = sxy * sy - syy * sx
    det = sxx * c00 + sxy * c01 + sx * c02
    if not abs(det) > 1e-9 * (1.0 + sxx * syy * s1):
        return False
    c11 = sxx * s1 - sx * sx
    c12 = sxy * sx - sxx * sy
    c22 = sxx * syy - sxy * sxy
    inv = 1.0 / det
    res[0] = (c00 * sxt + c01 * syt + c02 * st) * inv
    res[1] = (c01 * sxt + c11 * syt + c12 * st) * inv
    res[2] = (c02 * sxt + c12 * syt + c22 * st) * inv
    return True


@numba.njit(cache=True, inline="always")
def flow_from_gradient(a, b, min_gradient, k, vx, vy, life):
    """Write vx, vy (px/s) and lifetime (s) of gradient (a, b) us/px at ``k``; False (nothing written)
    when |g| < ``min_gradient`` us/px (faster than the largest speed accepted) or not finite."""
    g2 = a * a + b * b
    if not g2 >= min_gradient * min_gradient or not math.isfinite(g2):
        return False
    vx[k] = a / g2 * 1e6
    vy[k] = b / g2 * 1e6
    life[k] = math.sqrt(g2) * US
    return True


@numba.njit(cache=True, inline="always")
def backward_neighbour(vx, vy):
    """The 8-neighbour offset (dx, dy) pointing against the flow (where the edge came from)."""
    ang = math.atan2(-vy, -vx)
    k = int(math.floor(ang / (math.pi / 4) + 0.5)) % 8
    ox = (1, 1, 0, -1, -1, -1, 0, 1)
    oy = (0, 1, 1, 1, 0, -1, -1, -1)
    return ox[k], oy[k]


@numba.njit(cache=True, inline="always")
def xorshift(state):
    """Next value of a 64-bit xorshift generator kept in ``state[0]`` (uint64), as a uint64."""
    s = state[0]
    s ^= s << np.uint64(13)
    s ^= s >> np.uint64(7)
    s ^= s << np.uint64(17)
    state[0] = s
    return s


@numba.njit(cache=True, inline="always")
def random_below(state, n):
    """A uniform integer in [0, n) from the generator's top 32 bits, by multiply-shift (Lemire 2019: no
    division, unlike ``%``), as an int64."""
    return np.int64(((xorshift(state) >> np.uint64(32)) * np.uint64(n)) >> np.uint64(32))


def new_rng_state(seed: int) -> np.ndarray:
    s = np.uint64((int(seed) * 0x9E3779B97F4A7C15 + 0x2545F4914F6CDD1D) & 0xFFFFFFFFFFFFFFFF) or np.uint64(1)
    return np.array([s], np.uint64)
