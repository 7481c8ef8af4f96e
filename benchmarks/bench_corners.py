"""Corner detectors' throughput, one core: one JSON object per line.

For each input (a polygon scene and the shared real recordings that are present) and each detector:
events/s and us/event (median of ``--repeats`` runs of a fresh detector over the whole stream, after a
JIT warm-up), the reduction, and the target from the issue. There is no peer library for these
detectors to run in the same process; the reference C++ implementations' published claim is given as
``reference_claim`` where one exists (not measured here). ``snn-engine`` is the same spiking network
run by the framework's generic ``snn.engines.EventEngine`` (fan-out through every synapse), on a crop.

    python benchmarks/bench_corners.py [--repeats 5] [--quick]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DATA = Path(os.environ.get("MAHOWALD_DATA", ROOT.parent / "shared" / "data"))

from tasks.corners import DETECTORS, make_detector, reduction_pct  # noqa: E402
from tasks.corners.harness import load_input, time_detector  # noqa: E402

TARGET = {"efast": 5e6, "arc": 10e6, "snn": 1e6}
CLAIM = {"efast": "rpg_corner_events README: a million events per second on a single core (C++)"}
REAL = ["ecd/excerpt_events.txt", "dvs128/walking.aedat", "inivation/davis240c_translboxes_imu.aedat",
        "prophesee/evt2_gen3.raw", "prophesee/evt3_gen41.raw", "inivation/dvxplorer.aedat4"]


def inputs(quick):
    from encoders import scenes
    sc = scenes.get("shapes", duration=0.5 if quick else 1.0, seed=0)
    yield "scene:shapes", sc.events(seed=0).read().events, sc.width, sc.height
    for rel in REAL[:1] if quick else REAL:
        p = DATA / rel
        if p.exists():
            ev, w, h, _, _ = load_input(str(p))
            yield rel, ev, w, h


def bench_engine(ev, w, h, n_max=3000, repeats=3):
    """The generic event engine on a 32x32 crop of the stream (it fans every relay spike out through the
    9x9 kernels of 2 x 656 latches): median wall and CPU seconds of ``repeats`` fresh engines' ``run``, and
    the synaptic events of one run (``benchmarks/bench_engine_compare.py`` runs it against a previous tree)."""
    import numpy as np

    from snn.engines import EventEngine
    from tasks.corners import build_network
    from tasks.corners.spiking import SpikingParams
    cw, ch = min(w, 32), min(h, 32)
    x0, y0 = (w - cw) // 2, (h - ch) // 2
    sel = (ev["x"] >= x0) & (ev["x"] < x0 + cw) & (ev["y"] >= y0) & (ev["y"] < y0 + ch)
    crop = ev[sel][:n_max].copy()
    crop["x"] -= x0
    crop["y"] -= y0
    net = build_network(cw, ch, SpikingParams())
    EventEngine(net).run(crop[:50])  # compile
    wall, cpu = [], []
    for _ in range(repeats):
        eng = EventEngine(net)
        t0, c0 = time.perf_counter(), time.process_time()
        eng.run(crop)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return len(crop), float(np.median(wall)), float(np.median(cpu)), eng.counts["synaptic_events"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    for label, ev, w, h in inputs(args.quick):
        for name in DETECTORS:
            mask, s = time_detector(lambda: make_detector(name, w, h), ev, args.repeats)
            row = {"name": f"corners/{name}", "input": label, "events": int(len(ev)),
                   "events_per_s": 1.0 / s, "us_per_event": s * 1e6,
                   "reduction_pct": round(reduction_pct(len(ev), int(mask.sum())), 2),
                   "target_events_per_s": TARGET.get(name), "reference_claim": CLAIM.get(name),
                   "peer": None, "ratio": None}
            print(json.dumps(row), flush=True)
        if label.startswith("scene"):
            try:
                n, dt, dc, syn = bench_engine(ev, w, h, repeats=min(args.repeats, 3))
                print(json.dumps({"name": "corners/snn-engine", "input": label + " (32x32 crop)", "events": n,
                                  "events_per_s": n / dt, "us_per_event": dt / n * 1e6,
                                  "synaptic_events": syn, "synaptic_events_per_s": syn / dt,
                                  "synaptic_events_per_cpu_s": syn / dc, "target_synaptic_events_per_s": 40e6,
                                  "load_average_1min": round(os.getloadavg()[0], 2), "peer": None,
                                  "ratio": None}), flush=True)
            except Exception as e:  # the generic engine is optional for this benchmark
                print(json.dumps({"name": "corners/snn-engine", "error": f"{type(e).__name__}: {e}"[:200]}))


if __name__ == "__main__":
    main()
