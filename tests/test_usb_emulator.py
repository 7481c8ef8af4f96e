"""The USB camera pipeline (transport -> decode thread -> ring -> consumer) against the emulated devices:
every recording that fits each camera comes back element by element, every injected fault ends in its
documented behaviour, and configuration reaches the device in libcaer's layout and order. Every wait is
bounded (``_drain`` gives up after a deadline), so a hang fails instead of blocking the suite."""
import struct
import time

import numpy as np
import pytest

import encoders
from conftest import data_file
from hw.usb import biases as B
from hw.usb import discover, open_camera, parse_emulate
from hw.usb import protocol as P
from hw.usb.camera import Camera
from hw.usb.emulator import MODELS, EmulatedDevice, EmulatedTransport, Faults

DEADLINE_S = 30


def _drain(cam, sleep=0.0, timeout=0.2):
    """All chunks until the stream ends; (events, chunks, reads that timed out)."""
    chunks, nones = [], 0
    t0 = time.monotonic()
    while True:
        assert time.monotonic() - t0 < DEADLINE_S, "the camera stream did not end"
        try:
            c = cam.read(timeout)
        except EOFError:
            break
        if c is None:
            nones += 1
            continue
        chunks.append(c)
        if sleep:
            time.sleep(sleep)
    ev = encoders.concat_events([c.events for c in chunks])
    return ev, chunks, nones


def _run(model, rel, speed=None, faults=None, **camera_kw):
    t = EmulatedTransport.from_file(data_file(rel), model, speed=speed, faults=faults)
    cam = Camera(t, **camera_kw)
    cam.start()
    ev, chunks, nones = _drain(cam)
    cam.close()
    return ev, t, cam, chunks, nones


RECORDINGS = ["dvs128/walking.aedat", "inivation/davis240c_translboxes_imu.aedat", "inivation/dvxplorer.aedat4",
              "ros/libcaer_cmp_events.mcap", "ecd/excerpt_events.txt", "nmnist/train/1.bin", "prophesee/ncars_td.dat"]


NATIVE = {("DVS128", "dvs128/walking.aedat"), ("DAVIS240", "inivation/davis240c_translboxes_imu.aedat"),
          ("DVXplorer", "inivation/dvxplorer.aedat4"), ("DAVIS346", "ros/libcaer_cmp_events.mcap")}
# every camera with its own recording in the default suite; the whole matrix (also covered word by word,
# faster, by tests/test_codec_inivation_usb.py) with -m slow
PAIRS = [pytest.param(m, r, marks=() if (m, r) in NATIVE else pytest.mark.slow) for m in MODELS for r in RECORDINGS]


@pytest.mark.parametrize("model,rel", PAIRS)
def test_every_recording_through_every_camera(model, rel):
    rec = encoders.read(data_file(rel))
    m = MODELS[model]
    if rec.width > m.width or rec.height > m.height:
        pytest.skip(f"{rel} ({rec.width}x{rec.height}) does not fit the {model}")
    ev, t, cam, chunks, _ = _run(model, rel)
    truth = rec.events.copy()
    truth["t"] -= t.dev.t0_us
    assert np.array_equal(ev, truth)
    assert cam.stats.dropped_events == 0 and not cam.stats.unplugged and cam.stats.lost_bytes == 0
    assert t.sent_events == len(truth)
    if model != "DVS128" and len(rec.imu):
        imu = np.concatenate([c.imu for c in chunks])
        assert len(imu) == len(rec.imu[rec.imu["t"] >= t.dev.t0_us])


def test_recorded_pace():
    """At speed 4 the 9.24 s DVS128 recording takes about 2.3 s and arrives in many early packets."""
    t = EmulatedTransport.from_file(data_file("dvs128/walking.aedat"), "DVS128", speed=4.0)
    cam = Camera(t)
    t0 = time.monotonic()
    cam.start()
    ev, chunks, _ = _drain(cam)
    wall = time.monotonic() - t0
    cam.close()
    assert len(ev) == 70304 and cam.stats.usb_packets > 500
    assert wall > 9.24 / 4 * 0.9          # not faster than the pace (an upper bound would be a timing assert)
    arrivals = np.concatenate([c.packets["arrival_ns"] for c in chunks])
    assert np.all(np.diff(arrivals) >= 0)


def test_short_and_torn_packets_lose_nothing():
    ev, t, cam, _, _ = _run("DAVIS346", "ros/libcaer_cmp_events.mcap", faults=Faults(short_packets=True))
    assert np.array_equal(ev, t.dev.truth()) and cam.stats.lost_bytes == 0
    assert cam.stats.usb_packets > t.dev.model.width   # many more transfers than full ones


def test_timestamp_reset_mid_stream_is_resynchronised():
    at = 400_000
    ev, t, cam, chunks, _ = _run("DAVIS346", "ros/libcaer_cmp_events.mcap", faults=Faults(reset_at_us=at))
    truth = t.dev.truth()
    assert np.array_equal(ev, truth)
    assert np.all(np.diff(ev["t"]) >= 0)
    assert cam.stats.decoder["timestamp_resets"] == 2    # start-up and the injected one
    rec = encoders.read(data_file("ros/libcaer_cmp_events.mcap"))
    orig = rec.events["t"] - rec.events["t"][0]
    k = int(np.searchsorted(orig, at))
    assert np.array_equal(np.diff(ev["t"][k:]), np.diff(orig[k:]))   # spacing after the reset is kept
    assert ev["t"][k] == ev["t"][k - 1] + (orig[k] - at)     # last time seen + device time since the reset
    resets = np.concatenate([c.triggers for c in chunks])
    assert (resets["kind"] == 1).sum() == 2


@pytest.mark.parametrize("model,rel", [("DAVIS346", "ros/libcaer_cmp_events.mcap"),
                                       ("DVS128", "dvs128/walking.aedat")])
def test_wrap_storm_keeps_exact_time(model, rel):
    gap = (1 << 31) + 123_456_789       # a 38-minute silence: past the 31-bit counter
    ev, t, cam, _, _ = _run(model, rel, faults=Faults(wrap_storm=(300_000, gap)))
    assert np.array_equal(ev, t.dev.truth())
    assert cam.stats.decoder["big_wraps"] == 1 and cam.stats.decoder["wraps"] > 60_000


def test_stall_times_out_then_resumes():
    ev, t, cam, _, nones = _run("DVXplorer", "inivation/dvxplorer.aedat4", speed=1.0,
                                faults=Faults(stall=(150_000, 0.6)))
    assert np.array_equal(ev, t.dev.truth())
    assert nones >= 2          # read() returned None while the device was silent


def test_unplug_mid_transfer_stops_cleanly():
    ev, t, cam, _, _ = _run("DAVIS346", "ros/libcaer_cmp_events.mcap", speed=2.0,
                            faults=Faults(unplug_at_us=400_000))
    truth = t.dev.truth()
    assert cam.stats.unplugged and cam.ended
    assert 0 < len(ev) < len(truth)
    assert np.array_equal(ev, truth[:len(ev)])            # what came is exact, nothing after the unplug
    assert len(ev) == t.sent_events                       # the host got everything the device sent
    assert len(ev) + t.lost_on_unplug <= int(np.searchsorted(truth["t"], 400_000, "right"))
    with pytest.raises(EOFError, match="unplugged"):
        cam.read(0.1)


def test_slow_consumer_drops_are_counted():
    t = EmulatedTransport.from_file(data_file("ros/libcaer_cmp_events.mcap"), "DAVIS346", speed=2.0)
    cam = Camera(t, ring_events=20_000)
    cam.start()
    ev, chunks, _ = _drain(cam, sleep=0.03)
    cam.close()
    truth = t.dev.truth()
    s = cam.stats
    # the loss lands in the ring, or (when the decode thread is starved, e.g. on a loaded machine) in the
    # device's FIFO first; either way it is counted, never silent
    assert s.dropped_events + s.device_dropped_events > 0
    assert (s.dropped_events > 0) == (s.dropped_packets > 0)
    # every event is delivered or counted: by the ring, or by the device if its FIFO overflowed meanwhile
    assert s.delivered_events == len(ev) and len(ev) + s.dropped_events + s.device_dropped_events == len(truth)
    pos = 0
    for c in (c for c in chunks if len(c.events)):     # whole chunks, exact, in order
        cand = np.flatnonzero(truth[pos:] == c.events[0]) + pos
        hit = [k for k in cand if np.array_equal(truth[k:k + len(c.events)], c.events)]
        assert hit, "a delivered chunk is not a slice of the recording"
        pos = hit[0] + len(c.events)


def test_blocked_usb_thread_makes_the_device_drop_events_never_time():
    """The host stops taking transfers: the device's FIFO overflows, it drops event words (counted, and
    reported through its statistics register), and every delivered event keeps its exact time."""
    rec = encoders.read(data_file("ros/libcaer_cmp_events.mcap"))
    dev = EmulatedDevice("DAVIS346", rec.events, fifo_words=4096)
    t = EmulatedTransport(dev, speed=1.0)
    cam = Camera(t, queue_bytes=16 << 10)
    slow = cam._on_data

    def blocked(buf, arrival):
        if cam.stats.usb_packets == 50:
            time.sleep(0.25)
        slow(buf, arrival)
    cam._on_data = blocked
    cam.start()
    ev, _, _ = _drain(cam)
    cam.stop()
    truth = dev.truth()
    assert dev.dropped_events > 0
    assert cam.stats.device_dropped_events == dev.dropped_events
    assert len(ev) + dev.dropped_events == len(truth)
    keys = lambda a: (a["t"].astype(np.int64) << 20) | (a["x"].astype(np.int64) << 10) | a["y"]  # noqa: E731
    assert np.isin(keys(ev), keys(truth)).all()            # no event moved in time


def test_configuration_layout_and_start_order():
    rec = encoders.read(data_file("ros/libcaer_cmp_events.mcap"))
    dev = EmulatedDevice("DAVIS346", rec.events[:1000])
    log = []
    out = dev.control_out
    dev.control_out = lambda r, v, i, d: (log.append((v, i, struct.unpack(">I", d)[0])), out(r, v, i, d))
    cam = Camera(EmulatedTransport(dev, speed=None))
    assert cam.info.chip == "DAVIS346B" and (cam.info.width, cam.info.height) == (346, 260)
    cam.start()
    _drain(cam)
    cam.close()
    # OnBn = coarse 5, fine 255, enabled, N-type, normal, normal current: 0x5FFF (libcaer CF_N_TYPE(5, 255))
    assert dev.registers[(P.BIAS, 11)] == 0x5FFF
    assert dev.registers[(P.BIAS, 14)] == B.coarse_fine(2, 58, n_type=False) == 0x23AD   # PrBp
    assert dev.registers[(P.BIAS, 35)] == (1 << 4) | (33 << 10)                          # SSP: ref 1, reg 33
    order = [(v, i) for v, i, x in log if x == 1 and (v, i) in P.CONFIG.values()]
    c = P.CONFIG
    seq = [c["mux.run_chip"], c["usb.run"], c["mux.timestamp_run"], c["mux.run"], c["dvs.run"]]
    pos = [order.index(s) for s in seq]
    assert pos == sorted(pos)          # libcaer's start order
    # early packet delay: 8 x 125 us at the FX3's 80 MHz USB clock
    assert dev.registers[c["usb.early_packet_delay"]] == 8 * 125 * 80


def test_dvs128_biases_request():
    rec = encoders.read(data_file("dvs128/walking.aedat"))
    dev = EmulatedDevice("DVS128", rec.events[:100])
    cam = Camera(EmulatedTransport(dev, speed=None))
    cam.start()
    _drain(cam)
    cam.device.set_bias("pr", 1234)
    cam.close()
    payload = dev.registers["biases"]
    vals = [int.from_bytes(payload[3 * i:3 * i + 3], "big") for i in range(12)]
    assert vals[11] == 1234 and vals[0] == 1992 and vals[8] == 209996   # pr (new), cas and diffOn defaults
    with pytest.raises(KeyError, match="no bias"):
        cam.device.set_bias("OnBn", 1)
    with pytest.raises(ValueError, match="24 bits"):
        cam.device.set_bias("pr", 1 << 24)


def test_dvxplorer_presets_reach_the_sensor_registers():
    rec = encoders.read(data_file("inivation/dvxplorer.aedat4"))
    dev = EmulatedDevice("DVXplorer", rec.events[:100])
    cam = Camera(EmulatedTransport(dev, speed=None))
    cam.start(preset="high")
    r = dev.registers
    assert r[(P.DVX_DEVICE_DVS, P.DVX_REG_MODE)] == P.DVX_MODE_STREAM
    _drain(cam)
    cam.close()
    assert r[(P.DVX_DEVICE_DVS, 0x001C)] == 0x05 and r[(P.DVX_DEVICE_DVS, 0x001E)] == 0x03   # ON / OFF currents
    assert r[(P.DVX_DEVICE_DVS, P.DVX_REG_MODE)] == P.DVX_MODE_OFF                           # stopped
    with pytest.raises(KeyError, match="preset"):
        cam.device.apply_preset("nope")


def test_emulated_discovery_and_specs():
    names = {d.extra["emulate"] for d in discover(emulate=True) if d.emulated}
    assert names == set(MODELS)
    kw = parse_emulate("emulate:rec.aedat?model=DAVIS240&speed=inf")
    assert kw == {"path": "rec.aedat", "model": "DAVIS240", "speed": None, "end": "stop"}
    with pytest.raises(ValueError, match="unknown option"):
        parse_emulate("emulate:rec.aedat?colour=red")
    with pytest.raises(ValueError, match="does not fit"):
        EmulatedTransport.from_file(data_file("ros/libcaer_cmp_events.mcap"), "DVS128")
    cam = open_camera(f"emulate:{data_file('nmnist/train/1.bin')}?speed=inf")
    assert cam.info.model == "DVS128"
    cam.start()
    ev, _, _ = _drain(cam)
    cam.close()
    assert len(ev) == 4681


def test_udev_rules_cover_every_model():
    from pathlib import Path
    rules = (Path(P.__file__).parent / "65-mahowald-inivation.rules").read_text()
    lines = [ln for ln in rules.splitlines() if ln and not ln.startswith("#")]
    pids = {ln.split('ATTR{idProduct}=="')[1][:4] for ln in lines}
    assert pids == {f"{pid:04x}" for pid in P.MODELS}
    assert all('ATTR{idVendor}=="152a"' in ln and 'SUBSYSTEM=="usb"' in ln for ln in lines)
