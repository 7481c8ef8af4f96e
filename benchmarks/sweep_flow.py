"""Parameter sweep of the flow methods: every parameter the papers leave open, one at a time around the
defaults, on simulated scenes (noise-free and DAVIS240 noise) and the real DAVIS240C recording (gyro truth).

One JSON object per line: ``method, param, value, input, sensor, aee, aee_median, angular_error_deg,
density_pct, lifetime_within_10ms_pct``. ``--table`` prints instead a markdown table per method and
parameter: for each value the mean over inputs of AEE / AEE at the default, the mean density and the mean
share of lifetimes within 10 ms (what docs/flow.md quotes). Simulations are cached in ``--cache``.

    python benchmarks/sweep_flow.py [--quick] [--table] [--methods planefit,snn] [--cache /tmp/flow-sweep]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DATA = Path(os.environ.get("MAHOWALD_DATA", ROOT.parent / "shared" / "data"))

import numpy as np  # noqa: E402

from tasks.flow import default_thresholds, flow_scores, make_estimator, truth_mask  # noqa: E402
from tasks.flow.harness import SCENE_SUITE  # noqa: E402

SCENES = ["leaves_150px_30deg", "leaves_loom", "pinwheel", "bars"]
#: method -> {parameter: values}; the default value is among them
GRID = {
    "planefit": {"n": [5, 7], "mu": [500.0, 1000.0, 2000.0], "mu_rel": [0.0, 0.15, 0.3], "eps": [0.3, 0.5, 0.7],
                 "iterations": [4, 8, 16], "regularize": [False, True], "reg_rate": [0.0005, 0.005, 0.05],
                 "max_age": [50_000.0, 100_000.0, 200_000.0], "thin": [True]},
    "benosman": {"n": [3, 5, 7], "window": [20_000.0, 50_000.0, 100_000.0], "reject": [1000.0, 2000.0, 5000.0],
                 "min_points": [4, 6, 9], "converge": [0.01, 0.05, 0.2]},
    "lk": {"n": [3, 5, 7], "tau_s": [10_000.0, 30_000.0, 100_000.0], "tau_t": [2000.0, 5000.0, 20_000.0],
           "min_eigen": [0.3, 1.0, 3.0]},
    "snn": {"n": [5, 7], "scales": [(1,), (1, 2), (1, 3)], "agree": [0.15, 0.3, 0.5],
            "thresholds_us": ["16", "32", "64"], "mu": [500.0, 1000.0, 2000.0],
            "mu_rel": [0.0, 0.15, 0.2, 0.3], "pool_lifetimes": [0.0, 1.0, 2.0, 4.0], "min_units": [9, 13, 17],
            "iterations": [4, 8, 16]},
}


def _value(param, v):
    if param == "thresholds_us":          # the number of log-spaced bands from 200 us to 100 ms
        return default_thresholds(bands=int(v))
    return v


def inputs(args):
    from encoders import scenes
    os.makedirs(args.cache, exist_ok=True)
    names = SCENES[:2] if args.quick else SCENES
    for sensor in ("ideal", "davis240"):
        for label in names:
            name, params = SCENE_SUITE[label]
            params = dict(params, duration=0.15 if args.quick else params["duration"])
            path = Path(args.cache) / f"{label}_{sensor}_{params['duration']}.npz"
            sc = scenes.get(name, **params)
            if path.exists():
                z = np.load(path)
                ev, tr = z["ev"], {k: z[k] for k in ("flow", "normal_flow", "lifetime")}
            else:
                ev = sc.events(seed=0, sensor=sensor).read().events
                tr = sc.truth.flow_per_event(ev)
                np.savez(path, ev=ev, **tr)
            yield label, sensor, ev, sc.width, sc.height, tr
    p = DATA / "inivation/davis240c_translboxes_imu.aedat"
    if p.exists() and not args.quick:
        import encoders

        from tasks.flow.harness import gyro_truth
        rec = encoders.read(p)
        tr, _ = gyro_truth(rec, rec.width, rec.height)
        yield "davis240c_translboxes", "real", rec.events, rec.width, rec.height, tr


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--table", action="store_true")
    ap.add_argument("--methods", default=",".join(GRID))
    ap.add_argument("--cache", default=os.path.join(os.environ.get("TMPDIR", "/tmp"), "mahowald-flow-sweep"))
    args = ap.parse_args()
    methods = args.methods.split(",")
    rows = []
    for label, sensor, ev, w, h, tr in inputs(args):
        ref = tr.get("normal_flow", tr["flow"])
        valid = truth_mask(tr["flow"], tr.get("normal_flow"))
        for m in methods:
            for param, values in GRID[m].items():
                for v in values:
                    fl = make_estimator(m, w, h, **{param: _value(param, v)}).process(ev)
                    sc = flow_scores(fl, ref, tr.get("lifetime"), valid=valid)
                    row = {"method": m, "param": param, "value": v, "input": label, "sensor": sensor,
                           **{k: sc.get(k) for k in ("aee", "aee_median", "angular_error_deg", "density_pct",
                                                     "lifetime_within_10ms_pct")}}
                    rows.append(row)
                    if not args.table:
                        print(json.dumps({k: (None if isinstance(x, float) and not math.isfinite(x) else x)
                                          for k, x in row.items()}), flush=True)
    if args.table:
        print_table(rows)


def print_table(rows):
    from tasks.flow.harness import METHODS
    for m in sorted({r["method"] for r in rows}):
        cls, fixed = METHODS[m]
        est = cls(8, 8, **fixed)
        defaults = est.params.as_dict()
        if m == "snn":                       # None = derived from n
            defaults.update(keep=est.params.keep_units, min_units=est.params.min_agree)
        print(f"\n### {m}\n\n| parameter | value | AEE / AEE at default (mean) | density % | life<10ms % | inputs |")
        print("|---|---|---|---|---|---|")
        for param in GRID[m]:
            d = defaults[param]
            if param == "thresholds_us":
                d = str(len(d))
            base = {(r["input"], r["sensor"]): r["aee"] for r in rows if r["method"] == m and r["param"] == param
                    and r["value"] == d}
            for v in GRID[m][param]:
                sel = [r for r in rows if r["method"] == m and r["param"] == param and r["value"] == v]
                ratios = [r["aee"] / base[(r["input"], r["sensor"])] for r in sel
                          if base.get((r["input"], r["sensor"])) and math.isfinite(r["aee"] or np.nan)]
                dens = [r["density_pct"] for r in sel]
                life = [r["lifetime_within_10ms_pct"] for r in sel if r["lifetime_within_10ms_pct"] is not None
                        and math.isfinite(r["lifetime_within_10ms_pct"])]
                mark = " (default)" if v == d else ""
                print(f"| {param} | {v}{mark} | {np.mean(ratios) if ratios else float('nan'):.2f} | "
                      f"{np.mean(dens):.1f} | {np.mean(life) if life else float('nan'):.1f} | {len(sel)} |")


if __name__ == "__main__":
    main()
