"""Driving the pixel array: adaptive sampling of a render function, or a given sequence of frames,
streamed as time-ordered chunks."""
from __future__ import annotations

from typing import Callable, Iterable

import numpy as np

from ..stream import EventStream
from .core import PixelArray
from .sensor import get_sensor


class _Replayable:
    """An iterable that reruns a (deterministic) generator function on every iteration."""

    def __init__(self, fn, *args, **kw):
        self._fn, self._args, self._kw = fn, args, kw

    def __iter__(self):
        return self._fn(*self._args, **self._kw)


def _progress(total_us, progress, desc):
    if not progress:
        return None
    from tqdm import tqdm
    return tqdm(total=round(total_us / 1e6, 3), unit="sim s", desc=desc, leave=False, disable=None,
                bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} sim s [{elapsed}<{remaining}]")


def _image(r):
    """A render function returns an image, or (image, rects bounding the pixels changed since its last call)."""
    return r if isinstance(r, tuple) else (r, None)


def _adaptive_chunks(render, width, height, duration_us, sensor, seed, chunk_us, max_speed, t0_us,
                     max_change, dt_min_us, dt_max_us, stats, progress, overrides):
    arr = PixelArray(width, height, sensor, seed, **overrides)
    s = arr.sensor
    # largest log change a pixel may see between samples: a fraction of a low (-1 sigma) threshold
    budget = max_change * max(s.c_min, min(s.c_on, s.c_off) - s.sigma_c)
    t = float(t0_us)
    t_end = float(t0_us + duration_us)
    arr.reset(t, _image(render(t * 1e-6))[0])
    rate_obs = 0.0
    bar = _progress(duration_us, progress, "simulate")
    next_chunk = t + chunk_us
    try:
        while t < t_end:
            rate = rate_obs
            if max_speed is not None:
                rate = max(rate, arr.max_gradient * float(max_speed(t * 1e-6)))
            dt = dt_max_us if rate <= 0 else min(dt_max_us, max(dt_min_us, budget / rate * 1e6))
            tries = 0
            while True:
                t_next = min(t + dt, next_chunk, t_end)
                img, rects = _image(render(t_next * 1e-6))
                if tries == 0:     # pixels changed since the last sample taken: in any of the tries' rects
                    union = None if rects is None else rects.copy()
                elif union is not None:
                    union = None if rects is None else np.concatenate([union, rects])
                tries += 1
                # a sample that changes some pixel by more than twice the budget (the prediction missed
                # something, e.g. an edge entering a dark pixel) is rejected: halve the step
                if arr.look(img, union) <= 2 * budget or t_next - t <= dt_min_us:
                    break
                dt = max(dt_min_us, (t_next - t) / 2)
                arr.stats["rejected_samples"] += 1
            arr.step(t_next)
            rate_obs = arr.last_change / ((t_next - t) * 1e-6)
            if bar is not None:
                bar.update(round((t_next - t) * 1e-6, 6))
            t = t_next
            if t >= next_chunk or t >= t_end:
                yield arr.flush(t)
                next_chunk = t + chunk_us
                stats.clear()
                stats.update(arr.stats)
    finally:
        if bar is not None:
            bar.close()


def simulate(render: Callable[[float], np.ndarray], width: int, height: int, duration_us: int,
             sensor="ideal", seed: int = 0, chunk_us: int = 10_000, max_speed: Callable[[float], float] | None = None,
             t0_us: int = 0, max_change: float = 0.25, dt_min_us: float = 1.0, dt_max_us: float = 5_000.0,
             progress: bool = False, **sensor_overrides) -> EventStream:
    """Events of a scene given as ``render(t_seconds) -> (height, width)`` linear intensity (or
    ``-> (image, rects)``, rects an int (k, 4) array of rows y0, y1, x0, x1 bounding every pixel that
    changed since the previous call: the simulator then looks only there).

    Sample times are adaptive (as in ESIM, Rebecq et al. 2018): the next step is chosen so that no pixel's
    log intensity changes by more than ``max_change`` of the smallest threshold, predicted from
    ``max_speed(t)`` (an upper bound of the image speed, px/s) times the image's largest log change across
    two pixels, and from the change actually seen in the previous step; a sample that changes some pixel
    by more than twice that budget is rejected and the step halved. Steps stay within [``dt_min_us``,
    ``dt_max_us``].
    Chunks are ``chunk_us`` long; the stream's ``meta["simulator"]`` counts samples, signal and noise
    events, and ``skipped["bus_dropped"]`` the events the bus limit dropped. Iterating the stream again
    reruns the simulation and gives the same events.
    """
    if duration_us <= 0 or chunk_us <= 0:
        raise ValueError("duration_us and chunk_us must be positive")
    if not 0 < max_change <= 1:
        raise ValueError("max_change must be in (0, 1]")
    stats: dict = {}
    chunks = _Replayable(_adaptive_chunks, render, width, height, duration_us, sensor,
                         seed, chunk_us, max_speed, t0_us, max_change, dt_min_us, dt_max_us, stats, progress,
                         sensor_overrides)
    return _stream(chunks, width, height, stats, sensor, sensor_overrides, seed)


def _frame_chunks(frames, timestamps_us, width, height, sensor, seed, chunk_us, stats, overrides):
    arr = None
    next_chunk = None
    it = iter(frames) if timestamps_us is None else zip(timestamps_us, frames)
    for t, img in it:
        t = float(t)
        if arr is None:
            arr = PixelArray(width, height, sensor, seed, **overrides)
            arr.reset(t, img)
            next_chunk = t + chunk_us
            continue
        arr.step(t, img)
        if t >= next_chunk:
            yield arr.flush(t)
            next_chunk = t + chunk_us
            stats.clear()
            stats.update(arr.stats)
    if arr is not None:
        last = arr.flush(arr.t_us)
        stats.clear()
        stats.update(arr.stats)
        if len(last):
            yield last


def simulate_frames(frames: Iterable, timestamps_us=None, width: int | None = None, height: int | None = None,
                    sensor="ideal", seed: int = 0, chunk_us: int = 10_000, **sensor_overrides) -> EventStream:
    """Events from given frames: ``frames`` is a sequence of (H, W) images (uint8 / uint16 scaled to
    [0, 1], float taken as linear intensity) with ``timestamps_us`` beside them, or, with
    ``timestamps_us=None``, an iterable of ``(t_us, image)`` pairs. Log intensity is linear in time
    between frames, so timing is only as good as the frame rate (use ``simulate`` with a render function
    for exact timing)."""
    if width is None or height is None:
        if timestamps_us is None:
            raise ValueError("give width and height when frames come as (t_us, image) pairs")
        h, w = np.asarray(frames[0]).shape[:2]
        width, height = width or w, height or h
    if timestamps_us is not None:
        ts = np.asarray(timestamps_us, dtype=np.float64)
        if len(ts) != len(frames):
            raise ValueError(f"{len(frames)} frames but {len(ts)} timestamps")
        if len(ts) > 1 and not np.all(np.diff(ts) > 0):
            raise ValueError("frame timestamps must increase strictly")
    stats: dict = {}
    chunks = _Replayable(_frame_chunks, frames, timestamps_us, width, height, sensor, seed,
                         chunk_us, stats, sensor_overrides)
    return _stream(chunks, width, height, stats, sensor, sensor_overrides, seed)


def _stream(chunks, width, height, stats, sensor, overrides, seed) -> EventStream:
    s = get_sensor(sensor, **overrides)
    counting = _Counting(chunks, stats)
    stream = EventStream.from_chunks(counting, width, height, format="simulator")
    counting.skipped = stream.reader.skipped
    stream.reader.meta = {"simulator": stats, "sensor": s.name, "seed": int(seed)}
    stream.reader.camera = f"simulated {s.name}"
    return stream


class _Counting:
    """Mirrors the bus drops of the simulation into the stream's ``skipped`` counter."""

    def __init__(self, chunks, stats):
        self._chunks, self._stats, self.skipped = chunks, stats, None

    def __iter__(self):
        for c in self._chunks:
            n = int(self._stats.get("bus_dropped", 0))
            if n and self.skipped is not None:
                self.skipped["bus_dropped"] = n
            yield c


__all__ = ["simulate", "simulate_frames"]
