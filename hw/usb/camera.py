"""A streaming camera: transport -> bounded packet queue -> decode thread -> bounded event ring -> consumer.

::

    cam = Camera(transport)              # a LibusbTransport or an EmulatedTransport
    cam.start()                          # default biases and configuration, the vendor's start sequence
    for chunk in cam:                    # LiveChunk: events, imu, triggers, arrival times
        ...
    cam.stop(); print(cam.stats)

Threads: the transport's event thread completes bulk transfers and puts their bytes in a ``PacketQueue``
(it waits when the queue is full, so raw words are never dropped: see ``hw/usb/ring.py``); one decode
thread takes everything queued, decodes it in one call of the device's numba decoder (which releases the
GIL) and puts the chunk in the ``EventRing``; the consumer reads the ring. A chunk that does not fit the ring
is dropped and counted in ``stats.dropped_events`` / ``stats.dropped_packets``.

Ends: ``stop()`` runs the device's stop sequence, cancels the transfers (data they carry is still
decoded), drains the queue and closes the ring; iteration ends after the last chunk. On unplug the
transport reports the end of its transfers: the queue and ring are drained and closed the same way, iteration
ends, ``stats.unplugged`` is True and ``stats.lost_bytes`` counts the bytes of an incomplete last word.
``read(timeout)`` returns None when no chunk came within ``timeout`` s (a stalled sensor), never blocks
forever, and raises ``StopIteration``-free ``EOFError`` once the stream has ended.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np

from encoders.events import EVENT_DTYPE, concat_events
from encoders.recording import IMU_DTYPE, TRIGGER_DTYPE
from encoders.stream import EventStream

from .protocol import make_device
from .ring import Closed, EventRing, PacketQueue

PACKET_DTYPE = np.dtype([("t_last", "<i8"), ("arrival_ns", "<i8")])


@dataclass
class LiveChunk:
    """Decoded data of one or more USB transfers. ``packets``: per transfer, the time of its last event
    (us; -1 if it held none) and its arrival (``time.perf_counter_ns``): what latency is measured from."""
    events: np.ndarray
    imu: np.ndarray
    triggers: np.ndarray
    packets: np.ndarray

    @property
    def arrival_ns(self) -> int:
        return int(self.packets["arrival_ns"][-1]) if len(self.packets) else 0


@dataclass
class Stats:
    usb_packets: int = 0
    usb_bytes: int = 0
    events: int = 0              # decoded
    delivered_events: int = 0    # handed to the consumer
    imu_samples: int = 0
    triggers: int = 0
    dropped_events: int = 0      # decoded, then dropped because the ring was full
    dropped_packets: int = 0     # chunks dropped for the same reason
    producer_waits: int = 0      # times the USB thread waited for room in the packet queue
    device_dropped_events: int | None = None   # the device's own count (DAVIS / DVXplorer), read at stop
    unplugged: bool = False
    lost_bytes: int = 0          # an incomplete word when the stream ended
    decoder: dict = field(default_factory=dict)
    ring_high_water: int = 0

    def line(self, seconds: float | None = None) -> str:
        rate = f"{self.events / seconds / 1e6:.2f} M ev/s, " if seconds else ""
        return (f"{self.delivered_events:,} events ({rate}{self.usb_packets:,} USB packets), "
                f"dropped {self.dropped_events:,} events / {self.dropped_packets:,} packets")


class Camera:
    def __init__(self, transport, ring_events: int = 8 << 20, queue_bytes: int = 64 << 20,
                 transfers: int | None = None, transfer_size: int | None = None, clock: str = "device"):
        if clock not in ("device", "host"):
            raise ValueError("clock must be 'device' or 'host'")
        self.transport = transport
        self.device = make_device(transport)
        self.model = self.device.model
        self.info = self.device.info()
        self.decoder = self.device.decoder()
        self.transfers = transfers or self.model.transfers
        self.transfer_size = transfer_size or self.model.transfer_size
        self.ring = EventRing(ring_events)
        self.queue = PacketQueue(queue_bytes)
        self.stats = Stats()
        self.clock = clock
        self.origin_us = None            # host wall clock (us since the epoch) at device time 0, clock="host"
        self._stop = threading.Event()
        self._ended = threading.Event()
        self._decode_thread = None
        self._started = False
        self._t_start = None
        self._lock = threading.Lock()

    # -- life cycle -----------------------------------------------------------------------------------
    def start(self, preset: str | None = "default"):
        """Send the default configuration (and the bias ``preset``), then the start sequence."""
        if self._started:
            raise RuntimeError("camera already started")
        self.device.send_default_config()
        if preset not in (None, "default"):
            self.device.apply_preset(preset)
        self._decode_thread = threading.Thread(target=self._decode_loop, name="usb-decode", daemon=True)
        self._decode_thread.start()
        self._t_start = time.monotonic()
        self._started = True
        self.device.start(lambda: self.transport.start_bulk(self.model.endpoint, self.transfers,
                                                            self.transfer_size, self._on_data, self._on_end))

    def stop(self, timeout: float = 5.0):
        """Stop the device and the transfers; the consumer still gets everything decoded."""
        if not self._started or self._stop.is_set():
            return
        if not self.stats.unplugged:
            try:
                self.device.stop()
            except Exception:   # the device may be gone already
                pass
            try:
                self.stats.device_dropped_events = self.device.device_dropped()
            except Exception:
                pass
        self._stop.set()
        self.transport.stop_bulk(timeout)
        self.queue.close()
        if self._decode_thread is not None:
            self._decode_thread.join(timeout)

    def close(self):
        self.stop()
        self.transport.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- transport callbacks (transport event thread) -------------------------------------------------
    def _on_data(self, buf, arrival_ns):
        self.stats.usb_packets += 1
        self.stats.usb_bytes += len(buf)
        self.queue.put((buf, arrival_ns), len(buf), self._stop)

    def _on_end(self, reason):
        if reason == "unplugged":
            self.stats.unplugged = True
        self.queue.close()

    # -- decode thread ------------------------------------------------------------------------------------
    def _decode_loop(self):
        try:
            while True:
                try:
                    items = self.queue.get_all(0.05)
                except Closed:
                    break
                if items:
                    self._decode(items)
            self.stats.producer_waits = self.queue.waits
        finally:
            self.stats.lost_bytes = self.decoder.pending_bytes
            self.stats.decoder = self.decoder.counts
            self.ring.close()
            self._ended.set()

    def _decode(self, items):
        evs, imus, trigs = [], [], []
        packets = np.empty(len(items), PACKET_DTYPE)
        for k, (buf, arrival) in enumerate(items):   # one decoder call per transfer keeps per-packet times
            ev, imu, tr = self.decoder.decode(buf)
            packets[k] = (int(ev["t"][-1]) if len(ev) else -1, arrival)
            evs.append(ev)
            imus.append(imu)
            trigs.append(tr)
        ev = concat_events(evs)
        imu = np.concatenate(imus) if len(imus) > 1 else imus[0]
        tr = np.concatenate(trigs) if len(trigs) > 1 else trigs[0]
        if self.clock == "host" and len(ev):
            if self.origin_us is None:
                self.origin_us = time.time_ns() // 1000 - int(ev["t"][0])
            ev["t"] += self.origin_us
            imu["t"] += self.origin_us
            tr["t"] += self.origin_us
            packets["t_last"][packets["t_last"] >= 0] += self.origin_us
        s = self.stats
        s.events += len(ev)
        s.imu_samples += len(imu)
        s.triggers += len(tr)
        if self.ring.put(LiveChunk(ev, imu, tr, packets), len(ev) + len(imu) + len(tr)):
            s.delivered_events += len(ev)
        s.dropped_events, s.dropped_packets = self.ring.dropped_events, self.ring.dropped_packets
        s.ring_high_water = self.ring.high_water

    # -- consumer ---------------------------------------------------------------------------------------
    def read(self, timeout: float | None = 1.0) -> LiveChunk | None:
        """The next chunk, None after ``timeout`` s without data; ``EOFError`` once the stream has ended."""
        try:
            return self.ring.get(timeout)
        except Closed:
            raise EOFError("camera stream ended" + (" (unplugged)" if self.stats.unplugged else "")) from None

    def __iter__(self):
        while True:
            try:
                c = self.read(0.5)
            except EOFError:
                return
            if c is not None:
                yield c

    @property
    def ended(self) -> bool:
        return self._ended.is_set()

    def stream(self, duration_s: float | None = None) -> EventStream:
        """The events as an ``EventStream`` (for ``encoders.write``), until stopped, unplugged or ``duration_s``."""
        def chunks():
            t0 = time.monotonic()
            for c in self:
                if len(c.events):
                    yield c.events
                if duration_s is not None and time.monotonic() - t0 >= duration_s:
                    break
        s = EventStream.from_chunks(chunks(), self.info.width, self.info.height, format="usb")
        s.reader.camera, s.reader.serial = self.info.model, self.info.serial
        return s

    def elapsed(self) -> float:
        return 0.0 if self._t_start is None else time.monotonic() - self._t_start


def empty_chunk() -> LiveChunk:
    return LiveChunk(np.empty(0, EVENT_DTYPE), np.empty(0, IMU_DTYPE), np.empty(0, TRIGGER_DTYPE),
                     np.empty(0, PACKET_DTYPE))
