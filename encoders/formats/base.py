"""The reader / writer contract every file format implements.

A ``Reader`` parses its header in ``__init__`` (raising ``FormatError`` / ``TruncatedFileError`` with
the byte offset) and yields event arrays in file order from ``blocks()``, in bounded memory. Side
streams (IMU, frames, triggers) go to ``self.imu`` / ``self.frames`` / ``self.triggers`` as they are met.
Recoverable payload damage is skipped and counted in ``self.skipped[reason]``.

``EventStream`` (``encoders/stream.py``) wraps a reader: it re-chunks by count or duration, trims to a
time range, enforces time order, and seeks (through ``blocks(start_us)`` when ``seekable``).
"""
from __future__ import annotations

import os
import threading
from collections import Counter
from typing import Iterator

import numpy as np

from .. import _atomic
from ..errors import FormatError, TruncatedFileError


_SCRATCH = threading.local()
SCRATCH_KEEP = 16 << 20   # a thread keeps read buffers up to this size between files


def scratch_bytes(n: int) -> np.ndarray:
    """A uint8 buffer of ``n`` bytes reused by this thread's reads (its pages are already faulted in: reading
    many files in a row, as a dataset loader does, pays for them once). Valid until this thread's next call."""
    buf = getattr(_SCRATCH, "buf", None)
    if buf is None or buf.shape[0] < n:
        buf = np.empty(max(n, 1 << 16), np.uint8)
        if n <= SCRATCH_KEEP:
            _SCRATCH.buf = buf
    return buf[:n]


class Reader:
    name = "unknown"            # what ``snn info`` reports as the format
    extensions: tuple = ()      # lower-case, with the dot, e.g. (".raw",)
    seekable = False            # True when blocks(start_us) jumps close to start_us (index / bisection)
    block_events = 1 << 20      # preferred block size (events) for decoders that can choose
    hold_tail = True            # block boundaries mean nothing: the time-order policy may hold the last events
                                # of a block back until the next block confirms them (encoders/_timeorder.py)

    def __init__(self, path, **options):
        self.path = os.fspath(path)
        self.options = options
        self.width: int | None = None
        self.height: int | None = None
        self.camera: str | None = None
        self.serial: str | None = None
        self.meta: dict = {}
        self.variant: str | None = None  # e.g. "evt3.0" for a Prophesee RAW file: what ``format`` reports
        self.skipped: Counter = Counter()
        # strict=True: a file cut short raises TruncatedFileError instead of returning its decodable prefix
        self.strict = bool(options.pop("strict", False))
        self.reset_extras()

    def reset_extras(self):
        """Forget side-stream samples (called before each pass over the file)."""
        self.imu: list = []       # arrays of recording.IMU_DTYPE
        self.frames: list = []    # recording.Frame objects
        self.triggers: list = []  # arrays of recording.TRIGGER_DTYPE

    description = "an event file"  # for messages: "a Prophesee RAW file"
    magic: tuple = ()           # byte prefixes that identify the format for certain
    needs_signature = False     # True: picked by extension only when sniff() agrees (shared extensions)
    container_keys: frozenset = frozenset()  # meta keys about the file's layout, not the recording: never
                                             # copied into another file's header as provenance

    @classmethod
    def sniff(cls, head: bytes, path: str) -> bool:
        """True if the first bytes of a file look like this format (used when the extension is ambiguous)."""
        return cls.claims(head)

    @classmethod
    def claims(cls, head: bytes) -> bool:
        """True if the first bytes carry this format's signature for certain (a magic number, a fixed first
        line): then no other extension or ``format=`` is believed."""
        return bool(cls.magic) and head.startswith(cls.magic)

    def blocks(self, start_us: int | None = None) -> Iterator[np.ndarray]:
        raise NotImplementedError

    def read_all(self):
        """Optional one-array path for ``EventStream.read`` without a time range: ``(events, backward)``
        with every event of the file decoded into one preallocated array, and the number of backward time
        steps the decoder met (0: time-ordered; None: not counted). Side streams and skip counts as a full
        pass of ``blocks()`` leaves them. None (the default): use ``blocks()``."""
        return None

    def close(self):
        pass

    # helpers for decoders
    def fail(self, message, offset=None):
        raise FormatError(message, self.path, offset)

    def truncated(self, message, offset=None):
        raise TruncatedFileError(message, self.path, offset)

    def cut(self, nbytes: int, message: str, offset=None):
        """The file ends inside a record / packet: count the ``nbytes`` that cannot be decoded in
        ``skipped["truncated_bytes"]`` (the prefix before them is kept), or raise with ``strict=True``."""
        if self.strict:
            self.truncated(message, offset)
        self.skipped["truncated_bytes"] += int(nbytes)


class Writer:
    """Streaming writer: ``write_events`` may be called many times with time-ordered chunks.

    Writes are atomic (``encoders/_atomic.py``): a subclass opens its output with ``self._open()``, which
    writes ``<path>.partial`` beside the target; ``close()`` calls the subclass's ``_finish()`` (trailers,
    indexes), closes every file opened so and renames each onto its target. Leaving a ``with`` block by an
    exception (or interrupt) calls ``abort()`` instead, which removes the partial files. The target is
    checked when the writer is made: a missing parent folder, a folder as target or a read-only folder are
    one-line ``EventIOError`` s."""
    name = "unknown"
    extensions: tuple = ()

    def __init__(self, path, width: int | None, height: int | None, meta: dict | None = None, **options):
        self.path = os.fspath(path)
        self.width = width
        self.height = height
        self.meta = dict(meta or {})
        self.options = options
        self.unwritten: Counter = Counter()  # side streams this format cannot hold
        self._outputs: list = []             # (target path, open file) written as <target>.partial
        self._closed = False

    def _open(self, path=None, mode="wb", buffering=-1):
        """Open ``<path>.partial`` (default: this writer's path) for writing; renamed onto ``path`` by close()."""
        target = self.path if path is None else os.fspath(path)
        f = _atomic.open_partial(target, mode, buffering)
        self._outputs.append((target, f))
        return f

    def write_events(self, events: np.ndarray):
        raise NotImplementedError

    def write_imu(self, imu: np.ndarray):
        if len(imu):
            self.unwritten["imu"] += len(imu)

    def write_frames(self, frames: list):
        if len(frames):
            self.unwritten["frames"] += len(frames)

    def write_triggers(self, triggers: np.ndarray):
        if len(triggers):
            self.unwritten["triggers"] += len(triggers)

    def _finish(self):
        """Write what the format needs at the end (indexes, trailers, patched headers)."""

    def close(self):
        if self._closed:
            return
        self._closed = True
        try:
            self._finish()
            for _, f in self._outputs:
                f.close()
        except BaseException:
            self._discard()
            raise
        for target, _ in self._outputs:
            _atomic.commit(target)

    def abort(self):
        """Give up: close and remove the partial files (nothing is left under the target names)."""
        if self._closed:
            return
        self._closed = True
        self._discard()

    def _discard(self):
        for target, f in self._outputs:
            try:
                f.close()
            except Exception:  # noqa: BLE001 - already failing; the file is removed next
                pass
            _atomic.discard(target)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
