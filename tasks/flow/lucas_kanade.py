"""Event-based Lucas-Kanade (after Benosman, Ieng, Clercq, Bartolozzi, Srinivasan, *Asynchronous frameless
event-based optical flow*, Neural Networks 27, 2012), one event at a time.

An event of polarity ``+-1`` is a step of ``+-C`` in the pixel's log intensity ``L``. Two leaky per-pixel
integrators of the signed events (both polarities in one map) stand in for ``L`` and its time derivative:

    S_p(t) = sum_i s_i exp(-(t - t_i) / tau_s)            ~ (L_p(t) - L_p(t - tau_s)) / C
    R_p(t) = sum_i s_i exp(-(t - t_i) / tau_t) / tau_t    ~ dL_p/dt / C   (events per second)

At each event, over the ``N x N`` window: spatial gradients of ``S`` by central differences on the inner
``(N - 2) x (N - 2)`` pixels, ``I_t = R``, and the least-squares solution of brightness constancy
``S_x vx + S_y vy + R = 0`` (Lucas & Kanade's 2 x 2 normal equations). No flow when the smaller eigenvalue of
``[[sum S_x^2, sum S_x S_y], [.., sum S_y^2]]`` is below ``min_eigen`` (an edge with no gradient, or the
aperture degenerate both ways: then the minimum-norm solution along the dominant gradient is used when the
larger eigenvalue is above ``min_eigen``: that is the normal flow a single straight edge defines). Lifetime:
``1 / |v|``. The integrators decay lazily (value and time per pixel), so the state is exact at any time and
survives chunking.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numba
import numpy as np

from .base import FlowEstimator

MIN_SPEED = 1e-3   # px/s: slower solutions (lifetime > 1000 s) are no flow


@dataclass(frozen=True)
class LucasKanadeParams:
    """n: window side (odd, >= 3). tau_s: time constant (us) of the brightness integrator, tau_t: of the rate
    integrator. min_eigen: smallest eigenvalue (events^2) of the gradient matrix for a full solution. max_speed
    (px/s): faster solutions are rejected."""

    n: int = 5
    tau_s: float = 30_000.0
    tau_t: float = 5_000.0
    min_eigen: float = 1.0
    max_speed: float = 10_000.0

    def __post_init__(self):
        if self.n < 3 or self.n % 2 == 0:
            raise ValueError(f"window side n must be odd and >= 3, not {self.n}")
        if not (self.tau_s > 0 and self.tau_t > 0 and self.min_eigen > 0 and self.max_speed > 0):
            raise ValueError(f"bad Lucas-Kanade parameters {self}")

    def as_dict(self):
        return asdict(self)


@numba.njit(cache=True, inline="always")
def _decayed(val, last, yy, xx, t, inv_tau):
    return val[yy, xx] * math.exp(-(t - last[yy, xx]) * inv_tau)


@numba.njit(cache=True)
def lk_kernel(t, x, y, p, s_val, s_last, r_val, r_last, radius, tau_s, tau_t, min_eigen, max_speed, vx, vy, life):
    """One chunk; per pixel the two integrators (value and time of last update), updated in place."""
    h, w = s_val.shape
    side = 2 * radius + 1
    sv = np.empty((side, side))
    inv_s = 1.0 / tau_s
    inv_t = 1.0 / tau_t
    n_flow = 0
    for k in range(t.shape[0]):
        te = float(t[k])
        ex = np.int64(x[k])
        ey = np.int64(y[k])
        sgn = 1.0 if p[k] > 0 else -1.0
        s_val[ey, ex] = _decayed(s_val, s_last, ey, ex, te, inv_s) + sgn
        s_last[ey, ex] = te
        r_val[ey, ex] = _decayed(r_val, r_last, ey, ex, te, inv_t) + sgn * inv_t * 1e6
        r_last[ey, ex] = te
        if ex < radius or ey < radius or ex >= w - radius or ey >= h - radius:
            continue
        for dy in range(side):
            for dx in range(side):
                sv[dy, dx] = _decayed(s_val, s_last, ey + dy - radius, ex + dx - radius, te, inv_s)
        a11 = a12 = a22 = b1 = b2 = 0.0
        for dy in range(1, side - 1):
            for dx in range(1, side - 1):
                gx = 0.5 * (sv[dy, dx + 1] - sv[dy, dx - 1])
                gy = 0.5 * (sv[dy + 1, dx] - sv[dy - 1, dx])
                it = _decayed(r_val, r_last, ey + dy - radius, ex + dx - radius, te, inv_t)
                a11 += gx * gx
                a12 += gx * gy
                a22 += gy * gy
                b1 -= gx * it
                b2 -= gy * it
        tr = a11 + a22
        disc = math.sqrt(max(0.0, 0.25 * (a11 - a22) ** 2 + a12 * a12))
        lmax = 0.5 * tr + disc
        lmin = 0.5 * tr - disc
        if lmin >= min_eigen:
            det = a11 * a22 - a12 * a12
            u = (a22 * b1 - a12 * b2) / det
            v = (a11 * b2 - a12 * b1) / det
        elif lmax >= min_eigen:
            # rank one: the flow along the dominant gradient direction (normal flow)
            if abs(a12) > 1e-12:
                ux, uy = lmax - a22, a12
            elif a11 >= a22:
                ux, uy = 1.0, 0.0
            else:
                ux, uy = 0.0, 1.0
            nrm = math.hypot(ux, uy)
            ux /= nrm
            uy /= nrm
            s = (ux * b1 + uy * b2) / lmax
            u, v = s * ux, s * uy
        else:
            continue
        sp = math.hypot(u, v)
        if not (sp >= MIN_SPEED and sp <= max_speed):
            continue
        vx[k] = u
        vy[k] = v
        life[k] = 1.0 / sp
        n_flow += 1
    return n_flow


class LucasKanade(FlowEstimator):
    """Stateful event-based Lucas-Kanade: ``process(chunk)`` -> ``FLOW_DTYPE`` rows."""

    name = "lk"

    def __init__(self, width: int, height: int, params: LucasKanadeParams | None = None, **overrides):
        super().__init__(width, height)
        base = params or LucasKanadeParams()
        self.params = LucasKanadeParams(**{**base.as_dict(), **overrides})
        self.reset()

    def reset(self):
        shape = (self.height, self.width)
        self.s_val, self.s_last = np.zeros(shape), np.zeros(shape)
        self.r_val, self.r_last = np.zeros(shape), np.zeros(shape)
        self._restart()

    def _run(self, t, x, y, p, base, out):
        q = self.params
        return lk_kernel(t, x, y, p, self.s_val, self.s_last, self.r_val, self.r_last, q.n // 2, float(q.tau_s),
                         float(q.tau_t), float(q.min_eigen), float(q.max_speed), out["vx"], out["vy"],
                         out["lifetime"])


def lk_flow(events, width: int, height: int, params: LucasKanadeParams | None = None, **overrides):
    return LucasKanade(width, height, params, **overrides).process(events)
