"""``mahowald/LineFollow-v0``: a ground vehicle follows a dashed line on a textured floor, seen by a
forward-looking, tilted DVS128 (``tasks.envs.linefollow.world``).

Spaces
------
- action: ``Box(-1, 1, (1,), float32)``: the steering command as a fraction of ``max_steer_deg`` (positive
  turns left); clipped to the box;
- observation: what the DVS128 delivered during the step (``tasks.envs.camera``): ``obs_type="events"`` ->
  ``{"events": int64 (max_events, 4) rows t (us since reset), x, y, p; "count"}``, or ``"frames"`` ->
  ``uint8 (2, 128, 128)``. Everything moves in view (the floor's texture too), the dashes' ends and the
  paint's edges most.

Dynamics: a kinematic bicycle (rear axle at ``(x, y)``, heading ``psi``, wheelbase ``wheelbase_m``) at the
set ``speed`` (m/s); the steering angle follows the command through a servo of time constant
``steer_tau_s``; over a step the steering is taken at its mean and the vehicle moves on a circular arc.
Each ``reset(seed)`` draws a new line from the seed (``track_seed`` fixes one for every episode) and
puts the vehicle on its start, heading along it.

An episode ends (``terminated``) when the vehicle's rear axle is more than ``lane_half_width_m`` from the
line (it left the lane) or when it has followed the line to ``finish_before_end_m`` before its end (the
camera still sees line ahead): ``info["finished"]``. Reward: the progress along the line (m) times
``1 - |lateral error| / lane_half_width_m``.

``info``: ``lateral_error`` (m, signed, + left of the line), ``heading_error`` (rad), ``distance`` (m along
the line), ``progress`` (fraction of the course), ``steering`` (rad), ``finished``, ``left_lane``,
``line_seed`` (``make_line(line_seed)`` draws the episode's line again), plus
``t``, ``events``, ``events_dropped``.
"""
from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from ..base import DVSEnv, check_action
from .world import CameraParams, LineParams, Renderer, make_line, make_texture, paint_field, render_floor


class LineFollowEnv(DVSEnv):
    """The line-following environment (see the module docstring)."""

    default_sensor = "dvs128"
    default_control_hz = 100.0
    default_max_events = 8192
    render_scale = 4

    def __init__(self, speed: float = 0.5, wheelbase_m: float = 0.25, max_steer_deg: float = 30.0,
                 steer_tau_s: float = 0.05, lane_half_width_m: float = 0.25, finish_before_end_m: float = 1.5,
                 line: LineParams | dict | None = None, camera: CameraParams | dict | None = None,
                 track_seed: int | None = None, max_seconds: float | None = None, max_px_per_sample: float = 1.5,
                 **kw):
        self.line_params = line if isinstance(line, LineParams) else LineParams(**(line or {}))
        self.cam = camera if isinstance(camera, CameraParams) else CameraParams(**(camera or {}))
        if not speed > 0:
            raise ValueError("speed must be positive")
        course = self.line_params.length_m - finish_before_end_m
        if course <= 1.0:
            raise ValueError("the line is too short for finish_before_end_m")
        if max_seconds is None:
            max_seconds = 2.0 * course / speed + 5.0
        super().__init__(self.cam.width, self.cam.height, max_seconds=max_seconds,
                         max_px_per_sample=max_px_per_sample, **kw)
        self.speed = float(speed)
        self.wheelbase = float(wheelbase_m)
        self.max_steer = math.radians(max_steer_deg)
        self.steer_tau = float(steer_tau_s)
        self.lane = float(lane_half_width_m)
        self.course_m = course
        self.track_seed = track_seed
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.renderer = Renderer(self.cam)
        self._img = np.empty(self.cam.width * self.cam.height, np.float32)
        self._line_key = None
        self._top = None

    # -- the world ----------------------------------------------------------------------------------------
    def _make_world(self, seed: int) -> None:
        if self._line_key == seed:
            return
        self.line = make_line(seed, self.line_params)
        tex, off, size, texel = make_texture(seed + 1, self.line_params)
        self._tex = (tex, off, size, texel)
        self._levels = self.renderer.levels(texel, len(size))
        self._inv_texel = 1.0 / (texel * 2.0 ** np.arange(len(size)))
        self._field = paint_field(self.line)
        self._line_key = seed

    def _frame(self, x, y, psi, gx, gy, fp, levels, out):
        tex, off, size, texel = self._tex
        field, near, fx0, fy0, fres = self._field
        render_floor(out, gx, gy, fp, levels, x, y, math.cos(psi), math.sin(psi), tex, off, size, self._inv_texel,
                     field, near, fx0, fy0, fres, self.line_params.paint)
        return out

    # -- DVSEnv hooks -------------------------------------------------------------------------------------
    def _reset_world(self, rng, options) -> None:
        seed = self.track_seed if self.track_seed is not None else int(rng.integers(0, 2 ** 31 - 1))
        self._make_world(seed)
        self._x, self._y = float(self.line.xy[0, 0]), float(self.line.xy[0, 1])
        self._psi = float(self.line.heading[0])
        self._delta = 0.0
        self._cmd = 0.0
        self._idx = 0
        self._lat, self._head_err = 0.0, 0.0
        self._step_state = (0.0, self._x, self._y, self._psi, 0.0)
        self._finished = self._left = False
        self._reward = 0.0
        self._omega = 0.0

    def _info_after_reset(self) -> dict:
        return self._info()

    def _act(self, action) -> None:
        a = check_action(self.action_space, action, "LineFollow-v0")
        self._cmd = float(a[0]) * self.max_steer

    def _advance_world(self, t0: float, t1: float) -> None:
        dt = t1 - t0
        a = math.exp(-dt / self.steer_tau)
        # mean steering over the step (first-order servo), then the arc it drives
        d0, dc = self._delta, self._cmd
        mean = dc + (d0 - dc) * self.steer_tau * (1 - a) / dt
        self._delta = dc + (d0 - dc) * a
        omega = self.speed * math.tan(mean) / self.wheelbase
        self._omega = omega
        self._step_state = (t0, self._x, self._y, self._psi, omega)
        s_prev = self._idx * self.line.ds
        self._x, self._y, self._psi = self._pose_at(t1)
        self._idx, self._lat = self.line.nearest(self._x, self._y, self._idx)
        self._head_err = (self._psi - float(self.line.heading[self._idx]) + math.pi) % (2 * math.pi) - math.pi
        progress = self._idx * self.line.ds - s_prev
        self._left = abs(self._lat) > self.lane
        self._finished = not self._left and self._idx * self.line.ds >= self.course_m
        self._reward = progress * max(0.0, 1.0 - abs(self._lat) / self.lane)

    def _pose_at(self, t: float):
        t0, x, y, psi, w = self._step_state
        tau = t - t0
        v = self.speed
        if abs(w) < 1e-9:
            return x + v * tau * math.cos(psi), y + v * tau * math.sin(psi), psi
        p1 = psi + w * tau
        return x + v / w * (math.sin(p1) - math.sin(psi)), y - v / w * (math.cos(p1) - math.cos(psi)), p1

    def _render(self, t: float):
        x, y, psi = self._pose_at(t)
        r = self.renderer
        self._frame(x, y, psi, r.gx, r.gy, r.inv_footprint, self._levels, self._img)
        return self._img.reshape(self.cam.height, self.cam.width)

    def _image_speed(self) -> float:
        r = self.renderer
        w = max(abs(self._omega), abs(self.speed * math.tan(self._delta) / self.wheelbase))
        return self.speed * r.flow_v + w * r.flow_w

    def _outcome(self):
        return self._reward, self._finished or self._left, False, self._info()

    def _info(self) -> dict:
        return {"lateral_error": self._lat, "heading_error": self._head_err, "distance": self._idx * self.line.ds,
                "progress": min(1.0, self._idx * self.line.ds / self.course_m), "steering": self._delta,
                "finished": self._finished, "left_lane": self._left, "line_seed": self._line_key}

    # -- pictures ---------------------------------------------------------------------------------------
    def _world_rgb(self) -> np.ndarray:
        """Top-down view, 3 m square around the vehicle (up = the vehicle's heading), the camera's field of
        view outlined, the vehicle as a triangle."""
        import cv2
        n = self.cam.height * self.render_scale
        span = 3.0
        if self._top is None or self._top[0] != n:
            g = (np.arange(n) + 0.5) / n * span
            X = (span * 0.75 - g)[:, None] * np.ones((1, n))        # rows: ahead (top) to behind
            Y = (span * 0.5 - g)[None, :] * np.ones((n, 1))          # columns: left to right
            fp = np.full(n * n, span / n)
            inv_fp = 1.0 / fp
            self._top = (n, np.ascontiguousarray(X.ravel()), np.ascontiguousarray(Y.ravel()), fp, inv_fp,
                         np.empty(n * n, np.float32))
        _, X, Y, fp, inv_fp, buf = self._top
        tex, off, size, texel = self._tex
        lv = np.clip(np.floor(np.log2(np.maximum(fp / texel, 1))).astype(np.int64), 0, len(size) - 1)
        img = self._frame(self._x, self._y, self._psi, X, Y, inv_fp, lv, buf).reshape(n, n)
        rgb = cv2.cvtColor((np.clip(img, 0, 1) * 255).astype(np.uint8), cv2.COLOR_GRAY2RGB)
        px = lambda X_, Y_: (int((span * 0.5 - Y_) / span * n), int((span * 0.75 - X_) / span * n))  # noqa: E731
        r = self.renderer
        corners = [(r.gx.reshape(self.cam.height, -1)[i, j], r.gy.reshape(self.cam.height, -1)[i, j])
                   for i, j in ((0, 0), (0, -1), (-1, -1), (-1, 0))]
        pts = np.array([px(a, b) for a, b in corners], np.int32)
        cv2.polylines(rgb, [pts], True, (0, 160, 255), 1, cv2.LINE_AA)
        tri = np.array([px(0.3, 0), px(-0.05, 0.08), px(-0.05, -0.08)], np.int32)
        cv2.fillPoly(rgb, [tri], (230, 40, 40), cv2.LINE_AA)
        return rgb

    def _overlay(self, img, scale) -> None:
        import cv2
        txt = (f"{self._idx * self.line.ds:5.2f} / {self.course_m:.1f} m  lateral {self._lat * 100:+5.1f} cm  "
               f"steer {math.degrees(self._delta):+5.1f} deg")
        if self._left:
            txt += "  LEFT THE LANE"
        cv2.putText(img, txt, (6, self.cam.height * scale - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 0), 1,
                    cv2.LINE_AA)


__all__ = ["LineFollowEnv"]
