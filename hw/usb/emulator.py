"""An in-process emulated camera behind the same transport interface as a real one.

::

    from hw.usb.emulator import EmulatedTransport
    from hw.usb.camera import Camera
    t = EmulatedTransport.from_file("../shared/data/inivation/davis240c_translboxes_imu.aedat", "DAVIS240",
                                    speed=1.0)          # recorded pace; speed=None: as fast as possible
    with Camera(t) as cam:
        cam.start()
        for chunk in cam: ...

The recording (events, IMU samples, triggers) is rebased to start at device time 0 and encoded into the
exact word stream of the chosen camera (``encoders.codecs.inivation_usb``), which then plays the device's part:

* **registers**: vendor control transfers are answered like the camera's firmware / FPGA (identity, sizes,
  clocks, logic version; biases and configuration are stored; the DAVIS / DVXplorer MUX statistics report
  the events the device dropped). Streaming starts when the start sequence has run (DVS128: request 0xB3;
  DAVIS: chip, USB, timestamp, MUX and DVS running; DVXplorer: also the sensor in streaming mode).
* **transfers**: the words are released at recorded pace (``speed`` x real time) into bulk transfers of
  the size the host submitted; a transfer completes when full or when its first word has waited the
  early-packet delay (1 ms of device time), as the FPGA does. ``speed=None`` fills every transfer at once.
* **a FIFO** of ``fifo_words`` words (the FPGA's) between the sensor and USB: when the host does not take
  transfers fast enough (its event thread blocked), words pile up; past the FIFO's size the device drops
  *event* words (never timestamp words), counts them, and reports the count in ``dropped_events`` and in
  its MUX statistics register.

Emulated models (``MODELS``): DVS128 (PID 0x8400), DAVIS240 (a DAVIS240C on FX2, PID 0x841B), DAVIS346
(a DAVIS346B on FX3, PID 0x841A), DVXplorer (PID 0x8419).

Faults (``Faults``), each with its documented end:

==================  ===================================================================  =====================
fault               what the device does                                                 the host's outcome
==================  ===================================================================  =====================
``short_packets``   completes transfers early at random lengths, odd byte counts too     words reassembled:
                    (torn words)                                                          no loss
``wrap_storm``      a silence of ``gap_us`` after ``at_us``, one wrap word per 32.768 ms  exact times (the
                    (DVS128: per 16.384 ms), crossing 2**31 us if long enough              ground truth moves)
``reset_at_us``     a timestamp reset: the device clock restarts at 0                     resynchronised:
                                                                                          monotone, counted
``stall``           sends nothing for ``seconds`` once its clock passes ``at_us``          ``read`` times out,
                                                                                          the stream goes on
``unplug_at_us``    fails every transfer (no device) once its clock passes ``at_us``       clean stop,
                                                                                          ``stats.unplugged``
==================  ===================================================================  =====================

A consumer slower than the sensor is the host's fault: it ends in counted drops in the camera's ring
(``Camera.stats.dropped_events``). ``truth()`` gives the events the host should decode (after the faults
that move time), ``sent_events`` what the device actually put on the wire.
"""
from __future__ import annotations

import struct
import threading
import time
from dataclasses import dataclass

import numpy as np

from encoders.codecs import inivation_usb as iu
from encoders.events import EVENT_DTYPE, concat_events
from encoders.recording import IMU_DTYPE, TRIGGER_DTYPE

from . import protocol as P
from .transport import MIN_TRANSFERS, Transport


@dataclass(frozen=True)
class EmulatedModel:
    name: str
    pid: int
    width: int
    height: int
    chip_id: int
    family: str
    firmware: int
    imu_type: int = 1          # libcaer caer_imu_types: 1 InvenSense 6050/6150, 3 Bosch BMI160


MODELS = {
    "DVS128": EmulatedModel("DVS128", 0x8400, 128, 128, -1, "DVS128", 14),
    "DAVIS240": EmulatedModel("DAVIS240", 0x841B, 240, 180, 2, "DAVIS", 4),
    "DAVIS346": EmulatedModel("DAVIS346", 0x841A, 346, 260, 5, "DAVIS", 6),
    "DVXplorer": EmulatedModel("DVXplorer", 0x8419, 320, 240, 20, "DVXplorer", 8, 3),
}
EARLY_PACKET_US = 1000


@dataclass
class Faults:
    short_packets: bool = False
    wrap_storm: tuple | None = None      # (at_us, gap_us)
    reset_at_us: int | None = None
    stall: tuple | None = None           # (at_us, seconds)
    unplug_at_us: int | None = None
    seed: int = 0


def _fit(events, imu, triggers, width, height):
    """Rebase to device time 0; refuse a recording that does not fit the sensor."""
    if len(events) and (int(events["x"].max()) >= width or int(events["y"].max()) >= height):
        raise ValueError(f"the recording ({int(events['x'].max()) + 1}x{int(events['y'].max()) + 1}) does not fit "
                         f"the emulated sensor's {width}x{height}")
    t0 = min([int(a["t"][0]) for a in (events, imu, triggers) if len(a)], default=0)
    out = []
    for a in (events, imu, triggers):
        a = a[a["t"] >= t0].copy()
        a["t"] -= t0
        out.append(a)
    return out, t0


class EmulatedDevice:
    """The camera's side: registers, its word stream and the faults."""

    def __init__(self, model: str, events, imu=None, triggers=None, faults: Faults | None = None,
                 serial: str = "EMU00001", fifo_words: int = 1 << 20):
        if model not in MODELS:
            raise ValueError(f"unknown emulated camera {model!r} (known: {sorted(MODELS)})")
        self.model = MODELS[model]
        self.serial = serial
        self.faults = faults or Faults()
        self.fifo_words = int(fifo_words)
        ev = np.ascontiguousarray(events, EVENT_DTYPE)
        imu = np.empty(0, IMU_DTYPE) if imu is None or self.model.family == "DVS128" else np.asarray(imu, IMU_DTYPE)
        tr = np.empty(0, TRIGGER_DTYPE) if triggers is None else np.asarray(triggers, TRIGGER_DTYPE)
        (ev, imu, tr), self.t0_us = _fit(ev, imu, tr, self.model.width, self.model.height)
        self._truth = self._build(ev, imu, tr)
        self.word_bytes = 4 if self.model.family == "DVS128" else 2
        self.word_time = iu.word_clock(self.stream, self.model.family)
        self.word_events = iu.event_words(self.stream, self.model.family)
        self.registers = self._registers()
        self.dvs128_running = False
        self.dropped_events = 0

    # -- the word stream -------------------------------------------------------------------------------
    def _encode(self, ev, imu, tr, storm=False):
        m = self.model
        if m.family == "DVS128":
            return iu.encode_dvs128(ev, tr)
        enc = iu.encode_dvxplorer if m.family == "DVXplorer" else iu.encode_davis
        return enc(ev, imu, tr, width=m.width, height=m.height, max_wrap_multiplier=1 if storm else 4095)

    def _build(self, ev, imu, tr):
        f = self.faults
        storm = False
        if f.wrap_storm is not None:
            at, gap = (int(v) for v in f.wrap_storm)
            for a in (ev, imu, tr):
                a["t"][a["t"] >= at] += gap
            storm = True
        if f.reset_at_us is None:
            self.stream = self._encode(ev, imu, tr, storm)
            return ev
        at = int(f.reset_at_us)
        parts, truth = [], []
        last = 0
        for lo, hi in ((None, at), (at, None)):
            sel = [((a["t"] >= (lo if lo is not None else 0)) & ((a["t"] < hi) if hi is not None else True))
                   for a in (ev, imu, tr)]
            seg = [a[s].copy() for a, s in zip((ev, imu, tr), sel)]
            if lo is not None:
                for a in seg:
                    a["t"] -= at          # the device clock restarts at the reset
            parts.append(self._encode(*seg, storm))
            out = seg[0].copy()
            if lo is not None:
                out["t"] += last          # the host continues from the last time it saw
            truth.append(out)
            if len(seg[0]):
                last = int(out["t"][-1])
        self.stream = b"".join(parts)
        return concat_events(truth)

    def truth(self) -> np.ndarray:
        """The events the host should decode (device times, after the faults that move time)."""
        return self._truth

    # -- registers ------------------------------------------------------------------------------------
    def _registers(self):
        m = self.model
        r = {}
        if m.family == "DVS128":
            return r
        g = P.CONFIG
        r[g["sysinfo.logic_version"]] = 18
        r[g["sysinfo.logic_patch"]] = 2 if m.family == "DVXplorer" else 1
        r[g["sysinfo.chip_id"]] = m.chip_id
        r[g["sysinfo.is_master"]] = 1
        r[g["sysinfo.logic_clock"]] = 104
        r[g["sysinfo.adc_clock"]] = 64
        r[g["sysinfo.usb_clock"]] = 80 if m.pid == 0x841A else 30
        r[g["sysinfo.clock_deviation"]] = 1000
        r[g["dvs.size_columns"]] = m.width
        r[g["dvs.size_rows"]] = m.height
        r[g["dvs.orientation"]] = 0
        r[g["aps.size_columns"]] = m.width if m.family == "DAVIS" else 0
        r[g["aps.size_rows"]] = m.height if m.family == "DAVIS" else 0
        r[g["imu.type"]] = m.imu_type
        r[g["imu.orientation"]] = 0
        return r

    def control_out(self, request, value, index, data):
        if self.model.family == "DVS128":
            if request == P.REQ_DVS128_START:
                self.dvs128_running = True
            elif request == P.REQ_DVS128_STOP:
                self.dvs128_running = False
            elif request == P.REQ_DVS128_BIASES:
                if len(data) != 36:
                    raise OSError(f"DVS128 bias request needs 36 bytes, got {len(data)}")
                self.registers["biases"] = bytes(data)
            elif request not in (P.REQ_DVS128_RESET_TS, P.REQ_DVS128_RESET_ARRAY, P.REQ_DVS128_TS_MASTER):
                raise OSError(f"DVS128: unknown vendor request 0x{request:02X} (the device stalls)")
            return
        if request != P.REQ_FPGA_CONFIG or len(data) != 4:
            raise OSError(f"{self.model.name}: unsupported control request 0x{request:02X} ({len(data)} bytes)")
        self.registers[(value, index)] = struct.unpack(">I", bytes(data))[0]

    def control_in(self, request, value, index, length):
        if self.model.family == "DVS128" or request != P.REQ_FPGA_CONFIG or length != 4:
            raise OSError(f"{self.model.name}: unsupported control read 0x{request:02X}")
        if (value, index) == P.CONFIG["mux.statistics_dvs_dropped"]:
            return struct.pack(">I", self.dropped_events & 0xFFFFFFFF)
        return struct.pack(">I", self.registers.get((value, index), 0) & 0xFFFFFFFF)

    @property
    def streaming(self) -> bool:
        if self.model.family == "DVS128":
            return self.dvs128_running
        r, g = self.registers, P.CONFIG
        on = all(r.get(g[k], 0) for k in ("usb.run", "mux.run", "mux.timestamp_run", "dvs.run"))
        if self.model.family == "DAVIS":
            return on and bool(r.get(g["mux.run_chip"], 0))
        return on and r.get((P.DVX_DEVICE_DVS, P.DVX_REG_MODE), 0) == P.DVX_MODE_STREAM


class EmulatedTransport(Transport):
    """The transport interface over an ``EmulatedDevice``; ``speed`` 1.0 = recorded pace, None = as fast as
    possible; ``end``: ``"stop"`` ends the transfers once everything is sent (reason ``"finished"``),
    ``"silent"`` keeps them open like a camera looking at a static scene."""
    emulated = True

    def __init__(self, device: EmulatedDevice, speed: float | None = 1.0, end: str = "stop"):
        if speed is not None and speed <= 0:
            raise ValueError("speed must be positive (or None: as fast as possible)")
        if end not in ("stop", "silent"):
            raise ValueError("end must be 'stop' or 'silent'")
        self.dev = device
        self.speed = speed
        self.end = end
        self.vid, self.pid = P.VID, device.model.pid
        self.bcd_device = device.model.firmware
        self.serial = device.serial
        self.bus, self.address = 0, 0
        self._thread = None
        self._stop = threading.Event()
        self._running = False
        self.sent_words = 0
        self.sent_events = 0
        self.lost_on_unplug = 0      # events generated by the device but never delivered (unplug)
        self.transfers_completed = 0
        self._in_flight = 0

    @classmethod
    def from_file(cls, path, model: str | None = None, speed: float | None = 1.0, faults: Faults | None = None,
                  end: str = "stop", **kw) -> "EmulatedTransport":
        import encoders
        rec = encoders.read(path)
        model = model or pick_model(rec.width, rec.height)
        return cls(EmulatedDevice(model, rec.events, rec.imu, rec.triggers, faults, **kw), speed, end)

    # -- control ----------------------------------------------------------------------------------------
    def control_out(self, request, value, index, data=b""):
        self.dev.control_out(request, value, index, data)

    def control_in(self, request, value, index, length):
        return self.dev.control_in(request, value, index, length)

    def clear_halt(self, endpoint):
        pass

    @property
    def in_flight(self) -> int:
        return self._in_flight

    # -- bulk -------------------------------------------------------------------------------------------
    def start_bulk(self, endpoint, transfers, size, on_data, on_end):
        expect = 0x86 if self.dev.model.family == "DVS128" else 0x82
        if endpoint != expect:
            raise OSError(f"{self.dev.model.name} has no bulk IN endpoint 0x{endpoint:02X} (it is 0x{expect:02X})")
        if transfers < MIN_TRANSFERS:
            raise ValueError(f"keep at least {MIN_TRANSFERS} transfers in flight (got {transfers})")
        self._size = int(size) // self.dev.word_bytes * self.dev.word_bytes
        self._in_flight = transfers
        self._on_data, self._on_end = on_data, on_end
        self._running = True
        self._thread = threading.Thread(target=self._run, name="emulated-usb", daemon=True)
        self._thread.start()

    def stop_bulk(self, timeout=2.0):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    def _deliver(self, words: np.ndarray, rng):
        """Hand ``words`` to the host as one or more transfers (random short ones under the fault): read-only
        views of the word stream (never written to afterwards), no copies."""
        b = memoryview(np.ascontiguousarray(words)).cast("B").toreadonly()
        pos = 0
        while pos < len(b):
            n = min(self._size, len(b) - pos)
            if self.dev.faults.short_packets and n > 1:
                n = int(rng.integers(1, n + 1))
            self._on_data(b[pos:pos + n], time.perf_counter_ns())
            self.transfers_completed += 1
            pos += n

    def _run(self):
        """The device's loop. Produced words wait in the FIFO as a view of the word stream (``words[lo:gen]``,
        no copy) until a transfer is full or its first word has waited the early-packet delay; only after an
        overflow (words dropped) does the FIFO become a copy of what survived. At recorded pace the thread
        sleeps until the next transfer is due (full, early-packet deadline, or a fault's time), not per word:
        the emulated device should cost the host little CPU (``benchmarks/bench_live.py``)."""
        d = self.dev
        f = d.faults
        rng = np.random.default_rng(f.seed)
        words = np.frombuffer(d.stream, "<u4" if d.word_bytes == 4 else "<u2")
        wt, we = d.word_time, d.word_events
        n = len(words)
        per_transfer = max(self._size // d.word_bytes, 1)
        gen = 0                     # next word the sensor has not produced yet
        lo = 0                      # first produced word not yet delivered (while kept_w is None)
        kept_w = kept_e = None      # after an overflow: the produced, undelivered words that were kept
        first_wait = None           # device time of the oldest word waiting in the FIFO
        stalled = False
        stall_idx = n if f.stall is None else int(np.searchsorted(wt, f.stall[0], "right"))
        unplug_idx = n if f.unplug_at_us is None else int(np.searchsorted(wt, f.unplug_at_us, "right"))
        reason = "stopped"
        while not d.streaming and not self._stop.is_set():
            time.sleep(0.001)       # the host starts the transfers before the start sequence ends
        t_host0 = time.perf_counter()
        try:
            while not self._stop.is_set():
                now = float("inf") if self.speed is None else (time.perf_counter() - t_host0) * 1e6 * self.speed
                waiting = gen - lo if kept_w is None else len(kept_w)
                if f.unplug_at_us is not None and gen >= unplug_idx and now >= f.unplug_at_us:
                    fifo_e = we[lo:gen] if kept_w is None else kept_e
                    self.lost_on_unplug = int(fifo_e.sum(dtype=np.int64))    # words produced, never delivered
                    reason = "unplugged"
                    break
                if not stalled and gen >= stall_idx and f.stall is not None and not waiting:
                    stalled = True
                    self._stop.wait(float(f.stall[1]))
                    t_host0 += float(f.stall[1]) if self.speed is not None else 0.0
                    continue
                limit = min(unplug_idx, n if stalled else stall_idx)
                # an integer key: a float one would make numpy convert the whole time array on every call
                j = limit if self.speed is None else min(int(wt.searchsorted(int(now), "right")), limit)
                if j > gen:
                    new_w, new_e = words[gen:j], we[gen:j]
                    if self.speed is not None and waiting + len(new_w) > d.fifo_words:
                        room = max(d.fifo_words - waiting, 0)
                        drop = np.zeros(len(new_w), bool)
                        drop[room:] = new_e[room:] > 0          # the FPGA drops events, never time words
                        d.dropped_events += int(new_e[drop].sum(dtype=np.int64))
                        new_w, new_e = new_w[~drop], new_e[~drop]
                        if kept_w is None:
                            kept_w, kept_e = words[lo:gen], we[lo:gen]
                    if kept_w is not None:
                        kept_w, kept_e = np.concatenate([kept_w, new_w]), np.concatenate([kept_e, new_e])
                    if first_wait is None and len(new_w):
                        first_wait = int(wt[gen])
                    gen = j
                    waiting = gen - lo if kept_w is None else len(kept_w)
                done = gen >= n
                early = first_wait is not None and (self.speed is None or now - first_wait >= EARLY_PACKET_US)
                if waiting and (waiting >= per_transfer or early or done):
                    take = waiting if (early or done) else waiting // per_transfer * per_transfer
                    if kept_w is None:
                        self._deliver(words[lo:lo + take], rng)
                        self.sent_events += int(we[lo:lo + take].sum(dtype=np.int64))
                        lo += take
                    else:
                        self._deliver(kept_w[:take], rng)
                        self.sent_events += int(kept_e[:take].sum(dtype=np.int64))
                        kept_w, kept_e = kept_w[take:], kept_e[take:]
                        if not len(kept_w):   # drained: back to a view of the stream
                            kept_w = kept_e = None
                            lo = gen
                    self.sent_words += take
                    first_wait = int(now) if waiting > take else None
                    continue
                if done and not waiting:
                    if self.end == "stop":
                        reason = "finished"
                        break
                    self._stop.wait(0.01)
                    continue
                if self.speed is not None:   # sleep until the next transfer is due (bounded)
                    self._stop.wait(self._sleep(now, gen, waiting, first_wait, limit, per_transfer, t_host0))
        finally:
            self._in_flight = 0
            self._running = False
            self._on_end(reason)

    def _sleep(self, now, gen, waiting, first_wait, limit, per_transfer, t_host0):  # noqa: PLR0913
        """Host seconds until the next thing the device must do: a transfer fills up, the oldest waiting
        word reaches the early-packet delay, or the unplug is due (a stall begins once the FIFO is empty,
        which the early-packet delay brings about). At most 50 ms."""
        d, f = self.dev, self.dev.faults
        wt = d.word_time
        due = float("inf")
        fill = gen + per_transfer - waiting - 1          # the word that completes a transfer
        if fill < limit:
            due = float(wt[fill])
        if first_wait is not None:
            due = min(due, first_wait + EARLY_PACKET_US)
        elif gen < limit:
            due = min(due, float(wt[gen]) + EARLY_PACKET_US)   # the next word, then its early-packet deadline
        if gen >= limit and f.unplug_at_us is not None:   # the unplug holds the next words back
            due = min(due, float(f.unplug_at_us))
        left = due / self.speed / 1e6 + t_host0 - time.perf_counter()
        return min(max(left, 0.0), 0.05)


def pick_model(width, height) -> str:
    """The smallest emulated camera a recording of ``width`` x ``height`` fits."""
    for name in ("DVS128", "DAVIS240", "DVXplorer", "DAVIS346"):
        m = MODELS[name]
        if (width or 0) <= m.width and (height or 0) <= m.height:
            return name
    raise ValueError(f"no emulated camera holds {width}x{height} pixels (largest: DAVIS346, 346x260)")


def emulated_infos():
    """What ``snn devices --emulate`` lists: one entry per emulated model."""
    return [P.DeviceInfo(P.MODELS[m.pid].name, "EMU00001", m.firmware, m.width, m.height,
                         P.CHIPS.get(m.chip_id, m.name), 18 if m.family != "DVS128" else None, emulated=True,
                         extra={"emulate": m.name})
            for m in MODELS.values()]
