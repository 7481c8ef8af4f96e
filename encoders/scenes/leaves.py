"""A rigid plane covered with a "dead leaves" texture (random overlapping polygons) translating, rotating
about the image centre (the optical axis) or looming: sharp-edged texture with exact flow at every edge.

The smooth ``plane`` texture (band-limited waves) has exact flow too, but its level lines are spread over
many pixels, so each pixel's events come at times set by its own reference level and a local plane fit on
the Surface of Active Events sees mostly that phase noise; real scenes have edges. Here every polygon
edge is sharp, rendered by exact area coverage like every polygon scene.
"""
from __future__ import annotations

import numpy as np

from .polygons import PolygonScene, _shape_library
from .registry import register


def _cover_region(width, height, duration, motion, v, omega, loom_rate, margin):
    """Bounding box (x0, y0, x1, y1), in plane coordinates relative to the image centre at t = 0, of every
    plane point that is in view at some time in [0, duration]."""
    hx, hy = (width - 1) / 2 + margin, (height - 1) / 2 + margin
    if motion in ("rotation", "mixed") and omega:
        r = np.hypot(hx, hy)
        hx = hy = r
    box = np.array([-hx, -hy, hx, hy])
    if motion in ("translation", "mixed"):
        d = -v * duration                     # plane points seen at the end came from here
        box = np.array([min(box[0], box[0] + d[0]), min(box[1], box[1] + d[1]),
                        max(box[2], box[2] + d[0]), max(box[3], box[3] + d[1])])
    if motion in ("loom", "mixed") and loom_rate < 0:
        box *= np.exp(-loom_rate * duration)  # contracting: the plane shows more of itself later
    return box


@register("leaves", "rigid plane of random overlapping polygons (dead leaves) translating, rotating about the "
                    "optical axis or looming; exact flow at every edge")
def leaves(width=240, height=180, duration=1.0, seed=0, motion="translation", speed=150.0, direction=None,
           omega=1.5, loom_rate=1.0, r_min=5.0, r_max=25.0, coverage=3.0, background=0.5):
    """``motion``: "translation" (``speed`` px/s towards ``direction`` degrees from +x towards +y; None:
    random from ``seed``), "rotation" (``omega`` rad/s about the image centre), "loom" (scale
    ``exp(loom_rate t)`` about the image centre) or "mixed" (all three). Polygon radii uniform in
    [``r_min``, ``r_max``] px, intensities uniform in [0.1, 0.9], about ``coverage`` layers deep over every
    plane point that comes into view."""
    if motion not in ("translation", "rotation", "loom", "mixed"):
        raise ValueError(f"motion must be translation, rotation, loom or mixed, not {motion!r}")
    rng = np.random.default_rng(seed)
    a = rng.uniform(0, 2 * np.pi) if direction is None else np.radians(float(direction))
    v = float(speed) * np.array([np.cos(a), np.sin(a)]) if motion in ("translation", "mixed") else np.zeros(2)
    w = float(omega) if motion in ("rotation", "mixed") else 0.0
    k = float(loom_rate) if motion in ("loom", "mixed") else 0.0
    box = _cover_region(width, height, float(duration), motion, v, w, k, float(r_max))
    area = (box[2] - box[0]) * (box[3] - box[1])
    n = int(np.ceil(float(coverage) * area / (np.pi * ((r_min + r_max) / 2) ** 2)))
    centre = np.array([(width - 1) / 2, (height - 1) / 2])
    shapes = []
    for _ in range(n):
        r = rng.uniform(r_min, r_max)
        q = rng.uniform(box[:2], box[2:])
        ang = rng.uniform(0, 2 * np.pi)
        cs, sn = np.cos(ang), np.sin(ang)
        local = _shape_library(rng, r) @ np.array([[cs, sn], [-sn, cs]])
        shapes.append(dict(vertices=local + q, value=float(rng.uniform(0.1, 0.9)), c0=centre, velocity=v,
                           omega=w, loom=k))
    return PolygonScene(shapes, width, height, duration, seed, background, name="leaves",
                        params={"motion": motion, "speed": float(speed),
                                "direction": None if direction is None else float(direction), "omega": float(omega),
                                "loom_rate": float(loom_rate), "r_min": float(r_min), "r_max": float(r_max),
                                "coverage": float(coverage), "n_polygons": n})
