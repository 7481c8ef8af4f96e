"""Pure byte codecs for vendor event encodings (no files, no headers): bytes in, event arrays out, with the
decoder state kept explicitly so a stream can be fed in pieces (file blocks, MCAP messages).

- ``evt3``: Prophesee EVT 3.0 (16-bit words), decoder and encoder.
- ``evt2``: Prophesee EVT 2.0 (32-bit words) and EVT 2.1 (64-bit vectorised words), decoders and encoders.
- ``inivation_usb``: the USB word streams of DVS128, DAVIS and DVXplorer cameras, decoders and encoders.
- ``jaer``: jAER raw address-events (AEDAT 2.0 records, AEUnicast datagrams).
- ``spif``: SpiNNaker SPIF 32-bit event words; ``faery_udp``: faery's two UDP event formats.
"""
from __future__ import annotations

from collections import Counter

import numpy as np

from ..events import EVENT_DTYPE
from ..recording import TRIGGER_DTYPE


def as_byte_array(buf) -> np.ndarray:
    """A read-only uint8 view of ``buf`` (bytes, bytearray, memoryview or a numpy array)."""
    if isinstance(buf, np.ndarray):
        return buf.reshape(-1).view(np.uint8) if buf.dtype != np.uint8 else buf.reshape(-1)
    return np.frombuffer(buf, dtype=np.uint8)


def _new_events(n):
    return np.empty(n, EVENT_DTYPE)


class WordDecoder:
    """Shared driver of a stateful word decoder: splits byte buffers into words, carries an incomplete
    trailing word to the next buffer, and yields bounded chunks. Subclasses set ``word_bytes``,
    ``max_events_per_word`` and ``_run(words, start, ev, trig)``: a kernel that decodes from word ``start``
    until the words or the room in ``ev`` / ``trig`` run out and returns (events, triggers, next word)."""
    word_bytes = 2
    max_events_per_word = 12
    skip_reasons: tuple = ()

    def __init__(self, width: int | None = None, height: int | None = None, chunk_events: int = 1 << 20,
                 time_base: int = 0):
        self.time_base = int(time_base)     # added to every decoded time (the encoder's ``time_base``)
        self.max_x = 65535 if not width else int(width) - 1
        self.max_y = 65535 if not height else int(height) - 1
        self.chunk_events = max(int(chunk_events), 4 * self.max_events_per_word)
        self.skipped: Counter = Counter()
        self.triggers: list = []            # arrays of recording.TRIGGER_DTYPE, in stream order
        self._counts = np.zeros(len(self.skip_reasons), np.int64)
        self._trig = np.empty(4096, TRIGGER_DTYPE)  # scratch; copied out after every kernel call
        self._pending = b""                 # bytes of an incomplete word, waiting for the next buffer
        self.reset()

    def reset(self):
        """Back to the start-of-stream state (counters and triggers are kept)."""
        self._pending = b""

    def _words(self, buf) -> np.ndarray:
        data = as_byte_array(buf)
        if self._pending:
            data = np.concatenate([np.frombuffer(self._pending, np.uint8), data])
            self._pending = b""
        k = self.word_bytes
        usable = (data.shape[0] // k) * k
        if usable != data.shape[0]:
            self._pending = data[usable:].tobytes()
        return data[:usable].view(self._word_dtype)

    def iter_decode_stream(self, buffers):
        """Yield the events of consecutive byte buffers as chunks of ``chunk_events`` (the last one shorter):
        a chunk is filled across buffer boundaries. Each buffer is consumed before the next is asked for,
        so the caller may refill one buffer in place (``readinto``)."""
        room_min = self.max_events_per_word
        ev = None
        filled = 0
        for buf in buffers:
            words = self._words(buf)
            start = 0
            while start < words.shape[0]:
                if ev is None:
                    ev = np.empty(self.chunk_events, EVENT_DTYPE)
                    filled = 0
                ne, nt, nxt = self._run(words, start, ev[filled:], self._trig)
                self._collect(nt, ev, filled, ne)
                if nxt == start and ne == 0:  # cannot happen with the room kept below; never spin
                    raise RuntimeError("word decoder made no progress")
                start = nxt
                filled += ne
                if self.chunk_events - filled < room_min:
                    yield ev[:filled]
                    ev = None
        if ev is not None and filled:
            yield ev[:filled]

    def iter_decode(self, buf):
        """Yield the events of ``buf`` as chunks of at most ``chunk_events`` (state carries over)."""
        yield from self.iter_decode_stream((buf,))

    def decode(self, buf) -> np.ndarray:
        """All events of ``buf`` in one array (state carries over to the next call)."""
        n_bytes = as_byte_array(buf).shape[0] + len(self._pending)
        if n_bytes // self.word_bytes * self.max_events_per_word > 4 * self.chunk_events:   # big: by chunks
            parts = list(self.iter_decode(buf))
            return np.concatenate(parts) if parts else np.empty(0, EVENT_DTYPE)
        words = self._words(buf)
        n = (words.shape[0] // (2 if self.word_bytes == 8 else 1)) * self.max_events_per_word
        ev = np.empty(max(n, 1), EVENT_DTYPE)   # room for the densest possible words: one kernel call
        start = filled = 0
        while start < words.shape[0]:
            ne, nt, start = self._run(words, start, ev[filled:], self._trig)
            self._collect(nt, ev, filled, ne)
            filled += ne
        return ev[:filled] if filled * 2 > ev.shape[0] else ev[:filled].copy()

    backward_steps = None   # decoders that check time order while decoding report their count here

    def decode_all(self, buffers, capacity: int, alloc=None) -> np.ndarray:
        """All events of consecutive byte buffers in one array, decoded straight into it (no chunks to join
        afterwards). Starts with room for ``capacity`` events and grows by half (one copy) only where the
        words hold more events than that; the unused tail of an array that owns its memory is given back
        (``ndarray.resize``, no copy). ``alloc(n)`` makes the arrays (default ``np.empty``; the readers pass
        their reusable buffers, ``encoders.formats.base.EventBuffers``).
        This is the path behind ``encoders.read`` (``benchmarks/bench_io_prophesee.py``, ``read_*`` rows)."""
        room_min = 4 * self.max_events_per_word
        new = alloc or _new_events
        ev = new(max(int(capacity), room_min))
        filled = 0
        for buf in buffers:
            words = self._words(buf)
            start = 0
            while start < words.shape[0]:
                if ev.shape[0] - filled < room_min:
                    grown = new(ev.shape[0] + ev.shape[0] // 2 + room_min)
                    grown[:filled] = ev[:filled]
                    ev = grown
                ne, nt, start = self._run(words, start, ev[filled:], self._trig)
                self._collect(nt, ev, filled, ne)
                filled += ne
        if filled < ev.shape[0] - ev.shape[0] // 8 and ev.flags.owndata:
            try:
                ev.resize(filled, refcheck=True)
            except ValueError:  # another reference to the buffer exists: copy instead
                ev = ev[:filled].copy()
            return ev
        return ev[:filled]

    def finish(self) -> int:
        """End of stream: count the bytes of an incomplete last word (``skipped["truncated_bytes"]``)."""
        n = len(self._pending)
        if n:
            self.skipped["truncated_bytes"] += n
            self._pending = b""
        return n

    def _collect(self, nt, ev, filled, ne):
        if not nt and not self.time_base and not self._counts.any():
            return
        if self.time_base:
            ev["t"][filled:filled + ne] += self.time_base
            self._trig["t"][:nt] += self.time_base
        if nt:
            self.triggers.append(self._trig[:nt].copy())
        for reason, c in zip(self.skip_reasons, self._counts):
            if c:
                self.skipped[reason] += int(c)
        self._counts[:] = 0
