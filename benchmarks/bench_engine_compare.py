"""The generic ``EventEngine`` against a previous version of the code, in the same run (JSON lines).

The benchmark set's networks, each run through ``EventEngine.run`` on a fresh engine (after a JIT warm-up):

- ``corners``: the spiking corner network (``tasks.corners.build_network``, as ``bench_corners.py``'s
  ``corners/snn-engine``) on a 32x32 crop of the shapes scene, exact mode;
- ``conv_exact`` / ``conv_clocked``: ``bench_event_engine.py``'s Conv2d(2->4, 3x3) -> LIF on its moving bar;
- ``conv_exact_general``: the same with ``fast=False`` (the reference path every fused path is tested against).

Each network runs in child processes, one per code tree, alternating between the trees round after round,
so both see the same machine load; the child imports ``snn`` from ``PYTHONPATH`` = the tree. Figures:
median CPU seconds of this process (``time.process_time``: less sensitive to other processes than the wall
clock) and wall seconds, synaptic events per CPU-second and per wall-second, and the ratio new / previous
(> 1: faster). Output spikes of the two trees are compared (a hash of the record).

    git archive <previous commit> | tar -x -C /tmp/prev
    python benchmarks/bench_engine_compare.py --previous /tmp/prev [--rounds 3] [--repeats 3] [--only corners]
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
NETWORKS = ("corners", "conv_exact", "conv_clocked", "conv_exact_general")


def _child(net_name: str, repeats: int, n_events: int):
    """Runs in the tree on PYTHONPATH: prints one JSON object."""
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    import importlib.util

    import numpy as np

    from snn.engines import EventEngine
    if net_name == "corners":
        from encoders import scenes
        from tasks.corners import build_network
        from tasks.corners.spiking import SpikingParams
        sc = scenes.get("shapes", duration=1.0, seed=0)
        ev, w, h = sc.events(seed=0).read().events, sc.width, sc.height
        x0, y0 = (w - 32) // 2, (h - 32) // 2
        sel = (ev["x"] >= x0) & (ev["x"] < x0 + 32) & (ev["y"] >= y0) & (ev["y"] < y0 + 32)
        events = ev[sel][:n_events or 3000].copy()
        events["x"] -= x0
        events["y"] -= y0
        net, kw = build_network(32, 32, SpikingParams()), {}
    else:
        spec = importlib.util.spec_from_file_location("bench_event_engine", HERE / "bench_event_engine.py")
        bee = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(bee)
        events = bee.moving_bar(n_events or 1_000_000)
        net = bee.network()
        kw = {"mode": "clocked", "dt": 1e-3} if net_name == "conv_clocked" else {}
        if net_name == "conv_exact_general":
            kw["fast"] = False
    EventEngine(net, **kw).run(events[:2000])  # JIT warm-up / cache load
    cpu, wall = [], []
    for _ in range(repeats):
        eng = EventEngine(net, **kw)
        c0, t0 = time.process_time(), time.perf_counter()
        out = eng.run(events)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    c = eng.counts
    print(json.dumps({"cpu": cpu, "wall": wall, "input_events": c["input_events"],
                      "synaptic_events": c["synaptic_events"], "spikes": int(len(out)),
                      "spikes_sha1": hashlib.sha1(np.ascontiguousarray(out).tobytes()).hexdigest()}))


def _run(tree: Path, net_name: str, repeats: int, n_events: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), NUMBA_NUM_THREADS="1")
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", net_name, "--repeats", str(repeats),
           "--events", str(n_events)]
    r = subprocess.run(cmd, env=env, cwd=str(tree), capture_output=True, text=True)
    if r.returncode:
        raise RuntimeError(f"{tree} {net_name}: {r.stderr.strip().splitlines()[-1:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--previous", type=Path, help="a tree of the previous code (git archive COMMIT | tar -x)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--events", type=int, default=0, help="input events (default 3000 corners, 1 M conv)")
    ap.add_argument("--only", choices=NETWORKS, action="append")
    ap.add_argument("--child", choices=NETWORKS, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return _child(args.child, args.repeats, args.events)
    trees = {"new": ROOT}
    if args.previous:
        trees["previous"] = args.previous.resolve()
    for net_name in args.only or NETWORKS:
        got = {k: [] for k in trees}
        for _ in range(args.rounds):
            for k, tree in trees.items():
                got[k].append(_run(tree, net_name, args.repeats, args.events))
        row = {"name": f"engine_compare/{net_name}", "load_average_1min": round(os.getloadavg()[0], 2)}
        med = {}
        for k, runs in got.items():
            import statistics
            cpu = statistics.median(x for r in runs for x in r["cpu"])
            wall = statistics.median(x for r in runs for x in r["wall"])
            n_syn, n_in = runs[0]["synaptic_events"], runs[0]["input_events"]
            med[k] = cpu
            row[k] = {"cpu_s_median": round(cpu, 4), "wall_s_median": round(wall, 4),
                      "synaptic_events": n_syn, "input_events": n_in,
                      "synaptic_events_per_cpu_s": round(n_syn / cpu), "input_events_per_cpu_s": round(n_in / cpu),
                      "synaptic_events_per_wall_s": round(n_syn / wall), "spikes_sha1": runs[0]["spikes_sha1"]}
        if "previous" in med:
            row["ratio_cpu_previous_over_new"] = round(med["previous"] / med["new"], 3)
            row["same_spikes"] = row["new"]["spikes_sha1"] == row["previous"]["spikes_sha1"]
        row["target_synaptic_events_per_s"] = 40_000_000
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
