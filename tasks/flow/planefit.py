"""Per-event local plane fitting with event lifetime (Mueggler, Forster, Baumli, Gallego, Scaramuzza,
*Lifetime Estimation of Events from Dynamic Vision Sensors*, ICRA 2015; thesis ch. 3).

For each event ``e = (x, y, t, p)``, on the Surface of Active Events (SAE) of its own polarity, *before*
``e`` updates it (past events only):

1. **Window.** The ``N x N`` neighbourhood (``N`` = 5 or 7); of its pixels that fired within ``max_age``,
   the newer half (the ``N^2 // 2`` newest timestamps; at a tie, the first in raster order) is kept, plus
   ``e`` itself.
2. **RANSAC.** ``iterations`` times: the plane through ``e`` and 2 random kept events; its inliers are the
   points whose time lies within ``mu`` of the plane, or within ``mu_rel`` times the kept points' mean age
   if that is larger (slow edges jitter more in absolute time); a draw that every point agrees with ends
   the search. The plane with most inliers wins; with fewer than ``(1 - eps) N^2 / 2`` inliers (``e``
   counted) the event is noise: no flow, lifetime 0.
3. **Least squares** on the inliers. A plane through the current event cannot be written ``n . x = 1``
   (that form excludes planes through the origin, and ``e`` is the origin of the local coordinates), so we fit
   ``t = a x + b y + c`` (time as a function of position, ``c`` free: the fitted plane need not pass
   through ``e`` exactly), by the normal equations.
4. **Regulariser** (``regularize``): the constant-velocity prediction - the plane last fitted at the
   neighbour ``q`` against the flow (where the edge came from) predicts ``e``'s time as
   ``t_q + g_q . (p - q)``; with the prediction error ``dt_err = |t - t_pred|`` (us) the fit minimises
   ``sum_i (t_i - a x_i - b y_i - c)^2 + lambda(dt_err) |(a, b) - g_q|^2`` with
   ``lambda(dt_err) = 9 + 100 exp(-reg_rate dt_err)`` (thesis: ``9 + 100 exp(-0.005 dt_err)``; we read
   ``dt_err`` in microseconds, ``reg_rate = 0.005`` per us, and swept it).
5. **Flow and lifetime.** With ``g = (a, b)`` (us/px): ``v = g / |g|^2`` (px/s after scaling) and the
   lifetime ``tau = |g|`` - the time the edge needs to move one pixel, the thesis' ``sqrt(n1^2 + n2^2) / n3``
   for the plane normal ``n = (-a, -b, 1)``.
6. **Edge thinning** (``thin``): the last event of the neighbour against the flow, if still alive, has its
   lifetime reset to end now (its edge has moved on to ``e``). Output: ``cuts`` = that event's index in the
   stream (``apply_thinning`` applies it), so that chunked output equals whole output.

Units and values the paper leaves open are parameters (``PlaneFitParams``), chosen on the simulated scenes
and swept in ``benchmarks/sweep_flow.py``: ``mu`` (time residual, us), ``mu_rel``, ``eps``, ``iterations``,
``max_age``, ``reg_rate``, ``max_speed``. The RANSAC samples come from a seeded xorshift generator whose state lives in the
estimator, so results are reproducible and do not depend on chunking.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numba
import numpy as np

from ._planes import (backward_neighbour, fit_plane, flow_from_gradient, gather, inlier_band, keep_newest,
                      mark_inliers_and_origin, new_rng_state, ransac_through_origin)
from .base import NEVER, FlowEstimator


@dataclass(frozen=True)
class PlaneFitParams:
    """Parameters of the lifetime plane fit (see the module docstring).

    n: window side (odd: 5 or 7). mu: RANSAC inlier distance, us of time residual; mu_rel: at least this
    fraction of the kept points' mean age (slow edges have proportionally larger jitter). eps: outlier ratio (an
    event needs ``(1 - eps) n^2 / 2`` inliers). iterations: RANSAC draws. max_age: pixels older than this (us)
    are not in the window. regularize / reg_rate (1/us): the constant-velocity prior's weight
    ``9 + 100 exp(-reg_rate dt_err)``. thin: edge thinning. max_speed: faster fits (px/s) are rejected.
    seed: the RANSAC generator's seed.
    """

    n: int = 5
    mu: float = 1000.0
    mu_rel: float = 0.15
    eps: float = 0.5
    iterations: int = 8
    max_age: float = 100_000.0
    regularize: bool = True
    reg_rate: float = 0.005
    thin: bool = True
    max_speed: float = 10_000.0
    seed: int = 0

    def __post_init__(self):
        if self.n < 3 or self.n % 2 == 0:
            raise ValueError(f"window side n must be odd and >= 3, not {self.n}")
        if not (self.mu > 0 and self.mu_rel >= 0 and 0 <= self.eps < 1 and self.iterations >= 1 and self.max_age > 0
                and self.max_speed > 0 and self.reg_rate >= 0):
            raise ValueError(f"bad plane-fit parameters {self}")

    def as_dict(self):
        return asdict(self)

    @property
    def min_inliers(self) -> int:
        return int(math.ceil((1.0 - self.eps) * self.n * self.n / 2.0 - 1e-9))


@numba.njit(cache=True, inline="always")
def velocity_prior(sae, grad, pol, ex, ey, te, a, b, max_age, reg_rate):
    """The constant-velocity prior of the regulariser for an event at (ex, ey, te) whose RANSAC plane has
    gradient (a, b): the gradient ``g_q`` last fitted at the neighbour ``q`` against the flow predicts the
    event's time ``t_q + g_q . (p - q)``; returns ``(lambda(dt_err), g_q)`` with ``lambda = 9 + 100
    exp(-reg_rate |t - t_pred|)``, or weight 0 where ``q`` is off the sensor, older than ``max_age`` or has
    no fit."""
    g2 = a * a + b * b
    if not g2 > 0.0:
        return 0.0, 0.0, 0.0
    h, w = sae.shape[1], sae.shape[2]
    ox, oy = backward_neighbour(a / g2, b / g2)
    qx, qy = ex + ox, ey + oy
    if not (0 <= qx < w and 0 <= qy < h) or not math.isfinite(grad[pol, qy, qx, 0]) \
            or te - sae[pol, qy, qx] > max_age:
        return 0.0, 0.0, 0.0
    ga, gb = grad[pol, qy, qx, 0], grad[pol, qy, qx, 1]
    t_pred = sae[pol, qy, qx] - ga * ox - gb * oy
    return 9.0 + 100.0 * math.exp(-reg_rate * abs(te - t_pred)), ga, gb


@numba.njit(cache=True)
def planefit_kernel(t, x, y, p, base, sae, grad, last_index, dies, rng, radius, keep, iterations, mu, mu_rel,
                    min_inliers, regularize, reg_rate, thin, max_age, min_gradient, vx, vy, life, cuts):
    """One chunk of the lifetime plane fit (module docstring). State, updated in place, per polarity and
    pixel: ``sae`` last time (us), ``grad`` last fitted gradient (us/px, NaN: none), ``last_index`` stream
    index of the last event, ``dies`` when that event's lifetime ends (us). Returns the number of flows."""
    cap = (2 * radius + 1) * (2 * radius + 1)
    dxs = np.empty(cap)
    dys = np.empty(cap)
    dts = np.empty(cap)
    use = np.zeros(cap, np.bool_)
    key = np.empty(cap, np.int64)
    res = np.empty(3)
    h, w = sae.shape[1], sae.shape[2]
    n_flow = 0
    for k in range(t.shape[0]):
        te = t[k]
        ex = np.int64(x[k])
        ey = np.int64(y[k])
        pol = 1 if p[k] > 0 else 0
        n = gather(sae, pol, ex, ey, te, radius, max_age, dxs, dys, dts)
        for i in range(n):
            key[i] = np.int64(-dts[i])             # the age (whole us)
        n = keep_newest(n, keep, dxs, dys, dts, key)
        ok = False
        mu_k = inlier_band(n, dts, mu, mu_rel)
        if n >= 2 and n + 1 >= min_inliers:
            best_in, ba, bb = ransac_through_origin(n, dxs, dys, dts, iterations, mu_k, rng, min_inliers)
            if best_in >= min_inliers:
                mark_inliers_and_origin(n, dxs, dys, dts, ba, bb, mu_k, use)
                lam, ga, gb = (velocity_prior(sae, grad, pol, ex, ey, te, ba, bb, max_age, reg_rate)
                               if regularize else (0.0, 0.0, 0.0))
                if fit_plane(n + 1, dxs, dys, dts, use, lam, ga, gb, res):
                    ok = flow_from_gradient(res[0], res[1], min_gradient, k, vx, vy, life)
        if ok:
            n_flow += 1
            grad[pol, ey, ex, 0] = res[0]
            grad[pol, ey, ex, 1] = res[1]
            dies[pol, ey, ex] = te + np.int64(math.ceil(math.sqrt(res[0] ** 2 + res[1] ** 2)))
            if thin:
                ox, oy = backward_neighbour(vx[k], vy[k])
                qx, qy = ex + ox, ey + oy
                if 0 <= qx < w and 0 <= qy < h and last_index[pol, qy, qx] >= 0 and dies[pol, qy, qx] > te:
                    cuts[k] = last_index[pol, qy, qx]
                    dies[pol, qy, qx] = te
        else:
            grad[pol, ey, ex, 0] = np.nan
            grad[pol, ey, ex, 1] = np.nan
            dies[pol, ey, ex] = te
        sae[pol, ey, ex] = te
        last_index[pol, ey, ex] = base + k
    return n_flow


class PlaneFit(FlowEstimator):
    """Stateful lifetime plane fit (module docstring): ``process(chunk)`` -> ``FLOW_DTYPE`` rows."""

    name = "planefit"

    def __init__(self, width: int, height: int, params: PlaneFitParams | None = None, **overrides):
        super().__init__(width, height)
        base = params or PlaneFitParams()
        self.params = PlaneFitParams(**{**base.as_dict(), **overrides})
        self.reset()

    def reset(self):
        shape = (2, self.height, self.width)
        self.sae = np.full(shape, NEVER, np.int64)
        self.grad = np.full(shape + (2,), np.nan)
        self.last_index = np.full(shape, -1, np.int64)
        self.dies = np.full(shape, NEVER, np.int64)
        self.rng = new_rng_state(self.params.seed)
        self._restart()

    def _run(self, t, x, y, p, base, out):
        q = self.params
        return planefit_kernel(t, x, y, p, base, self.sae, self.grad, self.last_index, self.dies, self.rng,
                               q.n // 2, q.n * q.n // 2, q.iterations, float(q.mu), float(q.mu_rel), q.min_inliers,
                               q.regularize,
                               float(q.reg_rate), q.thin, float(q.max_age), 1e6 / q.max_speed,
                               out["vx"], out["vy"], out["lifetime"], out["cuts"])


def planefit_flow(events, width: int, height: int, params: PlaneFitParams | None = None, **overrides):
    """``FLOW_DTYPE`` rows for a whole, time-ordered event array (a fresh ``PlaneFit``)."""
    return PlaneFit(width, height, params, **overrides).process(events)
