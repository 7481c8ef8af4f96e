"""Delays in ticks: when each population's network step happens on the machine.

The network's semantics deliver feed-forward synapses within the same step; hardware delivers a spike one
tick later at the earliest (sPyNNaker ``MIN_SUPPORTED_DELAY = 1``, TrueNorth delays 1-15). So the mapping
*retimes* the network: network step ``k`` of population ``p`` runs at machine tick ``m k + s(p)``, and a
projection ``p -> q`` with a delay of ``d`` steps gets ``D = m d + s(q) - s(p)`` ticks. All inputs of one
step then reach a neuron in the same tick, as in the network. ``m`` (ticks per network step) is the
smallest integer for which offsets ``s`` with every ``D >= min_delay`` exist: 1 for a feed-forward network,
more where a loop has fewer steps of delay than it has synapses (the corner detector's latch <-> read loop
needs 2). ``s`` is the longest-path solution (Bellman-Ford on the difference constraints
``s(q) >= s(p) + min_delay - m d``), which keeps delays as short as possible.
"""
from __future__ import annotations

from dataclasses import dataclass

from .expand import HWGraph, MappingError


@dataclass
class Schedule:
    ticks_per_step: int            # m
    stage: dict                    # population -> tick offset s(p)
    delay_ticks: dict              # projection name -> (min, max) delay in ticks

    def tick_of(self, pop: str, step):
        return self.ticks_per_step * step + self.stage[pop]

    def step_of(self, pop: str, tick):
        return (tick - self.stage[pop]) // self.ticks_per_step

    @property
    def depth_ticks(self) -> int:
        return max(self.stage.values()) - min(self.stage.values())


def _offsets(graph: HWGraph, m: int, min_delay: int):
    names = list(graph.populations)
    s = {n: 0 for n in names}
    edges = [(p.src, p.dst, p.min_delay) for p in graph.projections]
    for _ in range(len(names) + 1):
        changed = False
        for a, b, d in edges:
            need = s[a] + min_delay - m * d
            if s[b] < need:
                s[b] = need
                changed = True
        if not changed:
            base = min(s.values())
            return {n: v - base for n, v in s.items()}
    return None


def schedule(graph: HWGraph, min_delay_ticks: int = 1, max_ticks_per_step: int = 64) -> Schedule:
    """The retiming of ``graph`` (see the module docstring)."""
    for m in range(1, max_ticks_per_step + 1):
        s = _offsets(graph, m, min_delay_ticks)
        if s is not None:
            delays = {}
            for p in graph.projections:
                base = s[p.dst] - s[p.src]
                delays[p.name] = (m * p.min_delay + base, m * p.max_delay + base)
            return Schedule(m, s, delays)
    raise MappingError(f"no retiming with up to {max_ticks_per_step} ticks per network step: a loop has no "
                       "delay (mark one of its edges recurrent)")
