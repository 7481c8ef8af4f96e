"""Slicing helpers on event arrays and streams: time windows, spatial crop, polarity split, merge; and the
geometric and temporal maps of event arrays (flip, shift, downsample, time stretch) that the dataset
transforms (``encoders.datasets.transforms``) call. Each returns a new array (inputs, which may be read-only
memory maps, are never written); events pushed outside the sensor are dropped."""
from __future__ import annotations

from typing import Iterable, Iterator

import numpy as np

from .events import EVENT_DTYPE, concat_events


def time_window(ev: np.ndarray, t0: int | None = None, t1: int | None = None) -> np.ndarray:
    """Events with ``t0 <= t < t1`` of a time-ordered array (a view, by bisection)."""
    t = ev["t"]
    i = 0 if t0 is None else int(np.searchsorted(t, t0, "left"))
    j = len(ev) if t1 is None else int(np.searchsorted(t, t1, "left"))
    return ev[i:max(i, j)]


def crop(ev: np.ndarray, x0: int, y0: int, width: int, height: int, shift: bool = True) -> np.ndarray:
    """Events inside the rectangle [x0, x0+width) x [y0, y0+height); with ``shift`` the rectangle's
    corner becomes the new origin."""
    x = ev["x"].astype(np.int64)
    y = ev["y"].astype(np.int64)
    keep = (x >= x0) & (x < x0 + width) & (y >= y0) & (y < y0 + height)
    out = ev[keep]
    if shift:
        out = out.copy()
        out["x"] -= np.uint16(x0)
        out["y"] -= np.uint16(y0)
    return out


def split_polarity(ev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ON events, OFF events), each still time-ordered."""
    on = ev["p"] != 0
    return ev[on], ev[~on]


def merge(*arrays: np.ndarray) -> np.ndarray:
    """Merge time-ordered arrays into one time-ordered array (stable: ties keep argument order)."""
    arrays = [a for a in arrays if len(a)]
    if not arrays:
        return np.empty(0, EVENT_DTYPE)
    cat = concat_events(arrays)
    return cat[np.argsort(cat["t"], kind="stable")]


def merge_streams(*streams: Iterable[np.ndarray]) -> Iterator[np.ndarray]:
    """Merge time-ordered streams lazily: each yielded chunk holds every event up to the smallest
    "last time seen" of the streams that are still running, so memory stays bounded by one chunk each."""
    its = [iter(s) for s in streams]
    pending = [np.empty(0, EVENT_DTYPE) for _ in its]
    alive = list(range(len(its)))

    def pull(i):
        for c in its[i]:
            if len(c):
                return c
        return None

    heads = {}
    for i in alive:
        c = pull(i)
        if c is not None:
            pending[i] = c
            heads[i] = int(c["t"][-1])
    while heads:
        horizon = min(heads.values())
        out = []
        for i in list(heads):
            k = int(np.searchsorted(pending[i]["t"], horizon, "right"))
            out.append(pending[i][:k])
            pending[i] = pending[i][k:]
            if not len(pending[i]):
                c = pull(i)
                if c is None:
                    del heads[i]
                else:
                    pending[i] = c
                    heads[i] = int(c["t"][-1])
        merged = merge(*out)
        if len(merged):
            yield merged


def _with_xy(ev: np.ndarray, x: np.ndarray, y: np.ndarray, keep: np.ndarray | None = None) -> np.ndarray:
    """A copy of ``ev`` (rows ``keep``) with new coordinates ``x`` / ``y`` (int64, already in range)."""
    out = ev[keep] if keep is not None else ev.copy()
    out["x"] = x if keep is None else x[keep]
    out["y"] = y if keep is None else y[keep]
    return out


def flip_lr(ev: np.ndarray, width: int) -> np.ndarray:
    """Mirror left-right on a sensor ``width`` pixels wide: ``x -> width - 1 - x`` (events at ``x >= width``
    are dropped)."""
    x = ev["x"].astype(np.int64)
    keep = x < width
    return _with_xy(ev, width - 1 - x, ev["y"].astype(np.int64), None if keep.all() else keep)


def flip_ud(ev: np.ndarray, height: int) -> np.ndarray:
    """Mirror top-bottom on a sensor ``height`` pixels high: ``y -> height - 1 - y``."""
    y = ev["y"].astype(np.int64)
    keep = y < height
    return _with_xy(ev, ev["x"].astype(np.int64), height - 1 - y, None if keep.all() else keep)


def flip_polarity(ev: np.ndarray) -> np.ndarray:
    """ON events become OFF and the other way round."""
    out = ev.copy()
    out["p"] = (ev["p"] == 0).astype(np.uint8)
    return out


def shift(ev: np.ndarray, dx: int, dy: int, width: int, height: int) -> np.ndarray:
    """Translate by ``(dx, dy)`` pixels on a ``width`` x ``height`` sensor; events that leave it are dropped."""
    x = ev["x"].astype(np.int64) + int(dx)
    y = ev["y"].astype(np.int64) + int(dy)
    keep = (x >= 0) & (x < width) & (y >= 0) & (y < height)
    return _with_xy(ev, x, y, None if keep.all() else keep)


def downsample(ev: np.ndarray, factor_x: int, factor_y: int | None = None) -> np.ndarray:
    """Coarser pixels: ``x -> x // factor_x``, ``y -> y // factor_y`` (default: the same factor). Events of one
    coarse pixel stay separate events (a count frame of the result sums them). The sensor becomes
    ``ceil(width / factor_x)`` x ``ceil(height / factor_y)`` (``downsampled_size``)."""
    fy = factor_x if factor_y is None else factor_y
    if int(factor_x) < 1 or int(fy) < 1:
        raise ValueError("downsampling factors must be >= 1")
    return _with_xy(ev, ev["x"].astype(np.int64) // int(factor_x), ev["y"].astype(np.int64) // int(fy))


def downsampled_size(width: int, height: int, factor_x: int, factor_y: int | None = None) -> tuple[int, int]:
    """The sensor size after ``downsample``."""
    fy = factor_x if factor_y is None else factor_y
    return -(-int(width) // int(factor_x)), -(-int(height) // int(fy))


def stretch_time(ev: np.ndarray, factor: float, origin: int | None = None) -> np.ndarray:
    """Scale time about ``origin`` (us; default: the first event): ``t -> origin + round((t - origin) * factor)``.
    Order is kept (``factor > 0``)."""
    if not factor > 0:
        raise ValueError("the time stretch factor must be positive")
    out = ev.copy()
    if not len(ev):
        return out
    t = ev["t"]
    o = int(t[0]) if origin is None else int(origin)
    out["t"] = o + np.rint((t - o) * float(factor)).astype(np.int64)
    return out


__all__ = ["time_window", "crop", "split_polarity", "merge", "merge_streams", "flip_lr", "flip_ud",
           "flip_polarity", "shift", "downsample", "downsampled_size", "stretch_time"]
