"""The default N-MNIST recipe from the command line, as a user runs it: train from scratch on the 1,000
samples of ../shared/data/nmnist, then measure the network on the held-out samples with both engines.
Prints one JSON object per line.

    python benchmarks/bench_nmnist.py [--data ../shared/data/nmnist] [--out /tmp/nmnist-run] [--event-limit N]

1. ``snn train --data DATA --dataset list --model nmnist --out RUN`` (the recipe's defaults: it holds out a
   seeded stratified 20 % that it never trains on);
2. the held-out samples are laid out as a folder of ``N.bin`` files with a ``labels.txt`` (``#sample #class``),
   the layout of the official test samples the independent check uses;
3. ``snn evaluate RUN --data DIR --json`` (clocked engine), ``--engine event`` (the event engine on the
   training grid, the default) and ``--engine event --event-mode exact`` (continuous time).

Wall time and the CPU time of each command (``RUSAGE_CHILDREN``) are printed with the load average before
and after, because the development machine is shared: on a loaded machine the CPU time is the figure that
says what the recipe costs.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def loadavg():
    try:
        return [float(v) for v in open("/proc/loadavg").read().split()[:3]]
    except OSError:
        return None


def run(cmd):
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    load0 = loadavg()
    p = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ))
    wall = time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    if p.returncode:
        sys.exit(f"{' '.join(cmd)} failed ({p.returncode}):\n{p.stderr[-4000:]}")
    return p.stdout, {"wall_s": round(wall, 1), "cpu_s": round(cpu, 1), "loadavg_before": load0,
                      "loadavg_after": loadavg()}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "nmnist"))
    ap.add_argument("--out", default=None, help="run folder (default: a temporary one)")
    ap.add_argument("--event-limit", type=int, default=None, help="evaluate only the first N held-out samples")
    ap.add_argument("--train-args", default="", help="extra snn train arguments (default: none, the recipe)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-nmnist-"))
    out = Path(args.out) if args.out else tmp / "run"
    if out.exists():
        shutil.rmtree(out)
    snn_cmd = [sys.executable, "-m", "mahowald"]
    cache = ["--cache", str(tmp / "cache")]        # a fresh cache: the decoding is part of the cost
    stdout, cost = run(snn_cmd + ["train", "--data", args.data, "--dataset", "list", "--model", "nmnist",
                                  "--out", str(out), "--no-progress", "--json"] + cache + args.train_args.split())
    summary = json.loads(stdout.strip().splitlines()[-1])
    print(json.dumps({"name": "nmnist/train", **cost, "epochs": summary["epochs"],
                      "val_accuracy": summary["val_accuracy"], "val_samples": summary["val_samples"],
                      "train_accuracy": summary["train_accuracy"], "skipped": summary["skipped"],
                      "trainer_wall_s": summary["seconds"], "trainer_cpu_s": summary["cpu_seconds"]}), flush=True)

    # the held-out samples as a folder of N.bin + labels.txt
    sys.path.insert(0, str(ROOT))
    from encoders import datasets
    conf = json.loads((out / "config.json").read_text())
    ds = datasets.file_list(args.data)
    _, held = ds.split(conf["val_fraction"], seed=conf["train"]["seed"])
    heldout = tmp / "heldout"
    heldout.mkdir()
    lines = ["#sample #class"]
    for k, s in enumerate(held.samples, 1):
        os.symlink(os.path.abspath(s.path), heldout / f"{k}.bin")
        lines.append(f"{k}\t{held.classes[s.label]}")
    (heldout / "labels.txt").write_text("\n".join(lines) + "\n")

    results = {}
    for label, extra in (("clocked", []), ("event_grid", ["--engine", "event"]),
                         ("event_exact", ["--engine", "event", "--event-mode", "exact"])):
        lim = ["--limit", str(args.event_limit)] if args.event_limit else []   # the same samples for all three
        stdout, cost = run(snn_cmd + ["evaluate", str(out), "--data", str(heldout), "--json", "--no-progress"]
                           + cache + extra + lim)
        r = json.loads(stdout)
        results[label] = r
        print(json.dumps({"name": f"nmnist/evaluate/{label}", **r, **cost}), flush=True)
    c = results["clocked"]["accuracy"]
    print(json.dumps({"name": "nmnist/summary", "heldout_samples": results["clocked"]["samples"],
                      "clocked_accuracy": c, "event_exact_accuracy": results["event_exact"]["accuracy"],
                      "event_grid_accuracy": results["event_grid"]["accuracy"],
                      "event_grid_minus_clocked_points": round(100 * (results["event_grid"]["accuracy"] - c), 2),
                      "event_exact_minus_clocked_points": round(100 * (results["event_exact"]["accuracy"] - c), 2),
                      "run": str(out)}))
    if args.out is None:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
