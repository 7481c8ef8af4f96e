"""Sensor geometry: the one place that decides how big a sensor is when a file does not say."""
from __future__ import annotations

import numpy as np


def sensor_size(source=None, width: int | None = None, height: int | None = None) -> tuple[int, int]:
    """``(width, height)`` of a sensor: what is given, else what the recording's header says, else the
    smallest sensor that holds every event (largest ``x`` / ``y`` + 1; headerless formats, event arrays).

    ``source``: a ``Recording``, an ``EventStream`` or anything with ``width`` / ``height`` attributes
    (only its header is used: a stream is not read), or an event array. Raises ``ValueError`` when the size
    cannot be known (no header and no events), naming what to give.
    """
    w = None if width is None else int(width)
    h = None if height is None else int(height)
    if w is not None and h is not None:
        return _checked(w, h)
    events = None
    if isinstance(source, np.ndarray):
        events = source
    elif source is not None:
        w = w if w is not None else getattr(source, "width", None)
        h = h if h is not None else getattr(source, "height", None)
        events = getattr(source, "events", None)
        if not isinstance(events, np.ndarray):
            events = None
    if (w is None or h is None) and events is not None and len(events):
        w = w if w is not None else int(events["x"].max()) + 1
        h = h if h is not None else int(events["y"].max()) + 1
    if w is None or h is None:
        what = getattr(source, "path", None) or "the input"
        raise ValueError(f"{what}: the sensor size is not known (no header and no events); give width and height")
    return _checked(int(w), int(h))


def _checked(w: int, h: int) -> tuple[int, int]:
    if w <= 0 or h <= 0 or w > 65536 or h > 65536:
        raise ValueError(f"sensor size {w}x{h} is not a valid event-camera size (1..65536 per side)")
    return w, h
