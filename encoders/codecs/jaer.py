"""jAER raw address-events: 32-bit addresses with 32-bit microsecond timestamps, big-endian on the wire.

The layout of AEDAT 2.0 records (``encoders/formats/aedat2.py``) and of jAER's AEUnicast datagrams
(``hw/bridge/udp.py``). Address conventions (jAER's extractors; see docs/formats-inivation.md):

* DVS128 (family 0): bit 0 polarity with **0 = ON**, bits 1-7 x, bits 8-14 y, bit 15 external sync.
  In top-left coordinates both axes are inverted: ``x = 127 - raw_x``, ``y = 127 - raw_y``.
* DAVIS (family 1): bit 31 = 0 for DVS; y bits 22-30 (bottom-left: ``y = height - 1 - raw_y``), x bits
  12-21 mirrored as jAER's DavisEventExtractor reads them (``x = width - 1 - raw_x``; APS samples keep raw
  x), polarity bit 11 (1 = ON), bit 10 external-input special event.

``decode_kernel`` is the one decoder of these words (unwrapping the 32-bit time); ``encode_addresses`` its
inverse for polarity events, and ``encode_records`` packs (address, timestamp) pairs big-endian.
"""
from __future__ import annotations

import numba
import numpy as np

from ..events import EVENT_DTYPE

DVS128, DAVIS = 0, 1
FAMILIES = {"DVS128": DVS128, "DAVIS": DAVIS}
RECORD = np.dtype([("addr", ">u4"), ("t", ">u4")])


@numba.njit(cache=True, nogil=True)
def _bswap(v):
    return ((v & 0xFF) << 24) | ((v & 0xFF00) << 8) | ((v >> 8) & 0xFF00) | ((v >> 24) & 0xFF)


@numba.njit(cache=True, nogil=True)
def decode_kernel(words, family, width, height, ev, other_a, other_t, state, counts):
    """One pass over big-endian (address, timestamp) records: unwrap time, write polarity events to
    ``ev`` (top-left origin), pass every other word (special / IMU / APS) on in ``other_a/t``.
    family 0 = DVS128, 1 = DAVIS. Returns (events, other words)."""
    n = min(words.shape[0] // 2, ev.shape[0], other_a.shape[0])
    last, offset, have = state[0], state[1], state[2]
    ne = 0
    no = 0
    for i in range(n):
        a = np.int64(_bswap(np.int64(words[2 * i])))
        traw = np.int64(_bswap(np.int64(words[2 * i + 1])))
        if have:
            d = traw - last
            if d < -2147483648:      # 32-bit counter wrapped
                offset += 4294967296
                counts[2] += 1
            elif d < 0:
                counts[1] += 1
        last = traw
        have = 1
        t = traw + offset
        if family == 0:
            if (a & 0x8000) != 0 or a >= 65536:
                other_a[no] = a
                other_t[no] = t
                no += 1
                continue
            x = 127 - ((a >> 1) & 0x7F)
            y = 127 - ((a >> 8) & 0x7F)
            p = 1 - (a & 1)
        else:
            if (a >> 31) != 0 or ((a >> 10) & 1) != 0:
                other_a[no] = a
                other_t[no] = t
                no += 1
                continue
            x = width - 1 - ((a >> 12) & 0x3FF)      # jAER's DavisEventExtractor: x = sizeX - 1 - raw x
            y = height - 1 - ((a >> 22) & 0x1FF)     # raw y counts from the bottom
            p = (a >> 11) & 1
        if x < 0 or x >= width or y < 0 or y >= height:
            counts[0] += 1
            continue
        ev[ne].t = t
        ev[ne].x = x
        ev[ne].y = y
        ev[ne].p = p
        ne += 1
    state[0], state[1], state[2] = last, offset, have
    return ne, no


def encode_addresses(events: np.ndarray, family: int, width: int, height: int) -> np.ndarray:
    """uint32 jAER raw addresses of polarity events (top-left coordinates) for a DVS128 or DAVIS chip."""
    ev = np.asarray(events, EVENT_DTYPE)
    x = ev["x"].astype(np.uint32)
    y = ev["y"].astype(np.uint32)
    on = ev["p"] != 0
    if len(ev) and (int(x.max()) >= width or int(y.max()) >= height):
        raise ValueError(f"events must lie inside {width} x {height}")
    if family == DVS128:
        if width > 128 or height > 128:
            raise ValueError("DVS128 addresses hold 128 x 128 pixels")
        return ((127 - y) << 8) | ((127 - x) << 1) | (~on).astype(np.uint32)
    if width > 1024 or height > 512:
        raise ValueError("DAVIS addresses hold x < 1024, y < 512")
    return ((np.uint32(height - 1) - y) << 22) | ((np.uint32(width - 1) - x) << 12) | (on.astype(np.uint32) << 11)


def encode_records(addresses: np.ndarray, t_us: np.ndarray) -> bytes:
    """Big-endian (int32 address, int32 timestamp) pairs; times are taken modulo 2**32 (the reader unwraps)."""
    rec = np.empty(len(addresses), RECORD)
    rec["addr"] = addresses
    rec["t"] = (np.asarray(t_us, np.int64) & 0xFFFFFFFF).astype(np.uint32)
    return rec.tobytes()


class RecordDecoder:
    """Stateful decoder of consecutive big-endian (address, timestamp) byte buffers (time unwrapped across
    buffers). ``decode(buf)`` returns (polarity events, other addresses, their times); ``counts`` =
    [out of range, backward time steps, 32-bit wraps]; trailing bytes of an incomplete record are counted
    in ``truncated_bytes`` and dropped (a datagram always holds whole records)."""

    def __init__(self, family: int, width: int, height: int):
        self.family, self.width, self.height = int(family), int(width), int(height)
        self.state = np.zeros(3, np.int64)
        self.counts = np.zeros(3, np.int64)
        self.truncated_bytes = 0

    def decode(self, buf):
        b = np.frombuffer(buf, np.uint8)
        n = b.shape[0] // 8
        self.truncated_bytes += b.shape[0] - 8 * n
        words = b[:8 * n].view("<u4")
        ev = np.empty(n, EVENT_DTYPE)
        oa = np.empty(n, np.int64)
        ot = np.empty(n, np.int64)
        ne, no = decode_kernel(words, self.family, self.width, self.height, ev, oa, ot, self.state, self.counts)
        return ev[:ne], oa[:no], ot[:no]
