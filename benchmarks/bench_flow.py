"""Optical flow and lifetime: accuracy on the simulated suite, the real DAVIS240C + IMU recording, speed
on one core, and the issue's targets. One JSON object per line.

Rows (``"kind"``):
- ``scene``: one per (scene of ``tasks.flow.harness.SCENE_SUITE``, sensor ideal / davis240, method): the
  harness's measures (AEE px/s against the normal flow, angular error, outliers, density, lifetime,
  events/s) - the same numbers as ``snn flow-eval SCENE --json`` plus extras;
- ``real``: the DAVIS240C recording against gyro flow (default parameters, and the slow-motion setting
  ``SLOW``: ``mu_rel = 0.3`` for the plane fits, ``mu_rel = 0.4, agree = 0.5`` for the spiking read-out), with the gyro model and how much of the
  image motion its rotation explains;
- ``speed``: events/s of every method on the real recordings in ``../shared/data`` that are present (median
  of ``--repeats`` fresh runs after a JIT warm-up, one core: the kernels are serial; wall clock and the
  process's CPU time, which the shared machine's load disturbs less), plus the spiking
  network run by the generic ``EventEngine`` on a crop (its event-driven evaluation by the engine);
- ``target``: each target of the issue, with the figures it rests on and ``met``.

There is no peer implementation of these estimators to run in the same process (jAER's are Java); the
spiking network's peer is the plane fit, measured in the same run. Every row has the load average.

    python benchmarks/bench_flow.py [--quick] [--repeats 3] [--sensors ideal,davis240]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DATA = Path(os.environ.get("MAHOWALD_DATA", ROOT.parent / "shared" / "data"))

import numpy as np  # noqa: E402

from tasks.flow import METHODS, evaluate  # noqa: E402
from tasks.flow.harness import SCENE_SUITE, load_input, make_estimator, time_estimator  # noqa: E402

DAVIS = "inivation/davis240c_translboxes_imu.aedat"
REAL = ["ecd/excerpt_events.txt", "dvs128/walking.aedat", DAVIS, "prophesee/evt2_gen3.raw",
        "inivation/dvxplorer.aedat4"]
BASELINES = ("planefit", "planefit7", "benosman", "lk")
#: the slow-motion setting for the real recording: a wider relative inlier band; the spiking read-out's 2-px
#: scale sees ages of up to 6 px there (240 ms at 25 px/s, beyond the last band), so it needs it wider still
#: and a looser consensus
SLOW = {"planefit": {"mu_rel": 0.3}, "planefit7": {"mu_rel": 0.3}, "snn": {"mu_rel": 0.4, "agree": 0.5}}


def load():
    return float(open("/proc/loadavg").read().split()[0]) if os.path.exists("/proc/loadavg") else None


def emit(row):
    row["load"] = load()
    print(json.dumps({k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()}),
          flush=True)


def scene_rows(args):
    from encoders import scenes
    out = []
    names = list(SCENE_SUITE)[:3] if args.quick else list(SCENE_SUITE)
    for sensor in args.sensors:
        for label in names:
            name, params = SCENE_SUITE[label]
            params = dict(params)
            if args.quick:
                params["duration"] = min(params["duration"], 0.15)
            sc = scenes.get(name, **params)
            rows = evaluate(sc, methods=tuple(METHODS), sensor=sensor, repeats=args.repeats)
            for r in rows:
                r.update(kind="scene", scene=label, sensor=sensor)
                emit(r)
            out += rows
    return out


def real_rows(args):
    p = DATA / DAVIS
    if not p.exists():
        return []
    import encoders
    rec = encoders.read(p)
    out = []
    for setting, mp in (("default", {}), ("slow", SLOW)):
        info = {}
        rows = evaluate(rec, methods=tuple(METHODS), repeats=args.repeats, method_params=mp, info=info,
                        reference="full")
        for r in rows:
            r.update(kind="real", input=DAVIS, setting=setting, params=mp.get(r["method"], {}))
            emit(r)
        out += rows
    emit({"kind": "real_truth", "input": DAVIS, **{k: info[k] for k in ("gyro_model", "rotation",
                                                                          "rotation_bias_free", "pan_rate_fit")
                                                   if k in info}})
    return out


def speed_rows(args):
    out = []
    for rel in REAL[:1] if args.quick else REAL:
        p = DATA / rel
        if not p.exists():
            continue
        ev, w, h, _, _, _ = load_input(str(p), imu=False)
        for name in METHODS:
            fl, s = time_estimator(lambda: make_estimator(name, w, h), ev, args.repeats)
            _, c = time_estimator(lambda: make_estimator(name, w, h), ev, args.repeats, clock=time.process_time)
            row = {"kind": "speed", "input": rel, "method": name, "events": int(len(ev)), "events_per_s": 1.0 / s,
                   "events_per_cpu_s": 1.0 / c, "us_per_event": s * 1e6,
                   "density_pct": 100.0 * float(np.isfinite(fl["vx"]).mean())}
            emit(row)
            out.append(row)
    # the generic engine on the network itself (a 24 x 24 crop of the DAVIS recording or of a scene)
    out.append(engine_row())
    return out


def engine_row(n_max=1000):
    from encoders import scenes
    from snn.engines import EventEngine
    from tasks.flow import SpikingFlowParams, build_network
    sc = scenes.get("bars", width=24, height=24, duration=0.2, n_bars=2, speed=150.0)
    ev = sc.events().read().events[:n_max]
    q = SpikingFlowParams()
    net = build_network(24, 24, q)
    EventEngine(net).run(ev[:30])
    eng = EventEngine(net)
    t0 = time.perf_counter()
    eng.run(ev)
    dt = time.perf_counter() - t0
    row = {"kind": "speed", "input": "scene:bars 24x24 crop", "method": "snn-engine", "events": int(len(ev)),
           "events_per_s": len(ev) / dt, "synaptic_events_per_input": eng.counts["synaptic_events"] / len(ev),
           "neurons": int(eng.program.pop_off[-1])}
    emit(row)
    return row


def targets(scene, real, speed):
    def pick(rows, **kw):
        return [r for r in rows if all(r.get(k) == v for k, v in kw.items())]
    # lifetime: plane fitting N = 5 on every simulated scene (noise-free and DAVIS240 noise)
    life = {f"{r['scene']}/{r['sensor']}": r.get("lifetime_within_10ms_pct") for r in pick(scene, method="planefit")}
    vals = [v for v in life.values() if v is not None and math.isfinite(v)]
    emit({"kind": "target", "target": "planefit N=5: lifetime within 10 ms for > 90 % of events, every scene",
          "per_scene": life, "min": min(vals) if vals else None, "met": bool(vals) and min(vals) > 90})
    ratios = {}
    for r in pick(scene, method="snn"):
        base = [b["aee"] for b in pick(scene, scene=r["scene"], sensor=r["sensor"]) if b["method"] in BASELINES
                and math.isfinite(b["aee"])]
        if base:
            ratios[f"{r['scene']}/{r['sensor']}"] = r["aee"] / min(base)
    edge = {k: v for k, v in ratios.items() if not k.startswith("plane_smooth")}
    emit({"kind": "target", "target": "snn AEE within 1.2x of the best baseline on every simulated scene",
          "ratio_per_scene": ratios, "worst": max(ratios.values()) if ratios else None,
          "met": bool(ratios) and max(ratios.values()) <= 1.2,
          "worst_edge_scenes": max(edge.values()) if edge else None,
          "met_edge_scenes": bool(edge) and max(edge.values()) <= 1.2})
    better = sorted(k for k, v in ratios.items() if v < 1.0)
    emit({"kind": "target", "target": "snn better than every baseline on at least one scene or in DAVIS240 noise",
          "better_on": better, "met": bool(better)})
    for setting in ("default", "slow"):
        rr = {r["method"]: r for r in pick(real, setting=setting)}
        if "snn" in rr and ("planefit" in rr or "planefit7" in rr):
            pf = [rr[m]["angular_error_deg"] for m in ("planefit", "planefit7") if m in rr
                  and math.isfinite(rr[m]["angular_error_deg"])]
            sn = rr["snn"]["angular_error_deg"]
            ok = bool(pf) and math.isfinite(sn)
            emit({"kind": "target", "target": f"real data ({setting}): snn angular error within 1.2x of plane fitting",
                  "snn_deg": sn, "planefit_deg": rr.get("planefit", {}).get("angular_error_deg"),
                  "planefit7_deg": rr.get("planefit7", {}).get("angular_error_deg"),
                  "ratio_to_best_planefit": sn / min(pf) if ok else None, "met": ok and sn <= 1.2 * min(pf),
                  "density_pct": {m: rr[m]["density_pct"] for m in rr}})
    for m in ("planefit", "snn"):
        rates = {r["input"]: r["events_per_s"] for r in speed if r.get("method") == m}
        cpu = {r["input"]: r["events_per_cpu_s"] for r in speed if r.get("method") == m}
        emit({"kind": "target", "target": f"{m}: >= 1 M events/s on one core", "events_per_s": rates,
              "events_per_cpu_s": cpu, "min": min(rates.values()) if rates else None,
              "min_cpu": min(cpu.values()) if cpu else None, "met": bool(rates) and min(rates.values()) >= 1e6,
              "met_cpu": bool(cpu) and min(cpu.values()) >= 1e6})


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="3 short scenes, one real file")
    ap.add_argument("--sensors", default="ideal,davis240")
    ap.add_argument("--only", default="scene,real,speed", help="comma-separated parts to run")
    args = ap.parse_args()
    args.sensors = args.sensors.split(",")
    only = set(args.only.split(","))
    scene = scene_rows(args) if "scene" in only else []
    real = real_rows(args) if "real" in only else []
    speed = speed_rows(args) if "speed" in only else []
    targets(scene, real, speed)


if __name__ == "__main__":
    main()
