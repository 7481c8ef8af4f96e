"""USB packet timing of a DVS128: events reach the host in packets, not one by one.

The camera's USB controller collects events into a packet and commits it when it holds
``events_per_packet`` events or when ``timeout`` seconds have passed since its first event (an early-packet
timer), whichever comes first; the host has it ``transfer`` seconds after the commit (bus and driver).
So an event reaches the controller between ``transfer`` and ``timeout + transfer`` after its timestamp,
plus the wait for the next control step.

Defaults (chosen, not measured on a device; the thesis does not state them): 128 events (one 512-byte
USB 2.0 bulk packet of 4-byte DVS128 events), a 1 ms timer (one USB frame) and 0.2 ms transfer. With the
sensor's 15 us pixel latency (``encoders.simulator`` preset ``dvs128``) an event is seen 0.2-1.2 ms after
the change that caused it.

``UsbLink`` keeps the state of one camera's link across control steps: ``push(events, labels)`` queues
the events the pixel array emitted, ``deliver(t_us)`` returns those whose packet has reached the host by
``t_us`` (a time-ordered prefix of the queue). The per-event packet assignment is one numba kernel
(``assign_packets``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numba
import numpy as np

from encoders.events import EVENT_DTYPE

NONE = np.int64(-1)
NOT_YET = np.int64(2 ** 62)          # delivery time of an event whose packet is still open

# state vector of a link: index -> meaning
OPEN_T = 0        # timestamp (us) of the open packet's first event, or NONE
OPEN_N = 1        # events in the open packet
OPEN_AT = 2       # queue index of the open packet's first event
PACKETS = 3       # packets committed so far
BY_TIMER = 4      # ... of which by the timer


@dataclass(frozen=True)
class UsbParams:
    """USB packet model (see the module docstring); times in seconds."""
    events_per_packet: int = 128
    timeout: float = 1e-3
    transfer: float = 0.2e-3

    def __post_init__(self):
        if int(self.events_per_packet) < 1 or not self.timeout > 0 or self.transfer < 0:
            raise ValueError(f"bad USB parameters {self}")

    def as_dict(self) -> dict:
        return asdict(self)


@numba.njit(cache=True)
def _commit(deliver, a, b, t_us):
    for k in range(a, b):
        deliver[k] = t_us


@numba.njit(cache=True)
def assign_packets(t, deliver, start, state, per_packet, timeout_us, transfer_us):
    """Packet commits for the queued events ``t[start:]`` (time-ordered, us): their delivery times go
    into ``deliver`` (``NOT_YET`` while their packet is open); ``state`` (see the constants) carries the
    open packet from call to call."""
    for i in range(start, t.shape[0]):
        if state[OPEN_T] != NONE and t[i] >= state[OPEN_T] + timeout_us:     # the timer fired before i
            _commit(deliver, state[OPEN_AT], i, state[OPEN_T] + timeout_us + transfer_us)
            state[OPEN_T] = NONE
            state[PACKETS] += 1
            state[BY_TIMER] += 1
        if state[OPEN_T] == NONE:
            state[OPEN_T] = t[i]
            state[OPEN_N] = 0
            state[OPEN_AT] = i
        deliver[i] = NOT_YET
        state[OPEN_N] += 1
        if state[OPEN_N] >= per_packet:                                     # full: committed at once
            _commit(deliver, state[OPEN_AT], i + 1, t[i] + transfer_us)
            state[OPEN_T] = NONE
            state[PACKETS] += 1


@numba.njit(cache=True)
def expire(deliver, n, state, t_now, timeout_us, transfer_us):
    """Commit the open packet if its timer has fired by ``t_now`` (us)."""
    if state[OPEN_T] != NONE and state[OPEN_T] + timeout_us <= t_now:
        _commit(deliver, state[OPEN_AT], n, state[OPEN_T] + timeout_us + transfer_us)
        state[OPEN_T] = NONE
        state[PACKETS] += 1
        state[BY_TIMER] += 1


class UsbLink:
    """One camera's USB link (see the module docstring)."""

    def __init__(self, params: UsbParams | None = None):
        self.params = params or UsbParams()
        self._per = int(self.params.events_per_packet)
        self._timeout = int(round(self.params.timeout * 1e6))
        self._transfer = int(round(self.params.transfer * 1e6))
        self.reset()

    def reset(self) -> None:
        self.state = np.zeros(5, np.int64)
        self.state[OPEN_T] = NONE
        self._ev = np.empty(0, EVENT_DTYPE)
        self._lab = np.empty(0, np.bool_)
        self._deliver = np.empty(0, np.int64)

    @property
    def queued(self) -> int:
        """Events emitted but not yet delivered."""
        return len(self._ev)

    @property
    def packets(self) -> int:
        return int(self.state[PACKETS])

    def push(self, events: np.ndarray, labels: np.ndarray | None = None) -> None:
        """Queue time-ordered events (after the queue's) with optional per-event bool labels."""
        if not len(events):
            return
        start = len(self._ev)
        lab = np.zeros(len(events), np.bool_) if labels is None else np.asarray(labels, np.bool_)
        if start:
            self._ev = np.concatenate([self._ev, events])
            self._lab = np.concatenate([self._lab, lab])
            self._deliver = np.concatenate([self._deliver, np.empty(len(events), np.int64)])
        else:
            self._ev, self._lab = events, lab
            self._deliver = np.empty(len(events), np.int64)
        assign_packets(self._ev["t"], self._deliver, start, self.state, self._per, self._timeout, self._transfer)

    def deliver(self, t_us: int):
        """(events, labels) whose packets the host has by ``t_us``."""
        n = len(self._ev)
        expire(self._deliver, n, self.state, int(t_us), self._timeout, self._transfer)
        if not n:
            return self._ev, self._lab
        cut = int(np.searchsorted(self._deliver, int(t_us), side="right"))
        out, lab = self._ev[:cut], self._lab[:cut]
        if cut:
            self._ev, self._lab, self._deliver = self._ev[cut:], self._lab[cut:], self._deliver[cut:]
            if self.state[OPEN_T] != NONE:
                self.state[OPEN_AT] -= cut
        return out, lab


__all__ = ["UsbParams", "UsbLink", "assign_packets"]
