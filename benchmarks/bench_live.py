"""Live-path benchmarks (JSON lines): emulated camera -> USB decode -> MCAP sink on one core; UDP loopback
throughput and loss; end-to-end latency emulator -> event engine -> spike.

    python benchmarks/bench_live.py [usb|udp|latency|all] [--seconds 1.0]

Input: the shared DAVIS346 ROS bag (571,266 events in 1.0 s), its time axis scaled to each target rate and
tiled to ``--seconds`` (or a seeded synthetic stream when the shared data is absent). The emulator plays it
at recorded pace, so a rate is what the sensor produces in real time; "no drop" means every event reached
the sink (ring and device drop counters both zero). Peers in the same run: the MCAP writer alone on the
same events (what the sink could take without USB and decoding), and the sender's own count for UDP.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import encoders  # noqa: E402
from hw.bridge import McapSink, NetworkSink, UdpReceiver, run_bridge  # noqa: E402
from hw.bridge.sources import UsbSource  # noqa: E402
from hw.usb.camera import Camera  # noqa: E402
from hw.usb.emulator import EmulatedDevice, EmulatedTransport  # noqa: E402

DATA = Path(os.environ.get("MAHOWALD_DATA", ROOT.parent / "shared" / "data"))


def emit(**kw):
    kw["loadavg"] = os.getloadavg()[0]
    print(json.dumps(kw), flush=True)


def base_events():
    p = DATA / "ros" / "libcaer_cmp_events.mcap"
    if p.exists():
        ev = encoders.read(p).events.copy()
        ev["t"] -= ev["t"][0]
        return ev, "ros/libcaer_cmp_events.mcap"
    rng = np.random.default_rng(0)
    n = 500_000
    return encoders.make_events(np.sort(rng.integers(0, 1_000_000, n)), rng.integers(0, 346, n),
                                rng.integers(0, 260, n), rng.integers(0, 2, n)), "synthetic"


def at_rate(ev, rate, seconds):
    """``ev`` time-scaled to ``rate`` events/s and tiled to ``seconds``."""
    span = int(ev["t"][-1]) + 1
    scale = len(ev) / span * 1e6 / rate
    one = ev.copy()
    one["t"] = (ev["t"] * scale).astype(np.int64)
    period = int(span * scale) + 1
    reps = max(1, int(np.ceil(seconds * 1e6 / period)))
    parts = []
    for k in range(reps):
        p = one.copy()
        p["t"] += k * period
        parts.append(p)
    out = encoders.concat_events(parts)
    return out[out["t"] < seconds * 1e6]


def pin_one_core():
    try:
        cpu = sorted(os.sched_getaffinity(0))[-1]
        os.sched_setaffinity(0, {cpu})
        return cpu
    except (AttributeError, OSError):
        return None


def _usb_run(ev, speed, out):
    dev = EmulatedDevice("DAVIS346", ev)
    cam = Camera(EmulatedTransport(dev, speed=speed))
    sink = McapSink(out, 346, 260, flush_s=1.0)
    t0 = time.process_time()
    rep = run_bridge(UsbSource(cam, "default"), [sink])
    return rep, time.process_time() - t0


def _writer_alone(ev, out):
    """The peer: the same events through the MCAP sink alone, in 1 ms batches (no USB, no decoding)."""
    from hw.bridge import Batch
    sink = McapSink(out, 346, 260, flush_s=1.0)
    k = np.searchsorted(ev["t"], np.arange(0, int(ev["t"][-1]) + 1001, 1000))
    t0, c0 = time.perf_counter(), time.process_time()
    for a, b in zip(k[:-1], k[1:]):
        if b > a:
            sink.write(Batch.single(ev[a:b]))
    sink.close()
    return len(ev) / (time.perf_counter() - t0), len(ev) / (time.process_time() - c0)


def bench_usb(ev0, name, seconds):
    cpu = pin_one_core()
    with tempfile.TemporaryDirectory() as d:
        _usb_run(ev0[:20000], None, os.path.join(d, "warm.mcap"))    # compile / load every kernel first
        # capacity on one core: the emulator as fast as it can go, events per CPU-second of the whole process
        ev = at_rate(ev0, 10e6, seconds)
        rep, cpu_s = _usb_run(ev, None, os.path.join(d, "cap.mcap"))
        peer_wall, peer_cpu = _writer_alone(ev, os.path.join(d, "alone.mcap"))
        emit(bench="usb_emulated_davis346_to_mcap_capacity", input=name, cpu=cpu, events=len(ev),
             recorded=rep["sinks"][0]["events"], wall_s=round(rep["seconds"], 3), cpu_s=round(cpu_s, 3),
             ev_per_s_wall=round(len(ev) / rep["seconds"]), ev_per_cpu_s=round(len(ev) / cpu_s),
             peer_mcap_sink_alone_ev_per_s_wall=round(peer_wall), peer_mcap_sink_alone_ev_per_cpu_s=round(peer_cpu))
        best = 0
        for rate in (2e6, 5e6, 10e6, 15e6, 20e6):   # recorded pace: the sensor produces in real time
            ev = at_rate(ev0, rate, seconds)
            rep, cpu_s = _usb_run(ev, 1.0, os.path.join(d, "paced.mcap"))
            s = rep["source"]
            dropped = (s["dropped_events"] or 0) + (s["device_dropped_events"] or 0)
            ok = dropped == 0 and rep["sinks"][0]["events"] == len(ev)
            best = max(best, rate) if ok else best
            emit(bench="usb_emulated_davis346_to_mcap_paced", input=name, cpu=cpu, target_ev_per_s=rate,
                 events=len(ev), recorded=rep["sinks"][0]["events"], ring_dropped=s["dropped_events"],
                 device_dropped=s["device_dropped_events"], wall_s=round(rep["seconds"], 3), cpu_s=round(cpu_s, 3),
                 no_drop=ok)
        emit(bench="usb_emulated_davis346_to_mcap_summary", highest_no_drop_ev_per_s=best)


SENDER = r"""
import sys, time, numpy as np
sys.path.insert(0, sys.argv[1])
from hw.bridge import UdpSender
import encoders
proto, port, rate, n, per = sys.argv[2], int(sys.argv[3]), float(sys.argv[4]), int(sys.argv[5]), int(sys.argv[6])
rng = np.random.default_rng(0)
ev = encoders.make_events(np.arange(n), rng.integers(0, 346, n), rng.integers(0, 260, n), rng.integers(0, 2, n))
tx = UdpSender("127.0.0.1", port, proto, 346, 260, events_per_datagram=per, rate=rate)
t0 = time.perf_counter()
for i in range(0, n, 100_000):
    tx.send(ev[i:i + 100_000])
print(tx.sent_events, tx.sent_datagrams, time.perf_counter() - t0, tx.send_errors, flush=True)
"""


def bench_udp(seconds):
    for proto, per in (("faery", 5000), ("aeunicast", None), ("spif", None)):
        for rate in (1e6, 2e6, 5e6, 10e6, 20e6):
            n = int(rate * seconds)
            per_dgram = per or (7874 if proto == "aeunicast" else 128)
            rx = UdpReceiver("127.0.0.1", 0, proto, 346, 260)
            p = subprocess.Popen([sys.executable, "-c", SENDER, str(ROOT), proto, str(rx.address[1]), str(rate),
                                  str(n), str(per_dgram)], stdout=subprocess.PIPE, text=True)
            got = 0
            t_end = None
            while True:
                b = rx.batches(0.2)
                if b is not None:
                    got += len(b.events)
                elif p.poll() is not None:
                    if t_end is None:
                        t_end = time.monotonic()
                    elif time.monotonic() - t_end > 0.5:
                        break
            sent, dgrams, send_s, errors = p.stdout.read().split()
            rx.close()
            sent = int(sent)
            emit(bench="udp_loopback", protocol=proto, events_per_datagram=per_dgram,
                 target_ev_per_s=rate, sent=sent, sender_ev_per_s=round(sent / float(send_s)), received=got,
                 lost=sent - got, loss_pct=round(100 * (sent - got) / max(sent, 1), 3), datagrams=int(dgrams),
                 send_errors=int(errors), receiver_overruns=rx.overruns, aeunicast_lost_datagrams=rx.lost_datagrams)


def bench_latency(ev0, name, seconds):
    import snn
    net = snn.Sequential(snn.SumPool2d(4), snn.LIF(tau=20e-3, r=20e-3, threshold=0.5, refractory=1e-3),
                         input_shape=(2, 260, 346))
    NetworkSink(net, 346, 260, latency=True)       # compile / load the engine's kernels first
    run_bridge(UsbSource(Camera(EmulatedTransport(EmulatedDevice("DAVIS346", ev0[:20000]), speed=None)), "default"),
               [NetworkSink(net, 346, 260, latency=True)])
    for rate, batch in ((1e6, 0.0), (1e6, 1e-3), (0.25e6, 0.0)):
        ev = at_rate(ev0, rate, seconds)
        sink = NetworkSink(net, 346, 260, latency=True, batch_s=batch)
        rep = run_bridge(UsbSource(Camera(EmulatedTransport(EmulatedDevice("DAVIS346", ev), speed=1.0)), "default"),
                         [sink], batch_s=batch)
        lat = rep["sinks"][0]["latency"]
        y = sink.latency.samples_us
        late = y[len(y) // 2:]                      # the second half: steady state, start-up backlog drained
        lat["steady_median_us"] = float(np.median(late)) if len(late) else None
        lat["steady_p99_us"] = float(np.percentile(late, 99)) if len(late) else None
        emit(bench="latency_emulator_to_spike", input=name, network="SumPool2d(4) -> LIF, 2x65x86", rate=rate,
             batch_s=batch, events=len(ev), spikes=rep["sinks"][0]["spikes"],
             **{k: (round(v, 1) if isinstance(v, float) else v) for k, v in lat.items()})


def main(argv):
    which = argv[1] if len(argv) > 1 and not argv[1].startswith("-") else "all"
    seconds = float(argv[argv.index("--seconds") + 1]) if "--seconds" in argv else 1.0
    ev0, name = base_events()
    if which in ("latency", "all"):
        bench_latency(ev0, name, seconds)
    if which in ("udp", "all"):
        bench_udp(seconds)
    if which in ("usb", "all"):
        bench_usb(ev0, name, seconds)   # last: it pins the process to one core


if __name__ == "__main__":
    main(sys.argv)
