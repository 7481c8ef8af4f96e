"""Benchmark: map a 1,000,000-neuron network onto SpiNNaker 1 (issue #13: under 60 s, every table fitting).

The network: a convolutional net on a 346 x 260 DAVIS346 input plus dense layers -
Conv2d(2->8, 3x3) + LIF (8 x 260 x 346 = 719,680 neurons), Conv2d(8->16, 3x3, stride 2) + LIF
(16 x 130 x 173 = 359,840), SumPool2d(4) + Linear(22,016 -> 256) + LIF, Linear(256 -> 10) + LIF:
1,079,786 neurons, ~129 M synapses. The whole public call ``hw.mapping.map_network`` is timed (expand,
retiming, quantisation, fit, partition, placement, routing with table compression and first-match
verification of every table), median of ``--repeats`` after one warm-up (numba compilation). Rates are
uniform (no input run): every core sends one packet per neuron per step for the link loads.

    python benchmarks/bench_hw_map.py [--repeats 3]

Prints JSON lines: one per run and a summary (median seconds, cores, chips, table sizes, fits).
"""
import argparse
import json
import os
import time

import numpy as np

import snn
from hw.mapping import map_network


def network(seed=0):
    return snn.Sequential(
        snn.Conv2d(2, 8, 3, padding=1, bias=False, seed=seed), snn.LIF(tau=20e-3),
        snn.Conv2d(8, 16, 3, stride=2, padding=1, bias=False, seed=seed + 1), snn.LIF(tau=20e-3),
        snn.SumPool2d(4), snn.Flatten(),
        snn.Linear(16 * 32 * 43, 256, bias=False, seed=seed + 2), snn.LIF(tau=20e-3),
        snn.Linear(256, 10, bias=False, seed=seed + 3), snn.LIF(tau=20e-3),
        input_shape=(2, 260, 346), dt=1e-3)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    net = network()
    n = sum(int(np.prod(node.shape)) for node in net.neurons().values() if node.shape) if False else None
    times = []
    m = None
    for r in range(args.repeats + 1):
        t0 = time.perf_counter()
        m = map_network(net, "spinnaker1")
        dt = time.perf_counter() - t0
        s = m.summary()
        row = {"bench": "hw_map_1M_spinnaker1", "run": r, "warmup": r == 0, "seconds": round(dt, 2),
               "stages_s": {k: round(v, 2) for k, v in m.timings.items()}, "loadavg": os.getloadavg()[0]}
        print(json.dumps(row), flush=True)
        if r:
            times.append(dt)
    s = m.summary()
    print(json.dumps({"bench": "hw_map_1M_spinnaker1", "summary": True, "median_s": round(float(np.median(times)), 2),
                      "neurons": s["neurons"], "synapses": s["synapses"], "cores": s["cores"], "chips": s["chips"],
                      "max_router_entries": s["max_router_entries"],
                      "max_router_entries_uncompressed": s["max_router_entries_uncompressed"],
                      "router_entries": s["router_entries"], "fits": s["fits"],
                      "compressed_chips": sum(1 for c in m.routing.tables if len(m.routing.tables[c]) > 1023),
                      "target_s": 60, "met": bool(np.median(times) < 60 and s["fits"]),
                      "loadavg": os.getloadavg()[0]}), flush=True)


if __name__ == "__main__":
    main()
