"""What both core-level simulators do with a kernel's spike output: grow the buffers until it fits, and
split the spikes by population on the network's time steps."""
from __future__ import annotations

import numpy as np


def run_growing(run, cap: int):
    """Call ``run(out_tick, out_id)``, a kernel that writes at most ``len(out_tick)`` spikes but returns how
    many it made, with buffers grown until every spike fits. Returns ``(ticks, ids, kernel's return)``;
    the kernel's return is its first value (the spike count) or a tuple that starts with it."""
    while True:
        out_tick = np.empty(cap, np.int64)
        out_id = np.empty(cap, np.int64)
        ret = run(out_tick, out_id)
        n = int(ret[0] if isinstance(ret, tuple) else ret)
        if n <= cap:
            return out_tick[:n], out_id[:n], ret
        cap = n + 1


def split_by_population(names, stage: dict, ticks_per_step: int, ticks, pop, neuron):
    """``{name: (step, neuron)}`` for every population but the input, from each spike's tick, population
    index (into ``names``) and neuron index in its population, plus the count of spikes off the step grid
    (a spike of population ``p`` is on the grid when ``tick - stage[p]`` is a multiple of the ticks per
    step)."""
    spikes, off_grid = {}, 0
    for pi, name in enumerate(names):
        if name == "input":
            continue
        sel = pop == pi
        tt = ticks[sel] - stage[name]
        off_grid += int(np.count_nonzero(tt % ticks_per_step))
        spikes[name] = (tt // ticks_per_step, neuron[sel])
    return spikes, off_grid
