"""Bridges: UDP wire formats (ours and faery's, on loopback, element by element), the MCAP recorder under
SIGKILL (read back with the ``mcap`` library), the network sink against the engine run directly, the
frame-phase latency model against analytic truth, and the ``snn devices / record / bridge`` commands."""
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import encoders
from conftest import ROOT, data_file
from encoders.codecs import cdr
from encoders.codecs import event_camera_codecs as ecc
from hw.bridge import (Batch, FileSource, McapSink, NetworkSink, SimSource, UdpReceiver, UdpSender,
                       frame_phase_model, open_sink, open_source, run_bridge)

ENV = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _receive(rx, n, timeout=10.0):
    parts, t0 = [], time.monotonic()
    while sum(len(p) for p in parts) < n and time.monotonic() - t0 < timeout:
        b = rx.batches(0.1)
        if b is not None:
            parts.append(b.events)
    return encoders.concat_events(parts)


def _free_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.mark.parametrize("protocol", ["spif", "aeunicast", "faery", "faery-t32"])
def test_udp_round_trip(protocol):
    ev = encoders.read(data_file("inivation/dvxplorer.aedat4")).events.copy()
    ev["t"] -= ev["t"][0] - 5
    rx = UdpReceiver("127.0.0.1", 0, protocol, 320, 240)
    tx = UdpSender("127.0.0.1", rx.address[1], protocol, 320, 240, rate=2e6)
    tx.send(ev)
    got = _receive(rx, len(ev))
    rx.close()
    tx.close()
    if protocol == "spif":   # SPIF carries no time: the receiver stamps arrival (host us)
        assert np.array_equal(got[["x", "y", "p"]], ev[["x", "y", "p"]])
        assert tx.per_datagram == 128 and tx.sent_datagrams == -(-len(ev) // 128)
    else:
        assert np.array_equal(got, ev)
    assert rx.lost_datagrams == 0 and rx.overruns == 0


def test_spif_words_on_the_wire():
    port = _free_port()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.settimeout(5)
    tx = UdpSender("127.0.0.1", port, "spif")
    tx.send(encoders.make_events([1] * 130, np.arange(130), [7] * 130, [1] * 130))
    first = s.recv(4096)
    second = s.recv(4096)
    s.close()
    tx.close()
    assert len(first) == 512 and len(second) == 8          # at most 512 bytes per datagram
    w = struct.unpack("<2I", second)
    assert w == (0x80000000 | (128 << 16) | (1 << 15) | 7, 0x80000000 | (129 << 16) | (1 << 15) | 7)


def test_aeunicast_sequence_gaps_are_counted():
    rx = UdpReceiver("127.0.0.1", 0, "aeunicast", 128, 128)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rec = struct.pack(">II", (3 << 8) | (4 << 1), 100)       # one DVS128 ON event
    for seq in (1, 2, 5, 6):                                  # 3 and 4 lost
        s.sendto(struct.pack(">i", seq) + rec, rx.address)
    got = _receive(rx, 4)
    rx.close()
    s.close()
    assert len(got) == 4 and rx.lost_datagrams == 2
    assert got[0].tolist() == (100, 123, 124, 1)


def test_faery_sends_we_receive_every_event():
    faery = pytest.importorskip("faery")
    path = data_file("inivation/dvxplorer.aedat4")
    ref = encoders.read(path).events
    for fmt, proto in (("t64_x16_y16_on8", "faery"), ("t32_x16_y15_on1", "faery-t32")):
        rx = UdpReceiver("127.0.0.1", 0, proto, 320, 240)
        faery.events_stream_from_file(path).to_udp(("127.0.0.1", rx.address[1]), format=fmt)
        got = _receive(rx, len(ref))
        rx.close()
        want = ref.copy()
        if proto == "faery-t32":
            want["t"] &= 0xFFFFFFFF   # the 32-bit format carries the low bits (no wrap inside 1 s)
        assert np.array_equal(got, want), fmt


def test_we_send_faery_receives_every_event(tmp_path):
    pytest.importorskip("faery")
    ref = encoders.read(data_file("inivation/dvxplorer.aedat4")).events
    port = _free_port()
    out = tmp_path / "faery.npy"
    code = (f"import faery, numpy as np\n"
            f"parts, n = [], 0\n"
            f"for ev in faery.events_stream_from_udp(dimensions=(320, 240), address=('127.0.0.1', {port})):\n"
            f"    parts.append(ev.copy()); n += len(ev)\n"
            f"    if n >= {len(ref)}: break\n"
            f"np.save({str(out)!r}, np.concatenate(parts))\n")
    p = subprocess.Popen([sys.executable, "-c", code], env=ENV)
    try:
        t0 = time.monotonic()                             # faery binds when its iteration starts
        while not _bound(port) and time.monotonic() - t0 < 60 and p.poll() is None:
            time.sleep(0.05)
        tx = UdpSender("127.0.0.1", port, "faery", rate=1e5)   # faery keeps the default 208 KiB socket buffer
        tx.send(ref)
        tx.close()
        p.wait(30)
    finally:
        if p.poll() is None:
            p.kill()
    got = np.load(out)
    assert len(got) == len(ref)
    assert np.array_equal(got["t"].astype(np.int64), ref["t"]) and np.array_equal(got["x"], ref["x"])
    assert np.array_equal(got["y"], ref["y"]) and np.array_equal(got["on"], ref["p"] == 1)


def _bound(port):
    """Is a UDP socket bound to ``port`` (Linux /proc/net/udp)?"""
    try:
        with open("/proc/net/udp") as f:
            return any(line.split()[1].endswith(f":{port:04X}") for line in f.readlines()[1:])
    except OSError:
        time.sleep(2.0)
        return True


def _mcap_events(path):
    """Event messages of a (possibly cut) MCAP file through the ``mcap`` library's stream reader."""
    from mcap.records import Channel, Message, MessageIndex
    from mcap.stream_reader import StreamReader
    evs, n_chunks = [], 0
    with open(path, "rb") as f:
        it = StreamReader(f, skip_magic=False, validate_crcs=True).records
        channels = {}
        while True:
            try:
                r = next(it)
            except StopIteration:
                break
            except Exception:          # the record cut by the kill
                break
            if isinstance(r, Channel):
                channels[r.id] = r
            elif isinstance(r, Message) and channels[r.channel_id].topic == "/event_camera/events":
                p = cdr.decode_event_packet(r.data)
                assert p.encoding == "mono"
                evs.append(ecc.decode_mono(p.events, p.time_base)[0])
            elif isinstance(r, MessageIndex) and channels[r.channel_id].topic == "/event_camera/events":
                n_chunks += 1                  # one message index per channel after every chunk
    return encoders.concat_events(evs), n_chunks


def test_mcap_recorder_killed_loses_at_most_the_last_interval(tmp_path):
    out = tmp_path / "killed.mcap"
    rec_path = data_file("ros/libcaer_cmp_events.mcap")
    p = subprocess.Popen([sys.executable, "-m", "mahowald", "record", "--device",
                          f"emulate:{rec_path}?speed=0.25&end=silent", "--out", str(out), "--flush", "100ms",
                          "--no-progress"], env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    part = tmp_path / "killed.mcap.partial"   # writes are atomic: the name a recording has until it is closed
    try:
        t0 = time.monotonic()       # kill once two chunks are on disk (a cold numba cache can take a while)
        while time.monotonic() - t0 < 240 and p.poll() is None:
            if part.exists() and part.stat().st_size > 0 and _mcap_events(part)[1] >= 2:
                break
            time.sleep(0.2)
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait(10)
    assert p.returncode == -signal.SIGKILL
    assert not out.exists()                   # a killed recorder leaves only the obviously partial name
    out = part
    ev, n_chunks = _mcap_events(out)
    truth = encoders.read(rec_path).events.copy()
    truth["t"] -= truth["t"][0]
    assert n_chunks >= 2 and 0 < len(ev) <= len(truth)    # (all of it if the child was slow to start)
    assert np.array_equal(ev, truth[:len(ev)])            # everything flushed is there, exactly
    with pytest.warns(UserWarning):
        back = encoders.read(out)                         # our reader recovers the same events
    assert np.array_equal(back.events, ev)


def test_network_sink_matches_the_engine_run_directly(tmp_path):
    import snn
    from snn.engines.event import EventEngine
    net = snn.Sequential(snn.SumPool2d(4), snn.LIF(tau=20e-3, r=20e-3, threshold=0.5, refractory=1e-3),
                         input_shape=(2, 180, 240))
    path = tmp_path / "net.h5"
    snn.save(net, path)
    src = FileSource(data_file("ecd/excerpt_events.txt"), speed=None)
    sink = NetworkSink(str(path), latency=True)
    rep = run_bridge(src, [sink])
    ev = encoders.read(data_file("ecd/excerpt_events.txt")).events
    direct = EventEngine(snn.load(path)).run(ev)
    r = rep["sinks"][0]
    assert rep["events"] == len(ev) and r["spikes"] == len(direct) > 0
    lat = r["latency"]
    assert lat["samples"] == len(direct) and lat["unmatched"] == 0 and lat["median_us"] > 0


def test_network_sink_matches_each_spike_to_its_packet(monkeypatch):
    """Every output spike is charged to the first packet whose last event is at or after it, though the sink
    forgets old packets as it goes: with a fake host clock (arrival = 1000 * t_last ns, "now" fixed) each
    latency sample is known from the full packet table and the engine run directly."""
    import snn
    from snn.engines.event import EventEngine
    from hw.bridge import sinks
    net = snn.Sequential(snn.SumPool2d(4), snn.LIF(tau=20e-3, r=20e-3, threshold=0.5, refractory=1e-3),
                         input_shape=(2, 180, 240))
    ev = encoders.read(data_file("ecd/excerpt_events.txt")).events
    now_ns = 10 ** 15

    class Clock:
        @staticmethod
        def perf_counter_ns():
            return now_ns
    monkeypatch.setattr(sinks, "time", Clock)
    sink = NetworkSink(net, latency=True)
    sink.MATCH_WINDOW_US = 100_000                 # a short window, so that the test sees packets forgotten
    cuts = np.searchsorted(ev["t"], np.arange(int(ev["t"][0]), int(ev["t"][-1]) + 2000, 1000))
    t_last = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        if b > a:
            t_last.append(int(ev["t"][b - 1]))
            sink.write(Batch.single(ev[a:b], arrival_ns=1000 * t_last[-1]))
        assert len(sink._packets) <= 150           # old packets are forgotten (0.1 s of 1 ms packets)
    sink.close()
    spikes = EventEngine(net).run(ev)
    t_sp = np.sort(sinks.spike_times_us(spikes))
    t_last = np.array(t_last)
    want = (now_ns - 1000 * t_last[np.searchsorted(t_last, t_sp, "left")]) / 1000.0
    got = np.sort(sink.latency.samples_us)
    assert len(got) == len(want) > 100 and sink.latency.unmatched == 0
    assert np.array_equal(got, np.sort(want))


def test_file_and_simulator_sources():
    src = FileSource(data_file("nmnist/train/1.bin"), speed=None, slice_us=5000)
    got = encoders.concat_events([b.events for b in src if b is not None])
    assert np.array_equal(got, encoders.read(data_file("nmnist/train/1.bin")).events)
    sim = SimSource("edge", speed=None, sensor="dvs128", duration=0.05)
    from encoders import scenes
    want = scenes.get("edge", width=128, height=128, duration=0.05).events(seed=0, sensor="dvs128").read().events
    got = encoders.concat_events([b.events for b in sim if b is not None])
    assert len(got) > 0 and np.array_equal(got, want)


def test_paced_file_source_and_duration():
    src = FileSource(data_file("dvs128/walking.aedat"), speed=1.0)
    t0 = time.monotonic()
    rep = run_bridge(src, [], duration_s=0.4)
    assert time.monotonic() - t0 < 5 and 0 < rep["events"] < 70304     # stopped early, and it was paced


def test_frame_phase_model_recovers_the_delay():
    rng = np.random.default_rng(3)
    dt = 2000.0
    x = rng.normal(700.0, 50.0, 400_000)
    mu, sigma = frame_phase_model(x + rng.uniform(0, dt, len(x)), dt)
    assert abs(mu - 700.0) < 5 and abs(sigma - 50.0) < 5
    assert frame_phase_model(x, 0.0) == pytest.approx((x.mean(), x.std()))


def test_sink_and_source_specs():
    with pytest.raises(ValueError, match="unknown sink"):
        open_sink("tape:out")
    with pytest.raises(ValueError, match="unknown source"):
        open_source("carrier-pigeon")
    with pytest.raises(ValueError, match="unknown UDP format"):
        open_sink("udp://127.0.0.1:9?format=morse")
    s = open_sink("faery-udp://127.0.0.1:9999?format=t32")
    assert s.sender.protocol == "faery-t32" and s.sender.address == ("127.0.0.1", 9999)
    s.close()
    s = open_sink("spif://127.0.0.1")
    assert s.sender.address[1] == 3333
    s.close()


# ------------------------------------------------------------------------------------------------ CLI
def _snn(*args):
    """Run ``snn ARGS`` in process (a subprocess per command would cost seconds of imports each)."""
    import contextlib
    import io
    from types import SimpleNamespace

    from mahowald.cli import main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(list(args))
        except SystemExit as e:          # argparse errors
            rc = e.code
    return SimpleNamespace(returncode=rc, stdout=out.getvalue(), stderr=err.getvalue())


def test_cli_without_a_camera_says_so_in_one_line():
    for args in (["devices"], ["record", "--device", "auto", "--out", "x.mcap"],
                 ["bridge", "--from", "usb", "--to", "mcap:x.mcap"]):
        r = _snn(*args)
        assert r.returncode != 0
        err = r.stderr.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"snn {args[0]}: error:"), r.stderr
        assert "camera" in err[0] or "usb" in err[0].lower()


def test_cli_devices_emulate_record_and_bridge(tmp_path):
    r = _snn("devices", "--emulate")
    assert r.returncode == 0 and r.stdout.count("emulated") == 4
    rec = data_file("nmnist/train/1.bin")
    out = tmp_path / "rec.mcap"
    r = _snn("record", "--device", f"emulate:{rec}?speed=inf", "--out", str(out), "--biases", "default")
    assert r.returncode == 0, r.stderr
    got = encoders.read(out)
    truth = encoders.read(rec).events.copy()
    truth["t"] -= truth["t"][0]
    assert np.array_equal(got.events, truth) and got.camera == "DVS128"
    r = _snn("bridge", "--from", f"file:{rec}", "--to", f"mcap:{tmp_path / 'b.mcap'}", "--speed", "inf")
    assert r.returncode == 0, r.stderr
    assert np.array_equal(encoders.read(tmp_path / "b.mcap").events, encoders.read(rec).events)
    r = _snn("bridge", "--from", f"file:{rec}", "--to", f"mcap:{tmp_path / 'c.mcap'}", "--latency")
    assert r.returncode == 2 and "network sink" in r.stderr
    r = _snn("record", "--device", f"emulate:{rec}", "--out", str(out), "--duration", "5 parsecs")
    assert r.returncode == 2 and "duration" in r.stderr       # argparse's usage line + the error
    r = _snn("record", "--device", f"emulate:{rec}", "--out", str(out), "--biases", "loud")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "preset" in r.stderr
