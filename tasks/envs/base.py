"""``DVSEnv``: the gymnasium environment every closed-loop task here is built on.

A subclass describes a world; the base class puts a simulated event camera in it and runs the loop:

    step(action):
        self._act(action)                      # subclass: check and hold the action over the step
        self._advance_world(t0, t1)            # subclass: the world's trajectory over the step (physics)
        events = camera.advance(t1, self._render, self._image_speed())
                                               # the DVS samples self._render(t) inside the step
        obs = events or frames of the step     # from the camera, never from the world's state
        reward, terminated, truncated, info = self._outcome()   # subclass

Subclass hooks (all required unless marked):

- ``_reset_world(rng, options)``: build the world for a new episode (``rng``: the env's ``np_random``);
- ``_act(action)``: validate the action (``self.action_space.contains``) and keep it for the step;
- ``_advance_world(t0_s, t1_s)``: move the world from ``t0`` to ``t1`` (seconds since reset) under the
  held action; afterwards ``_render(t)`` must work for any ``t`` in ``[t0, t1]``;
- ``_render(t_s) -> image`` or ``(image, rects)``: the camera's linear-intensity image (float32 (H, W) in
  (0, 1]) at ``t``; ``rects`` bound what changed since the previous call (see ``encoders.scenes``);
- ``_image_speed() -> float``: an upper bound of the image speed (px/s) over the current step;
- ``_outcome() -> (reward, terminated, truncated, info)`` after the step;
- ``_world_rgb() -> uint8 (h, w, 3)``: the world view for ``render()``;
- ``_overlay(img, scale)`` (optional): draw the world's state (text) on the side-by-side picture.

The base class owns the spaces' observation half, seeding (``reset(seed=...)`` -> the world's layout and
the pixel array's mismatch and noise: same seed, same events), the control period (``control_hz``; times
are whole microseconds), the time limit (``max_seconds``: ``truncated``), ``render_mode="rgb_array"``
(world view and the events of the last ``render_window`` seconds side by side) and the common ``info``
keys: ``t`` (s since reset), ``events`` (delivered this step), ``events_dropped`` (beyond ``max_events``).
"""
from __future__ import annotations

from collections import deque

import gymnasium
import numpy as np

from encoders.events import EVENT_DTYPE, concat_events
from encoders.representations import render_events

from .camera import OBS_TYPES, EventCamera


class DVSEnv(gymnasium.Env):
    """Base of the event-camera environments (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}
    #: sensor preset and control rate of a subclass (overridable per instance)
    default_sensor = "davis240"
    default_control_hz = 100.0
    default_max_events = 2048
    #: upscaling of ``render()``'s picture (a 240x180 sensor becomes 720x540 per half)
    render_scale = 3

    def __init__(self, width: int, height: int, *, obs_type: str = "events", control_hz: float | None = None,
                 sensor=None, latency: float | None = None, noise: bool = True, max_events: int | None = None,
                 max_seconds: float = 60.0, max_px_per_sample: float = 0.5, render_mode: str | None = None,
                 render_window: float = 0.02, sensor_overrides: dict | None = None):
        if obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type must be one of {OBS_TYPES}, not {obs_type!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}")
        hz = float(self.default_control_hz if control_hz is None else control_hz)
        if not hz > 0:
            raise ValueError(f"control_hz must be positive, got {control_hz}")
        self.period_us = int(round(1e6 / hz))
        if self.period_us < 1:
            raise ValueError(f"control_hz={hz} gives a period under 1 us")
        if not max_seconds > 0:
            raise ValueError("max_seconds must be positive")
        self.obs_type = obs_type
        self.max_seconds = float(max_seconds)
        self.max_steps = int(np.ceil(self.max_seconds * 1e6 / self.period_us))
        self.render_mode = render_mode
        self.render_window = float(render_window)
        self.camera = EventCamera(width, height, sensor or self.default_sensor, latency=latency, noise=noise,
                                  max_px_per_sample=max_px_per_sample,
                                  max_events=max_events or self.default_max_events,
                                  sensor_overrides=sensor_overrides)
        t_max = self.max_steps * self.period_us + 10 ** 6       # latency and bus delays stay far below 1 s
        self.observation_space = self.camera.observation_space(obs_type, t_max)
        self.width, self.height = int(width), int(height)
        self._t_us = 0
        self._steps = 0
        self._recent: deque = deque()
        self._last_events = None

    # -- properties ------------------------------------------------------------------------------------
    @property
    def control_hz(self) -> float:
        """Control steps per second (1e6 / the period in whole microseconds)."""
        return 1e6 / self.period_us

    @property
    def dt(self) -> float:
        """The control period (s)."""
        return self.period_us * 1e-6

    @property
    def t(self) -> float:
        """Seconds since the last reset."""
        return self._t_us * 1e-6

    # -- gymnasium API ---------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._t_us = 0
        self._steps = 0
        self._recent.clear()
        self._reset_world(self.np_random, options or {})
        img = self._render(0.0)
        img = img[0] if isinstance(img, tuple) else img
        self.camera.reset(img, seed=int(self.np_random.integers(0, 2 ** 63 - 1)), t_us=0)
        obs, _ = self.camera.observation(self.obs_type, np.empty(0, EVENT_DTYPE))   # nothing seen yet
        info = self._info_after_reset()
        info.update(t=0.0, events=0, events_dropped=0)
        return obs, info

    def step(self, action):
        self._act(action)
        t0, t1 = self._t_us, self._t_us + self.period_us
        self._advance_world(t0 * 1e-6, t1 * 1e-6)
        ev = self.camera.advance(t1, self._render, self._image_speed())
        self._t_us = t1
        self._steps += 1
        obs, dropped = self.camera.observation(self.obs_type, ev)
        reward, terminated, truncated, info = self._outcome()
        truncated = bool(truncated or (self._steps >= self.max_steps and not terminated))
        info.update(t=self._t_us * 1e-6, events=len(ev), events_dropped=int(dropped))
        if self.render_mode is not None:
            self._keep_for_render(ev)
        return obs, float(reward), bool(terminated), truncated, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self.side_by_side()

    # -- pictures --------------------------------------------------------------------------------------
    def _keep_for_render(self, ev) -> None:
        self._recent.append(ev)
        keep = max(1, int(round(self.render_window * 1e6 / self.period_us)))
        while len(self._recent) > keep:
            self._recent.popleft()

    def recent_events(self) -> np.ndarray:
        """The events of the last ``render_window`` seconds (kept when ``render_mode`` is set)."""
        return concat_events(list(self._recent))

    def side_by_side(self) -> np.ndarray:
        """uint8 (H*s, 2*W*s + gap, 3): the world (left) and the events of the last ``render_window`` s
        (right; ON blue, OFF red on white), ``s = render_scale``."""
        import cv2
        s = self.render_scale
        world = np.ascontiguousarray(self._world_rgb())
        if world.shape[:2] != (self.height * s, self.width * s):
            world = cv2.resize(world, (self.width * s, self.height * s), interpolation=cv2.INTER_NEAREST)
        events = render_events(self.recent_events(), self.width, self.height, scale=s)
        gap = np.full((self.height * s, 4, 3), 60, np.uint8)
        img = np.ascontiguousarray(np.concatenate([world, gap, events], axis=1))
        cv2.putText(img, f"t = {self.t:6.3f} s", (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1,
                    cv2.LINE_AA)
        cv2.putText(img, f"DVS events, last {self.render_window * 1e3:.0f} ms (ON blue, OFF red)",
                    (self.width * s + 10, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        self._overlay(img, s)
        return img

    def _overlay(self, img, scale) -> None:
        pass

    # -- hooks -----------------------------------------------------------------------------------------
    def _info_after_reset(self) -> dict:
        return {}

    def _reset_world(self, rng, options) -> None:
        raise NotImplementedError

    def _act(self, action) -> None:
        raise NotImplementedError

    def _advance_world(self, t0: float, t1: float) -> None:
        raise NotImplementedError

    def _render(self, t: float):
        raise NotImplementedError

    def _image_speed(self) -> float:
        raise NotImplementedError

    def _outcome(self):
        raise NotImplementedError

    def _world_rgb(self) -> np.ndarray:
        raise NotImplementedError


def check_action(space, action, name: str) -> np.ndarray:
    """The action as a float32 array of the Box ``space``'s shape, clipped to its bounds (as gymnasium's
    continuous-control environments do); a one-line ValueError for a wrong shape or a NaN."""
    a = np.asarray(action, dtype=np.float32)
    if a.size != int(np.prod(space.shape)):
        raise ValueError(f"{name}: action of shape {a.shape} where the action space is {space}")
    a = a.reshape(space.shape)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: action {a.tolist()} is not finite")
    return np.clip(a, space.low, space.high)


__all__ = ["DVSEnv", "check_action"]
