"""The scene interface every synthetic scene implements (see the package docstring)."""
from __future__ import annotations

import numpy as np


class Truth:
    """Ground truth of a scene. Subclasses fill ``FIELDS`` ({name: meaning}) and implement ``arrays``;
    ``per_event`` gives truth aligned with an event array (empty dict where a scene has none)."""

    FIELDS: dict[str, str] = {}
    PER_EVENT: dict[str, str] = {}

    def describe(self) -> dict:
        return {**self.FIELDS, **{f"event_{k}": v for k, v in self.PER_EVENT.items()}}

    def arrays(self, rate_hz: float = 1000.0) -> dict:
        raise NotImplementedError

    def per_event(self, events) -> dict:
        return {}

    def flow_per_event(self, events) -> dict:
        """Flow truth per event: ``{"flow", "normal_flow", "lifetime", ...}`` (see ``FLOW_PER_EVENT``), or an
        empty dict for a scene without flow truth."""
        return {}

    def _times(self, rate_hz):
        n = int(np.floor(self.duration_s * rate_hz + 1e-9)) + 1
        return np.arange(n) / float(rate_hz)


#: per-event flow truth, the same fields for every scene that has it (``Truth.flow_per_event``)
FLOW_PER_EVENT = {
    "flow": "true optical flow (vx, vy) px/s of the edge or texture at each event's pixel centre and time, "
            "(M, 2) float32; NaN where the scene defines none (e.g. no edge within 1 px)",
    "normal_flow": "its component along the local brightness gradient (the edge normal): what a local "
                   "method can measure, (M, 2) float32",
    "lifetime": "true event lifetime 1 / |normal_flow| (s): the time the edge takes to move one pixel along "
                "its normal, (M,) float32 (inf where the normal flow is 0)",
}


def normal_flow_and_lifetime(flow, normal):
    """``(normal_flow, lifetime)`` from full flow ``(M, 2)`` and edge normals ``(M, 2)`` (any length, any
    sign; a zero normal gives NaN): ``v_n = (v . n) n / |n|^2``, ``lifetime = 1 / |v_n|`` seconds."""
    flow = np.asarray(flow, np.float64)
    normal = np.asarray(normal, np.float64)
    nn = np.einsum("ij,ij->i", normal, normal)
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.einsum("ij,ij->i", flow, normal) / nn
        vn = normal * k[:, None]
        speed = np.hypot(vn[:, 0], vn[:, 1])
        life = np.where(speed > 0, 1.0 / speed, np.inf)
    life = np.where(np.isnan(speed), np.nan, life)
    return vn.astype(np.float32), life.astype(np.float32)


class Scene:
    """A synthetic scene: analytic content, an anti-aliased renderer and exact ground truth.

    Subclasses set ``name``, implement ``render(t, out=None)`` (linear intensity float32 (H, W) in (0, 1])
    and ``max_speed(t)`` (px/s bound), and build ``self.truth``.
    """

    name = "scene"
    #: after ``render(t, out)``: None, or int64 (k, 4) rows y0, y1, x0, x1 (half-open) bounding every pixel
    #: of ``out`` that may differ from the previous render into the same buffer (lets the simulator skip
    #: the rest of the image)
    dirty = None

    def __init__(self, width: int, height: int, duration: float, seed: int, params: dict):
        if width < 2 or height < 2:
            raise ValueError("width and height must be at least 2")
        if not duration > 0:
            raise ValueError("duration must be positive")
        self.width, self.height = int(width), int(height)
        self.duration = float(duration)
        self.seed = int(seed)
        self.params = {"width": self.width, "height": self.height, "duration": self.duration,
                       "seed": self.seed, **params}
        self.truth: Truth | None = None

    @property
    def duration_us(self) -> int:
        return int(round(self.duration * 1e6))

    def render(self, t: float, out=None) -> np.ndarray:
        raise NotImplementedError

    def max_speed(self, t: float) -> float:
        raise NotImplementedError

    def events(self, seed: int = 0, sensor="ideal", chunk_us: int = 10_000, duration_us: int | None = None,
               progress: bool = False, max_change: float = 0.25, **sensor_overrides):
        """The scene's events as an ``encoders.EventStream`` (simulated lazily, chunk by chunk; iterating
        again reruns the same simulation). ``seed`` seeds the sensor's mismatch and noise only."""
        from ..simulator import simulate
        buf = np.empty((self.height, self.width), np.float32)

        def render(t):
            img = self.render(t, out=buf)
            return img if self.dirty is None else (img, self.dirty)
        stream = simulate(render, self.width, self.height,
                          duration_us or self.duration_us, sensor=sensor, seed=seed, chunk_us=chunk_us,
                          max_speed=self.max_speed, max_change=max_change, progress=progress,
                          **sensor_overrides)
        stream.reader.meta["scene"] = self.name
        stream.reader.meta["scene_params"] = dict(self.params)
        return stream

    def __repr__(self):
        return f"<{type(self).__name__} {self.name} {self.width}x{self.height} {self.duration:g} s>"
