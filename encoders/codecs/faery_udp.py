"""faery's UDP event formats (faery ``udp_encoder.py`` / ``udp_decoder.py``, 0.7), little-endian, packed:

``t64_x16_y16_on8`` (13 bytes, faery's default): uint64 t (us), uint16 x, uint16 y, uint8 on. It is the
byte layout of the project's event record (``EVENT_DTYPE``), so encoding is a view.

``t32_x16_y15_on1`` (8 bytes): uint32 t (us, the low 32 bits), uint16 x, uint16 ``(y << 1) | on``. faery's
encoder masks ``(y << 1) & 0x7FFF``, so only y < 16384 survives; its receiver unwraps t where a datagram
starts more than 2**31 us before the previous one ended. A datagram holds whole events; faery sends 100
per datagram by default.
"""
from __future__ import annotations

import numpy as np

from ..events import EVENT_DTYPE

FORMATS = ("t64_x16_y16_on8", "t32_x16_y15_on1")
T32 = np.dtype([("t", "<u4"), ("x", "<u2"), ("y_on", "<u2")])
RECORD_BYTES = {"t64_x16_y16_on8": 13, "t32_x16_y15_on1": 8}


def encode(events: np.ndarray, format: str = "t64_x16_y16_on8") -> bytes:
    ev = np.ascontiguousarray(events, EVENT_DTYPE)
    if format == "t64_x16_y16_on8":
        if len(ev) and int(ev["t"].min()) < 0:
            raise ValueError("t64_x16_y16_on8 carries unsigned times: t must be >= 0")
        return ev.tobytes()
    if format == "t32_x16_y15_on1":
        if len(ev) and int(ev["y"].max()) >= 1 << 14:
            raise ValueError("t32_x16_y15_on1 (as faery writes it) keeps y < 16384")
        r = np.empty(len(ev), T32)
        r["t"] = (ev["t"] & 0xFFFFFFFF).astype(np.uint32)
        r["x"] = ev["x"]
        r["y_on"] = ((ev["y"].astype(np.uint16) << 1) & 0x7FFF) | (ev["p"] != 0)
        return r.tobytes()
    raise ValueError(f"unknown faery UDP format {format!r} (known: {FORMATS})")


class Decoder:
    """Datagram decoder; ``t32_x16_y15_on1`` times are unwrapped as faery's receiver does. Returns the
    events and the number of trailing bytes that did not make a whole record."""

    def __init__(self, format: str = "t64_x16_y16_on8"):
        if format not in FORMATS:
            raise ValueError(f"unknown faery UDP format {format!r} (known: {FORMATS})")
        self.format = format
        self._offset = 0
        self._previous = 0

    def decode(self, buf) -> tuple[np.ndarray, int]:
        b = np.frombuffer(buf, np.uint8)
        size = RECORD_BYTES[self.format]
        n = b.shape[0] // size
        if self.format == "t64_x16_y16_on8":
            ev = b[:n * size].view(EVENT_DTYPE).copy()
            ev["p"] = ev["p"] != 0
            return ev, b.shape[0] - n * size
        r = b[:n * size].view(T32)
        ev = np.empty(n, EVENT_DTYPE)
        ev["t"] = r["t"].astype(np.int64) + self._offset
        ev["x"] = r["x"]
        ev["y"] = r["y_on"] >> 1
        ev["p"] = r["y_on"] & 1
        if n:
            if self._previous - int(ev["t"][0]) > (1 << 31):
                self._offset += 1 << 32
                ev["t"] += 1 << 32
            self._previous = int(ev["t"][-1])
        return ev, b.shape[0] - n * size
