"""Synthetic scenes with exact ground truth, rendered analytically and turned into events by
``encoders.simulator``.

API (stable; other packages code against it)
-------------------------------------------
``list_scenes() -> dict[str, str]``
    Scene name -> one-line description.
``get(name, **params) -> Scene``
    Build a scene. Every scene accepts ``width``, ``height`` (pixels), ``duration`` (seconds) and
    ``seed`` (the random layout / texture; the *event* noise has its own seed, see ``Scene.events``);
    the other parameters are listed in each scene class's docstring. Unknown name -> ``KeyError``
    with one line naming the known scenes.

``Scene`` (see ``base.Scene``)
    ``name``, ``width``, ``height``, ``duration_us`` (int), ``params`` (dict, JSON-able)
    ``render(t, out=None) -> float32 (height, width)`` *linear* intensity in (0, 1] at time ``t``
        seconds, anti-aliased by exact pixel-area coverage. The simulator takes ``log(I + eps)``.
    ``max_speed(t) -> float``: an upper bound of the image-plane speed (px/s) of anything in the scene
        near time ``t`` (drives the simulator's adaptive sampling).
    ``events(seed=0, sensor="ideal", chunk_us=10_000, duration_us=None, progress=False, max_change=0.25,
        **sensor_overrides) -> encoders.EventStream`` (built with ``EventStream.from_chunks``; streams in
        constant memory; ``seed`` seeds the sensor's mismatch and noise; iterating again reruns it).
    ``dirty``: after ``render(t, out)`` into the buffer of the previous call, None or the (k, 4) int64
        rectangles (y0, y1, x0, x1) that may have changed; the simulator then looks only there.
    ``truth`` -> the scene's ground-truth object (below). ``truth.describe()`` -> {field: meaning};
        ``truth.arrays(rate_hz=1000.0)`` -> {field: ndarray} sampled over the scene's duration, the
        content of ``snn simulate``'s ``OUT.truth.npz`` (fields described in ``OUT.truth.json``).

Coordinates: continuous image coordinates in pixels with the *centre* of pixel column ``x`` at
``x`` (so pixel ``(x, y)`` covers ``[x-0.5, x+0.5) x [y-0.5, y+0.5)``), y pointing down, origin at the
top-left pixel's centre; times in seconds (float) for ``render``/truth functions and microseconds (int)
in event arrays. Truth functions accept a scalar ``t`` or an array of times.

Truth objects
-------------
polygons (``shapes``, ``shapes_translation``, ``shapes_rotation``, ``square``): ``PolygonTruth``
    ``corners(t) -> (N, 2)`` float64 (or ``(len(t), N, 2)`` for an array ``t``): every polygon vertex;
    row ``i`` is corner id ``i``; ``corner_polygon`` (N,) int: which polygon a corner belongs to;
    ``visible(t) -> (N,)`` bool (or ``(len(t), N)``): inside the image (by >= 1 px) and not covered by
        a polygon drawn later (painter's order = index order);
    ``angle`` (N,) interior angle in degrees (a reflex vertex > 180);
    ``corner_tracks(rate_hz) -> structured array (t float64 s, id int32, x, y float64, visible bool)``;
    ``nearest_corner(events) -> (dist float64 px, id int32)`` per event: distance from the event's pixel
        centre to the nearest *visible* corner at the event's time (inf / -1 when none).
    ``edge_flow(events) -> (flow, unit edge normal, distance)`` of the nearest visible polygon edge within
        1 px; ``event_flow(events)`` its flow (rigid motion of that polygon at the edge point).
bars (bars translating at constant velocities), pinwheel (sectors turning about the image centre), leaves
    (a rigid plane of random overlapping polygons translating, rotating or looming): polygon scenes, so
    ``PolygonTruth`` as above.
plane (textured plane translating / rotating / zooming / looming parallel to the image plane): ``FlowTruth``
    ``flow(x, y, t) -> (vx, vy)`` px/s, analytic; ``event_flow(events) -> (M, 2)`` float32 flow at each
    event's pixel centre and time; ``pose(t) -> (cx, cy, theta, scale)``; the scene's ``gradient(x, y, t)``
    is the analytic intensity gradient.
disk (rotating disk with one dark dot): ``DiskTruth``: ``flow``, ``event_flow`` as above (zero off the
    disk), ``dot(t) -> (2,)`` / ``(len(t), 2)`` dot centre, ``dot_tracks(rate_hz)``.
Flow scenes (polygons, plane, disk) share ``truth.flow_per_event(events) -> {"flow", "normal_flow",
    "lifetime"}``: the full flow, its component along the local edge normal / brightness gradient (what a
    local method measures) and the lifetime ``1 / |normal_flow|`` (s), per event (``base.FLOW_PER_EVENT``);
    ``snn simulate`` writes them as ``event_flow``, ``event_normal_flow``, ``event_lifetime``.
ball (ball thrown on a ballistic path towards the camera): ``BallTruth``: ``position(t)`` 3-D centre
    in the camera frame (metres; x right, y down, z forward), ``image(t) -> (u, v, radius_px)``,
    ``t_contact`` (s, when the ball's surface reaches the camera plane z = 0), ``ttc(t)`` (= t_contact -
    t), ``tau(t)`` (= z / -vz, the optical time-to-contact a vision system estimates).
edge (one straight edge sweeping across the image at constant speed): ``EdgeTruth``:
    ``position(t)`` (edge x at time t), ``crossing_times(x, levels)`` analytic event times for a pixel.
"""
from __future__ import annotations

from .base import Scene
from .registry import get, list_scenes, register

__all__ = ["Scene", "get", "list_scenes", "register"]
