"""Optical-flow ground truth from a camera's gyroscope (Rueckauer & Delbruck, *Evaluation of event-based
algorithms for optical flow with ground-truth from inertial measurement sensor*, Front. Neurosci. 2016).

When the camera only rotates, with angular velocity ``w = (wx, wy, wz)`` (rad/s, camera frame: x right,
y down, z along the optical axis), a static scene point at normalised image coordinates
``u = (x - cx) / f``, ``v = (y - cy) / f`` moves at (Longuet-Higgins & Prazdny 1980)

    dx/dt = f (u v wx - (1 + u^2) wy + v wz)
    dy/dt = f ((1 + v^2) wx - u v wy - u wz)        (px/s, whatever its depth)

so the gyro gives the flow at every pixel. What a recording leaves open is calibrated here:

- ``f``: the focal length in pixels, from the file's header where jAER saved one (``lensFocalLengthMm``,
  divided by the pixel pitch: 18.5 um for the DAVIS240), else a parameter;
- the IMU axes and signs relative to the image axes (they differ between IMU chips, and a reader that
  mirrors x flips two of them): each gyro axis maps to the camera axis of the same name with a sign, and the
  signs are chosen by *contrast maximisation* (Gallego & Scaramuzza, RA-L 2017): the events of short
  windows, moved back along the candidate flow to the window's middle, give the sharpest image for the
  right model. The events alone decide, independently of the flow methods under test;
- the gyro bias: MEMS gyros read a few deg/s when still. A constant bias cannot be told apart from a
  constant rotation, so ``fit_gyro_model`` fits it by the same contrast criterion (``fit_bias=True``) and
  reports it; the bias-free model is reported too.

``global_motion`` measures each window's dominant image translation by contrast maximisation, which
``rotation_report`` compares with the gyro's prediction: how much of the image motion the rotation
explains (the rest is translation, or a calibration error).
"""
from __future__ import annotations

import re
from dataclasses import asdict, dataclass

import numba
import numpy as np

DAVIS240_PITCH_UM = 18.5    # DAVIS240 pixel pitch (Brandli et al., IEEE JSSC 2014)
DEG = np.pi / 180.0


@dataclass(frozen=True)
class GyroModel:
    """Rotational flow from gyro samples: camera rate ``w_i = sign_i * (g_i - bias_i)`` (deg/s in, rad/s
    used), ``f`` px, principal point ``(cx, cy)``; ``lag_us``: the IMU samples' delay behind the events."""

    f: float
    cx: float
    cy: float
    signs: tuple = (1, 1, 1)
    bias_dps: tuple = (0.0, 0.0, 0.0)
    lag_us: float = 0.0

    def as_dict(self):
        return asdict(self)

    def rates(self, imu, t_us) -> np.ndarray:
        """(N, 3) camera angular velocity (rad/s) at times ``t_us``, interpolated linearly between samples."""
        ti = imu["t"].astype(np.float64) - self.lag_us
        t = np.asarray(t_us, np.float64)
        g = np.stack([np.interp(t, ti, imu[a].astype(np.float64)) for a in ("gx", "gy", "gz")], 1)
        return (g - np.asarray(self.bias_dps)) * np.asarray(self.signs, np.float64) * DEG

    def flow(self, x, y, omega) -> tuple[np.ndarray, np.ndarray]:
        """Rotational flow (px/s) at pixels ``x, y`` for angular velocities ``omega`` (N, 3) rad/s."""
        return rotational_flow(x, y, omega, self.f, self.cx, self.cy)

    def event_flow(self, events, imu) -> np.ndarray:
        """(M, 2) float32 gyro flow at every event's pixel and time."""
        w = self.rates(imu, events["t"])
        vx, vy = self.flow(events["x"].astype(np.float64), events["y"].astype(np.float64), w)
        return np.stack([vx, vy], 1).astype(np.float32)


def rotational_flow(x, y, omega, f, cx, cy):
    """Image motion (px/s) of static points at pixels ``(x, y)`` for a camera rotating at ``omega``
    ((N, 3) or (3,) rad/s, camera frame x right, y down, z forward); see the module docstring."""
    w = np.asarray(omega, np.float64).reshape(-1, 3)
    u = (np.asarray(x, np.float64) - cx) / f
    v = (np.asarray(y, np.float64) - cy) / f
    wx, wy, wz = w[:, 0], w[:, 1], w[:, 2]
    return f * (u * v * wx - (1 + u * u) * wy + v * wz), f * ((1 + v * v) * wx - u * v * wy - u * wz)


def header_focal_length_px(rec, pitch_um: float = DAVIS240_PITCH_UM):
    """Focal length (px) from a jAER header's ``lensFocalLengthMm`` (the ImuFlow filter's entry first), or
    None."""
    lines = rec.meta.get("header") or []
    found = {}
    for line in lines:
        m = re.search(r'key="([\w.]*)lensFocalLengthMm" value="([0-9.eE+-]+)"', line)
        if m:
            found.setdefault(m.group(1), float(m.group(2)))
    for key in ("ImuFlow.", "LocalPlanesFlow.", ""):
        if key in found:
            return found[key] * 1000.0 / pitch_um
    return None


# ---------------------------------------------------------------------------------------------------
# contrast maximisation

@numba.njit(cache=True)
def _splat(x, y, dt, vx, vy, img):
    """Bilinear votes of the events moved back by (vx, vy) dt (per event, or one value for all) into
    ``img`` (zeroed first): a smooth image of warped events, so the contrast is smooth in the motion."""
    h, w = img.shape
    img[:] = 0.0
    per_event = vx.shape[0] > 1
    for k in range(x.shape[0]):
        ux = vx[k] if per_event else vx[0]
        uy = vy[k] if per_event else vy[0]
        xs = x[k] - ux * dt[k]
        ys = y[k] - uy * dt[k]
        x0 = int(np.floor(xs))
        y0 = int(np.floor(ys))
        if x0 < 0 or y0 < 0 or x0 + 1 >= w or y0 + 1 >= h:
            continue
        fx = xs - x0
        fy = ys - y0
        img[y0, x0] += (1 - fx) * (1 - fy)
        img[y0, x0 + 1] += fx * (1 - fy)
        img[y0 + 1, x0] += (1 - fx) * fy
        img[y0 + 1, x0 + 1] += fx * fy


def _iwe_contrast(x, y, dt, vx, vy, width, height, sigma=1.0):
    """Variance of the (bilinear, Gaussian-blurred) image of events moved back by ``(vx, vy) dt``."""
    from scipy.ndimage import gaussian_filter
    img = np.empty((height, width))
    _splat(x, y, dt, np.atleast_1d(np.asarray(vx, np.float64)), np.atleast_1d(np.asarray(vy, np.float64)), img)
    if sigma > 0:
        img = gaussian_filter(img, sigma)
    return float(img.var())


def _windows(events, window_us, max_windows=None):
    t = events["t"]
    edges = np.arange(int(t[0]), int(t[-1]) + 1, int(window_us))
    sl = [(int(np.searchsorted(t, a)), int(np.searchsorted(t, a + window_us))) for a in edges]
    sl = [(a, b) for a, b in sl if b - a >= 200]
    if max_windows and len(sl) > max_windows:
        sl = [sl[i] for i in np.linspace(0, len(sl) - 1, max_windows).round().astype(int)]
    return sl


def model_contrast(model: GyroModel, events, imu, width, height, window_us=200_000, max_windows=None) -> float:
    """Sum over windows of the contrast of the events moved back along ``model``'s flow to mid-window."""
    total = 0.0
    for a, b in _windows(events, window_us, max_windows):
        e = events[a:b]
        t = e["t"].astype(np.float64)
        tm = 0.5 * (t[0] + t[-1])
        vx, vy = model.flow(e["x"].astype(np.float64), e["y"].astype(np.float64), model.rates(imu, np.full(len(e), tm)))
        total += _iwe_contrast(e["x"].astype(np.float64), e["y"].astype(np.float64), (t - tm) * 1e-6, vx, vy,
                               width, height)
    return total


def fit_gyro_model(events, imu, width: int, height: int, f: float, fit_bias: bool = True, window_us=200_000,
                   max_windows: int | None = 24) -> tuple[GyroModel, dict]:
    """The ``GyroModel`` (signs, optionally bias) whose rotational flow best sharpens the events (module
    docstring), with ``f`` fixed. Returns the model and a report: every sign choice's contrast, the
    bias-free contrast, the fitted bias."""
    from scipy.optimize import minimize
    cx, cy = (width - 1) / 2, (height - 1) / 2
    report = {"f_px": float(f), "signs_tried": {}}
    best = None
    for sx in (1, -1):
        for sy in (1, -1):
            for sz in (1, -1):
                m = GyroModel(f, cx, cy, (sx, sy, sz))
                c = model_contrast(m, events, imu, width, height, window_us, max_windows)
                report["signs_tried"][f"{sx:+d}{sy:+d}{sz:+d}"] = c
                if best is None or c > best[0]:
                    best = (c, m)
    c0, model = best
    report["contrast_bias_free"] = c0
    if fit_bias:
        start = np.zeros(3)

        def loss(b):
            mm = GyroModel(f, cx, cy, model.signs, tuple(float(v) for v in b))
            return -model_contrast(mm, events, imu, width, height, window_us, max_windows)
        res = minimize(loss, start, method="Nelder-Mead",
                       options={"xatol": 0.02, "fatol": 1e-3 * c0, "initial_simplex": start + np.vstack(
                           [np.zeros(3), np.eye(3) * 2.0])})
        model = GyroModel(f, cx, cy, model.signs, tuple(float(v) for v in res.x))
        report["contrast_fitted_bias"] = -float(res.fun)
    report["model"] = model.as_dict()
    return model, report


def global_motion(events, width: int, height: int, window_us=100_000, search=80.0, step=10.0):
    """Per window: (t_mid us, vx, vy px/s), the single image translation that maximises the contrast of
    the window's events (a grid search of ``step`` px/s up to ``search``, then Nelder-Mead)."""
    from scipy.optimize import minimize
    out = []
    for a, b in _windows(events, window_us):
        e = events[a:b]
        t = e["t"].astype(np.float64)
        tm = 0.5 * (t[0] + t[-1])
        x, y, dt = e["x"].astype(np.float64), e["y"].astype(np.float64), (t - tm) * 1e-6
        grid = np.arange(-search, search + step / 2, step)
        c = [(_iwe_contrast(x, y, dt, gx, gy, width, height), gx, gy) for gx in grid for gy in grid]
        _, gx, gy = max(c)
        res = minimize(lambda v: -_iwe_contrast(x, y, dt, v[0], v[1], width, height), [gx, gy], method="Nelder-Mead",
                       options={"xatol": 0.1, "fatol": 1e-9, "initial_simplex": [[gx, gy], [gx + step / 2, gy],
                                                                                  [gx, gy + step / 2]]})
        out.append((tm, float(res.x[0]), float(res.x[1])))
    return np.array(out).reshape(-1, 3)


def rotation_report(model: GyroModel, imu, motion) -> dict:
    """How much of the measured image motion (``global_motion`` rows) the gyro's rotation explains, at the
    image centre: mean speeds, the share ``|rotation| / |measured|``, the mean angle between them, and the
    residual (measured - rotation) that translation (or calibration) must account for."""
    if not len(motion):
        return {}
    w = model.rates(imu, motion[:, 0])
    rx, ry = model.flow(np.full(len(w), model.cx), np.full(len(w), model.cy), w)
    mv = motion[:, 1:3]
    rot = np.stack([rx, ry], 1)
    sm, sr = np.hypot(*mv.T), np.hypot(*rot.T)
    cos = np.sum(mv * rot, 1) / np.maximum(sm * sr, 1e-12)
    res = mv - rot
    return {"windows": int(len(mv)), "measured_speed_px_s": float(sm.mean()), "rotation_speed_px_s": float(sr.mean()),
            "rotation_share_pct": float(100.0 * sr.mean() / max(sm.mean(), 1e-12)),
            "angle_rotation_vs_measured_deg": float(np.degrees(np.arccos(np.clip(cos, -1, 1))).mean()),
            "residual_px_s": [float(v) for v in res.mean(0)], "measured_mean_px_s": [float(v) for v in mv.mean(0)],
            "rotation_mean_px_s": [float(v) for v in rot.mean(0)]}
