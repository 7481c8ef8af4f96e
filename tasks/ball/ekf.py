"""The ball's state from stereo image measurements: triangulation, an extended Kalman filter on a ballistic
model, and the collision decision on the predicted closest approach and its covariance.

EKF. State ``x = (X, Y, Z, Vx, Vy, Vz)`` in the world frame (``tasks.ball.rig``: y down), time in seconds.
Process: ballistic, ``p' = p + v dt + g dt^2 / 2 e_y``, ``v' = v + g dt e_y`` (linear), with white
acceleration noise of spectral density ``accel_noise^2`` (drag, spin and what else the model ignores).
Measurements, one camera at a time at its own time stamp: the ball's image ``(u, v)`` and apparent
radius ``r`` (``StereoRig.ball_image``; the camera's position is the quadrotor's plus its offset), noise
``pixel_sigma`` and ``radius_sigma`` px (times ``sqrt(activity_ref / n)`` for a track made of ``n < activity_ref``
decayed events: a centroid of few events is noisier), innovations beyond ``gate`` (squared Mahalanobis)
rejected. The
model is non-linear only in the projection, linearised at the prediction (the "extended" part).
Initialisation: a stereo-matched pair (same row within ``1.5 + 0.2 r`` px, positive disparity, similar
radii) triangulated (``StereoRig.triangulate``), its covariance from the pixel noise; velocity from the
prior ``(0, 0, -prior_speed)`` +- ``prior_sigma`` (the ball comes from in front). A filter that has
gated out ``restart_after`` measurements in a row, more than it ever accepted, started from a wrong pair
(``rejected_run``): the controllers drop it and start again from the next pair (``controllers.EKFDodger``).

Decision (``predict_impact``, ``decide``): a path crosses the quadrotor's plane ``z = z_q`` after
``T = -(Z - z_q) / Vz``, at the offset ``m = (X + Vx T, Y + Vy T + g T^2/2) - q``; its closest approach
``c`` is the distance of its tangent line there from the quadrotor's centre. Early on the depth velocity
is barely observed (a 5 m/s ball at 5 m changes its disparity by 0.02 px in 15 ms) and ``T`` depends on it
as ``1/Vz``, so a linearised covariance of ``c`` is badly overconfident; instead ``samples`` paths are drawn from the
state's Gaussian (common random numbers, so runs are deterministic), those whose forward speed lies
outside the throws' known ``speed_range`` dropped, and ``c`` is their median closest approach, ``sigma``
the half-width of the central 68 % of their crossing points along ``m`` (robust to the heavy tail of paths
with a small ``Vz``). Hit when ``c + k_sigma sigma < r_safe``, miss when ``c - k_miss sigma > r_safe``, else
wait; when the mean path is due within ``t_force`` s (no time left to wait) the mean decides. A hit is
final (the dodge is flown at once); a miss costs nothing while the quadrotor hovers, so the controllers
keep watching and a later hit replaces it (``controllers.Dodger.observe``): ``k_miss`` can be small and
the misses quick, while ``k_sigma`` sets the precision of the dodges (``benchmarks/sweep_ball_ekf.py``). The
dodge: left, right or up, whichever leaves the largest miss distance after the displacement the
quadrotor reaches in ``T`` (``dodge_misses``); for ``redirect_window`` s after the hit the controllers may
turn a dodge now predicted to fail to one predicted to clear (``controllers.EKFDodger.after_decision``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .rig import StereoRig
from .throws import GRAVITY


@dataclass(frozen=True)
class EKFParams:
    """EKF and decision parameters (see the module docstring). Units: m, s, px."""
    pixel_sigma: float = 0.15
    radius_sigma: float = 0.2
    radius_bias: float = -0.1               # px: the circle fit's mean error on the radius (measured)
    accel_noise: float = 2.0                # m/s^2 / sqrt(Hz)
    gate: float = 16.0
    activity_ref: float = 30.0              # a track of fewer (decayed) events is noisier: sigma * sqrt(ref / n)
    prior_speed: float = 17.5
    prior_sigma: tuple = (5.0, 5.0, 7.5)     # m/s; 7.5: the spread of a uniform 5-30 m/s
    use_radius: bool = True
    r_safe: float = 0.31                    # decision radius (m): the hit radius by default
    k_sigma: float = 1.0                    # a hit when c + k_sigma sigma < r_safe (final: the dodge is flown)
    k_miss: float = 0.5                     # a miss when c - k_miss sigma > r_safe (revised by a later hit)
    t_force: float = 0.17                   # s: decide on the mean when the ball is closer in time
    min_updates: int = 4
    min_span: float = 4e-3                  # s of measurements before any decision
    samples: int = 256                      # paths drawn from the state's Gaussian for the spread
    speed_range: tuple = (5.0, 30.0)        # the throws' known forward speeds (m/s): paths outside are dropped
    redirect_window: float = 0.01           # s after a hit in which the dodge may turn (controllers.EKFDodger)
    restart_after: int = 5                  # gated out in a row, more than accepted: restart (0: never)

    def as_dict(self) -> dict:
        return asdict(self)


class BallEKF:
    """Extended Kalman filter of the ball's position and velocity (see the module docstring)."""

    def __init__(self, rig: StereoRig, ball_radius: float, params: EKFParams | None = None,
                 gravity: float = GRAVITY):
        self.rig, self.R, self.p, self.g = rig, float(ball_radius), params or EKFParams(), float(gravity)
        self.x = None
        self.P = None
        self.t = None
        self.t_init = None
        self.updates = 0
        self.rejected = 0
        self.rejected_run = 0          # measurements gated out in a row (since the last accepted one)

    @property
    def initialised(self) -> bool:
        return self.x is not None

    def init_from_stereo(self, t: float, left, right, quad_pos) -> bool:
        """Start from a matched pair of tracks (``u, v, radius`` attributes) seen at ``t`` (s); False when
        they do not match."""
        if not stereo_match(left, right):
            return False
        rig, p = self.rig, self.p
        pb = rig.triangulate(left.u, left.v, right.u, right.v)
        z = pb[2]
        f, b = rig.focal_px, rig.baseline
        sd = np.sqrt(2) * p.pixel_sigma
        sz = z * z / (f * b) * sd
        sxy = z / f * p.pixel_sigma
        self.x = np.concatenate([pb + np.asarray(quad_pos, np.float64), [0.0, 0.0, -p.prior_speed]])
        # position: the depth error moves the point along its line of sight (x/z, y/z, 1), plus the
        # independent error of the bearing
        ray = np.array([pb[0] / z, pb[1] / z, 1.0])
        P = np.zeros((6, 6))
        P[:3, :3] = sz ** 2 * np.outer(ray, ray) + np.diag([sxy ** 2, sxy ** 2, 0.0])
        P[3:, 3:] = np.diag(np.square(p.prior_sigma))
        self.P = P
        self.t = float(t)
        self.t_init = float(t)
        self.updates = 0
        self.rejected = 0
        self.rejected_run = 0
        return True

    def predict(self, t: float) -> None:
        """Propagate to ``t`` (s); no-op for t at or before the filter's time."""
        dt = float(t) - self.t
        if dt <= 0:
            return
        x, g = self.x, self.g
        x[0:3] += x[3:6] * dt
        x[1] += 0.5 * g * dt * dt
        x[4] += g * dt
        F = np.eye(6)
        F[0, 3] = F[1, 4] = F[2, 5] = dt
        q = self.p.accel_noise ** 2
        Q = np.zeros((6, 6))
        for i in range(3):
            Q[i, i] = q * dt ** 3 / 3
            Q[i, i + 3] = Q[i + 3, i] = q * dt ** 2 / 2
            Q[i + 3, i + 3] = q * dt
        self.P = F @ self.P @ F.T + Q
        self.t = float(t)

    def measurement(self, cam: int, quad_pos):
        """Predicted (u, v, r) and its Jacobian (3, 6) in camera ``cam``."""
        rig = self.rig
        pb = self.x[:3] - np.asarray(quad_pos, np.float64) - rig.offset(cam)
        X, Y, Z = pb
        f = rig.focal_px
        h = np.array([rig.cx + f * X / Z, rig.cy + f * Y / Z, f * self.R / np.sqrt(max(Z * Z - self.R ** 2, 1e-9))])
        H = np.zeros((3, 6))
        H[0, 0], H[0, 2] = f / Z, -f * X / Z ** 2
        H[1, 1], H[1, 2] = f / Z, -f * Y / Z ** 2
        H[2, 2] = -f * self.R * Z / max(Z * Z - self.R ** 2, 1e-9) ** 1.5
        return h, H

    def update(self, t: float, cam: int, track, quad_pos) -> bool:
        """Fuse one camera's track (``u, v, radius``) seen at ``t``; False when gated out."""
        self.predict(t)
        if self.x[2] - quad_pos[2] <= self.R * 1.5:
            return False
        h, H = self.measurement(cam, quad_pos)
        p = self.p
        few = max(1.0, p.activity_ref / max(float(getattr(track, "activity", p.activity_ref)), 1e-9))
        if p.use_radius:
            z = np.array([track.u, track.v, track.radius - p.radius_bias])
            Rm = np.diag([p.pixel_sigma ** 2, p.pixel_sigma ** 2, p.radius_sigma ** 2]) * few
        else:
            z, h, H = np.array([track.u, track.v]), h[:2], H[:2]
            Rm = np.eye(2) * p.pixel_sigma ** 2 * few
        y = z - h
        S = H @ self.P @ H.T + Rm
        Si = np.linalg.inv(S)
        if float(y @ Si @ y) > p.gate * (len(y) / 2):
            self.rejected += 1
            self.rejected_run += 1
            return False
        K = self.P @ H.T @ Si
        self.x = self.x + K @ y
        IKH = np.eye(6) - K @ H
        P = IKH @ self.P @ IKH.T + K @ Rm @ K.T
        self.P = 0.5 * (P + P.T)
        self.updates += 1
        self.rejected_run = 0
        return True

    def path(self, t_end: float, n: int = 40) -> np.ndarray:
        """The mean predicted path (n, 3) from the filter's time to ``t_end`` (s)."""
        s = np.linspace(0.0, max(t_end - self.t, 0.0), n)[:, None]
        x = self.x
        return x[:3] + x[3:] * s + 0.5 * np.array([0.0, self.g, 0.0]) * s * s


@dataclass(frozen=True)
class Impact:
    """Where the predicted path meets the quadrotor's plane: after ``T`` s (mean path), offset ``m`` (x, y)
    from the quadrotor's centre, closest approach ``c`` (m) of the mean path, and ``sigma``, the spread of
    the offset along ``m`` over the state's Gaussian (inf when many of its paths do not approach)."""
    T: float
    m: np.ndarray
    c: float
    sigma: float


def impacts(x, quad_pos, gravity: float = GRAVITY):
    """For states ``x`` (n, 6): time to the quadrotor's plane ``T`` (n,) (inf where the ball does not
    approach), in-plane offset ``m`` (n, 2) and closest approach ``c`` (n,) (the distance of the path's
    tangent line at the crossing from the quadrotor's centre)."""
    x = np.atleast_2d(x)
    q = np.asarray(quad_pos, np.float64)
    px, py, pz, vx, vy, vz = x.T
    approaching = (vz < -1e-3) & (pz > q[2])
    T = np.where(approaching, -(pz - q[2]) / np.where(approaching, vz, -1.0), np.inf)
    Tf = np.where(approaching, T, 0.0)
    m = np.column_stack([px + vx * Tf - q[0], py + vy * Tf + 0.5 * gravity * Tf * Tf - q[1]])
    d = np.column_stack([vx, vy + gravity * Tf, vz])
    d /= np.linalg.norm(d, axis=1)[:, None]
    along = m[:, 0] * d[:, 0] + m[:, 1] * d[:, 1]
    c = np.sqrt(np.maximum(m[:, 0] ** 2 + m[:, 1] ** 2 - along ** 2, 0.0))
    return T, m, np.where(approaching, c, np.inf)


def predict_impact(x, P, quad_pos, gravity: float = GRAVITY, normals=None,
                   speed_range=(0.0, np.inf)) -> Impact | None:
    """The impact of the state ``x`` (6,) with covariance ``P`` on the plane of ``quad_pos``: ``T`` and ``m``
    of the mean path; ``c`` the median closest approach and ``sigma`` the half-width of the central 68 %
    of the crossing points along ``m`` over the paths ``x + L n`` (``L L^T = P``, ``normals`` (k, 6)
    standard normal draws, common random numbers) whose forward speed ``-Vz`` lies in ``speed_range``
    (sigma inf when fewer than a tenth of them do); None when the mean path does not approach."""
    T, m, c = impacts(x, quad_pos, gravity)
    if not np.isfinite(T[0]):
        return None
    if normals is None:
        normals = np.random.default_rng(0).standard_normal((256, 6))
    try:
        L = np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(P)
        L = V * np.sqrt(np.maximum(w, 0.0))
    xs = x + normals @ L.T
    keep = (-xs[:, 5] >= speed_range[0]) & (-xs[:, 5] <= speed_range[1])
    mm = m[0]
    if keep.mean() < 0.1:
        return Impact(T=float(T[0]), m=mm, c=float(c[0]), sigma=float("inf"))
    Ts, ms, cs = impacts(xs[keep], quad_pos, gravity)
    nrm = float(np.hypot(mm[0], mm[1]))
    n = mm / nrm if nrm > 1e-9 else np.array([1.0, 0.0])
    lo, hi = np.percentile(ms @ n, [15.87, 84.13])
    return Impact(T=float(T[0]), m=mm, c=float(np.median(cs)), sigma=float(0.5 * (hi - lo)))


def decide(imp: Impact | None, params: EKFParams):
    """"hit", "miss" or None (wait) for an impact prediction, and whether the deadline forced it: hit when
    ``c + k_sigma sigma < r_safe``, miss when ``c - k_miss sigma > r_safe``; when the mean path meets the
    plane within ``t_force`` s, the mean's ``c < r_safe``."""
    if imp is None:
        return None, False
    p = params
    if imp.c + p.k_sigma * imp.sigma < p.r_safe:
        return "hit", False
    if imp.c - p.k_miss * imp.sigma > p.r_safe:
        return "miss", False
    if imp.T < p.t_force:
        return ("hit" if imp.c < p.r_safe else "miss"), True
    return None, False


def stereo_match(left, right, max_disparity: float = 60.0) -> bool:
    """Whether two tracks can be the same ball in the rectified pair: same row within ``1.5 + 0.2 r`` px,
    disparity in (0, max], radii within ``1 + 0.3 r``."""
    r = max(left.radius, right.radius)
    d = left.u - right.u
    return bool(abs(left.v - right.v) <= 1.5 + 0.2 * r and 0.0 < d <= max_disparity
                and abs(left.radius - right.radius) <= 1.0 + 0.3 * r)


def dodge_misses(m, T: float, reach) -> np.ndarray:
    """(4,): the miss distance each dodge leaves (index as ``tasks.ball.quadrotor.DODGES``: 0 hover, 1
    left, 2 right, 3 up) from the impact offset ``m`` (x, y) after ``reach(direction, T)`` metres of
    displacement (hover: ``|m|``)."""
    out = np.empty(4)
    out[0] = float(np.hypot(m[0], m[1]))
    for k, e in ((1, (-1.0, 0.0)), (2, (1.0, 0.0)), (3, (0.0, -1.0))):
        dist = reach(k, T)
        out[k] = float(np.hypot(m[0] - dist * e[0], m[1] - dist * e[1]))
    return out


def choose_dodge(m, T: float, reach) -> int:
    """The dodge (1 left, 2 right, 3 up: ``tasks.ball.quadrotor.DODGES``) that leaves the largest miss
    distance (``dodge_misses``); the first of equals."""
    return int(np.argmax(dodge_misses(m, T, reach)[1:])) + 1


__all__ = ["EKFParams", "BallEKF", "Impact", "impacts", "predict_impact", "decide", "stereo_match",
           "choose_dodge", "dodge_misses"]
