"""Benchmark: the core-level simulators against the float model (issue #13's agreement figures).

1. The spiking corner detector (``tasks.corners.spiking``) on 9 x 9 windows (the smallest with an interior
   pixel; 240 k neurons) centred on corners found by its event-driven kernel, from a simulated scene
   (``shapes``) and real recordings (the ECD excerpt and the DVS128 walk in ../shared/data), mapped onto
   SpiNNaker 1 and TrueNorth: spike agreement (Jaccard of (step, neuron) spikes over every layer) and the
   corner spikes. The detector compares event orders, not ages, so a window's events are re-timed to one
   100 us step per distinct timestamp (order kept) to keep the float run short.
2. The trained N-MNIST classifier (tests/data/nmnist_hw_classifier.h5) on the 200 held-out samples, mapped
   onto SpiNNaker 1: spike agreement and accuracy against the float model (TrueNorth refuses it: its
   dense layer needs 2,040 axons per neuron; the error is printed).

    python benchmarks/bench_hw_sim.py [--windows 2] [--samples 200]
"""
import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

import encoders
import snn
from hw.mapping import MappingError, map_network
from hw.sim import spinnaker as S
from hw.sim.compare import compare, float_spikes

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"


def corner_windows(events, width, height, n, size=9, window_us=100_000, dt_us=100):
    from tasks.corners.spiking import detect_spiking
    cand = events[detect_spiking(events, width, height)]
    h = size // 2
    out = []
    for c in cand[::max(1, len(cand) // 200)]:
        sel = (events["x"] >= c["x"] - h) & (events["x"] <= c["x"] + h) & (events["y"] >= c["y"] - h) & \
              (events["y"] <= c["y"] + h) & (events["t"] <= c["t"]) & (events["t"] > c["t"] - window_us)
        e = events[sel].copy()
        if len(e) > 120:
            continue
        e["x"] = e["x"] - (c["x"] - h)
        e["y"] = e["y"] - (c["y"] - h)
        e["t"] = np.unique(e["t"], return_inverse=True)[1] * dt_us
        if detect_spiking(e, size, size, dt=dt_us * 1e-6).any():
            out.append(e)
        if len(out) == n:
            break
    return out


def bench_corners(n_windows):
    from encoders import scenes
    from snn.bridge import to_input
    from tasks.corners.spiking import SpikingParams, build_network
    dt = 1e-4
    sources = [("shapes (simulated)", scenes.get("shapes", duration=0.3).events(seed=0).read())]
    for rel in ("ecd/excerpt_events.txt", "dvs128/walking.aedat"):
        if (DATA / rel).exists():
            sources.append((rel, encoders.read(DATA / rel)))
    net = build_network(9, 9, SpikingParams(dt=dt))
    maps = {t: map_network(net, t) for t in ("spinnaker1", "truenorth")}
    for name, rec in sources:
        ev = rec.events
        w, h = encoders.sensor_size(rec)
        for k, e in enumerate(corner_windows(ev, w, h, n_windows)):
            steps = int(e["t"][-1]) // 100 + 2
            x = to_input(e, (2, 9, 9), dt=dt, t0=0, n_steps=steps).values
            fl = float_spikes(net, x, dt)
            for tname, m in maps.items():
                t0 = time.perf_counter()
                res = compare(m, x, float_result=fl)
                print(json.dumps({"bench": "hw_sim_corners", "input": name, "window": k, "target": tname,
                                  "events": len(e), "steps": steps, "agreement_pct": round(res["agreement_pct"], 4),
                                  "exact": res["exact"], "float_corners": int(fl[0]["corner"].sum()),
                                  "hw_corners": res["per_population"]["corner"]["hw_spikes"],
                                  "spikes": res["hw"].counts["spikes"], "sim_s": round(time.perf_counter() - t0, 2),
                                  "loadavg": os.getloadavg()[0]}), flush=True)


def bench_classifier(n):
    sys.path.insert(0, str(ROOT / "examples"))
    from train_hw_classifier import load_nmnist
    x, y = load_nmnist(DATA / "nmnist")
    x, y = x[800:800 + n], y[800:800 + n]
    net = snn.load(ROOT / "tests" / "data" / "nmnist_hw_classifier.h5")
    with torch.no_grad():
        out, rec = snn.ClockedEngine(net).run(torch.tensor(x).transpose(0, 1), record=["1", "5"])
    fpred = out.sum(0).argmax(1).numpy()
    m = map_network(net, "spinnaker1", input=x[0])
    prog = S.build(m)
    inter = union = 0
    hpred = []
    t0 = time.perf_counter()
    for i in range(len(y)):
        r = S.simulate(m, x[i], prog=prog)
        for pop in ("1", "5"):
            a = r.raster(pop, m.graph.populations[pop].size).astype(bool)
            b = rec[pop]["output"][:, i].reshape(x.shape[1], -1).numpy().astype(bool)
            inter += int((a & b).sum())
            union += int((a | b).sum())
        hpred.append(int(r.raster("5", 10).sum(0).argmax()))
    hpred = np.array(hpred)
    print(json.dumps({"bench": "hw_sim_classifier", "target": "spinnaker1", "samples": int(len(y)),
                      "agreement_pct": round(100 * inter / union, 4), "float_accuracy": float((fpred == y).mean()),
                      "hw_accuracy": float((hpred == y).mean()), "same_prediction": float((hpred == fpred).mean()),
                      "cores": m.n_cores, "lossless": m.qnet.lossless, "sim_s": round(time.perf_counter() - t0, 2),
                      "loadavg": os.getloadavg()[0]}), flush=True)
    try:
        map_network(net, "truenorth")
    except MappingError as e:
        print(json.dumps({"bench": "hw_sim_classifier", "target": "truenorth", "error": str(e)}), flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--windows", type=int, default=2)
    ap.add_argument("--samples", type=int, default=200)
    args = ap.parse_args()
    bench_classifier(args.samples)
    bench_corners(args.windows)


if __name__ == "__main__":
    main()
