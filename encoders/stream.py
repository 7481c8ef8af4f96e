"""Event streams: time-ordered chunks from any reader, re-chunked by count or duration in bounded memory."""
from __future__ import annotations

import warnings
from collections import Counter
from typing import Iterable, Iterator

import numpy as np

from ._timeorder import NO_TIME, OrderGuard, count_disorder, filter_array, first_backward
from .errors import TimeOrderError
from .events import EVENT_DTYPE, concat_events
from .formats.base import Reader
from .recording import IMU_DTYPE, TRIGGER_DTYPE, Recording

_ORDER_POLICIES = ("drop", "raise", "keep")


class EventStream:
    """An iterator of event chunks whose times never go backwards.

    Parameters
    ----------
    reader: the format reader (or use ``EventStream.from_array`` / ``from_chunks``).
    chunk_events: yield chunks of exactly this many events (the last may be shorter).
    chunk_us: yield one chunk per consecutive window of this many microseconds (empty windows included).
    start_us, end_us: keep events with ``start_us <= t < end_us``.
    on_disorder: the time-order policy (encoders/_timeorder.py). ``"drop"`` (default): an isolated event
        whose time the following events do not confirm (a glitch, forward or backward) is dropped alone and
        counted in ``skipped["time_glitch"]``; a backward step that the following events confirm (a clock
        reset) is kept, listed in ``meta["time_resets"]`` and warned about. ``"raise"``: ``TimeOrderError`` at
        the first backward step. ``"keep"``: events as the reader decoded them.
    """

    def __init__(self, reader: Reader, chunk_events: int | None = None, chunk_us: int | None = None,
                 start_us: int | None = None, end_us: int | None = None, on_disorder: str = "drop"):
        if chunk_events is not None and chunk_us is not None:
            raise ValueError("give chunk_events or chunk_us, not both")
        if chunk_events is not None and chunk_events <= 0:
            raise ValueError("chunk_events must be positive")
        if chunk_us is not None and chunk_us <= 0:
            raise ValueError("chunk_us must be positive")
        if on_disorder not in _ORDER_POLICIES:
            raise ValueError(f"on_disorder must be one of {_ORDER_POLICIES}")
        self.reader = reader
        self.chunk_events = chunk_events
        self.chunk_us = chunk_us
        self.start_us = start_us
        self.end_us = end_us
        self.on_disorder = on_disorder

    # -- what the file says about itself -------------------------------------------------------
    @property
    def path(self):
        return self.reader.path

    @property
    def format(self) -> str:
        """The reader's name: what ``format=`` / ``--format`` accepts and ``snn info`` prints."""
        return self.reader.name

    @property
    def encoding(self):
        """The encoding inside the format where it has several (``evt3.0`` for a Prophesee RAW file), else None."""
        return self.reader.variant

    @property
    def width(self):
        return self.reader.width

    @property
    def height(self):
        return self.reader.height

    @property
    def camera(self):
        return self.reader.camera

    @property
    def serial(self):
        return self.reader.serial

    @property
    def meta(self) -> dict:
        return self.reader.meta

    @property
    def skipped(self) -> Counter:
        return self.reader.skipped

    @property
    def imu(self) -> np.ndarray:
        """IMU samples met so far (all of them once the stream has been iterated to its end)."""
        return _joined(self.reader.imu, IMU_DTYPE)

    @property
    def frames(self) -> list:
        return list(self.reader.frames)

    @property
    def triggers(self) -> np.ndarray:
        return _joined(self.reader.triggers, TRIGGER_DTYPE)

    # -- construction from memory ----------------------------------------------------------------
    @classmethod
    def from_array(cls, events: np.ndarray, width=None, height=None, format="memory", **kw) -> "EventStream":
        return cls(_MemoryReader([events], width, height, format), **kw)

    @classmethod
    def from_chunks(cls, chunks: Iterable[np.ndarray], width=None, height=None, format="memory",
                    **kw) -> "EventStream":
        """Wrap any iterable of event arrays (e.g. a simulator's output). Iterable only once if it is an iterator."""
        return cls(_MemoryReader(chunks, width, height, format), **kw)

    @classmethod
    def from_recording(cls, rec: Recording, **kw) -> "EventStream":
        r = _MemoryReader([rec.events], rec.width, rec.height, rec.format)
        r.camera, r.serial, r.meta = rec.camera, rec.serial, dict(rec.meta)
        r._extras = ([rec.imu], list(rec.frames), [rec.triggers])
        return cls(r, **kw)

    # -- re-configuration --------------------------------------------------------------------------
    def _with(self, **changes) -> "EventStream":
        args = dict(chunk_events=self.chunk_events, chunk_us=self.chunk_us, start_us=self.start_us,
                    end_us=self.end_us, on_disorder=self.on_disorder)
        args.update(changes)
        return EventStream(self.reader, **args)

    def by_count(self, n: int) -> "EventStream":
        return self._with(chunk_events=n, chunk_us=None)

    def by_time(self, us: int) -> "EventStream":
        return self._with(chunk_us=us, chunk_events=None)

    def between(self, start_us=None, end_us=None) -> "EventStream":
        return self._with(start_us=start_us, end_us=end_us)

    def seek(self, t_us: int) -> "EventStream":
        """Make the next iteration start at the first event with ``t >= t_us`` (fast where the format has an
        index or sorted fixed-size records; otherwise by scanning)."""
        self.start_us = t_us
        return self

    # -- iteration ------------------------------------------------------------------------------------
    def _start_pass(self):
        self.reader.reset_extras()
        for k in ("time_glitch", "time_backwards"):
            self.reader.skipped.pop(k, None)
        self.reader.meta.pop("time_resets", None)
        self.reader.meta.pop("time_reset_count", None)

    def _ordered(self):
        """The reader's blocks under the time-order policy (encoders/_timeorder.py); each block comes out
        time-ordered, and the only backward steps left between blocks are confirmed resets."""
        policy = self.on_disorder
        guard = OrderGuard(hold=self.reader.hold_tail) if policy == "drop" else None
        last = NO_TIME
        start = self.start_us
        for b in self.reader.blocks(start if self.reader.seekable else None):
            if b.dtype != EVENT_DTYPE:
                raise TypeError(f"{self.reader.name} reader yielded dtype {b.dtype}")
            if not len(b):
                continue
            if guard is not None:
                yield from guard.feed(b)
            elif policy == "raise":
                i = first_backward(b["t"], last)
                if i >= 0:
                    prev = last if i == 0 else int(b["t"][i - 1])
                    raise TimeOrderError(f"event time goes backwards ({int(b['t'][i])} us after {prev} us)",
                                         self.reader.path)
                last = int(b["t"][-1])
                yield b
            else:
                yield b
        if guard is not None:
            yield from guard.finish()
            self._report(guard.glitches, guard.reset_list(), guard.n_resets)

    def _report(self, glitches, resets, n_resets):
        """Count and warn about what the policy did (one line each)."""
        if glitches:
            self.reader.skipped["time_glitch"] += glitches
            warnings.warn(f"{self.reader.path}: dropped {glitches} event(s) whose time did not fit the events "
                          "around them (isolated time glitches; skipped['time_glitch'])", stacklevel=4)
        if n_resets:
            self.reader.meta["time_resets"] = resets          # the first 64, as (time before, time after)
            self.reader.meta["time_reset_count"] = n_resets
            a, b = resets[0]
            warnings.warn(f"{self.reader.path}: time goes back {n_resets} time(s), confirmed by the events after "
                          f"it (a clock reset?), first from {a} us to {b} us; kept (meta['time_resets'])",
                          stacklevel=4)

    def _ordered_blocks(self) -> Iterator[np.ndarray]:
        self._start_pass()
        start, end = self.start_us, self.end_us
        for b in self._ordered():
            t = b["t"]
            if start is not None and t[-1] < start:
                continue
            if start is not None and t[0] < start:
                b = b[np.searchsorted(t, start, "left"):] if self.on_disorder != "keep" else b[t >= start]
                t = b["t"]
            if end is not None and t[-1] >= end:
                b = b[:np.searchsorted(t, end, "left")] if self.on_disorder != "keep" else b[t < end]
                if len(b):
                    yield b
                if self.on_disorder != "keep":
                    return
                continue
            yield b

    def __iter__(self) -> Iterator[np.ndarray]:
        blocks = self._ordered_blocks()
        if self.chunk_events:
            yield from _by_count(blocks, self.chunk_events)
        elif self.chunk_us:
            yield from _by_time(blocks, self.chunk_us, self.start_us)
        else:
            yield from blocks

    def read(self, _detach: bool = False) -> Recording:
        """Everything (within the time range) as one Recording. Readers with a one-array path
        (``Reader.read_all``: decoded straight into one buffer, time order checked by the decoder) skip the
        block machinery when no time range is set."""
        ev = None
        if self.start_us is None and self.end_us is None:
            self._start_pass()
            got = self.reader.read_all()
            if got is not None:
                ev = self._order_array(*got)
        if ev is None:
            ev = concat_events(list(self._ordered_blocks()))
        r = self.reader
        if _detach:   # encoders.read: the reader is closed next, so its dicts pass on uncopied
            meta, skipped = r.meta, r.skipped
        else:
            meta, skipped = dict(r.meta), r.skipped.copy()
        return Recording(events=ev, width=r.width, height=r.height, format=r.name,
                         imu=_joined(r.imu, IMU_DTYPE, not _detach), frames=list(r.frames),
                         triggers=_joined(r.triggers, TRIGGER_DTYPE, not _detach), camera=r.camera, serial=r.serial,
                         meta=meta, skipped=skipped, path=r.path)

    def _order_array(self, ev, backward):
        """The policy applied to a whole array; ``backward`` is the decoder's count of backward steps
        (None: not counted, so count here)."""
        if self.on_disorder == "keep" or not len(ev):
            return ev
        if backward is None:
            backward = count_disorder(ev["t"], NO_TIME)
        if not backward:
            return ev
        if self.on_disorder == "raise":
            i = first_backward(ev["t"], NO_TIME)
            raise TimeOrderError(f"event time goes backwards ({int(ev['t'][i])} us after {int(ev['t'][i - 1])} us)",
                                 self.reader.path)
        out, glitches, resets, n_resets = filter_array(ev)
        self._report(glitches, resets, n_resets)
        return out

    def close(self):
        self.reader.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self):
        return f"<EventStream {self.format} {self.width}x{self.height} {self.reader.path}>"


def _joined(parts, dtype, copy: bool = True) -> np.ndarray:
    """Side-stream arrays joined into one new array (a fresh empty one when there are none: ``np.empty`` is
    several times cheaper than copying a shared empty structured array). ``copy=False``: a single part may
    be passed on as it is (the reader is closed next)."""
    parts = [a for a in parts if len(a)]
    if not parts:
        return np.empty(0, dtype)
    if len(parts) == 1:
        return parts[0].astype(dtype, copy=copy or parts[0].dtype != dtype)
    return np.concatenate(parts).astype(dtype, copy=False)


def _by_count(blocks, n):
    buf, have = [], 0
    for b in blocks:
        while len(b):
            take = min(n - have, len(b))
            buf.append(b[:take])
            have += take
            b = b[take:]
            if have == n:
                yield concat_events(buf)
                buf, have = [], 0
    if have:
        yield concat_events(buf)


def _by_time(blocks, us, origin):
    buf = []
    w0 = origin
    for b in blocks:
        if w0 is None:
            w0 = int(b["t"][0])
        elif b["t"][0] < w0:   # a kept clock reset: close the window, restart the grid at the new time
            if buf:
                yield concat_events(buf)
                buf = []
            w0 = int(b["t"][0])
        while len(b):
            w1 = w0 + us
            if b["t"][-1] < w1:
                buf.append(b)
                break
            k = int(np.searchsorted(b["t"], w1, "left"))
            buf.append(b[:k])
            yield concat_events(buf)
            buf = []
            b = b[k:]
            w0 = w1
    if w0 is not None and buf:
        yield concat_events(buf)


class _MemoryReader(Reader):
    name = "memory"
    hold_tail = False   # chunks from memory or a live source keep their boundaries (and their latency)

    def __init__(self, chunks, width, height, format="memory"):
        super().__init__("<memory>")
        self._chunks = chunks
        self.width, self.height = width, height
        self.name = format
        self._extras = None

    def blocks(self, start_us=None):
        if self._extras is not None:
            self.imu, self.frames, self.triggers = self._extras
        for c in self._chunks:
            yield np.asarray(c)
