"""``mahowald/BallDodge-v0``: a ball thrown at a hovering quadrotor that sees it with a stereo pair of DVS128
cameras and must decide, within milliseconds, whether to dodge (Mueggler et al., "Towards Evasive
Maneuvers with Quadrotors using Dynamic Vision Sensors", ECMR 2015).

The world (``tasks.ball``): a point-mass quadrotor hovering at the origin (``quadrotor``), a forward-facing
rectified stereo pair of DVS128 (``rig``: 112.5 px focal length, 0.15 m baseline; ``sensor``: the
``encoders.simulator`` DVS128 preset with its noise, mismatch, latency and bus, behind modelled USB packet
timing, ``usb``), and one throw per episode (``throws``: from 3-6 m at 5-30 m/s under gravity, a known
fraction of which would hit; a 0.11 m radius dark ball on a bright background).

Spaces
------
- action (``action_type="accel"``, default): ``Box(-60, 60, (3,), float32)``, a net-acceleration command
  (m/s^2, world frame x right, y down, z forward; 0 hovers), held over the control step and limited by the
  quadrotor's thrust (``QuadParams``); ``action_type="discrete"``: ``Discrete(4)``, 0 hover, 1 dodge left,
  2 dodge right, 3 dodge up (``quadrotor.DODGES``; the env flies the dodge with ``dodge_command``);
- observation (``obs_type="events"``, default): ``Dict(left=..., right=...)``, per camera what its USB link
  delivered during the step: ``{"events": int64 (max_events, 4)`` rows ``t`` (us since reset, the sensor's
  timestamp), ``x``, ``y``, ``p`` (1 = ON), zero-padded after row ``count``; ``"count"}``; when more than
  ``max_events`` arrive in one step the newest are kept and the rest counted (``info["events_dropped"]``).
  ``obs_type="frames"``: ``uint8 (2, 2, 128, 128)`` counts per camera (0 left, 1 right) and polarity
  (0 OFF, 1 ON), under ``obs["frames"]``. ``events_from_obs(obs["left"])`` gives the event record back.
  Both carry ``"odometry"``: float32 (6,), the quadrotor's own position and velocity (world frame, m and
  m/s) at the end of the step, as its state estimator (IMU / visual-inertial odometry) would give them.

An episode starts with the ball at rest at the release point; it is released 10-30 ms later. It ends
(``terminated``) when the ball hits (its centre comes within ``r_hit`` of the quadrotor's, checked at 8
points per step) or has passed (it is more than ``r_hit`` behind the quadrotor), or is ``truncated``
after ``max_seconds``. Reward: -1 at a hit, +1 when the ball has passed without one, 0 otherwise.

``info`` (at reset and every step; nothing a controller may use, it is the truth):
``would_hit`` (the throw would hit the hovering quadrotor), ``hit_radius`` (m), ``hit`` (it did, so far),
``min_distance`` (m, closest so far), ``ball_position`` / ``quad_position`` / ``quad_velocity`` (m, m/s),
``first_ball_event_t`` (sensor time, s, of the first event caused by the ball in either camera; -1 before),
``ball_events`` (how many so far), ``t`` (s), ``events`` (delivered this step, both cameras),
``events_left``, ``events_right``, ``events_dropped``; at reset and at the episode's end also
``throw`` (its parameters, ``Throw.as_dict``) and ``trajectory`` (float64 (256, 4): t (s), x, y, z (m) of the
ball at evenly spaced times from 0 to its crossing of the quadrotor's plane plus 50 ms).

Registration: ``tasks.envs`` registers it with a ``TaskSpec`` (controllers ``snn``: ``tasks.ball.spiking``,
``ekf``: ``tasks.ball.controllers``; report ``tasks.ball.report``; metric ``dodge_success_pct``), so
``gymnasium.make("mahowald/BallDodge-v0")``, ``tasks.envs.runner`` and ``snn task list|run|eval BallDodge-v0``
work as for the other tasks. It follows their contract (gymnasium's checker, seeding, events or frames
observations, ``control_hz``, ``render_mode="rgb_array"``, ``info`` with ``t``, ``events`` and
``events_dropped``) but is not a ``DVSEnv``: that base drives one camera, this world two behind USB links.

Seeding: ``reset(seed=s)`` draws the throw first and then the two pixel arrays' seeds from gymnasium's
``np_random``: the same seed gives the same throw, the same events and the same episode
(``tasks.ball.throws.sample_throws(params, s, n)`` lists the throws of seeds ``s .. s+n-1``).
"""
from __future__ import annotations

import math

import gymnasium
import numpy as np
from gymnasium import spaces

from encoders.events import EVENT_DTYPE, concat_events
from encoders.representations import count_frame, render_events

from ..ball.quadrotor import (DODGES, QuadParams, QuadState, advance_into, dodge_command, relative_positions,
                              thrust_command)
from ..ball.rig import CAMERAS, StereoRig
from ..ball.sensor import StereoDVS
from ..ball.throws import Throw, ThrowParams
from ..ball.usb import UsbParams
from .base import check_action
from .camera import events_from_obs

ENV_ID = "mahowald/BallDodge-v0"
OBS_TYPES = ("events", "frames")
ACTION_TYPES = ("accel", "discrete")
_HIT_SAMPLES = 8
TRAJECTORY_POINTS = 256


def _params(cls, value, what):
    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    if isinstance(value, dict):
        try:
            return cls(**value)
        except TypeError as e:
            raise ValueError(f"{what}: {e}") from None
    raise ValueError(f"{what} must be a {cls.__name__} or a dict of its fields, not {type(value).__name__}")


class BallDodgeEnv(gymnasium.Env):
    """The ball-dodging environment (see the module docstring). Parameters: ``obs_type``, ``action_type``,
    ``control_hz`` (1000), ``rig`` (``StereoRig`` or dict), ``throws`` (``ThrowParams`` or dict), ``quad``
    (``QuadParams`` or dict), ``usb`` (``UsbParams`` or dict), ``sensor`` (preset, "dvs128"), ``noise``
    (False: no noise and no mismatch), ``latency`` (s; the preset's 15 us by default), ``sensor_overrides``,
    ``max_events`` (per camera and step), ``max_seconds``, ``render_mode`` ("rgb_array"),
    ``render_window`` (s of events shown)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}
    render_scale = 3

    def __init__(self, obs_type: str = "events", action_type: str = "accel", control_hz: float = 1000.0,
                 rig=None, throws=None, quad=None, usb=None, sensor="dvs128", noise: bool = True,
                 latency: float | None = None, sensor_overrides: dict | None = None, max_events: int = 4096,
                 max_seconds: float = 2.0, render_mode: str | None = None, render_window: float = 0.01,
                 background: float = 0.75, ball_value: float = 0.15, max_px_per_sample: float = 0.5):
        if obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type must be one of {OBS_TYPES}, not {obs_type!r}")
        if action_type not in ACTION_TYPES:
            raise ValueError(f"action_type must be one of {ACTION_TYPES}, not {action_type!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}")
        hz = float(control_hz)
        if not hz > 0 or int(round(1e6 / hz)) < 1:
            raise ValueError(f"control_hz must be positive (a period of at least 1 us), got {control_hz}")
        if not max_seconds > 0:
            raise ValueError("max_seconds must be positive")
        if int(max_events) < 1:
            raise ValueError("max_events must be at least 1")
        self.obs_type, self.action_type = obs_type, action_type
        self.period_us = int(round(1e6 / hz))
        self.max_seconds = float(max_seconds)
        self.max_events = int(max_events)
        self.render_mode, self.render_window = render_mode, float(render_window)
        self.rig = _params(StereoRig, rig, "rig")
        self.throw_params = _params(ThrowParams, throws, "throws")
        self.quad = _params(QuadParams, quad, "quad")
        self.usb = _params(UsbParams, usb, "usb")
        self.dvs = StereoDVS(self.rig, self.throw_params.ball_radius, sensor=sensor, noise=noise, latency=latency,
                             usb=self.usb, background=background, ball_value=ball_value,
                             max_px_per_sample=max_px_per_sample, sensor_overrides=sensor_overrides)
        w, h = self.rig.width, self.rig.height
        t_max = int(self.max_seconds * 1e6) + 10 ** 6
        odometry = spaces.Box(-np.inf, np.inf, shape=(6,), dtype=np.float32)
        if obs_type == "events":
            hi = np.broadcast_to(np.array([t_max, w - 1, h - 1, 1], np.int64), (self.max_events, 4)).copy()
            cam = spaces.Dict({"events": spaces.Box(0, hi, shape=(self.max_events, 4), dtype=np.int64),
                               "count": spaces.Discrete(self.max_events + 1)})
            self.observation_space = spaces.Dict({**{name: cam for name in CAMERAS}, "odometry": odometry})
        else:
            self.observation_space = spaces.Dict({"frames": spaces.Box(0, 255, shape=(2, 2, h, w), dtype=np.uint8),
                                                  "odometry": odometry})
        if action_type == "accel":
            m = np.float32(self.quad.max_command)
            self.action_space = spaces.Box(-m, m, shape=(3,), dtype=np.float32)
            self._max_cmd = float(m)
        else:
            self.action_space = spaces.Discrete(len(DODGES))
        self.throw: Throw | None = None
        self.prediction = None          # (n, 3) world points a controller may set for render()
        self._recent = []

    # -- properties ------------------------------------------------------------------------------------
    @property
    def dt(self) -> float:
        """The control period (s)."""
        return self.period_us * 1e-6

    @property
    def control_hz(self) -> float:
        return 1e6 / self.period_us

    @property
    def t(self) -> float:
        """Seconds since the last reset."""
        return self._t_us * 1e-6

    @property
    def hit_radius(self) -> float:
        return self.throw_params.r_hit

    # -- gymnasium API ---------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        th = options.get("throw")
        self.throw = th if isinstance(th, Throw) else self.throw_params.sample(self.np_random)
        seeds = self.np_random.integers(0, 2 ** 63 - 1, size=2)
        self.state = QuadState.hover(self.quad.gravity)
        self._cmd = self.state.T.copy()
        self._dodge = 0
        self._t_us = 0
        self._hit = False
        self._passed = False
        self._min_dist = float(np.linalg.norm(self.throw.p0))
        self._first_ball_t = -1.0
        self._ball_events = 0
        self._dropped = 0
        self._steps = 0
        self.prediction = None
        self._recent = []
        self.dvs.reset(self.throw.p0 - self.state.q, seeds)
        info = self._info(final=True)
        info.update(t=0.0, events=0, events_left=0, events_right=0, events_dropped=0)
        return self._observation([(np.empty(0, EVENT_DTYPE), None)] * 2)[0], info

    def step(self, action):
        if self.throw is None:
            raise RuntimeError("BallDodge-v0: call reset() before step()")
        s0 = self.state
        if self.action_type == "accel":
            accel = self._accel(action)
        else:
            a = np.asarray(action)
            if a.size != 1 or a.dtype.kind not in "iu" or not 0 <= int(a.reshape(())) < self.action_space.n:
                raise ValueError(f"BallDodge-v0: action {action!r} is not in {self.action_space}")
            self._dodge = int(a.reshape(()))
            accel = dodge_command(self.quad, s0, self._dodge)
        cmd = thrust_command(self.quad, accel)
        t0, t1 = self._t_us, self._t_us + self.period_us
        h = (t1 - t0) * 1e-6
        th = self.throw
        t_start = t0 * 1e-6
        p0, v0, g, tau = th.p0, th.v0, th.gravity, self.quad.tau

        def ball_body(t):
            """Ball centre minus quadrotor centre (body frame) at times t (s) inside this step."""
            t = np.asarray(t, np.float64)
            out = np.empty((t.shape[0], 3))
            relative_positions(t, th.t_release, p0, v0, g, s0.q, s0.w, s0.T, cmd, tau, t_start, out)
            return out

        # collision check inside the step (ball and quadrotor both move)
        dist = np.sqrt((ball_body(t_start + self._hit_offsets(h)) ** 2).sum(1)).min()
        self._min_dist = min(self._min_dist, float(dist))
        if dist < th.r_hit:
            self._hit = True
        self.state = QuadState(np.empty(3), np.empty(3), np.empty(3))
        advance_into(s0.q, s0.w, s0.T, cmd, g, tau, h, self.state.q, self.state.w, self.state.T)

        moving = t1 * 1e-6 > th.t_release or np.any(s0.w != 0) or np.any(self.state.w != 0)
        got = self.dvs.advance(t1, ball_body, moving=bool(moving), label_after=th.t_release)
        for ev, lab in got:
            if lab is not None and lab.any():
                k = int(np.argmax(lab))
                t_first = float(ev["t"][k]) * 1e-6
                self._first_ball_t = t_first if self._first_ball_t < 0 else min(self._first_ball_t, t_first)
                self._ball_events += int(lab.sum())
        self._t_us = t1
        self._steps += 1
        obs, dropped = self._observation(got)
        self._dropped += dropped
        s_flight = max(t1 * 1e-6 - th.t_release, 0.0)            # the ball's z (it is not accelerated in z)
        self._passed = bool(p0[2] + v0[2] * s_flight - self.state.q[2] < -th.r_hit)
        terminated = self._hit or self._passed
        truncated = (not terminated) and self._t_us >= self.max_seconds * 1e6
        reward = -1.0 if self._hit else (1.0 if self._passed else 0.0)
        info = self._info(final=terminated or truncated)
        n_l, n_r = len(got[0][0]), len(got[1][0])
        info.update(t=self._t_us * 1e-6, events=n_l + n_r, events_left=n_l, events_right=n_r,
                    events_dropped=int(dropped))
        if self.render_mode is not None:
            self._keep_for_render([g[0] for g in got])
        return obs, reward, bool(terminated), bool(truncated), info

    def _accel(self, action) -> np.ndarray:
        """The acceleration action as float64 (3,), clipped to the action space: ``check_action``'s rules,
        with a fast path for a finite (3,) array (the per-step cost; ``benchmarks/bench_ball.py``)."""
        a = np.asarray(action, dtype=np.float32)
        if a.shape == (3,):
            x, y, z = a.tolist()
            if math.isfinite(x) and math.isfinite(y) and math.isfinite(z):
                m = self._max_cmd
                return np.array([min(max(x, -m), m), min(max(y, -m), m), min(max(z, -m), m)])
        return check_action(self.action_space, a, "BallDodge-v0").astype(np.float64)

    def _hit_offsets(self, h: float) -> np.ndarray:
        if getattr(self, "_hs_for", None) != h:
            self._hs, self._hs_for = np.linspace(0.0, h, _HIT_SAMPLES + 1), h
        return self._hs

    def _info(self, final: bool) -> dict:
        th = self.throw
        info = {"would_hit": th.would_hit, "hit_radius": th.r_hit, "hit": self._hit,
                "min_distance": self._min_dist, "ball_position": th.position(self._t_us * 1e-6),
                "quad_position": self.state.q.copy(), "quad_velocity": self.state.w.copy(),
                "first_ball_event_t": self._first_ball_t, "ball_events": self._ball_events}
        if final:
            info["throw"] = th.as_dict()
            info["trajectory"] = self.trajectory()
        return info

    def trajectory(self, n: int = TRAJECTORY_POINTS) -> np.ndarray:
        """The ball's true path (n, 4): t (s), x, y, z (m) at ``n`` evenly spaced times from 0 to its
        crossing of the quadrotor's plane z = 0 plus 50 ms (a fixed shape, so vector envs can stack it)."""
        th = self.throw
        t = np.linspace(0.0, th.t_plane + 0.05, int(n))
        return np.column_stack([t, th.position(t)])

    # -- observations ----------------------------------------------------------------------------------
    def _observation(self, got):
        odo = np.concatenate([self.state.q, self.state.w]).astype(np.float32)
        if self.obs_type == "frames":
            w, h = self.rig.width, self.rig.height
            fr = np.stack([count_frame(ev, w, h, polarity="split") for ev, _ in got])
            return {"frames": np.minimum(fr, 255).astype(np.uint8), "odometry": odo}, 0
        obs, dropped = {"odometry": odo}, 0
        for name, (ev, _) in zip(CAMERAS, got):
            extra = max(0, len(ev) - self.max_events)
            if extra:
                ev = ev[extra:]
                dropped += extra
            arr = np.zeros((self.max_events, 4), np.int64)
            n = len(ev)
            arr[:n, 0], arr[:n, 1], arr[:n, 2], arr[:n, 3] = ev["t"], ev["x"], ev["y"], ev["p"]
            obs[name] = {"events": arr, "count": np.int64(n)}
        return obs, dropped

    # -- pictures --------------------------------------------------------------------------------------
    def _keep_for_render(self, evs) -> None:
        self._recent.append(evs)
        keep = max(1, int(round(self.render_window * 1e6 / self.period_us)))
        del self._recent[:-keep]

    def recent_events(self, cam: int) -> np.ndarray:
        """Camera ``cam``'s events of the last ``render_window`` s (kept when ``render_mode`` is set)."""
        return concat_events([r[cam] for r in self._recent])

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self.render_frame(self.prediction)

    def render_frame(self, prediction=None) -> np.ndarray:
        """uint8 RGB picture: the world seen from above and from the side (ball, its true path dashed, the
        predicted path ``prediction`` (n, 3) world points, the quadrotor and its hit radius) beside both
        cameras' events of the last ``render_window`` s (ON blue, OFF red)."""
        import cv2
        s = self.render_scale
        w, h = self.rig.width * s, self.rig.height * s
        world = self._world_view(h, prediction)
        gap = np.full((h, 4, 3), 60, np.uint8)
        views = [render_events(self.recent_events(c), self.rig.width, self.rig.height, scale=s)
                 for c in range(len(CAMERAS))]
        img = np.ascontiguousarray(np.concatenate([world, gap, views[0], gap, views[1]], axis=1))
        x0 = world.shape[1] + 4
        for k, name in enumerate(CAMERAS):
            cv2.putText(img, f"{name} DVS128, last {self.render_window * 1e3:.0f} ms", (x0 + k * (w + 4) + 6, 16),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
        return img

    def _world_view(self, size: int, prediction) -> np.ndarray:
        """Top view (z to the right, x down) over side view (z to the right, y down), metres to pixels: the
        forward axis at one scale, the lateral axes at a scale that fits the throw."""
        import cv2
        th = self.throw
        width = int(size * 1.4)
        half = size // 2
        img = np.full((size, width, 3), 250, np.uint8)
        if th is None:
            return img
        traj = self.trajectory()
        zmax = max(3.0, float(th.p0[2]) + 0.3)
        z2p = (width - 50) / (zmax + 1.0)
        zpx = (lambda z: int(round(30 + (z + 1.0) * z2p)))
        for axis, row0, label in ((0, 0, "top view: x (m) across, z (m) along"), (1, half, "side view: y (m, down), z")):
            lat = traj[:, 1 + axis]
            ext = max(0.8, float(np.max(np.abs(lat))) + th.r_hit, abs(float(self.state.q[axis])) + th.r_hit)
            l2p = (half / 2 - 12) / ext
            lpx = (lambda v, r0=row0, s=l2p: int(round(r0 + half / 2 + v * s)))
            cv2.rectangle(img, (0, row0), (width - 1, row0 + half - 1), (180, 180, 180), 1)
            cv2.putText(img, label, (6, row0 + 14), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (60, 60, 60), 1, cv2.LINE_AA)
            for z in range(0, int(zmax) + 1):
                cv2.line(img, (zpx(z), row0 + half - 8), (zpx(z), row0 + half - 3), (120, 120, 120), 1)
                cv2.putText(img, f"{z}", (zpx(z) - 3, row0 + half - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.3, (120, 120, 120),
                            1, cv2.LINE_AA)
            pts = [(zpx(z), lpx(v)) for z, v in zip(traj[::4, 3], lat[::4])]
            for a, b in zip(pts[0::2], pts[1::2]):
                cv2.line(img, a, b, (150, 150, 150), 1, cv2.LINE_AA)
            if prediction is not None and len(prediction):
                pr = np.asarray(prediction)
                pp = np.array([(zpx(z), lpx(v)) for z, v in zip(pr[:, 2], pr[:, axis])], np.int32)
                cv2.polylines(img, [pp.reshape(-1, 1, 2)], False, (255, 140, 0), 1, cv2.LINE_AA)
            q = self.state.q
            c = (zpx(q[2]), lpx(q[axis]))
            cv2.ellipse(img, c, (max(2, int(th.r_hit * z2p)), max(2, int(th.r_hit * l2p))), 0, 0, 360, (0, 150, 0), 1,
                        cv2.LINE_AA)
            cv2.ellipse(img, c, (max(2, int(self.quad.radius * z2p)), max(2, int(self.quad.radius * l2p))), 0, 0, 360,
                        (0, 150, 0), -1, cv2.LINE_AA)
            bpos = th.position(self._t_us * 1e-6)
            cv2.ellipse(img, (zpx(bpos[2]), lpx(bpos[axis])), (max(2, int(th.ball_radius * z2p)),
                                                                max(2, int(th.ball_radius * l2p))), 0, 0, 360,
                        (40, 40, 40), -1, cv2.LINE_AA)
        status = "HIT" if self._hit else ("passed" if self._passed else "")
        cv2.putText(img, f"t = {self.t * 1e3:6.1f} ms  would hit: {'yes' if th.would_hit else 'no'}  {status}",
                    (6, 32), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(img, "grey: true path, orange: predicted, green: quadrotor, hit radius", (6, half + 30),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.33, (60, 60, 60), 1, cv2.LINE_AA)
        return img


__all__ = ["BallDodgeEnv", "events_from_obs", "ENV_ID"]
