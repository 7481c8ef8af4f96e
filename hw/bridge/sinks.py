"""Bridge sinks: a network in the event engine (in process), an MCAP recorder, UDP senders.

``McapSink`` writes ``event_camera_msgs/msg/EventPacket`` messages with the project's MCAP writer
(``encoders.formats.mcap_events``) and flushes a chunk every ``flush_s`` seconds of host time: the
pending events become a packet, the chunk is closed and the file flushed, so a recording killed (even with
SIGKILL) loses at most the last interval; such a file has no summary and is read linearly by
``encoders.read`` (and by the ``mcap`` library's stream reader). Closed normally it is complete and indexed.

``NetworkSink`` feeds a ``snn`` network (an object, or a ``.h5`` file saved with ``snn.save``) in the event
engine and counts its output spikes per population; with ``latency`` it records the end-to-end latency of
every output spike (``hw/bridge/latency.py``). Events outside the network's input are dropped and counted.
Times are fed relative to the first event (the engine's clock starts at 0), and spikes reported back in
the source's time.
"""
from __future__ import annotations

import time

import numpy as np

from encoders.events import EVENT_DTYPE

from .core import Batch, arrival_of
from .latency import LatencyRecorder
from .udp import UdpSender


class McapSink:
    def __init__(self, path, width, height, flush_s: float = 1.0, meta: dict | None = None, **writer_options):
        from encoders.formats.mcap_events import McapWriter
        if flush_s <= 0:
            raise ValueError("flush interval must be positive")
        self.path = str(path)
        self.flush_s = float(flush_s)
        self.w = McapWriter(path, width, height, meta or {}, **writer_options)
        self._held: list = []        # batches gathered between writer calls (one large call is cheaper)
        self._held_n = 0
        self.write_events_every = 1 << 18
        self._last_flush = time.monotonic()
        self.events = 0
        self.flushes = 0
        self.dropped_backwards = 0
        self._last_t = None

    def write(self, batch: Batch):
        ev = batch.events
        if len(ev):
            if self._last_t is not None and int(ev["t"][0]) < self._last_t:   # a device reset seen by UDP
                keep = ev["t"] >= self._last_t
                self.dropped_backwards += int((~keep).sum())
                ev = ev[keep]
            if len(ev):
                self._held.append(ev)
                self._held_n += len(ev)
                self.events += len(ev)
                self._last_t = int(ev["t"][-1])
                if self._held_n >= self.write_events_every:
                    self._write_held()
        if time.monotonic() - self._last_flush >= self.flush_s:
            self.flush()

    def _write_held(self):
        if self._held:
            from encoders.events import concat_events
            self.w.write_events(concat_events(self._held))
            self._held, self._held_n = [], 0

    def flush(self):
        self._write_held()
        self.w.flush()
        self.flushes += 1
        self._last_flush = time.monotonic()

    def close(self) -> dict:
        self._write_held()
        self.w.close()
        return {"sink": "mcap", "path": self.path, "events": self.events, "flushes": self.flushes,
                "dropped_backwards": self.dropped_backwards}


def spike_times_us(spikes) -> np.ndarray:
    """Output spike times in us, for either engine convention (float seconds or integer us)."""
    t = spikes["t"]
    if np.issubdtype(t.dtype, np.floating):
        return np.rint(t * 1e6).astype(np.int64)
    return t.astype(np.int64)


class NetworkSink:
    MATCH_WINDOW_US = 1_000_000   # how far (sensor time) a spike may come out behind an earlier one
    def __init__(self, net, width=None, height=None, mode: str = "exact", dt: float | None = None,
                 record=None, latency: bool = False, batch_s: float = 0.0, keep_packets: int = 1 << 14):
        import snn
        from snn.engines.event import EventEngine
        if isinstance(net, (str, bytes)) or hasattr(net, "__fspath__"):
            self.path = str(net)
            net = snn.load(net)
        else:
            self.path = None
        self.engine = EventEngine(net, mode=mode, dt=dt, record=record)
        shape = tuple(self.engine.input_shape)
        self.in_h, self.in_w = int(shape[-2]), int(shape[-1])
        self.latency = LatencyRecorder(batch_s) if latency else None
        self._packets = np.empty(0, Batch.single(np.empty(0, EVENT_DTYPE)).packets.dtype)
        self._keep = keep_packets
        self._origin = None
        self.events = 0
        self.outside_input = 0
        self.spikes = 0
        self.per_node = {}
        self._warm_up()

    def _warm_up(self):
        """Compile (or load) the engine's kernels now, not on the first live event."""
        ev = np.zeros(1, EVENT_DTYPE)
        self.engine.feed(ev)
        self.engine.flush(1.0)
        self.engine.reset()

    def write(self, batch: Batch):
        ev = batch.events
        if self.latency is not None:   # the packets that later spikes may still be matched to (see _count)
            self._packets = np.concatenate([self._packets, batch.packets]) if len(self._packets) else batch.packets
            if len(self._packets) > self._keep:
                self._packets = self._packets[-self._keep:]
        if not len(ev):
            return
        if self._origin is None:
            self._origin = int(ev["t"][0])
        inside = (ev["x"] < self.in_w) & (ev["y"] < self.in_h)
        if not inside.all():
            self.outside_input += int((~inside).sum())
            ev = ev[inside]
        if not len(ev):
            return
        local = ev.copy()
        local["t"] -= self._origin
        self._count(self.engine.feed(local))
        self.events += len(ev)

    def _count(self, spikes):
        if not len(spikes):
            return
        now = time.perf_counter_ns()
        self.spikes += len(spikes)
        counts = np.bincount(spikes["node"])
        for k in np.flatnonzero(counts):
            name = self.engine.node_names[int(k)]
            self.per_node[name] = self.per_node.get(name, 0) + int(counts[k])
        if self.latency is not None:
            t_us = spike_times_us(spikes) + self._origin
            self.latency.add(now, arrival_of(self._packets, t_us))
            # a packet whose last event is over MATCH_WINDOW_US before this call's earliest spike can match no
            # later spike (arrival_of takes the first packet at or after a spike's time, and spikes come out
            # in time order, give or take the engine's delays): forget those, so that each write concatenates
            # a short array (keep_packets still caps it)
            p = self._packets
            cut = int(t_us.min()) - self.MATCH_WINDOW_US
            k = int(np.argmax(p["t_last"] >= cut)) if len(p) and p["t_last"][-1] >= cut else 0
            if k:
                self._packets = p[k:]

    def flush(self):
        pass

    def close(self) -> dict:
        if self._origin is not None:
            self._count(self.engine.flush())
        out = {"sink": "net", "model": self.path, "events": self.events, "spikes": self.spikes,
               "per_node": self.per_node, "outside_input": self.outside_input}
        if self.latency is not None:
            out["latency"] = self.latency.summary()
        return out


class UdpSink:
    def __init__(self, host, port, protocol, width=None, height=None, events_per_datagram=None, rate=None):
        self.sender = UdpSender(host, port, protocol, width, height, events_per_datagram, rate)

    def write(self, batch: Batch):
        self.sender.send(batch.events)

    def flush(self):
        pass

    def close(self) -> dict:
        s = self.sender
        s.close()
        return {"sink": s.protocol, "address": f"{s.address[0]}:{s.address[1]}", "events": s.sent_events,
                "datagrams": s.sent_datagrams, "send_errors": s.send_errors}
