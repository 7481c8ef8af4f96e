"""A textured plane parallel to the image plane, translating, rotating and zooming: the optical flow is
known exactly at every pixel and time."""
from __future__ import annotations

import numba
import numpy as np

from .base import FLOW_PER_EVENT, Scene, Truth, normal_flow_and_lifetime
from .registry import register

_TWO_PI = 2.0 * np.pi


@numba.njit(cache=True, fastmath=True)
def _render_waves(out, kx, ky, ph, amp, mean):
    """``out[y, x] = mean + sum_k amp_k cos(2 pi (kx_k x + ky_k y) + ph_k)``, separably: each wave is the
    real part of a product of a row factor and a column factor."""
    h, w = out.shape
    nk = kx.shape[0]
    rx = np.empty((nk, w), np.float32)     # float32: twice the SIMD width, ~1e-7 relative error
    ix = np.empty((nk, w), np.float32)
    ry = np.empty((nk, h), np.float32)
    iy = np.empty((nk, h), np.float32)
    for k in range(nk):
        for x in range(w):
            a = 2 * np.pi * kx[k] * x + ph[k]
            rx[k, x] = amp[k] * np.cos(a)
            ix[k, x] = amp[k] * np.sin(a)
        for y in range(h):
            a = 2 * np.pi * ky[k] * y
            ry[k, y] = np.cos(a)
            iy[k, y] = np.sin(a)
    acc = np.empty(w, np.float32)
    for y in range(h):
        acc[:] = np.float32(mean)
        for k in range(nk):          # row-wise accumulation: contiguous, vectorises
            a, b = ry[k, y], iy[k, y]
            for x in range(w):
                acc[x] += rx[k, x] * a - ix[k, x] * b
        for x in range(w):
            out[y, x] = acc[x]


class PlaneScene(Scene):
    """Texture ``T(q) = 0.5 + sum_k a_k cos(2 pi f_k . q + phi_k)`` (band-limited random waves, contrast
    ``contrast``) seen through the similarity ``p = c(t) + s(t) R(theta(t)) q``, with
    ``c(t) = c0 + v t``, ``theta(t) = omega t``, ``s(t) = exp(zoom_amp sin(2 pi zoom_freq t))``.
    Each pixel shows the exact pixel-area average of the texture (a wave's box filter is a sinc factor).
    Optical flow: ``u(p, t) = c' + (s'/s) (p - c) + theta' J (p - c)``, ``J (dx, dy) = (-dy, dx)``."""

    name = "plane"

    def __init__(self, width=346, height=260, duration=1.0, seed=0, motion="mixed", speed=60.0, omega=0.5,
                 zoom_amp=0.2, zoom_freq=0.5, n_waves=16, max_freq=0.12, contrast=0.4, direction=None,
                 loom_rate=0.5):
        if motion not in ("translation", "rotation", "zoom", "loom", "mixed"):
            raise ValueError(f"motion must be translation, rotation, zoom, loom or mixed, not {motion!r}")
        super().__init__(width, height, duration, seed,
                         {"motion": motion, "speed": float(speed), "omega": float(omega),
                          "zoom_amp": float(zoom_amp), "zoom_freq": float(zoom_freq), "n_waves": int(n_waves),
                          "max_freq": float(max_freq), "contrast": float(contrast),
                          "direction": None if direction is None else float(direction),
                          "loom_rate": float(loom_rate)})
        rng = np.random.default_rng(seed)
        ang = rng.uniform(0, _TWO_PI, n_waves)
        f = max_freq * np.sqrt(rng.uniform(0.05, 1.0, n_waves))      # cycles per texture unit (= px at s = 1)
        self.kq = np.stack([f * np.cos(ang), f * np.sin(ang)], 1)
        self.phase = rng.uniform(0, _TWO_PI, n_waves)
        a = rng.uniform(0.5, 1.0, n_waves)
        self.amp = contrast * a / a.sum()                            # |T - 0.5| <= contrast
        self.c0 = np.array([(self.width - 1) / 2, (self.height - 1) / 2])
        direction = rng.uniform(0, _TWO_PI) if direction is None else np.radians(float(direction))
        self.v = (speed * np.array([np.cos(direction), np.sin(direction)])
                  if motion in ("translation", "mixed") else np.zeros(2))
        self.omega = float(omega) if motion in ("rotation", "mixed") else 0.0
        self.zoom_amp = float(zoom_amp) if motion in ("zoom", "mixed") else 0.0
        self.zoom_freq = float(zoom_freq)
        self.loom_rate = float(loom_rate) if motion == "loom" else 0.0
        self.truth = FlowTruth(self)

    def pose(self, t):
        """(cx, cy, theta, scale) at time(s) ``t``."""
        t = np.asarray(t, float)
        c = self.c0 + self.v * t[..., None]
        log_s = self.zoom_amp * np.sin(_TWO_PI * self.zoom_freq * t) + self.loom_rate * t
        return c[..., 0], c[..., 1], self.omega * t, np.exp(log_s)

    def _rates(self, t):
        """(c', theta', s'/s) at t."""
        return self.v, self.omega, (self.zoom_amp * _TWO_PI * self.zoom_freq * np.cos(_TWO_PI * self.zoom_freq * t)
                                    + self.loom_rate)

    def _image_waves(self, t):
        """Image-plane wave vectors, phases and (box-filtered) amplitudes at time(s) ``t`` (shape ``t.shape +
        (n_waves,)``): ``I(p) = 0.5 + sum_k amp_k cos(2 pi (kx_k x + ky_k y) + ph_k)``."""
        cx, cy, th, s = (np.asarray(a, np.float64)[..., None] for a in self.pose(t))
        # image-plane wave vectors: f . q = (R(theta) f / s) . (p - c)
        cs, sn = np.cos(th), np.sin(th)
        kx = (cs * self.kq[:, 0] - sn * self.kq[:, 1]) / s
        ky = (sn * self.kq[:, 0] + cs * self.kq[:, 1]) / s
        ph = self.phase - _TWO_PI * (kx * cx + ky * cy)
        amp = self.amp * np.sinc(kx) * np.sinc(ky)                   # exact unit-pixel box average
        return kx, ky, ph, amp

    def gradient(self, x, y, t, batch: int = 65536):
        """(dI/dx, dI/dy) of the rendered (pixel-averaged) intensity at image points ``(x, y)`` and times ``t``
        (1-D arrays of one length), analytic."""
        x, y, t = (np.atleast_1d(np.asarray(a, np.float64)) for a in (x, y, t))
        gx, gy = np.empty(len(x)), np.empty(len(x))
        for a in range(0, len(x), batch):
            sl = slice(a, a + batch)
            kx, ky, ph, amp = self._image_waves(t[sl])
            d = -_TWO_PI * amp * np.sin(_TWO_PI * (kx * x[sl, None] + ky * y[sl, None]) + ph)
            gx[sl], gy[sl] = (d * kx).sum(1), (d * ky).sum(1)
        return gx, gy

    def render(self, t, out=None):
        kx, ky, ph, amp = self._image_waves(float(t))
        if out is None:
            out = np.empty((self.height, self.width), np.float32)
        _render_waves(out, kx, ky, ph, amp, 0.5)
        return out

    def max_speed(self, t):
        cx, cy, _, _ = self.pose(float(t))
        r = np.hypot(np.maximum(abs(cx), abs(self.width - 1 - cx)), np.maximum(abs(cy), abs(self.height - 1 - cy)))
        v, w, z = self._rates(float(t))
        return float(np.hypot(*v) + (abs(w) + abs(self.zoom_amp * _TWO_PI * self.zoom_freq) + abs(self.loom_rate)) * r)


class FlowTruth(Truth):
    FIELDS = {"t": "sample times (s)", "cx": "plane origin x (px) at t", "cy": "plane origin y (px) at t",
              "theta": "plane rotation (rad) at t", "scale": "plane scale at t",
              "velocity": "c'(t): origin velocity (px/s), shape (T, 2)", "omega": "theta'(t) rad/s",
              "zoom_rate": "s'(t)/s(t) 1/s; flow(p, t) = velocity + zoom_rate (p - c) + omega J (p - c)"}
    PER_EVENT = dict(FLOW_PER_EVENT, flow="analytic optical flow (vx, vy) px/s at each event's pixel centre and "
                                         "time, (M, 2) float32", normal_flow="its component along the analytic "
                                         "intensity gradient at the pixel centre (the normal of the level lines "
                                         "whose crossings make the events), (M, 2) float32")

    def __init__(self, scene):
        self.scene = scene
        self.duration_s = scene.duration

    def flow(self, x, y, t):
        """(vx, vy) px/s at image points (x, y) and time(s) t (broadcast together)."""
        s = self.scene
        t = np.asarray(t, float)
        x, y = np.asarray(x, float), np.asarray(y, float)
        cx, cy, _, _ = s.pose(t)
        v, w, z = s._rates(t)
        dx, dy = x - cx, y - cy
        return v[0] + z * dx - w * dy, v[1] + z * dy + w * dx

    def event_flow(self, events) -> np.ndarray:
        vx, vy = self.flow(events["x"].astype(np.float64), events["y"].astype(np.float64),
                           events["t"].astype(np.float64) * 1e-6)
        return np.stack([vx, vy], 1).astype(np.float32)

    def flow_per_event(self, events) -> dict:
        t = events["t"].astype(np.float64) * 1e-6
        x, y = events["x"].astype(np.float64), events["y"].astype(np.float64)
        vx, vy = self.flow(x, y, t)
        flow = np.stack([vx, vy], 1)
        gx, gy = self.scene.gradient(x, y, t) if len(t) else (np.zeros(0), np.zeros(0))
        vn, life = normal_flow_and_lifetime(flow, np.stack([gx, gy], 1))
        return {"flow": flow.astype(np.float32), "normal_flow": vn, "lifetime": life}

    def per_event(self, events):
        return self.flow_per_event(events)

    def arrays(self, rate_hz=1000.0):
        s = self.scene
        ts = self._times(rate_hz)
        cx, cy, th, sc = s.pose(ts)
        v, w, z = s._rates(ts)
        return {"t": ts, "cx": cx, "cy": cy, "theta": th, "scale": sc, "velocity": np.tile(v, (len(ts), 1)),
                "omega": np.full(len(ts), w), "zoom_rate": z}


register("plane", "textured plane translating, rotating and zooming; exact optical flow per event")(PlaneScene)
