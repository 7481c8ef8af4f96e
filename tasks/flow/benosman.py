"""Event-based visual flow by local plane fitting (Benosman, Clercq, Lagorce, Ieng, Bartolozzi, IEEE TNNLS
25(2) 2014), one event at a time.

For each event ``e``, on the SAE of its polarity: every pixel of the ``N x N`` window (``e`` itself
included) whose last event is at most ``window`` us old gives a point ``(dx, dy, dt)``. A plane
``t = a x + b y + c`` is fitted by least squares; points farther than ``reject`` us (time residual) from it
are dropped and the plane refitted, until nothing is dropped, the gradient changes by less than
``converge`` (relative), or fewer than ``min_points`` remain (then: no flow). The flow is the normal flow of
the plane, ``v = g / |g|^2`` with ``g = (a, b)``; the paper's printed ``v = (1/a, 1/b)`` is only right for
edges aligned with an axis (Rueckauer & Delbruck 2016 point this out), so we use the gradient form.
Lifetime ``|g|``, as for ``planefit``.

Differences from ``planefit``: all recent pixels rather than the newer half, no RANSAC (iterative
rejection from the full fit), no regulariser, no edge thinning. ``window``, ``reject``, ``converge`` and
``min_points`` are our choices (the paper's thresholds are for its own units), swept in
``benchmarks/sweep_flow.py``.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numba
import numpy as np

from ._planes import fit_plane, flow_from_gradient, gather
from .base import NEVER, FlowEstimator


@dataclass(frozen=True)
class BenosmanParams:
    """n: window side (odd). window: largest age (us) of a pixel used. reject: outlier distance (us of time
    residual). converge: stop when the gradient changes by less than this fraction. min_points: fewer
    points left -> no flow. max_iterations: refits. max_speed: faster fits (px/s) are rejected."""

    n: int = 5
    window: float = 50_000.0
    reject: float = 2000.0
    converge: float = 0.05
    min_points: int = 6
    max_iterations: int = 5
    max_speed: float = 10_000.0

    def __post_init__(self):
        if self.n < 3 or self.n % 2 == 0:
            raise ValueError(f"window side n must be odd and >= 3, not {self.n}")
        if not (self.window > 0 and self.reject > 0 and self.converge >= 0 and self.min_points >= 3
                and self.max_iterations >= 1 and self.max_speed > 0):
            raise ValueError(f"bad Benosman parameters {self}")

    def as_dict(self):
        return asdict(self)


@numba.njit(cache=True)
def benosman_kernel(t, x, y, p, sae, radius, window, reject, converge, min_points, max_iterations, min_gradient,
                    vx, vy, life):
    """One chunk; ``sae`` (2, H, W) last times (us), updated in place. Returns the number of flows."""
    cap = (2 * radius + 1) * (2 * radius + 1)
    dxs = np.empty(cap)
    dys = np.empty(cap)
    dts = np.empty(cap)
    use = np.empty(cap, np.bool_)
    res = np.empty(3)
    n_flow = 0
    for k in range(t.shape[0]):
        te = t[k]
        ex = np.int64(x[k])
        ey = np.int64(y[k])
        pol = 1 if p[k] > 0 else 0
        n = gather(sae, pol, ex, ey, te, radius, window, dxs, dys, dts)
        dxs[n] = 0.0
        dys[n] = 0.0
        dts[n] = 0.0
        n += 1
        for m in range(n):
            use[m] = True
        left = n
        ok = left >= min_points and fit_plane(n, dxs, dys, dts, use, 0.0, 0.0, 0.0, res)
        it = 0
        while ok and it < max_iterations:
            it += 1
            a, b, c = res[0], res[1], res[2]
            dropped = 0
            for m in range(n):
                if use[m] and abs(dts[m] - a * dxs[m] - b * dys[m] - c) > reject:
                    use[m] = False
                    dropped += 1
            if dropped == 0:
                break
            left -= dropped
            if left < min_points or not fit_plane(n, dxs, dys, dts, use, 0.0, 0.0, 0.0, res):
                ok = False
                break
            da, db = res[0] - a, res[1] - b
            if da * da + db * db <= converge * converge * (a * a + b * b):
                break
        if ok and flow_from_gradient(res[0], res[1], min_gradient, k, vx, vy, life):
            n_flow += 1
        sae[pol, ey, ex] = te
    return n_flow


class Benosman(FlowEstimator):
    """Stateful Benosman et al. 2014 plane fit: ``process(chunk)`` -> ``FLOW_DTYPE`` rows."""

    name = "benosman"

    def __init__(self, width: int, height: int, params: BenosmanParams | None = None, **overrides):
        super().__init__(width, height)
        base = params or BenosmanParams()
        self.params = BenosmanParams(**{**base.as_dict(), **overrides})
        self.reset()

    def reset(self):
        self.sae = np.full((2, self.height, self.width), NEVER, np.int64)
        self._restart()

    def _run(self, t, x, y, p, base, out):
        q = self.params
        return benosman_kernel(t, x, y, p, self.sae, q.n // 2, float(q.window), float(q.reject), float(q.converge),
                               q.min_points, q.max_iterations, 1e6 / q.max_speed, out["vx"], out["vy"],
                               out["lifetime"])


def benosman_flow(events, width: int, height: int, params: BenosmanParams | None = None, **overrides):
    return Benosman(width, height, params, **overrides).process(events)
