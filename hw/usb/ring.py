"""The two bounded queues between a camera's USB transfers and its consumer.

``PacketQueue``: raw transfers from the USB event thread to the decode thread, bounded in bytes. When it is
full the producer waits (a real camera's transfers are then not resubmitted, the FPGA's FIFO fills and the
device drops DVS events itself, as libcaer's default "drop DVS on transfer stall" configures): raw words
are never dropped on the host, so no timestamp word can be lost.

``EventRing``: decoded chunks from the decode thread to the consumer, bounded in events. The decode thread
never waits: a chunk that does not fit is dropped whole and counted (``dropped_events``,
``dropped_packets``), so a slow consumer costs counted data, never a stalled sensor.
"""
from __future__ import annotations

import collections
import threading
import time


class Closed(Exception):
    """The queue was closed and is empty."""


class PacketQueue:
    def __init__(self, capacity_bytes: int = 64 << 20):
        self.capacity = int(capacity_bytes)
        self._q: collections.deque = collections.deque()
        self._bytes = 0
        self._cv = threading.Condition()
        self._closed = False
        self.waits = 0          # times the producer had to wait for room

    def put(self, item, nbytes: int, stop: threading.Event | None = None) -> bool:
        """Append; waits while the queue is over capacity (returns False if closed or ``stop`` is set)."""
        with self._cv:
            waited = False
            while self._bytes + nbytes > self.capacity and self._q and not self._closed:
                if stop is not None and stop.is_set():
                    return False
                waited = True
                self._cv.wait(0.05)
            if waited:
                self.waits += 1
            if self._closed:
                return False
            self._q.append((item, nbytes))
            self._bytes += nbytes
            self._cv.notify_all()
            return True

    def get_all(self, timeout: float) -> list:
        """Everything queued (waiting up to ``timeout`` s for the first item); raises ``Closed`` when closed
        and drained."""
        with self._cv:
            if not self._q:
                if self._closed:
                    raise Closed
                self._cv.wait(timeout)
                if not self._q:
                    if self._closed:
                        raise Closed
                    return []
            items = [it for it, _ in self._q]
            self._q.clear()
            self._bytes = 0
            self._cv.notify_all()
            return items

    def close(self):
        with self._cv:
            self._closed = True
            self._cv.notify_all()

    @property
    def nbytes(self) -> int:
        return self._bytes


class EventRing:
    def __init__(self, capacity_events: int = 8 << 20):
        self.capacity = int(capacity_events)
        self._q: collections.deque = collections.deque()
        self._events = 0
        self._cv = threading.Condition()
        self._closed = False
        self.dropped_events = 0
        self.dropped_packets = 0
        self.high_water = 0

    def put(self, item, n_events: int) -> bool:
        """Append without waiting; a chunk that does not fit is dropped and counted (returns False)."""
        with self._cv:
            if self._closed:
                return False
            if self._events + n_events > self.capacity and self._q:
                self.dropped_events += n_events
                self.dropped_packets += 1
                return False
            self._q.append((item, n_events))
            self._events += n_events
            self.high_water = max(self.high_water, self._events)
            self._cv.notify()
            return True

    def get(self, timeout: float | None = None):
        """The next chunk; None after ``timeout`` s without one; raises ``Closed`` when closed and drained."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cv:
            while not self._q:
                if self._closed:
                    raise Closed
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return None
                self._cv.wait(left if left is not None else 0.1)
            item, n = self._q.popleft()
            self._events -= n
            return item

    def close(self):
        with self._cv:
            self._closed = True
            self._cv.notify_all()

    @property
    def events(self) -> int:
        return self._events
