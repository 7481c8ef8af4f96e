"""A rotating disk carrying one dark dot: only the dot makes events; its track and the disk's rigid
rotation flow are exact."""
from __future__ import annotations

import numpy as np

from .base import FLOW_PER_EVENT, Scene, Truth, normal_flow_and_lifetime
from .raster import PolygonCanvas, circle_polygon
from .registry import register


class DiskScene(Scene):
    """A disk of radius ``radius`` px (intensity ``disk_value``) centred in the image on a ``background``,
    turning at ``omega`` rad/s; a dot of radius ``dot_radius`` px (intensity ``dot_value``) sits at
    ``dot_offset`` px from the centre. Disk and dot are drawn as regular polygons within 0.01 px of the
    circles; the truth is the circles' geometry."""

    name = "disk"

    def __init__(self, width=240, height=180, duration=2.0, seed=0, omega=2 * np.pi, radius=None,
                 dot_radius=None, dot_offset=None, background=0.2, disk_value=0.7, dot_value=0.1, phase=0.0):
        size = min(width, height)
        radius = float(radius or 0.4 * size)
        dot_radius = float(dot_radius or 0.05 * size)
        dot_offset = float(dot_offset or 0.7 * radius)
        super().__init__(width, height, duration, seed,
                         {"omega": float(omega), "radius": radius, "dot_radius": dot_radius,
                          "dot_offset": dot_offset, "background": background, "disk_value": disk_value,
                          "dot_value": dot_value, "phase": float(phase)})
        self.omega, self.radius, self.dot_radius, self.dot_offset = float(omega), radius, dot_radius, dot_offset
        self.phase = float(phase)
        self.centre = np.array([(self.width - 1) / 2, (self.height - 1) / 2])
        self._canvas = PolygonCanvas(self.width, self.height)
        bg = np.full((self.height, self.width), background, np.float32)
        self._bg = self._canvas.render(bg, [circle_polygon(radius) + self.centre], [disk_value])
        self._dot = circle_polygon(dot_radius)
        self._dot_value = float(dot_value)
        self.truth = DiskTruth(self)

    def dot(self, t):
        a = self.phase + self.omega * np.asarray(t, float)
        return np.stack([self.centre[0] + self.dot_offset * np.cos(a),
                         self.centre[1] + self.dot_offset * np.sin(a)], -1)

    def render(self, t, out=None):
        out = self._canvas.render(self._bg, [self._dot + self.dot(float(t))], [self._dot_value], out, track=True)
        self.dirty = self._canvas.dirty
        return out

    def max_speed(self, t):
        return abs(self.omega) * (self.dot_offset + self.dot_radius)


class DiskTruth(Truth):
    FIELDS = {"t": "sample times (s)", "dot": "dot centre (px) at t, shape (T, 2)",
              "centre": "disk centre (px), shape (2,)", "omega": "angular velocity (rad/s, y-down image: "
              "positive turns from +x towards +y)", "radius": "disk radius (px)", "dot_radius": "dot radius (px)"}
    PER_EVENT = dict(FLOW_PER_EVENT, flow="rigid-rotation flow (vx, vy) px/s at each event's pixel centre (0 off "
                                         "the disk)", normal_flow="its component along the dot's radius through "
                                         "the pixel centre (the dot's edge normal), (M, 2) float32")

    def __init__(self, scene):
        self.scene = scene
        self.duration_s = scene.duration

    def dot(self, t):
        return self.scene.dot(t)

    def flow(self, x, y, t=None):
        s = self.scene
        dx, dy = np.asarray(x, float) - s.centre[0], np.asarray(y, float) - s.centre[1]
        on = dx * dx + dy * dy <= s.radius ** 2
        return np.where(on, -s.omega * dy, 0.0), np.where(on, s.omega * dx, 0.0)

    def event_flow(self, events):
        vx, vy = self.flow(events["x"].astype(np.float64), events["y"].astype(np.float64))
        return np.stack([vx, vy], 1).astype(np.float32)

    def flow_per_event(self, events) -> dict:
        flow = self.event_flow(events)
        dot = self.dot(events["t"].astype(np.float64) * 1e-6).reshape(-1, 2)
        normal = np.stack([events["x"] - dot[:, 0], events["y"] - dot[:, 1]], 1)
        vn, life = normal_flow_and_lifetime(flow, normal)
        return {"flow": flow, "normal_flow": vn, "lifetime": life}

    def per_event(self, events):
        return self.flow_per_event(events)

    def dot_tracks(self, rate_hz=1000.0):
        ts = self._times(rate_hz)
        xy = self.dot(ts)
        out = np.empty(len(ts), [("t", "f8"), ("x", "f8"), ("y", "f8")])
        out["t"], out["x"], out["y"] = ts, xy[:, 0], xy[:, 1]
        return out

    def arrays(self, rate_hz=1000.0):
        s = self.scene
        ts = self._times(rate_hz)
        return {"t": ts, "dot": self.dot(ts), "centre": s.centre, "omega": np.float64(s.omega),
                "radius": np.float64(s.radius), "dot_radius": np.float64(s.dot_radius)}


register("disk", "rotating disk with one dark dot; exact dot track and rotation flow")(DiskScene)
