"""ATIS ``.bin`` files of N-MNIST and N-Caltech101 (Orchard et al. 2015): 5 bytes per event, no header.

Byte 0: x; byte 1: y; byte 2: bit 7 polarity (1 = ON), bits 6..0 time bits 22..16; bytes 3, 4: time bits
15..8 and 7..0 (microseconds, big-endian within the 23 bits).

Timestamp overflow: the datasets' original loader (``Read_Ndataset.m``, carried on by ``eventvision.py``
and tonic) treats every record with ``y == 240`` as an overflow marker, not an event: it adds 2**13 us to
the time of every later record. This reader does the same (markers counted in ``skipped["atis_overflow"]``)
so times agree with every published decoding of these datasets.

Geometry: 34x34 when the path names N-MNIST (``mnist`` in it, any case; the saccade crops are 34x34);
otherwise max + 1 of x and y over the file (N-Caltech101 samples vary in size); ``width=`` / ``height=``
options override both. Seekable by bisection (records are fixed size, times non-decreasing).
"""
from __future__ import annotations

import os

import numba
import numpy as np

from ..events import EVENT_DTYPE
from . import register_reader, register_writer
from .base import Reader, Writer

OVERFLOW_Y = 240
OVERFLOW_US = 1 << 13
NMNIST_SIZE = 34


@numba.njit(cache=True, nogil=True)
def _unpack(raw, t_offset, out_t, out_x, out_y, out_p):
    """Unpack whole 5-byte records of ``raw``; returns (events written, overflow markers, new offset)."""
    n = raw.shape[0] // 5
    k = 0
    ovf = 0
    for i in range(n):
        j = 5 * i
        y = np.int64(raw[j + 1])
        if y == OVERFLOW_Y:
            t_offset += OVERFLOW_US
            ovf += 1
            continue
        if k >= out_t.shape[0]:
            break
        b2 = np.int64(raw[j + 2])
        out_t[k] = t_offset + (((b2 & 0x7F) << 16) | (np.int64(raw[j + 3]) << 8) | np.int64(raw[j + 4]))
        out_x[k] = raw[j]
        out_y[k] = y
        out_p[k] = b2 >> 7
        k += 1
    return k, ovf, t_offset


@register_reader
class AtisBinReader(Reader):
    description = "an ATIS .bin file (N-MNIST / N-Caltech101)"
    container_keys = frozenset({"geometry_source"})
    name = "atis_bin"
    extensions = (".bin",)
    seekable = True

    def __init__(self, path, **options):
        super().__init__(path, **options)
        size = os.path.getsize(self.path)
        self.n_records = size // 5
        self._tail = size % 5
        self._raw = (np.memmap(self.path, dtype=np.uint8, mode="r", shape=(self.n_records * 5,))
                     if self.n_records else np.empty(0, np.uint8))
        self._rec = self._raw.reshape(-1, 5)
        # overflow markers are rare: keep their record indices so a record's time is known in O(log n)
        ovf = []
        step = 1 << 22
        for i in range(0, self.n_records, step):
            ovf.append(np.flatnonzero(self._rec[i:i + step, 1] == OVERFLOW_Y) + i)
        self._overflows = np.concatenate(ovf) if ovf else np.empty(0, np.int64)
        if "mnist" in os.path.abspath(self.path).lower():
            w = h = NMNIST_SIZE
            self.meta["geometry_source"] = "N-MNIST"
        else:
            w, h = self._max_geometry()
            self.meta["geometry_source"] = "max+1"
        self.width = options.get("width", w)
        self.height = options.get("height", h)
        self.camera = "ATIS"

    def _max_geometry(self):
        mx = my = -1
        step = 1 << 22
        for i in range(0, self.n_records, step):
            r = np.asarray(self._rec[i:i + step])
            keep = r[:, 1] != OVERFLOW_Y
            if keep.any():
                mx = max(mx, int(r[keep, 0].max()))
                my = max(my, int(r[keep, 1].max()))
        return (mx + 1, my + 1) if mx >= 0 else (None, None)

    def _time_of(self, i: int) -> int:
        r = self._rec[i]
        ts = ((int(r[2]) & 0x7F) << 16) | (int(r[3]) << 8) | int(r[4])
        return ts + OVERFLOW_US * int(np.searchsorted(self._overflows, i, "right"))

    def _first_at_or_after(self, t_us: int) -> int:
        lo, hi = 0, self.n_records   # bisection over records (markers share the running time)
        while lo < hi:
            mid = (lo + hi) // 2
            if self._time_of(mid) < t_us:
                lo = mid + 1
            else:
                hi = mid
        return lo

    def blocks(self, start_us=None):
        self.skipped.clear()
        i = 0 if start_us is None else self._first_at_or_after(int(start_us))
        offset = OVERFLOW_US * int(np.searchsorted(self._overflows, i, "left"))
        n = self.block_events
        while i < self.n_records:
            raw = self._raw[5 * i:5 * (i + n)]
            ev = np.empty(raw.shape[0] // 5, EVENT_DTYPE)
            k, ovf, offset = _unpack(raw, offset, ev["t"], ev["x"], ev["y"], ev["p"])
            if ovf:
                self.skipped["atis_overflow"] += int(ovf)
            i += raw.shape[0] // 5
            if k:
                yield ev[:k]
        if self._tail:
            self.skipped.pop("truncated_bytes", None)
            self.cut(self._tail, "file ends inside a 5-byte record", self.n_records * 5)


@register_writer
class AtisBinWriter(Writer):
    """Writes the 5-byte N-MNIST layout: x, y < 256 (y != 240, the overflow marker), times < 2**23 us
    (overflow markers are not written)."""
    name = "atis_bin"
    extensions = (".bin",)

    def __init__(self, path, width, height, meta=None, **options):
        super().__init__(path, width, height, meta, **options)
        self._f = self._open()

    def write_events(self, events):
        ev = np.asarray(events)
        if not len(ev):
            return
        t = ev["t"].astype(np.int64)
        x = ev["x"].astype(np.int64)
        y = ev["y"].astype(np.int64)
        if t.min() < 0 or t.max() >= 1 << 23:
            raise ValueError("ATIS .bin times must lie in 0..2**23-1 us")
        if x.min() < 0 or y.min() < 0 or x.max() > 255 or y.max() > 255 or np.any(y == OVERFLOW_Y):
            raise ValueError("ATIS .bin coordinates must lie in 0..255 with y != 240")
        raw = np.empty((len(ev), 5), np.uint8)
        raw[:, 0] = x
        raw[:, 1] = y
        raw[:, 2] = ((ev["p"].astype(np.int64) & 1) << 7) | (t >> 16)
        raw[:, 3] = (t >> 8) & 0xFF
        raw[:, 4] = t & 0xFF
        self._f.write(raw.tobytes())
