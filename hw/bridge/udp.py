"""UDP event transports: SpiNNaker SPIF words, jAER AEUnicast and faery's formats, out and in.

================  ===========================================  ===============  ===========================
protocol          datagram                                     default port     time
================  ===========================================  ===============  ===========================
``spif``          uint32 LE words ``[31]`` no-timestamp flag,    3333 (pipe 0),   none: the receiver stamps
                  ``[30:16]`` x, ``[15]`` p, ``[14:0]`` y;        3334 (pipe 1)    arrival time (host us)
                  at most 512 bytes (128 events)
``aeunicast``     int32 BE sequence number, then (int32 BE       8991             the sender's us, 32-bit,
                  address, int32 BE timestamp) per event; jAER                     unwrapped
                  raw DVS128 / DAVIS addresses; <= 63000 bytes
``faery``         ``t64_x16_y16_on8`` (13 B) or ``t32_x16_y15_on1``  7777 (ours)     the sender's us
                  (8 B) records, 100 per datagram by default
================  ===========================================  ===============  ===========================

The codecs are pure (``encoders.codecs.spif``, ``encoders.codecs.jaer``, ``encoders.codecs.faery_udp``);
this module adds sockets, datagram sizing, sequence numbers and loss counting. ``UdpSender.send(events)``
splits a chunk into datagrams (optionally paced to ``rate`` events/s); ``UdpReceiver`` runs a thread that
``recv_into``s datagrams into a preallocated buffer and a consumer that decodes them in batches
(``batches()`` yields ``hw.bridge.core.Batch``). Loss: AEUnicast's sequence numbers reveal lost datagrams
(``lost_datagrams``); SPIF and faery carry none, so only the sender's count can tell (the benchmarks do).
"""
from __future__ import annotations

import socket
import struct
import threading
import time
from collections import deque

import numpy as np

from encoders.codecs import faery_udp, jaer, spif
from encoders.events import EVENT_DTYPE, concat_events

from .core import PACKET_DTYPE, Batch

PROTOCOLS = ("spif", "aeunicast", "faery", "faery-t32")
DEFAULT_PORTS = {"spif": spif.PORT_PIPE0, "aeunicast": 8991, "faery": 7777, "faery-t32": 7777}
AEUNICAST_MAX_BYTES = 63000
RCVBUF = 32 << 20


def _family(width, height):
    return (jaer.DVS128, 128, 128) if (width or 0) <= 128 and (height or 0) <= 128 else (jaer.DAVIS, width, height)


class UdpSender:
    """Events -> datagrams of one protocol to (host, port)."""

    def __init__(self, host: str, port: int | None, protocol: str = "spif", width: int | None = None,
                 height: int | None = None, events_per_datagram: int | None = None, rate: float | None = None):
        if protocol not in PROTOCOLS:
            raise ValueError(f"unknown UDP protocol {protocol!r} (known: {PROTOCOLS})")
        self.protocol = protocol
        self.address = (host, int(port if port is not None else DEFAULT_PORTS[protocol]))
        self.width, self.height = width, height
        if protocol == "spif":
            cap = spif.MAX_DATAGRAM_BYTES // 4
        elif protocol == "aeunicast":
            cap = (AEUNICAST_MAX_BYTES - 4) // 8
        else:
            cap = 65000 // faery_udp.RECORD_BYTES[self._faery_format]
        self.per_datagram = min(int(events_per_datagram or (100 if protocol.startswith("faery") else cap)), cap)
        if self.per_datagram <= 0:
            raise ValueError("events_per_datagram must be positive")
        self.rate = rate
        self.sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 8 << 20)
        self.seq = 0
        self.sent_events = 0
        self.sent_datagrams = 0
        self.send_errors = 0
        self._t0 = None
        if protocol == "aeunicast":
            self._family = _family(width, height)

    @property
    def _faery_format(self):
        return "t32_x16_y15_on1" if self.protocol == "faery-t32" else "t64_x16_y16_on8"

    def _payload(self, ev) -> tuple[bytes, int]:
        """(bytes, record size) of a chunk; datagrams are cut at record boundaries."""
        if self.protocol == "spif":
            return spif.encode(ev).tobytes(), 4
        if self.protocol == "aeunicast":
            fam, w, h = self._family
            return jaer.encode_records(jaer.encode_addresses(ev, fam, w, h), ev["t"]), 8
        return faery_udp.encode(ev, self._faery_format), faery_udp.RECORD_BYTES[self._faery_format]

    def send(self, events: np.ndarray):
        ev = np.ascontiguousarray(events, EVENT_DTYPE)
        if not len(ev):
            return
        data, size = self._payload(ev)
        mv = memoryview(data)
        step = self.per_datagram * size
        if self._t0 is None:
            self._t0 = time.perf_counter()
        for pos in range(0, len(data), step):
            part = mv[pos:pos + step]
            if self.protocol == "aeunicast":
                self.seq = self.seq + 1 if self.seq < 0x7FFFFFFF else 0   # jAER: positive, wraps to 0
                part = struct.pack(">i", self.seq) + part
            if self.rate:
                due = self._t0 + (self.sent_events + len(part) // size) / self.rate
                while (d := due - time.perf_counter()) > 0:
                    time.sleep(min(d, 0.001)) if d > 0.0002 else None
            try:
                self.sock.sendto(part, self.address)
            except OSError:   # ENOBUFS and the like: the datagram is lost, count it
                self.send_errors += 1
                continue
            self.sent_datagrams += 1
            self.sent_events += len(mv[pos:pos + step]) // size

    def close(self):
        self.sock.close()


class UdpReceiver:
    """A bound socket and its receive thread; ``batches(timeout)`` decodes what arrived."""

    def __init__(self, host: str, port: int | None, protocol: str = "spif", width: int | None = None,
                 height: int | None = None, buffer_bytes: int = 64 << 20):
        if protocol not in PROTOCOLS:
            raise ValueError(f"unknown UDP protocol {protocol!r} (known: {PROTOCOLS})")
        self.protocol = protocol
        self.width, self.height = width, height
        self.sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        for opt in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
            if opt is None:
                continue
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, opt, RCVBUF)
                break
            except OSError:   # SO_RCVBUFFORCE needs CAP_NET_ADMIN
                continue
        self.sock.bind((host, int(port if port is not None else DEFAULT_PORTS[protocol])))
        self.sock.settimeout(0.05)
        self.address = self.sock.getsockname()
        self._buf = bytearray(buffer_bytes)
        self._mv = memoryview(self._buf)
        self._q: deque = deque()          # (offset, length, arrival_ns)
        self._pos = 0
        self._lock = threading.Lock()
        self._cv = threading.Condition(self._lock)
        self._running = True
        self.datagrams = 0
        self.bytes = 0
        self.overruns = 0                 # datagrams dropped because the consumer fell a whole buffer behind
        self.lost_datagrams = 0           # AEUnicast: gaps in the sequence numbers
        self.flag_clear_words = 0         # SPIF words without the no-timestamp flag
        self.trailing_bytes = 0
        self._seq = None
        fam, w, h = _family(width, height) if protocol == "aeunicast" else (0, 0, 0)
        self._jaer = jaer.RecordDecoder(fam, w or 128, h or 128) if protocol == "aeunicast" else None
        self._faery = faery_udp.Decoder("t32_x16_y15_on1" if protocol == "faery-t32" else "t64_x16_y16_on8") \
            if protocol.startswith("faery") else None
        self._thread = threading.Thread(target=self._recv_loop, name="udp-recv", daemon=True)
        self._thread.start()

    def _recv_loop(self):
        cap, room = len(self._buf), 65536
        scratch = memoryview(bytearray(room))
        while self._running:
            with self._lock:
                pos = self._pos if self._pos + room <= cap else 0
                safe = not self._busy(pos, room)
            try:
                n = self.sock.recv_into(self._mv[pos:pos + room] if safe else scratch, room)
            except socket.timeout:
                continue
            except OSError:
                break
            arrival = time.perf_counter_ns()
            with self._cv:
                if not safe:          # the consumer is a whole buffer behind: this datagram is dropped
                    self.overruns += 1
                    continue
                self._q.append((pos, n, arrival))
                self._pos = pos + n
                self.datagrams += 1
                self.bytes += n
                self._cv.notify()

    def _busy(self, pos, length):
        """Does [pos, pos + length) hold a datagram not decoded yet? Queued data is one arc of the ring,
        from the oldest queued datagram to the write position."""
        if not self._q:
            return False
        start, end = self._q[0][0], self._pos
        if start < end:                                   # [start, end)
            return pos < end and pos + length > start
        return pos < end or pos + length > start          # [start, cap) + [0, end)

    def batches(self, timeout: float = 0.1):
        """Decode every datagram that has arrived (waiting up to ``timeout`` s for one) into one Batch, or None."""
        with self._cv:
            if not self._q:
                self._cv.wait(timeout)
            items = list(self._q)
            self._q.clear()
        if not items:
            return None
        parts = []
        packets = np.empty(len(items), PACKET_DTYPE)
        for k, (pos, n, arrival) in enumerate(items):
            ev = self._decode(self._mv[pos:pos + n], arrival)
            parts.append(ev)
            packets[k] = (int(ev["t"][-1]) if len(ev) else -1, arrival)
        return Batch(concat_events(parts), packets)

    def _decode(self, data, arrival_ns):
        if self.protocol == "spif":
            ev, clear, tail = spif.decode(data, arrival_ns // 1000)
            self.flag_clear_words += clear
            self.trailing_bytes += tail
            return ev
        if self.protocol == "aeunicast":
            if len(data) < 4:
                self.trailing_bytes += len(data)
                return np.empty(0, EVENT_DTYPE)
            seq = struct.unpack_from(">i", data, 0)[0]
            if self._seq is not None:
                gap = (seq - self._seq - 1) % 0x80000000
                if 0 < gap < 1 << 30:
                    self.lost_datagrams += gap
            self._seq = seq
            ev, _, _ = self._jaer.decode(data[4:])
            self.trailing_bytes = self._jaer.truncated_bytes
            return ev
        ev, tail = self._faery.decode(data)
        self.trailing_bytes += tail
        return ev

    def close(self):
        self._running = False
        self._thread.join(1.0)
        self.sock.close()
