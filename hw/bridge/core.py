"""The bridge's contract: sources yield ``Batch``es, sinks take them, ``run_bridge`` pumps one into the other.

A ``Batch`` is a time-ordered event chunk plus, per transport packet it came in (a USB transfer, a UDP
datagram, a paced slice of a file or simulation), the time of its last event and its arrival
(``time.perf_counter_ns``): latency is measured from there. A source has ``width``, ``height``,
``describe()``, ``stats()`` and ``close()``, and iterates Batches until it ends; a sink has
``write(batch)``, ``flush()`` and ``close() -> dict`` (its report).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from encoders.events import EVENT_DTYPE

PACKET_DTYPE = np.dtype([("t_last", "<i8"), ("arrival_ns", "<i8")])


@dataclass
class Batch:
    events: np.ndarray
    packets: np.ndarray          # PACKET_DTYPE, one row per transport packet, in arrival order

    @classmethod
    def single(cls, events, arrival_ns=None):
        p = np.empty(1, PACKET_DTYPE)
        p[0] = (int(events["t"][-1]) if len(events) else -1, time.perf_counter_ns() if arrival_ns is None
                else arrival_ns)
        return cls(np.ascontiguousarray(events, EVENT_DTYPE), p)


def arrival_of(packets: np.ndarray, t_us: np.ndarray) -> np.ndarray:
    """Arrival (ns) of the packet that carried the input at each time ``t_us``: the first packet whose last
    event is at or after it (packets without events are skipped)."""
    p = packets[packets["t_last"] >= 0]
    if not len(p):
        return np.full(len(t_us), -1, np.int64)
    idx = np.searchsorted(p["t_last"], t_us, "left")
    return p["arrival_ns"][np.minimum(idx, len(p) - 1)]


def run_bridge(source, sinks, duration_s: float | None = None, batch_s: float = 0.0, progress=None,
               stop=None) -> dict:
    """Pump ``source`` into every sink until the source ends, ``duration_s`` passes or ``stop`` (a
    ``threading.Event``) is set. ``batch_s`` > 0 gathers what arrives for that long before writing (the
    frame period of the latency model). ``progress(events, seconds, source_stats)`` is called about every
    0.25 s. Returns the source's and sinks' reports."""
    sinks = list(sinks)
    t0 = time.monotonic()
    last_report = t0
    n = 0
    pending, pending_t0 = [], None
    try:
        if hasattr(source, "start"):
            source.start()
            t0 = last_report = time.monotonic()
        for b in source:
            now = time.monotonic()
            if b is not None and len(b.packets):
                if batch_s > 0:
                    pending.append(b)
                    pending_t0 = pending_t0 or now
                if batch_s <= 0 or now - pending_t0 >= batch_s:
                    out = b if batch_s <= 0 else _join(pending)
                    pending, pending_t0 = [], None
                    for s in sinks:
                        s.write(out)
                    n += len(out.events)
            if progress is not None and now - last_report >= 0.25:
                progress(n, now - t0, source.stats())
                last_report = now
            if (duration_s is not None and now - t0 >= duration_s) or (stop is not None and stop.is_set()):
                break
        if pending:
            out = _join(pending)
            for s in sinks:
                s.write(out)
            n += len(out.events)
    finally:
        source.close()
        reports = [s.close() for s in sinks]
    elapsed = time.monotonic() - t0
    if progress is not None:
        progress(n, elapsed, source.stats())
    return {"events": n, "seconds": elapsed, "source": source.stats(), "sinks": reports}


def _join(batches):
    from encoders.events import concat_events
    return Batch(concat_events([b.events for b in batches]), np.concatenate([b.packets for b in batches]))
