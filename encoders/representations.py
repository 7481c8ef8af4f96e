"""Event representations: count frames, event frames, voxel grids, the Surface of Active Events (SAE)
and time surfaces, one window at a time or stacked over windows; torch variants with a batch axis;
colour rendering of events for viewers.

Conventions
-----------
- Arrays are channel-first: a single window is ``[C, H, W]`` (count frames without polarity are ``[H, W]``),
  stacked windows ``[T, C, H, W]``; torch helpers add a batch axis: ``[B, C, H, W]`` / ``[T, B, C, H, W]``.
- Where polarity makes channels, the channel index is the polarity value: channel 0 = OFF, channel 1 = ON.
  Voxel grids with separate polarity channels are ``[2 * bins, H, W]``: channel ``p * bins + b``.
- Times are microseconds; ``tau`` (time-surface decay) too.
- Events outside ``width`` x ``height`` raise ``ValueError`` (crop first: ``encoders.crop``).

All per-event work happens in numba kernels; ``torch`` is imported only inside the torch helpers.
"""
from __future__ import annotations

from typing import Iterator

import numba
import numpy as np

from .events import EVENT_DTYPE
from .timeline import PS_PER_US, grid_origin

#: SAE value of a pixel that has seen no event yet.
EMPTY_TIME = np.iinfo(np.int64).min

KINDS = ("count", "event_frame", "voxel", "time_surface")


# --------------------------------------------------------------------------------------------------
# sources: one event array, an EventStream, or any iterable of event arrays
# --------------------------------------------------------------------------------------------------
def iter_chunks(source) -> Iterator[np.ndarray]:
    """Event arrays of ``source``: an event array (one chunk), an ``EventStream`` or an iterable of arrays."""
    if isinstance(source, np.ndarray):
        yield require_events(source)
        return
    for chunk in source:
        yield require_events(np.asarray(chunk))


def require_events(ev: np.ndarray) -> np.ndarray:
    """``ev`` itself if it is an event array; ``TypeError`` otherwise."""
    if getattr(ev, "dtype", None) != EVENT_DTYPE:
        raise TypeError(f"expected an event array (encoders.EVENT_DTYPE), got {getattr(ev, 'dtype', type(ev))}; "
                        "convert with encoders.as_events")
    return ev


def _outside(n_out: int, width: int, height: int):
    if n_out:
        raise ValueError(f"{n_out} events lie outside the {width}x{height} sensor (crop them first)")


# --------------------------------------------------------------------------------------------------
# kernels (field views of the structured array are strided: numba takes them as 'A' layout arrays)
# --------------------------------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def _count_kernel(x, y, p, mode, out):
    """mode 0: all events in channel 0; 1: channel = polarity; 2: signed (+1 ON / -1 OFF) in channel 0;
    3: binary occupancy, channel = polarity. Returns the number of events outside the frame."""
    _, h, w = out.shape
    n_out = 0
    for i in range(x.shape[0]):
        xi = np.int64(x[i])
        yi = np.int64(y[i])
        if xi >= w or yi >= h:
            n_out += 1
            continue
        if mode == 0:
            out[0, yi, xi] += 1
        elif mode == 1:
            out[np.int64(p[i] != 0), yi, xi] += 1
        elif mode == 2:
            out[0, yi, xi] += 1 if p[i] else -1
        else:
            out[1 if p[i] else 0, yi, xi] = 1
    return n_out


@numba.njit(cache=True, nogil=True)
def _voxel_kernel(ev, t0, scale, bins, split, out):
    """Bilinear in time: event at normalised time s = (t - t0) * scale (clipped to [0, bins-1]) adds
    (1-frac) to bin floor(s) and frac to the next. Value +-1 (signed) or 1 in the polarity's channel block.
    Returns the number of events outside the frame, or -1 (nothing written) when ``out`` does not have
    ``(2 if split else 1) * bins`` channels.

    Written for speed (2x the straightforward loop, same results bit for bit):
    - reads the event records themselves: one base pointer and a stride known at compile time, where four
      strided field views cost a pointer and a runtime stride each (register spills in the loop);
    - value and channel offset per polarity come from 256-entry tables indexed by the raw ``p`` byte:
      written as arithmetic on ``p != 0``, LLVM emits a branch on the (random) polarity, mispredicted half
      the time;
    - unsigned flat indices into a 1-D view of ``out``: no negative-index wraparound code;
    - the bin is kept while s stays inside it (events are time-ordered, so it changes a few times per
      window) and recomputed otherwise, so unsorted times are still right;
    - no ``b + 1 < bins`` branch: b is capped at bins - 2, so an event at s = bins - 1 gets frac = 1 and adds
      val - val = +0.0 to bin bins - 2, which leaves every value as it was (cells are never -0.0); with one bin
      the "next bin" is the same cell and gets val * 0 = +-0.0.
    """
    nc, h, w = out.shape
    if nc != (2 if split else 1) * bins:
        return -1                                   # wrong output shape: refuse rather than write past it
    flat = out.reshape(-1)
    hw = np.uint64(h * w)
    step = hw if bins > 1 else np.uint64(0)       # offset of the next bin's cell
    uw = np.uint64(w)
    uh = np.uint64(h)
    last = np.float64(bins - 1)
    bmax = max(bins - 2, 0)
    value = np.empty(256, np.float32)               # by polarity byte: 0 = OFF, anything else ON
    offset = np.empty(256, np.uint64)
    for q in range(256):
        value[q] = np.float32(1.0) if (split or q != 0) else np.float32(-1.0)
        offset[q] = np.uint64(bins) * hw if (split and q != 0) else np.uint64(0)
    n_out = 0
    b_lo = np.inf                                   # current bin [b_lo, b_hi): none yet
    b_hi = -np.inf
    base = np.uint64(0)
    for i in range(ev.shape[0]):
        e = ev[i]
        xi = np.uint64(e.x)
        yi = np.uint64(e.y)
        if (xi >= uw) | (yi >= uh):
            n_out += 1
            continue
        s = np.float64(e.t - t0) * scale
        s = min(max(s, 0.0), last)
        if not (s >= b_lo and s < b_hi):
            b = min(np.int64(s), bmax)
            b_lo = np.float64(b)
            b_hi = b_lo + 1.0 if b < bmax else np.inf
            base = np.uint64(b) * hw
        frac = np.float32(s - b_lo)                 # exact in float64, as s - floor(s)
        q = e.p
        val = value[q]
        k = base + offset[q] + yi * uw + xi
        hi = val * frac
        flat[k] += val - hi
        flat[k + step] += hi
    return n_out


@numba.njit(cache=True, nogil=True)
def _sae_kernel(t, x, y, p, split, sae):
    """Latest timestamp per pixel (and polarity). Uses the maximum, so the result does not depend on order."""
    _, h, w = sae.shape
    n_out = 0
    for i in range(x.shape[0]):
        xi = np.int64(x[i])
        yi = np.int64(y[i])
        if xi >= w or yi >= h:
            n_out += 1
            continue
        c = (1 if p[i] else 0) if split else 0
        if t[i] > sae[c, yi, xi]:
            sae[c, yi, xi] = t[i]
    return n_out


@numba.njit(cache=True, nogil=True)
def _render_kernel(x, y, p, on, off, img):
    h, w, _ = img.shape
    n_out = 0
    for i in range(x.shape[0]):
        xi = np.int64(x[i])
        yi = np.int64(y[i])
        if xi >= w or yi >= h:
            n_out += 1
            continue
        col = on if p[i] else off
        img[yi, xi, 0] = col[0]
        img[yi, xi, 1] = col[1]
        img[yi, xi, 2] = col[2]
    return n_out


@numba.njit(cache=True, nogil=True)
def _bin_kernel(t, x, y, p, t0, dt_ps, mode, out):
    """Count events into grid steps ``k = floor((t - t0) / dt)`` of ``out`` ``[T, C, H, W]`` (``_count_kernel``'s
    modes); events before ``t0`` or at step ``T`` or later are left out. Returns (events outside the frame,
    the largest step seen, -1 if none)."""
    n_steps, _, h, w = out.shape
    n_out = 0
    k_max = np.int64(-1)
    for i in range(t.shape[0]):
        rel = (np.int64(t[i]) - t0) * np.int64(1_000_000)
        if rel < 0:
            continue
        k = rel // dt_ps
        if k > k_max:
            k_max = k
        if k >= n_steps:
            continue
        xi = np.int64(x[i])
        yi = np.int64(y[i])
        if xi >= w or yi >= h:
            n_out += 1
            continue
        if mode == 0:
            out[k, 0, yi, xi] += 1
        elif mode == 1:
            out[k, np.int64(p[i] != 0), yi, xi] += 1
        elif mode == 2:
            out[k, 0, yi, xi] += 1 if p[i] else -1
        else:
            out[k, 1 if p[i] else 0, yi, xi] = 1
    return n_out, k_max


def bin_events(source, width: int, height: int, dt_ps: int, t0: int | None = None, n_bins: int | None = None,
               polarity: str | None = "split", binary: bool = False, dtype=np.int32) -> tuple[np.ndarray, int]:
    """Events counted on a time grid: the one binning of the framework (``encoders.timeline``).

    Step ``k`` holds ``t0 + k dt <= t < t0 + (k + 1) dt``; ``t0`` (us) defaults to the first event's time;
    ``dt_ps`` is the step in picoseconds (``timeline.seconds_to_ps``). Returns ``(counts [T, C, H, W], t0)``
    with ``T = n_bins`` when given (later events are left out), else up to the step of the last event.
    ``polarity`` as ``count_frame`` (``None``: one channel; ``"split"``: channel = polarity; ``"signed"``);
    ``binary=True`` marks occupancy per polarity instead (``event_frame``). ``source``: an event array, an
    ``EventStream`` or an iterable of chunks, read once.
    """
    if polarity not in _COUNT_MODES:
        raise ValueError(f"polarity must be None, 'split' or 'signed', not {polarity!r}")
    if int(dt_ps) <= 0:
        raise ValueError("the time step must be positive")
    mode = 3 if binary else _COUNT_MODES[polarity]
    channels = 2 if mode in (1, 3) else 1
    out = np.zeros((n_bins or 0, channels, height, width), dtype)
    origin = None if t0 is None else grid_origin(None, t0)
    n_out, k_last = 0, -1
    for c in iter_chunks(source):
        if not len(c):
            continue
        if origin is None:
            origin = grid_origin(c["t"][0])
        args = (c["t"], c["x"], c["y"], c["p"], np.int64(origin), np.int64(dt_ps), mode)
        if n_bins is None:  # the steps this chunk reaches (a counting pass into no steps), then room for them
            k_last = max(k_last, int(_bin_kernel(*args, out[:0])[1]))
            if k_last >= out.shape[0]:
                grown = np.zeros((max(k_last + 1, 2 * out.shape[0]), channels, height, width), dtype)
                grown[:out.shape[0]] = out
                out = grown
        n_out += _bin_kernel(*args, out)[0]
    _outside(n_out, width, height)
    if n_bins is None:
        out = out[:k_last + 1]
    return out, (0 if origin is None else origin)


# --------------------------------------------------------------------------------------------------
# single-window representations
# --------------------------------------------------------------------------------------------------
_COUNT_MODES = {None: 0, "split": 1, "signed": 2}


def count_frame(ev: np.ndarray, width: int, height: int, polarity: str | None = None,
                dtype=np.int32) -> np.ndarray:
    """Events per pixel. ``polarity``: ``None`` -> ``[H, W]`` total counts; ``"split"`` -> ``[2, H, W]``
    (channel 0 OFF, 1 ON); ``"signed"`` -> ``[H, W]`` ON minus OFF counts."""
    if polarity not in _COUNT_MODES:
        raise ValueError(f"polarity must be None, 'split' or 'signed', not {polarity!r}")
    ev = require_events(ev)
    mode = _COUNT_MODES[polarity]
    out = np.zeros((2 if mode == 1 else 1, height, width), dtype=dtype)
    _outside(_count_kernel(ev["x"], ev["y"], ev["p"], mode, out), width, height)
    return out if mode == 1 else out[0]


def event_frame(ev: np.ndarray, width: int, height: int) -> np.ndarray:
    """Polarity-separated binary event frame ``[2, H, W]`` uint8: 1 where the pixel had at least one event
    of that polarity (channel 0 OFF, 1 ON)."""
    ev = require_events(ev)
    out = np.zeros((2, height, width), dtype=np.uint8)
    _outside(_count_kernel(ev["x"], ev["y"], ev["p"], 3, out), width, height)
    return out


def voxel_grid(ev: np.ndarray, width: int, height: int, bins: int, polarity: str = "signed",
               t0: int | None = None, t1: int | None = None, dtype=np.float32) -> np.ndarray:
    """Voxel grid with bilinear interpolation in time (Zhu et al. 2019; the E2VID formulation).

    The event at time ``t`` has normalised time ``s = (bins - 1) (t - t0) / (t1 - t0)``, clipped to
    ``[0, bins - 1]``, and adds ``1 - frac(s)`` to bin ``floor(s)`` and ``frac(s)`` to the next, so each event's
    weights sum to one. ``t0`` / ``t1`` default to the first and last event's times.
    ``polarity``: ``"signed"`` -> ``[bins, H, W]`` with ON = +1, OFF = -1; ``"split"`` -> ``[2 * bins, H, W]``,
    channels ``p * bins + b`` (OFF bins first).
    """
    if bins < 1:
        raise ValueError("bins must be >= 1")
    if polarity not in ("signed", "split"):
        raise ValueError(f"polarity must be 'signed' or 'split', not {polarity!r}")
    ev = require_events(ev)
    split = polarity == "split"
    out = np.zeros(((2 if split else 1) * bins, height, width), dtype=dtype)
    _voxel_into(out, ev, bins, split, t0, t1, width, height)
    return out


def _voxel_into(out, ev, bins, split, t0, t1, width, height):
    if not len(ev):
        return
    t = ev["t"]
    t0 = int(t[0]) if t0 is None else int(t0)
    t1 = int(t[-1]) if t1 is None else int(t1)
    scale = (bins - 1) / float(t1 - t0) if t1 > t0 else 0.0
    target = out if out.flags.c_contiguous else np.ascontiguousarray(out)   # the kernel needs a flat view
    n_out = _voxel_kernel(ev, t0, scale, bins, split, target)
    if n_out < 0:
        raise ValueError(f"voxel output has {out.shape[0]} channels, expected {(2 if split else 1) * bins}")
    if target is not out:
        out[...] = target
    _outside(n_out, width, height)


def sae(ev: np.ndarray, width: int, height: int, split_polarity: bool = True) -> np.ndarray:
    """Surface of Active Events: the latest timestamp per pixel, ``[2, H, W]`` int64 (per polarity) or
    ``[1, H, W]``; pixels without events hold ``EMPTY_TIME``."""
    s = SurfaceOfActiveEvents(width, height, split_polarity)
    s.update(ev)
    return s.timestamps


def decay(timestamps: np.ndarray, t_ref: int, tau: float, dtype=np.float32, out=None) -> np.ndarray:
    """``exp(-(t_ref - t) / tau)`` of an SAE (``tau`` in microseconds); 0 where the pixel has no event,
    1 where its event is at or after ``t_ref``. Written into ``out`` when given (same shape)."""
    if tau <= 0:
        raise ValueError("tau must be positive")
    ts = np.ascontiguousarray(timestamps, dtype=np.int64)
    if out is None:
        out = np.empty(ts.shape, dtype)
    elif out.shape != ts.shape:
        raise ValueError(f"out has shape {out.shape}, the SAE {ts.shape}")
    flat = out.reshape(-1) if out.flags.c_contiguous else np.empty(ts.size, out.dtype)
    _decay_kernel(ts.reshape(-1), np.int64(t_ref), 1.0 / float(tau), flat)
    if not out.flags.c_contiguous:
        out[...] = flat.reshape(ts.shape)
    return out


@numba.njit(cache=True, nogil=True)
def _decay_kernel(ts, t_ref, inv_tau, out):
    for i in range(ts.shape[0]):
        s = ts[i]
        if s == EMPTY_TIME:
            out[i] = 0.0
        else:
            age = t_ref - s
            out[i] = np.exp(-max(age, 0) * inv_tau)


def time_surface(ev: np.ndarray, width: int, height: int, tau: float, t_ref: int | None = None,
                 split_polarity: bool = True, dtype=np.float32) -> np.ndarray:
    """Exponentially decaying time surface of the SAE: ``exp(-(t_ref - sae) / tau)``, ``[2, H, W]`` (channel =
    polarity) or ``[1, H, W]``; ``t_ref`` defaults to the last event's time."""
    s = SurfaceOfActiveEvents(width, height, split_polarity)
    s.update(ev)
    return s.time_surface(tau, t_ref, dtype)


class SurfaceOfActiveEvents:
    """An SAE fed chunk by chunk: ``timestamps[c, y, x]`` is the latest event time at that pixel
    (``c`` = polarity when ``split_polarity``, else 0), ``EMPTY_TIME`` before any event.

    >>> s = SurfaceOfActiveEvents(640, 480)
    >>> for chunk in stream: s.update(chunk); surface = s.time_surface(tau=50_000)
    """

    def __init__(self, width: int, height: int, split_polarity: bool = True):
        self.width, self.height = int(width), int(height)
        self.split_polarity = bool(split_polarity)
        self.timestamps = np.full((2 if split_polarity else 1, self.height, self.width), EMPTY_TIME, np.int64)
        self.t_last: int | None = None   # latest event time seen
        self.n_events = 0

    def update(self, ev: np.ndarray) -> "SurfaceOfActiveEvents":
        ev = require_events(ev)
        if len(ev):
            n_out = _sae_kernel(ev["t"], ev["x"], ev["y"], ev["p"], self.split_polarity, self.timestamps)
            _outside(n_out, self.width, self.height)
            t_max = int(ev["t"][-1])
            self.t_last = t_max if self.t_last is None else max(self.t_last, t_max)
            self.n_events += len(ev)
        return self

    def feed(self, source) -> Iterator[np.ndarray]:
        """Update with each chunk of ``source`` and pass the chunk on."""
        for chunk in iter_chunks(source):
            self.update(chunk)
            yield chunk

    def time_surface(self, tau: float, t_ref: int | None = None, dtype=np.float32, out=None) -> np.ndarray:
        """``decay`` of the SAE at ``t_ref`` (default: the latest event seen)."""
        if t_ref is None:
            t_ref = self.t_last if self.t_last is not None else 0
        return decay(self.timestamps, t_ref, tau, dtype, out)

    def reset(self):
        self.timestamps.fill(EMPTY_TIME)
        self.t_last, self.n_events = None, 0


# --------------------------------------------------------------------------------------------------
# windows: one representation per window of a stream, stacked [T, C, H, W]
# --------------------------------------------------------------------------------------------------
def iter_windows(source, duration_us: int | None = None, count: int | None = None,
                 t_start: int | None = None, drop_incomplete: bool = False):
    """Split a stream (or array) into consecutive windows; yields ``(t0, t1, events)``.

    By ``duration_us``: windows ``[t0, t0 + duration_us)`` from ``t_start`` (default: first event's time),
    empty windows included, the last window being the one holding the last event. By ``count``: runs of
    ``count`` events, ``t0`` / ``t1`` = first event's time / last event's time + 1. ``drop_incomplete`` drops a
    shorter last run (count mode only). Memory: one window plus one chunk.
    """
    if (duration_us is None) == (count is None):
        raise ValueError("give exactly one of duration_us or count")
    if duration_us is not None:
        if duration_us <= 0:
            raise ValueError("duration_us must be positive")
        yield from _windows_by_time(iter_chunks(source), int(duration_us), t_start)
    else:
        if count <= 0:
            raise ValueError("count must be positive")
        for w in _windows_by_count(iter_chunks(source), int(count), drop_incomplete):
            yield int(w["t"][0]), int(w["t"][-1]) + 1, w


def _windows_by_time(chunks, d, w0):
    pending = []                                  # parts of the current window from earlier chunks
    for c in chunks:
        if not len(c):
            continue
        t = c["t"]
        if w0 is None:
            w0 = int(t[0])
        c = c[np.searchsorted(t, w0, "left"):]    # events before t_start are not in any window
        if not len(c):
            continue
        t = c["t"]
        # every window boundary that falls inside this chunk, found at once
        n_close = (int(t[-1]) - w0) // d          # windows that end at or before the chunk's last event
        if n_close > 0:
            edges = w0 + d * np.arange(1, n_close + 1, dtype=np.int64)
            cuts = np.searchsorted(t, edges, "left")
            start = 0
            for k in range(n_close):
                part = c[start:cuts[k]]
                yield w0, w0 + d, _join(pending, part)
                pending = []
                start = int(cuts[k])
                w0 += d
            c = c[start:]
        if len(c):
            pending.append(c)
    if pending:
        yield w0, w0 + d, _join(pending, None)


def _windows_by_count(chunks, n, drop_incomplete):
    pending, have = [], 0
    for c in chunks:
        while len(c):
            take = min(n - have, len(c))
            pending.append(c[:take])
            have += take
            c = c[take:]
            if have == n:
                yield _join(pending, None)
                pending, have = [], 0
    if have and not drop_incomplete:
        yield _join(pending, None)


def _join(pending, part):
    parts = pending + ([part] if part is not None else [])
    parts = [p for p in parts if len(p)] or [np.empty(0, EVENT_DTYPE)]
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


class _Filler:
    """Writes one window's representation into a zeroed ``[C, H, W]`` slice; keeps state (the SAE) between
    windows."""

    def __init__(self, kind, width, height, polarity=None, bins=None, tau=None, split_polarity=True):
        self.kind, self.width, self.height = kind, width, height
        if kind == "count":
            if polarity not in _COUNT_MODES:
                raise ValueError(f"polarity must be None, 'split' or 'signed', not {polarity!r}")
            self.mode, self.polarity = _COUNT_MODES[polarity], polarity
            self.channels, self.dtype = (2 if self.mode == 1 else 1), np.int32
        elif kind == "event_frame":
            self.mode, self.channels, self.dtype = 3, 2, np.uint8
        elif kind == "voxel":
            if not bins or bins < 1:
                raise ValueError("voxel windows need bins >= 1")
            polarity = polarity or "signed"
            if polarity not in ("signed", "split"):
                raise ValueError(f"polarity must be 'signed' or 'split', not {polarity!r}")
            self.bins, self.split = int(bins), polarity == "split"
            self.channels, self.dtype = (2 if self.split else 1) * self.bins, np.float32
        elif kind == "time_surface":
            if tau is None or tau <= 0:
                raise ValueError("time_surface windows need tau > 0 (microseconds)")
            self.tau, self.sae = tau, SurfaceOfActiveEvents(width, height, split_polarity)
            self.channels, self.dtype = self.sae.timestamps.shape[0], np.float32
        else:
            raise ValueError(f"unknown representation {kind!r}; one of {KINDS}")

    def fill(self, out, ev, t0, t1):
        if self.kind in ("count", "event_frame"):
            _outside(_count_kernel(ev["x"], ev["y"], ev["p"], self.mode, out), self.width, self.height)
        elif self.kind == "voxel":
            _voxel_into(out, ev, self.bins, self.split, t0, t1, self.width, self.height)
        else:
            self.sae.update(ev)
            self.sae.time_surface(self.tau, t1, out=out)


def windows(source, width: int, height: int, kind: str = "count", duration_us: int | None = None,
            count: int | None = None, t_start: int | None = None, drop_incomplete: bool = False,
            **options) -> np.ndarray:
    """One representation per window of ``source``, stacked ``[T, C, H, W]``.

    ``kind``: ``"count"`` (``polarity`` None/"split"/"signed"), ``"event_frame"``, ``"voxel"`` (``bins``,
    ``polarity`` "signed"/"split"; duration windows normalise time over the window ``[t0, t1)``, count windows
    over their first..last event) or ``"time_surface"`` (``tau``, ``split_polarity``; the SAE carries over
    from window to window and is read at each window's end: ``t1`` for duration windows, the last event for
    count windows). Windows as in ``iter_windows``.
    """
    f = _Filler(kind, width, height, **options)
    if duration_us is not None and count is None and kind in ("count", "event_frame"):
        if duration_us <= 0:
            raise ValueError("duration_us must be positive")
        out, _ = bin_events(source, width, height, int(duration_us) * PS_PER_US, t_start,
                            polarity=getattr(f, "polarity", "split"), binary=kind == "event_frame", dtype=f.dtype)
        return out
    spans = list(iter_windows(source, duration_us, count, t_start, drop_incomplete))
    out = np.zeros((len(spans), f.channels, height, width), f.dtype)   # one allocation, filled in place
    by_time = duration_us is not None
    for k, (t0, t1, ev) in enumerate(spans):
        f.fill(out[k], ev, t0, t1) if by_time else f.fill(out[k], ev, None, None)
    return out


def iter_representations(source, width: int, height: int, kind: str = "count", duration_us: int | None = None,
                         count: int | None = None, t_start: int | None = None, drop_incomplete: bool = False,
                         **options) -> Iterator[np.ndarray]:
    """Like ``windows`` but yields each window's ``[C, H, W]`` array as it completes (bounded memory)."""
    f = _Filler(kind, width, height, **options)
    by_time = duration_us is not None
    for t0, t1, ev in iter_windows(source, duration_us, count, t_start, drop_incomplete):
        out = np.zeros((f.channels, height, width), f.dtype)
        if by_time:
            f.fill(out, ev, t0, t1)
        else:
            f.fill(out, ev, None, None)
        yield out


def represent(ev: np.ndarray, width: int, height: int, kind: str = "count", **options) -> np.ndarray:
    """One ``[C, H, W]`` representation of a whole event array (same ``kind`` / options as ``windows``)."""
    f = _Filler(kind, width, height, **options)
    out = np.zeros((f.channels, height, width), f.dtype)
    f.fill(out, require_events(ev), None, None)
    return out


# --------------------------------------------------------------------------------------------------
# torch variants (torch is imported here, never at module load)
# --------------------------------------------------------------------------------------------------
def to_tensor(x, device=None, dtype=None):
    """numpy ``[C, H, W]`` (or any shape) -> torch ``[1, ...]``; a list of same-shaped arrays -> ``[B, ...]``."""
    import torch
    if isinstance(x, np.ndarray):
        t = torch.from_numpy(np.ascontiguousarray(x)).unsqueeze(0)
    else:
        t = torch.stack([torch.from_numpy(np.ascontiguousarray(a)) for a in x])
    return t.to(device=device, dtype=dtype) if (device is not None or dtype is not None) else t


def to_sequence_tensor(x, device=None, dtype=None):
    """Stacked windows ``[T, C, H, W]`` -> torch ``[T, 1, C, H, W]``; a list of B such arrays (their T may
    differ: shorter ones are zero-padded at the end) -> ``[T, B, C, H, W]``."""
    import torch
    seqs = [x] if isinstance(x, np.ndarray) else list(x)
    if not seqs:
        raise ValueError("no sequences given")
    t_max = max(s.shape[0] for s in seqs)
    out = torch.zeros((t_max, len(seqs)) + tuple(seqs[0].shape[1:]), dtype=torch.from_numpy(seqs[0][:0]).dtype)
    for b, s in enumerate(seqs):
        if s.shape[1:] != seqs[0].shape[1:]:
            raise ValueError(f"sequence {b} has frames of shape {s.shape[1:]}, expected {seqs[0].shape[1:]}")
        out[:s.shape[0], b] = torch.from_numpy(np.ascontiguousarray(s))
    return out.to(device=device, dtype=dtype) if (device is not None or dtype is not None) else out


def represent_tensor(events, width: int, height: int, kind: str = "count", device=None, dtype=None, **options):
    """torch ``[B, C, H, W]`` of one event array (B = 1) or of a list of event arrays (one sample each)."""
    evs = [events] if isinstance(events, np.ndarray) else list(events)
    return to_tensor([represent(e, width, height, kind, **options) for e in evs], device, dtype)


def windows_tensor(sources, width: int, height: int, kind: str = "count", device=None, dtype=None, **options):
    """torch ``[T, B, C, H, W]`` of one source (B = 1) or of a list of sources (arrays or streams); see
    ``windows`` for the options. Sequences with fewer windows are zero-padded at the end."""
    from .stream import EventStream
    srcs = [sources] if isinstance(sources, (np.ndarray, EventStream)) else list(sources)
    return to_sequence_tensor([windows(s, width, height, kind, **options) for s in srcs], device, dtype)


# --------------------------------------------------------------------------------------------------
# pictures
# --------------------------------------------------------------------------------------------------
ON_COLOR = (0, 90, 255)     # RGB: blue
OFF_COLOR = (230, 30, 30)   # RGB: red


def render_events(ev: np.ndarray, width: int, height: int, background: str = "white",
                  on_color=ON_COLOR, off_color=OFF_COLOR, scale: int = 1, bgr: bool = False) -> np.ndarray:
    """Colour picture ``[H * scale, W * scale, 3]`` uint8 of an event window: each pixel shows the colour of its
    latest event's polarity on a ``"white"`` or ``"black"`` background. Colours are RGB; ``bgr=True`` gives
    OpenCV's channel order (for ``cv2.imshow`` / ``cv2.imwrite``)."""
    if background not in ("white", "black"):
        raise ValueError("background must be 'white' or 'black'")
    ev = require_events(ev)
    img = np.full((height, width, 3), 255 if background == "white" else 0, np.uint8)
    on = np.asarray(on_color, np.uint8)
    off = np.asarray(off_color, np.uint8)
    _outside(_render_kernel(ev["x"], ev["y"], ev["p"], on, off, img), width, height)
    if scale > 1:
        img = np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)
    return img[:, :, ::-1].copy() if bgr else img


def overlay_points(img: np.ndarray, points, color=(0, 170, 0), radius: int = 3, thickness: int = 1,
                   scale: int = 1, copy: bool = True) -> np.ndarray:
    """Draw circles at ``points`` (``(N, 2)`` array of x, y, or an array with ``x`` / ``y`` fields such as
    corner events) on an ``[H, W, 3]`` uint8 image, with OpenCV. ``scale`` is the image's upsampling relative to
    the points' pixel grid (as given to ``render_events``); ``color`` is in the image's channel order."""
    import cv2
    img = np.array(img, copy=True) if copy else np.ascontiguousarray(img)
    pts = np.asarray(points)
    if pts.dtype.names is not None:
        xs, ys = pts["x"], pts["y"]
    else:
        pts = pts.reshape(-1, 2)
        xs, ys = pts[:, 0], pts[:, 1]
    c = (scale - 1) / 2.0
    col = tuple(int(v) for v in color)
    for px, py in zip(np.rint(xs * scale + c).astype(int), np.rint(ys * scale + c).astype(int)):
        cv2.circle(img, (int(px), int(py)), int(radius), col, int(thickness), lineType=cv2.LINE_AA)
    return img


__all__ = [
    "EMPTY_TIME", "KINDS", "iter_chunks", "require_events", "count_frame", "event_frame", "voxel_grid", "sae", "decay",
    "time_surface", "SurfaceOfActiveEvents", "iter_windows", "windows", "iter_representations", "represent",
    "to_tensor", "to_sequence_tensor", "represent_tensor", "windows_tensor", "render_events", "overlay_points",
    "ON_COLOR", "OFF_COLOR",
]
