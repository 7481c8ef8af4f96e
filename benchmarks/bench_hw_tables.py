"""Benchmark: routing-table compression against rig's ordered covering, on the same tables, same run.

Tables: the per-chip multicast tables of real mappings made by ``hw.mapping.map_network`` -
the spiking corner detector (12 x 12 sensor, 426 k neurons) onto SpiNNaker 1, and the 1 M-neuron
convolutional network of ``bench_hw_map.py`` - before compression. For each table longer than the
router (1,023 entries) both minimisers run to the router's length (``target_length = 1023``); for the
others to a quarter of the table (so that both have to work). Ours: ``hw.mapping.tables.minimise``
(numba); the peer: ``rig.routing_table.ordered_covering.minimise`` (rig 2.4.1, pure Python), run with
``no_raise`` semantics (``ordered_covering`` + ``remove_default_routes``). Both results are checked by
first-match equivalence (``tables.verify``). Median of ``--repeats`` timings per table.

    python benchmarks/bench_hw_tables.py [--repeats 3] [--max-tables 12] [--skip-1m]

JSON lines: one per table (entries before, ours, rig's, seconds each, ratio) and a summary.
"""
import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from hw.mapping import map_network
from hw.mapping import tables as T

sys.path.insert(0, str(Path(__file__).resolve().parent))


def rig_minimise(table, target):
    from rig.routing_table.ordered_covering import ordered_covering
    from rig.routing_table.remove_default_routes import minimise as rdr
    oc, _ = ordered_covering(table.to_rig(), target, no_raise=True)
    return T.RoutingTable.from_rig(rdr(oc, None), table.chip)


def median_time(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


def tables_of(name, max_tables):
    if name == "corners12":
        from tasks.corners.spiking import SpikingParams, build_network
        m = map_network(build_network(12, 12, SpikingParams(dt=1e-4)), "spinnaker1", compress=False)
    else:
        from bench_hw_map import network
        m = map_network(network(), "spinnaker1", compress=False)
    ts = sorted(m.routing.tables.values(), key=len, reverse=True)
    return ts[:max_tables]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--max-tables", type=int, default=12)
    ap.add_argument("--skip-1m", action="store_true")
    args = ap.parse_args()
    T.minimise(T.RoutingTable((0, 0), np.array([0, 256]), np.array([0xFFFFFF00] * 2), np.array([1, 1]),
                              np.array([64, 64])))   # JIT warm-up
    rows = []
    for name in (["corners12"] + ([] if args.skip_1m else ["conv1M"])):
        for t in tables_of(name, args.max_tables):
            target = 1023 if len(t) > 1023 else max(1, len(t) // 4)
            t_ours, ours = median_time(lambda: T.minimise(t, target), args.repeats)
            t_rig, theirs = median_time(lambda: rig_minimise(t, target), args.repeats)
            ok = not T.verify(t, ours) and not T.verify(t, theirs)
            row = {"bench": "hw_table_compression", "network": name, "chip": list(t.chip), "entries": len(t),
                   "target": target, "ours_entries": len(ours), "rig_entries": len(theirs),
                   "ours_s": round(t_ours, 5), "rig_s": round(t_rig, 4), "speedup": round(t_rig / t_ours, 1),
                   "verified": ok, "loadavg": os.getloadavg()[0]}
            rows.append(row)
            print(json.dumps(row), flush=True)
    print(json.dumps({"bench": "hw_table_compression", "summary": True, "tables": len(rows),
                      "never_longer_than_rig": all(r["ours_entries"] <= r["rig_entries"] for r in rows),
                      "same_length": sum(r["ours_entries"] == r["rig_entries"] for r in rows),
                      "all_verified": all(r["verified"] for r in rows),
                      "median_speedup": float(np.median([r["speedup"] for r in rows])),
                      "min_speedup": min(r["speedup"] for r in rows),
                      "total_ours_s": round(sum(r["ours_s"] for r in rows), 3),
                      "total_rig_s": round(sum(r["rig_s"] for r in rows), 2), "loadavg": os.getloadavg()[0]}))


if __name__ == "__main__":
    main()
