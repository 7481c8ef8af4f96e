"""SpiNNaker SPIF events: 32-bit little-endian words, as SPIF's ``spiffer`` forwards them from UDP to the
board (SpiNNakerManchester/spif, ``spiffer/README.md``)::

    [31] timestamp flag: 1 = no timestamp (the only form ``spiffer`` produces from a camera)
    [30:16] x (15 bits)   [15] polarity (1 = ON)   [14:0] y (15 bits)

``spiffer`` listens on UDP port 3333 (pipe 0) and 3334 (pipe 1) and passes each datagram on as is; a
datagram carries at most ``MAX_DATAGRAM_BYTES`` (512, 128 events). The words carry no time: a receiver
stamps events with their arrival time.
"""
from __future__ import annotations

import numpy as np

from ..events import EVENT_DTYPE

PORT_PIPE0, PORT_PIPE1 = 3333, 3334
MAX_DATAGRAM_BYTES = 512
NO_TIMESTAMP = np.uint32(1 << 31)
MAX_COORD = (1 << 15) - 1


def encode(events: np.ndarray) -> np.ndarray:
    """uint32 SPIF words (no-timestamp flag set) of an event array."""
    ev = np.asarray(events, EVENT_DTYPE)
    if len(ev) and (int(ev["x"].max()) > MAX_COORD or int(ev["y"].max()) > MAX_COORD):
        raise ValueError("SPIF words hold x, y < 32768")
    return (NO_TIMESTAMP | (ev["x"].astype(np.uint32) << 16) | ((ev["p"] != 0).astype(np.uint32) << 15)
            | ev["y"].astype(np.uint32)).astype("<u4")


def decode(buf, t_us) -> tuple[np.ndarray, int, int]:
    """Events of a datagram, all stamped ``t_us`` (int or per-word array); returns (events, words whose
    timestamp flag was clear, trailing bytes). Words with the flag clear are decoded the same way (their
    timestamp form is not defined for UDP) and counted."""
    b = np.frombuffer(buf, np.uint8)
    n = b.shape[0] // 4
    w = b[:4 * n].view("<u4")
    ev = np.empty(n, EVENT_DTYPE)
    ev["t"] = t_us
    ev["x"] = (w >> 16) & MAX_COORD
    ev["y"] = w & MAX_COORD
    ev["p"] = (w >> 15) & 1
    return ev, int(n - np.count_nonzero(w & NO_TIMESTAMP)), b.shape[0] - 4 * n
