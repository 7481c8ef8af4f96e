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
import sys
import threading
from collections import Counter
from typing import Iterator

import numpy as np

from .. import _atomic
from ..errors import FormatError, TruncatedFileError
from ..events import EVENT_DTYPE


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


MAP_FROM_BYTES = 1 << 20   # whole-file reads decode from a memory map of the file from this size on


def map_file(f, offset: int, nbytes: int) -> np.ndarray:
    """``nbytes`` of open file ``f`` from ``offset`` as a read-only uint8 array over a memory map of the file
    (the map is released when the last view of it goes). Decoding from the map saves the copy a read makes:
    a fifth of a 5 M-event EVT 2.0 read (``benchmarks/bench_io_prophesee.py``). A file cut shorter by another
    process while it is mapped makes the process fail (SIGBUS), as with any memory map (``np.memmap``)."""
    import mmap
    if nbytes <= 0:
        return np.empty(0, np.uint8)
    m = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    return np.frombuffer(m, np.uint8, count=min(nbytes, len(m) - offset), offset=offset)


class EventBuffers:
    """Output arrays of whole-file reads (``Reader.read_all``, hence ``encoders.read``), reused from one read to
    the next once nothing refers to them any more.

    A fresh multi-megabyte array costs its first touch: the kernel maps and zeroes every page as the decoder
    writes it, about as long as the decoding itself (``benchmarks/bench_io_prophesee.py``: ~10 ms of a 25 ms
    read of a 5 M-event file). A loop ``rec = encoders.read(f)`` over a dataset's files frees the previous
    recording's array just after the next one is made, so two blocks alternate and no page is touched twice
    by the kernel. Arrays from here are views of a block kept by this pool (``events.base`` is the block):
    a block is handed out again only when nothing but the pool refers to it (any view of the events, field
    views included, holds a reference to the block), so a recording that is still in use is never
    overwritten. At most ``keep`` blocks are known to the pool (a block it forgets stays valid for whoever
    holds it), each of ``min_bytes`` .. ``max_bytes``: smaller arrays come from malloc's heap, which reuses
    them without new pages; larger ones are not kept. The pool holds at most ``keep * max_bytes`` of free
    memory; ``release()`` gives it back, ``configure(keep=0)`` turns the reuse off."""

    def __init__(self, keep: int = 2, min_bytes: int = 1 << 20, max_bytes: int = 128 << 20):
        self._blocks: list = []
        self._lock = threading.Lock()
        self.configure(keep, min_bytes, max_bytes)

    def configure(self, keep: int | None = None, min_bytes: int | None = None, max_bytes: int | None = None):
        with self._lock:
            if keep is not None:
                self.keep = int(keep)
            if min_bytes is not None:
                self.min_bytes = int(min_bytes)
            if max_bytes is not None:
                self.max_bytes = int(max_bytes)
            self._trim()

    def events(self, n: int) -> np.ndarray:
        """An uninitialised array of ``n`` events (``EVENT_DTYPE``)."""
        nbytes = n * _EVENT_BYTES
        if nbytes < self.min_bytes or nbytes > self.max_bytes or self.keep <= 0:
            return np.empty(n, EVENT_DTYPE)
        blocks = self._blocks
        with self._lock:
            best = -1
            for i in range(len(blocks)):   # the smallest free block with at most ~1/8 of it left over
                size = blocks[i].shape[0]
                if nbytes <= size <= nbytes + nbytes // 7 + _BLOCK_ROUND and \
                        sys.getrefcount(blocks[i]) <= _UNREFERENCED and (best < 0 or size < blocks[best].shape[0]):
                    best = i
            if best < 0:
                blocks.append(np.empty(-(-nbytes // _BLOCK_ROUND) * _BLOCK_ROUND, np.uint8))
                best = len(blocks) - 1
            block = blocks.pop(best)
            blocks.append(block)   # most recently used last
            self._trim()
        return block[:nbytes].view(EVENT_DTYPE)

    def release(self):
        """Forget every block (memory of blocks nobody holds goes back to the system)."""
        with self._lock:
            self._blocks.clear()

    def _trim(self):
        blocks = self._blocks
        while len(blocks) > max(self.keep, 0):   # forget free blocks first, oldest first
            free = [i for i in range(len(blocks)) if sys.getrefcount(blocks[i]) <= _UNREFERENCED]
            blocks.pop(free[0] if free else 0)
        for i in reversed(range(len(blocks))):
            if blocks[i].shape[0] > self.max_bytes or blocks[i].shape[0] < self.min_bytes:
                blocks.pop(i)


_BLOCK_ROUND = 1 << 16
_EVENT_BYTES = EVENT_DTYPE.itemsize
# sys.getrefcount(blocks[i]) of a block that only the pool's list refers to (the list's reference and the call's)
_probe = [object()]
_UNREFERENCED = sys.getrefcount(_probe[0])
del _probe
EVENT_BUFFERS = EventBuffers()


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
