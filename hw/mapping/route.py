"""Stage 6, route: multicast trees, keys and per-chip tables (SpiNNaker); (dx, dy, axon, tick) targets
(TrueNorth).

SpiNNaker. Every core's spikes carry a 32-bit key: ``(population block + core) << neuron bits | neuron``;
a population's cores get one aligned, power-of-two block of keys so that ordered covering can merge
them. A core's packets follow a multicast tree over the chips holding its destination cores, built as
PACMAN's and rig's routers build them: each destination chip is reached by a shortest path on the
hexagonal torus that moves along its longest dimension first (x, y and the diagonal z, longest leg
first), and a path that meets the tree already built joins it there (a chip has one parent per key).
Each chip of a tree gets one entry per key: the links to its children and its destination cores, with
the link the packet arrives on as the entry's source. Tables longer than the router are compressed by
ordered covering (``tables.minimise``), shorter ones lose only the entries default routing replaces;
every compressed table is then checked by first-match equivalence (``tables.verify``).

TrueNorth. A neuron drives one axon: each (destination core, axon type, delay) a neuron reaches gets its
own copy of the neuron (``fit``'s splitters), and each copy one target: the core offset ``(dx, dy)`` on
the core grid (chips side by side), the axon on that core and the delivery delay (1-15 ticks). Axons of a
core are numbered by (source, type, delay); their count is the fit's axon count.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .expand import HWGraph, MappingError, core_pairs_of, synapses
from .fit import Fit
from .partition import fit_core_bases
from .place import HEX_DIRS, Placement, hex_torus_vector, hex_vector
from . import tables as T

FULL = 0xFFFFFFFF


@dataclass
class SpinnakerRouting:
    key_bits: int                       # neuron bits of a key
    core_key: np.ndarray                # base key of every neuron core
    tables: dict                        # chip -> RoutingTable (before compression)
    compressed: dict                    # chip -> RoutingTable (what the routers hold)
    link_load: dict = field(default_factory=dict)   # (chip, link) -> packets per network step
    router_load: dict = field(default_factory=dict)  # chip -> packets per step through the router
    dest_cores: dict = field(default_factory=dict)  # source core -> destination cores
    verify_failures: dict = field(default_factory=dict)
    router_entries: int = 1023
    compress_s: float = 0.0

    @property
    def max_entries(self) -> int:
        return max((len(t) for t in self.compressed.values()), default=0)

    @property
    def max_entries_uncompressed(self) -> int:
        return max((len(t) for t in self.tables.values()), default=0)

    @property
    def fits(self) -> bool:
        return self.max_entries <= self.router_entries and not self.verify_failures


@dataclass
class TrueNorthRouting:
    src_pop: np.ndarray                 # per neuron copy: population index
    src_neuron: np.ndarray
    src_core: np.ndarray
    dst_core: np.ndarray                # global core id (-1: an output, no target)
    axon: np.ndarray
    delay: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    axons_per_core: np.ndarray
    axon_key: dict                      # destination core -> sorted axon keys (src_global, type, delay)
    link_load: dict = field(default_factory=dict)
    fits: bool = True

    @property
    def n_targets(self) -> int:
        return int((self.dst_core >= 0).sum())


def core_dest_sets(graph: HWGraph, fit: Fit) -> dict:
    """Source core -> sorted array of destination cores (global ids)."""
    bases = fit_core_bases(fit)
    acc: dict = {}
    for proj in graph.projections:
        ps, pd = fit.pops[proj.src], fit.pops[proj.dst]
        if ps.n_cores == 0 or pd.n_cores == 0:
            continue
        a, b, _ = core_pairs_of(proj, ps.core_of + bases[proj.src], pd.core_of + bases[proj.dst])
        if not a.size:
            continue
        o = np.lexsort((b, a))
        for src, grp in _groups(a[o], b[o]):
            acc.setdefault(src, []).append(grp)
    return {k: np.unique(np.concatenate(v)) for k, v in acc.items()}


def _groups(a, b):
    if not a.size:
        return
    cut = np.nonzero(np.diff(a))[0] + 1
    for sa, sb in zip(np.split(a, cut), np.split(b, cut)):
        yield int(sa[0]), sb


def ldf_path(src_xy, dst_xy, machine, wrap=True):
    """Links (0-5) of the longest-dimension-first shortest path between two chips of a hex torus."""
    w, h = machine
    dx, dy = int(dst_xy[0] - src_xy[0]), int(dst_xy[1] - src_xy[1])
    x, y, z = hex_torus_vector(dx, dy, w, h) if wrap else hex_vector(dx, dy)
    legs = []
    for amount, pos_link, neg_link in ((x, 0, 3), (y, 2, 5), (z, 4, 1)):
        if amount:
            legs.append((abs(amount), pos_link if amount > 0 else neg_link))
    legs.sort(key=lambda t: -t[0])   # longest dimension first (stable for ties: x, y, z)
    out = []
    for n, link in legs:
        out += [link] * n
    return out


def _step(xy, link, machine):
    dx, dy = HEX_DIRS[link]
    return ((xy[0] + dx) % machine[0], (xy[1] + dy) % machine[1])


def route_spinnaker(graph: HWGraph, fit: Fit, placement: Placement, target, rates=None,
                    compress: bool = True) -> SpinnakerRouting:
    import time
    cores = list(fit.cores())
    max_n = max((nrn.size for _, _, nrn in cores), default=1)
    key_bits = max(1, math.ceil(math.log2(max(max_n, 2))))
    # keys: aligned power-of-two block per population
    core_key = np.zeros(len(cores), np.int64)
    base = 0
    k = 0
    for name, pf in fit.pops.items():
        if pf.n_cores == 0:
            continue
        block = 1 << max(0, math.ceil(math.log2(pf.n_cores)))
        base = -(-base // block) * block
        core_key[k:k + pf.n_cores] = (base + np.arange(pf.n_cores)) << key_bits
        k += pf.n_cores
        base += block
    if (base << key_bits) > (1 << 32):
        raise MappingError(f"the keys need {math.ceil(math.log2(base)) + key_bits} bits, more than a SpiNNaker "
                           "packet's 32-bit key (fewer layers or smaller cores)")
    mask = (FULL << key_bits) & FULL
    dests = core_dest_sets(graph, fit)
    W, H = placement.machine
    chip_xy = lambda c: (int(c % W), int(c // W))  # noqa: E731
    # per-core spike rate (packets per step)
    core_rate = np.ones(len(cores))
    for kc, name, nrn in cores:
        r = rates.get(name) if rates else None
        core_rate[kc] = float(np.asarray(r)[nrn].sum()) if r is not None else float(nrn.size)
    entries: dict = {}       # chip -> list of (key, route, source)
    link_load: dict = {}
    router_load: dict = {}
    for src, dcores in dests.items():
        s_chip = int(placement.core_chip[src])
        s_xy = chip_xy(s_chip)
        by_chip: dict = {}
        for dc in dcores.tolist():
            by_chip.setdefault(int(placement.core_chip[dc]), []).append(int(placement.core_slot[dc]))
        # tree: chip -> (arrival link or -1, set of out links)
        tree = {s_chip: [-1, set()]}
        for d_chip in by_chip:
            if d_chip == s_chip:
                continue
            cur = s_xy
            for link in ldf_path(s_xy, chip_xy(d_chip), (W, H), placement.wrap):
                nxt = _step(cur, link, (W, H))
                c_cur = cur[0] + cur[1] * W
                c_nxt = nxt[0] + nxt[1] * W
                if c_nxt not in tree:
                    tree[c_cur][1].add(link)
                    tree[c_nxt] = [(link + 3) % 6, set()]
                cur = nxt
        rate = core_rate[src]
        for chip, (arrive, outs) in tree.items():
            route = 0
            for l in outs:
                route |= 1 << l
                link_load[(chip, l)] = link_load.get((chip, l), 0.0) + rate
            for slot in by_chip.get(chip, ()):
                route |= 1 << (T.CORE_BIT0 + slot)
            router_load[chip] = router_load.get(chip, 0.0) + rate
            source = T.LOCAL_SOURCE if arrive < 0 else (1 << arrive)
            entries.setdefault(chip, []).append((int(core_key[src]), route, source))
    tables, compressed, failures = {}, {}, {}
    t0 = time.perf_counter()
    for chip, rows in sorted(entries.items()):
        a = np.array(rows, np.int64)
        t = T.RoutingTable(chip_xy(chip), a[:, 0], np.full(len(rows), mask, np.int64), a[:, 1], a[:, 2])
        tables[chip] = t
        if not compress:
            compressed[chip] = t
            continue
        c = T.remove_default_routes(t)
        if len(c) > target.router_entries:
            c = T.minimise(t, target.router_entries)
        compressed[chip] = c
        bad = T.verify(t, c)
        if bad:
            failures[chip] = bad
    return SpinnakerRouting(key_bits, core_key, tables, compressed, link_load, router_load, dests, failures,
                            target.router_entries, time.perf_counter() - t0)


# ----------------------------------------------------------------------------------------------------

def route_truenorth(graph: HWGraph, fit: Fit, qnet, placement: Placement, target, rates=None) -> TrueNorthRouting:
    from .fit import _global_offsets, _types_of
    off, n_total = _global_offsets(graph)
    bases = fit_core_bases(fit)
    names = list(graph.populations)
    pid = {n: i for i, n in enumerate(names)}
    sched = qnet.schedule
    # every synapse as (src_global, dst_core, type, delay) -> distinct axons
    rows = []
    for proj in graph.projections:
        pd = fit.pops[proj.dst]
        s, d, _, dl = synapses(proj)
        if not s.size:
            continue
        t = _types_of(proj, qnet, s, d)
        keep = t >= 0
        s, d, t, dl = s[keep], d[keep], t[keep], dl[keep]
        dt_ticks = sched.ticks_per_step * dl + sched.stage[proj.dst] - sched.stage[proj.src]
        dcore = pd.core_of[d] + bases[proj.dst]
        rows.append(((dcore * (n_total + 1) + off[proj.src] + s) * 4 + t) * 64 + np.minimum(dt_ticks, 63))
    key = np.unique(np.concatenate(rows)) if rows else np.zeros(0, np.int64)
    dly, key = key % 64, key // 64
    typ, key = key % 4, key // 4
    src_g, dcore = key % (n_total + 1), key // (n_total + 1)
    if dly.size and (dly.min() < target.min_delay_ticks or dly.max() > target.max_delay_ticks):
        raise MappingError(f"TrueNorth delays must be {target.min_delay_ticks}-{target.max_delay_ticks} ticks; "
                           f"the mapping needs {int(dly.min())}-{int(dly.max())}")
    # axon index per destination core: rank of (src, type, delay) among that core's axons (already sorted)
    first = np.r_[0, np.nonzero(np.diff(dcore))[0] + 1] if dcore.size else np.zeros(0, np.int64)
    axon = np.arange(dcore.size) - np.repeat(first, np.diff(np.r_[first, dcore.size]))
    n_cores = sum(pf.n_cores for pf in fit.pops.values())
    axons_per_core = np.bincount(dcore, minlength=n_cores) if dcore.size else np.zeros(n_cores, np.int64)
    fits = not axons_per_core.size or axons_per_core.max() <= target.axons_per_core
    # population and local neuron of every global source index
    pop_of = np.empty(n_total, np.int64)
    local_of = np.empty(n_total, np.int64)
    for n in names:
        pop_of[off[n]:off[n] + graph.populations[n].size] = pid[n]
        local_of[off[n]:off[n] + graph.populations[n].size] = np.arange(graph.populations[n].size)
    spop = pop_of[src_g]
    sneu = local_of[src_g]
    score = np.full(src_g.size, -1, np.int64)
    for n in names:
        pf = fit.pops[n]
        m = spop == pid[n]
        if pf.n_cores:
            score[m] = pf.core_of[sneu[m]] + bases[n]
    # neurons without any target (outputs): one entry with no target
    has = np.zeros(n_total, bool)
    has[src_g] = True
    lone = np.nonzero(~has)[0]
    if lone.size:
        is_in = np.zeros(n_total, bool)
        is_in[off["input"]:off["input"] + graph.populations["input"].size] = True
        lone = lone[~is_in[lone]]
    cxy = placement.core_xy
    dx = np.where(score >= 0, cxy[dcore, 0] - cxy[np.maximum(score, 0), 0], 0)
    dy = np.where(score >= 0, cxy[dcore, 1] - cxy[np.maximum(score, 0), 1], 0)
    core_of_g = np.full(n_total, -1, np.int64)
    for n in names:
        if fit.pops[n].n_cores:
            core_of_g[off[n]:off[n] + graph.populations[n].size] = fit.pops[n].core_of + bases[n]
    lone_core = core_of_g[lone]
    link_load = {}
    r = np.concatenate([np.asarray(rates.get(n, np.ones(graph.populations[n].size)) if rates else
                                   np.ones(graph.populations[n].size), np.float64) for n in names])
    ok = score >= 0
    if ok.any():
        nc = int(max(score.max(), dcore.max())) + 1
        pk, inv = np.unique(score[ok] * nc + dcore[ok], return_inverse=True)
        w = np.bincount(inv, weights=r[src_g[ok]])
        link_load = {(int(a // nc), int(a % nc)): float(x) for a, x in zip(pk.tolist(), w.tolist())}
    akey = {}
    for c0, c1 in zip(first.tolist(), np.r_[first[1:], dcore.size].tolist() if dcore.size else []):
        akey[int(dcore[c0])] = np.stack([src_g[c0:c1], typ[c0:c1], dly[c0:c1]], axis=1)
    return TrueNorthRouting(np.r_[spop, pop_of[lone]], np.r_[sneu, local_of[lone]], np.r_[score, lone_core],
                            np.r_[dcore, np.full(lone.size, -1)], np.r_[axon, np.full(lone.size, -1)],
                            np.r_[dly, np.zeros(lone.size, np.int64)], np.r_[dx, np.zeros(lone.size, np.int64)],
                            np.r_[dy, np.zeros(lone.size, np.int64)], axons_per_core, akey, link_load, bool(fits))
