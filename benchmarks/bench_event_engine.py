"""Event engine throughput on one core: a camera stream through Conv2d -> LIF (JSON lines).

Input (2, 180, 240) ON/OFF events from a moving bar (numpy, seeded, plus 10 % background noise)
-> Conv2d(2 -> 4, 3x3, padding 1): 36 synapses per input event -> LIF. Reports input events/s and
synaptic events/s after JIT warm-up, median of 5 runs of the whole stream, for exact and clocked
(dt = 1 ms) modes (wall and CPU time). Targets: >= 1 M input events/s and >= 20 M synaptic events/s.
Run: ``python benchmarks/bench_event_engine.py [--events N] [--repeats 5] [--general]``
(``--general`` also times ``EventEngine(fast=False)`` in the same run, as the baseline).
"""
from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import snn  # noqa: E402
from encoders.events import make_events  # noqa: E402
from snn.engines import _event_exact as ex  # noqa: E402
from snn.engines.event import EventEngine  # noqa: E402

H, W = 180, 240


def moving_bar(n_events: int, seed: int = 0, duration_us: int = 1_000_000) -> np.ndarray:
    """A vertical bar sweeping left to right: ON events at its leading edge, OFF at its trailing
    edge, 10 % uniform noise; time-ordered, int64 microseconds."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, duration_us, n_events))
    pos = (t / duration_us * (W + 20)).astype(np.int64) - 10
    p = rng.integers(0, 2, n_events)
    x = np.where(p == 1, pos + 4, pos - 4) + rng.integers(-1, 2, n_events)
    y = rng.integers(0, H, n_events)
    noise = rng.random(n_events) < 0.1
    x = np.where(noise, rng.integers(0, W, n_events), x)
    keep = (x >= 0) & (x < W)
    return make_events(t[keep], x[keep], y[keep], p[keep])


def network(seed=0):
    rng = np.random.default_rng(seed)
    return snn.Sequential(
        snn.Conv2d(weight=rng.uniform(-0.3, 1.0, (4, 2, 3, 3)), bias=None, padding=1),
        snn.LIF(tau=20e-3, r=20e-3, threshold=2.0, refractory=1e-3),
        input_shape=(2, H, W))


def bench(mode: str, events: np.ndarray, repeats: int = 5, fast: bool = True) -> dict:
    net = network()
    kw = {"dt": 1e-3} if mode == "clocked" else {}
    eng = EventEngine(net, mode=mode, fast=fast, **kw)
    eng.run(events[:2000])  # JIT warm-up (and numba cache load)
    times, cpu, counts = [], [], None
    for _ in range(repeats):
        eng.reset()
        t0, c0 = time.perf_counter(), time.process_time()
        eng.run(events)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)  # CPU time of this process: less sensitive to the load
        counts = eng.counts
    dt = float(np.median(times))
    best = float(np.min(times))
    dc = float(np.median(cpu))
    return {
        "name": f"event_engine_{mode}{'' if fast else '_general'}_conv3x3_2to4_lif_{H}x{W}",
        "mode": mode,
        "path": "fast" if fast else "general",
        # exact mode: _event_exact._input_groups runs the camera front end's groups of input events
        "input_group_loop": bool(mode == "exact" and ex.input_group_projection(eng.program.arrays) >= 0),
        "input_events": counts["input_events"],
        "synaptic_events": counts["synaptic_events"],
        "spikes": counts["spikes"],
        "synapses_per_input_event": round(counts["synaptic_events"] / max(counts["input_events"], 1), 2),
        "seconds_median": round(dt, 4),
        "seconds_best": round(best, 4),
        "synaptic_events_per_s_best": round(counts["synaptic_events"] / best),
        "load_average_1min": round(os.getloadavg()[0], 2),
        "cpu_seconds_median": round(dc, 4),
        "input_events_per_cpu_s": round(counts["input_events"] / dc),
        "synaptic_events_per_cpu_s": round(counts["synaptic_events"] / dc),
        "input_events_per_s": round(counts["input_events"] / dt),
        "synaptic_events_per_s": round(counts["synaptic_events"] / dt),
        "target_input_events_per_s": 1_000_000,
        "target_synaptic_events_per_s": 20_000_000,
        "peer": None,
        "ratio": None,
        "repeats": repeats,
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--events", type=int, default=2_000_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--general", action="store_true",
                    help="also time the general path (EventEngine(fast=False)) in the same run, as the baseline")
    args = ap.parse_args()
    events = moving_bar(args.events)
    for mode in ("exact", "clocked"):
        for fast in ((True, False) if args.general else (True,)):
            print(json.dumps(bench(mode, events, args.repeats, fast)), flush=True)


if __name__ == "__main__":
    main()
