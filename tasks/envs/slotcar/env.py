"""``mahowald/SlotCar-v0``: a slot car on a closed track, seen from above by a DAVIS240 (the reference
thesis' "Human vs. Computer Slot Car Racing with a DAVIS").

Spaces
------
- action: ``Box([0, 0], [1, 1], float32)``: ``[throttle, brake]``, throttle the PWM duty in [0, 1], the
  motor brake on when ``brake >= 0.5`` (then the throttle is ignored); values are clipped to the box;
- observation: what the DAVIS240 delivered during the step (``tasks.envs.camera``): ``obs_type="events"``
  -> ``{"events": int64 (max_events, 4) rows t (us since reset), x, y, p; "count": rows filled}``, or
  ``obs_type="frames"`` -> ``uint8 (2, 180, 240)`` OFF/ON counts. The static track produces no events; the
  car does (its body is brighter than the track: ON events at its front, OFF at its back), and so do the
  sensor's noise sources.

Dynamics: ``tasks.envs.slotcar.dynamics`` (DC motor, PWM throttle, motor brake, grip limit); the car runs
in the slot along the track's centre line. An episode starts with the car at rest on the start line and
ends (``terminated``) after ``laps`` laps or when the car leaves the slot (a crash), or is ``truncated``
after ``max_seconds``. The control period defaults to 1.5 ms (666 Hz), the DAVIS's early-packet timer.

Reward: the progress along the track in laps (a lap is worth 1), minus ``crash_penalty`` on a crash.

``info``: ``lap`` (laps completed), ``lap_times`` (s, each lap from the previous crossing of the start line;
the first from the standing start), ``crash`` (bool), ``finished``, ``progress`` (laps, fractional),
``position`` (fraction of the current lap), ``track_position_m``, ``speed`` (m/s),
``lateral_acceleration`` (m/s^2), ``throttle``, ``brake``, plus ``t``, ``events``, ``events_dropped``.
The controllers of ``tasks.envs.slotcar`` use only the observation and the track model
(``env.unwrapped.track``); the "human" baseline reads ``info`` (what a person sees), late and noisily.
"""
from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from encoders.scenes.raster import bboxes, draw_polygons, restore

from ..base import DVSEnv, check_action
from .dynamics import CarParams, advance
from .track import Track, TrackLook, default_track, generate_track

SENSOR = "davis240"
WIDTH, HEIGHT = 240, 180


def resolve_track(track, rng=None) -> Track:
    """A ``Track`` from ``"default"``, an int (a generator seed), ``"random"`` (a seed drawn from ``rng``),
    a ``Track``, a dict (``Track.from_dict``), an (N, 2) vertex list (px, 0.894 cm/px) or a JSON path."""
    if isinstance(track, Track):
        return track
    if track is None or (isinstance(track, str) and track == "default"):
        return default_track()
    if isinstance(track, str) and track == "random":
        if rng is None:
            raise ValueError("track='random' needs a random generator (it is drawn at each reset)")
        return generate_track(int(rng.integers(0, 2 ** 31 - 1)))
    if isinstance(track, (int, np.integer)):
        return generate_track(int(track))
    if isinstance(track, dict):
        return Track.from_dict(track)
    if isinstance(track, str):
        return Track.load(track)
    pts = np.asarray(track, np.float64)
    if pts.ndim == 2 and pts.shape[1] == 2:
        return Track.from_points(pts, cm_per_px=default_track().cm_per_px, name="vertices")
    raise ValueError(f"cannot make a track from {type(track).__name__}")


class SlotCarEnv(DVSEnv):
    """The slot-car environment (see the module docstring). Parameters: ``track`` (see
    ``resolve_track``), ``laps``, ``car`` (``CarParams`` or a dict of its fields, e.g. ``{"a_grip": 12}``),
    ``crash_penalty``, ``look`` (``TrackLook``), and those of ``tasks.envs.base.DVSEnv``
    (``obs_type``, ``control_hz``, ``sensor``, ``latency``, ``noise``, ``max_events``, ``max_seconds``,
    ``render_mode``, ...)."""

    default_sensor = SENSOR
    default_control_hz = 1e6 / 1500.0          # the DAVIS early-packet timer: 1.5 ms
    default_max_events = 1024

    def __init__(self, track="default", laps: int = 3, car: CarParams | dict | None = None,
                 crash_penalty: float = 0.0, look: TrackLook | None = None, max_seconds: float = 60.0, **kw):
        super().__init__(WIDTH, HEIGHT, max_seconds=max_seconds, **kw)
        if int(laps) < 1:
            raise ValueError("laps must be at least 1")
        self.laps = int(laps)
        self.car = car if isinstance(car, CarParams) else CarParams(**(car or {}))
        self.crash_penalty = float(crash_penalty)
        self.look = look or TrackLook()
        self._track_spec = track
        self.track = resolve_track(track, np.random.default_rng(0)) if not (isinstance(track, str)
                                                                             and track == "random") else None
        self.action_space = spaces.Box(np.zeros(2, np.float32), np.ones(2, np.float32), dtype=np.float32)
        if self.track is not None:
            self._build_view(self.track)

    # -- the scene -------------------------------------------------------------------------------------
    def _build_view(self, track: Track) -> None:
        self.track = track
        lk = self.look
        self._m_per_px = track.m_per_px
        bg = np.full((HEIGHT, WIDTH), lk.table, np.float32)
        scratch = np.zeros((HEIGHT, WIDTH + 2), np.float64)
        for half_cm, value in ((lk.road_width_cm / 2, lk.road), (lk.slot_width_cm / 2, lk.slot)):
            outer, inner = _offsets(track, half_cm / track.cm_per_px)
            # one polygon with a hole: the outer loop, a bridge, the inner loop the other way round
            ring = np.concatenate([outer, outer[:1], inner[:1], inner[1:][::-1], inner[:1]])
            _draw(bg, scratch, [ring], [value])
        self._bg = bg
        self._img = bg.copy()
        self._scratch = scratch
        self._car_box = np.zeros((1, 4), np.int64)
        self._new_box = np.zeros((1, 4), np.int64)
        self._rects = np.zeros((2, 4), np.int64)
        self._starts = np.array([0, 4], np.int64)
        self._car_value = np.array([lk.car], np.float64)
        half_l = 0.5 * self.car.length / self._m_per_px
        half_w = 0.5 * self.car.width / self._m_per_px
        self._car_local = np.array([[half_l, half_w], [half_l, -half_w], [-half_l, -half_w], [-half_l, half_w]])
        self._kappa_car = track.smoothed_kappa(self.car.length / self._m_per_px) / self._m_per_px   # 1/m
        self._world_bg = None

    def _car_polygon(self, s_m: float) -> np.ndarray:
        x, y, h = self.track.at(s_m / self._m_per_px)
        c, s = math.cos(h), math.sin(h)
        loc = self._car_local
        return np.column_stack([x + c * loc[:, 0] - s * loc[:, 1], y + s * loc[:, 0] + c * loc[:, 1]])

    def _draw_car(self, s_m: float):
        poly = self._car_polygon(s_m)
        vx, vy = np.ascontiguousarray(poly[:, 0]), np.ascontiguousarray(poly[:, 1])
        bboxes(vx, vy, self._starts, HEIGHT, WIDTH, self._new_box)
        restore(self._img, self._bg, self._car_box)
        draw_polygons(self._img, self._scratch, vx, vy, self._starts, self._car_value)
        self._rects[0] = self._car_box[0]
        self._rects[1] = self._new_box[0]
        self._car_box[:] = self._new_box
        return self._img, self._rects

    # -- DVSEnv hooks ----------------------------------------------------------------------------------
    def _reset_world(self, rng, options) -> None:
        if isinstance(self._track_spec, str) and self._track_spec == "random":
            self._build_view(resolve_track("random", rng))
        self._img[:] = self._bg
        self._car_box[:] = 0
        self._s = 0.0                 # m along the track since the start (not wrapped)
        self._v = 0.0
        self._u, self._b = 0.0, False
        self._step_state = (0.0, 0.0, 0.0, False, 0.0)
        self._lap_times: list[float] = []
        self._last_cross = 0.0
        self._crash = False
        self._finished = False
        self._a_lat = 0.0
        self._reward = 0.0

    def _info_after_reset(self) -> dict:
        return self._info()

    def _act(self, action) -> None:
        a = check_action(self.action_space, action, "SlotCar-v0")
        self._b = bool(a[1] >= 0.5)
        self._u = 0.0 if self._b else float(a[0])

    def _lateral(self, s_m: float, v: float) -> float:
        return v * v * float(self._kappa_car[self.track.index(s_m / self._m_per_px)])

    def _advance_world(self, t0: float, t1: float) -> None:
        s0, v0 = self._s, self._v
        self._step_state = (t0, s0, v0, self._b, self._u)
        p = self.car
        s1, v1 = advance(p, s0, v0, self._u, self._b, t1 - t0)
        sm, vm = advance(p, s0, v0, self._u, self._b, 0.5 * (t1 - t0))
        a_mid, a_end = self._lateral(sm, vm), self._lateral(s1, v1)
        self._a_lat = a_end if abs(a_end) >= abs(a_mid) else a_mid
        L = self.track.length_m
        reward = (s1 - s0) / L
        lap0, lap1 = int(s0 // L), int(s1 // L)
        for k in range(lap0 + 1, lap1 + 1):          # start line crossings inside the step
            tc = t0 + (k * L - s0) / max(s1 - s0, 1e-12) * (t1 - t0)
            self._lap_times.append(tc - self._last_cross)
            self._last_cross = tc
        self._s, self._v = s1, v1
        if abs(self._a_lat) > p.a_grip:
            self._crash = True
            reward -= self.crash_penalty
        self._finished = len(self._lap_times) >= self.laps and not self._crash
        self._reward = reward

    def _pose_at(self, t: float) -> float:
        t0, s0, v0, b, u = self._step_state
        if t <= t0:
            return s0
        return advance(self.car, s0, v0, u, b, t - t0)[0]

    def _render(self, t: float):
        return self._draw_car(self._pose_at(t))

    def _image_speed(self) -> float:
        v = max(self._step_state[2], self._v) / self._m_per_px
        k = float(np.abs(self._kappa_car).max()) * self._m_per_px       # 1/px
        return v * (1.0 + k * 0.5 * self.car.length / self._m_per_px) + 1.0

    def _outcome(self):
        terminated = self._crash or self._finished
        return self._reward, terminated, False, self._info()

    def _info(self) -> dict:
        L = self.track.length_m
        return {"lap": len(self._lap_times), "lap_times": list(self._lap_times), "crash": self._crash,
                "finished": self._finished, "progress": self._s / L, "position": (self._s % L) / L,
                "track_position_m": self._s % L, "speed": self._v, "lateral_acceleration": self._a_lat,
                "throttle": self._u, "brake": self._b}

    # -- pictures --------------------------------------------------------------------------------------
    def _world_rgb(self) -> np.ndarray:
        import cv2
        s = self.render_scale
        if self._world_bg is None:
            lk = self.look
            g = np.clip(self._bg, 0, 1)
            rgb = np.empty((HEIGHT, WIDTH, 3), np.float32)
            table = np.array([0.80, 0.86, 0.80], np.float32)          # a green table cloth
            road = np.array([0.30, 0.30, 0.33], np.float32)
            slot = np.array([0.08, 0.08, 0.08], np.float32)
            w_road = np.clip((lk.table - g) / (lk.table - lk.road), 0, 1)[..., None]
            w_slot = np.clip((lk.road - g) / (lk.road - lk.slot), 0, 1)[..., None]
            rgb[:] = table * (1 - w_road) + road * w_road
            rgb = rgb * (1 - w_slot) + slot * w_slot
            img = cv2.resize((rgb * 255).astype(np.uint8), (WIDTH * s, HEIGHT * s), interpolation=cv2.INTER_CUBIC)
            x, y, h = self.track.at(0.0)                               # the start line
            nx, ny = -math.sin(h), math.cos(h)
            half = 0.5 * self.look.road_width_cm / self.track.cm_per_px
            cv2.line(img, (int((x - nx * half) * s), int((y - ny * half) * s)),
                     (int((x + nx * half) * s), int((y + ny * half) * s)), (255, 255, 255), 2, cv2.LINE_AA)
            self._world_bg = img
        img = self._world_bg.copy()
        poly = self._car_polygon(self._s)
        pts = np.round((poly + 0.5) * s * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.fillPoly(img, [pts], (220, 30, 30), lineType=cv2.LINE_AA, shift=4)
        return img

    def _overlay(self, img, scale) -> None:
        import cv2
        lap = f"lap {min(len(self._lap_times) + 1, self.laps)}/{self.laps}"
        txt = f"{lap}  {self._v:4.2f} m/s  throttle {self._u:.2f}{'  BRAKE' if self._b else ''}"
        if self._crash:
            txt += "  CRASH"
        cv2.putText(img, txt, (6, HEIGHT * scale - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)


def _offsets(track: Track, d_px: float):
    """The centre line offset by +-``d_px`` along its normal, every pixel (two closed polygons)."""
    step = max(1, int(round(1.0 / 0.25)))
    p = track.xy[::step]
    h = track.heading[::step]
    nrm = np.stack([-np.sin(h), np.cos(h)], 1)
    return p + d_px * nrm, p - d_px * nrm


def _draw(img, scratch, polys, values) -> None:
    starts = np.zeros(len(polys) + 1, np.int64)
    starts[1:] = np.cumsum([len(p) for p in polys])
    v = np.concatenate(polys)
    draw_polygons(img, scratch, np.ascontiguousarray(v[:, 0]), np.ascontiguousarray(v[:, 1]), starts,
                  np.asarray(values, np.float64))


__all__ = ["SlotCarEnv", "resolve_track"]
