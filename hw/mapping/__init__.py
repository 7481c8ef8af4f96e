"""The mapping pipeline: a network -> populations and projections -> the chip's integers -> cores ->
partition -> placement -> routes and tables. Each stage is a function with a plain data result:

    from hw.mapping import map_network
    m = map_network(net, "spinnaker1", input=raster)      # raster: [T, *input_shape] event counts
    m.summary()          # cores, chips, router entries, fits, ...

``expand`` (``expand.py``) -> ``schedule`` (delays in ticks, ``schedule.py``) -> ``quantise``
(``quantise.py``) -> ``fit`` (``fit.py``) -> ``partition`` (``partition.py``) -> ``place`` (``place.py``) ->
``route`` (``route.py`` with ``tables.py``). ``map_network`` runs them all and times each stage.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .expand import HWGraph, MappingError, Population, Projection, expand, synapses
from .fit import Fit, fit
from .partition import partition, traffic
from .place import Placement, hop_traffic, place
from .quantise import QNetwork, dequantised, quantise
from .route import SpinnakerRouting, TrueNorthRouting, route_spinnaker, route_truenorth
from .schedule import Schedule, schedule

__all__ = ["map_network", "Mapping", "MappingError", "expand", "schedule", "quantise", "fit", "partition",
           "place", "route_spinnaker", "route_truenorth", "measure_rates", "HWGraph", "Population", "Projection",
           "synapses", "traffic", "hop_traffic", "dequantised", "Fit", "Placement", "QNetwork", "Schedule",
           "SpinnakerRouting", "TrueNorthRouting"]


@dataclass
class Mapping:
    target: object
    net: object
    graph: HWGraph
    schedule: Schedule
    qnet: QNetwork
    fit: Fit
    placement: Placement
    routing: object
    rates: dict | None = None
    timings: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)

    @property
    def n_cores(self) -> int:
        return int(self.placement.core_chip.size)

    @property
    def n_chips(self) -> int:
        return int(self.placement.chips_used if self.target.family != "truenorth" else
                   np.unique(self._tn_chip()).size)

    def _tn_chip(self):
        gw, gh = self.target.core_grid
        xy = self.placement.core_xy
        return (xy[:, 0] // gw) + (xy[:, 1] // gh) * (self.placement.machine[0] // gw)

    @property
    def max_router_entries(self):
        return self.routing.max_entries if isinstance(self.routing, SpinnakerRouting) else None

    @property
    def fits(self) -> bool:
        r = self.routing
        if isinstance(r, (SpinnakerRouting, TrueNorthRouting)):
            return bool(r.fits)
        return True

    def summary(self) -> dict:
        r = self.routing
        out = {"target": self.target.name, "neurons": self.graph.n_neurons, "synapses": self.graph.n_synapses(),
               "cores": self.n_cores, "chips": self.n_chips, "ticks_per_step": self.schedule.ticks_per_step,
               "splitters": self.fit.splitters, "delay_extension_cores": self.fit.delay_extension_cores,
               "max_router_entries": self.max_router_entries, "fits": self.fits,
               "lossless": self.qnet.lossless}
        if isinstance(r, SpinnakerRouting):
            out["max_router_entries_uncompressed"] = r.max_entries_uncompressed
            out["router_entries"] = r.router_entries
        if isinstance(r, TrueNorthRouting):
            out["max_axons_per_core"] = int(r.axons_per_core.max()) if r.axons_per_core.size else 0
        return out


def measure_rates(net, raster: np.ndarray, dt: float | None = None, max_steps: int = 400) -> dict:
    """Spikes per network step of every neuron population (and of the input), from a float run of ``net``
    on ``raster`` ``[T, *input_shape]`` (the clocked engine, batch 1)."""
    import torch

    import snn
    from snn.neurons import Neuron
    raster = np.asarray(raster, np.float32)[:max_steps]
    eng = snn.ClockedEngine(net, dt=dt)
    names = [n for n, node in net.nodes.items() if isinstance(node, Neuron)]
    with torch.no_grad():
        _, rec = eng.run(torch.as_tensor(raster[:, None]), record=names)
    out = {"input": raster.reshape(raster.shape[0], -1).mean(0).astype(np.float64)}
    for n in names:
        out[n] = rec[n]["output"][:, 0].reshape(raster.shape[0], -1).double().mean(0).numpy()
    return out


def map_network(net, target, *, input=None, rates=None, neurons_per_core=None, partition_method: str = "auto",
                placement: str = "hilbert", rounding: str = "nearest", scale=None, seed: int = 0,
                compress: bool = True, dt: float | None = None, **target_overrides) -> Mapping:
    """Map ``net`` (``snn.Network`` or NIR graph) onto ``target`` (a name, a file or a ``Target``).
    ``input``: a raster ``[T, *input_shape]`` used to measure spike rates for the partition and the link
    loads (or give ``rates``); without either, every neuron counts as one spike per step."""
    from ..targets import get_target
    from .expand import caching
    t = get_target(target, **target_overrides)
    import contextlib
    t0 = time.perf_counter()
    g0 = expand(net, dt=dt)
    t_expand = time.perf_counter() - t0
    big = sum(p.n_synapses() for p in g0.projections if p.kind != "pool_dense") > 8_000_000
    with (contextlib.nullcontext() if big else caching()):
        m = _map(net, t, input, rates, neurons_per_core, partition_method, placement, rounding, scale, seed,
                 compress, dt, g0)
    m.timings["expand_s"] = t_expand
    return m


def _map(net, t, input, rates, neurons_per_core, partition_method, placement, rounding, scale, seed, compress, dt,
         g=None):
    times = {}
    t0 = time.perf_counter()
    g = g if g is not None else expand(net, dt=dt)
    times["expand_s"] = time.perf_counter() - t0
    if rates is None and input is not None:
        t0 = time.perf_counter()
        import snn
        rates = measure_rates(net if isinstance(net, snn.Network) else snn.from_nir(net, dt=g.dt), input, dt=g.dt)
        times["rates_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    sch = schedule(g, t.min_delay_ticks)
    q = quantise(g, t, sch, rounding=rounding, scale=scale, seed=seed)
    times["quantise_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    f = fit(g, q, t, neurons_per_core)
    times["fit_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    notes = []
    if t.family != "dynapcnn":
        p = partition(g, f, rates, partition_method, seed, qnet=q)
        if t.family == "truenorth":
            p, n2 = _recheck_truenorth(g, q, f, p)
            notes += n2
    else:
        p = f
    times["partition_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    pl = place(g, p, t, placement, seed)
    times["place_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    if t.family == "spinnaker":
        r = route_spinnaker(g, p, pl, t, rates, compress=compress)
    elif t.family == "truenorth":
        r = route_truenorth(g, p, q, pl, t, rates)
    else:
        r = None
    times["route_s"] = time.perf_counter() - t0
    return Mapping(t, net, g, sch, q, p, pl, r, rates, times, list(p.notes) + notes)


def _recheck_truenorth(g, q, f, p):
    """After a partition the splitter copies change with the destinations; keep it only if every core still
    holds its neurons and copies."""
    from .fit import PopFit, _fanout_copies
    if p is f:
        return p, []
    pops = dict(p.pops)
    ok = True
    for name, pf in pops.items():
        if pf.n_cores == 0:
            continue
        copies = _fanout_copies(g, q, pops, name, True)
        load = np.bincount(pf.core_of, weights=copies, minlength=pf.n_cores)
        if load.max() > p.target.neuron_limit:
            ok = False
            break
        pops[name] = PopFit(name, pf.n_cores, pf.capacity, pf.bound, pf.core_of, copies)
    if not ok:
        return f, ["partition rejected: splitter copies would overfill a core; the fit's assignment is kept"]
    p.pops = pops
    p.splitters = int(sum(int((x.copies - 1).sum()) for x in pops.values() if x.copies is not None))
    return p, []
