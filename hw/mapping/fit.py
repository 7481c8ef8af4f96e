"""Stage 3, fit: split every population into cores under all of the target's constraints.

The result is a ``Fit``: per population the number of cores, the neurons of each core (a core holds
neurons of one population, as sPyNNaker, TrueNorth corelets and Loihi's compiler do) and which limit bound
it. The default order of neurons is spatial for ``(C, H, W)`` populations - tiles of all channels over a
block of pixels, or channel groups of one pixel when the channels alone exceed a core - and flat
otherwise; cores are consecutive runs of that order. ``hw.mapping.partition`` may later move neurons
between a population's cores to cut traffic; the constraints below hold for its result too.

Constraints per family:

- SpiNNaker: ``neurons_per_core`` (256 by default, settable per run and per layer); the synaptic matrix of
  a core (4 bytes per synapse, sPyNNaker's 32-bit synaptic words) within its share of the chip's SDRAM;
  delays: up to ``max_delay_ticks`` natively, up to ``max_delay_ticks + max_delay_ext_ticks`` through delay
  extension cores (one per core of the source population, as sPyNNaker's delay extension vertices).
- TrueNorth: 256 neurons *including splitter copies*: a neuron whose spikes must reach ``k`` axons
  (distinct destination core and axon type) occupies ``k`` neurons of its core (the copies share its
  crossbar column and parameters; each drives one axon), so ``k - 1`` splitters are inserted and counted;
  256 axons per core = distinct (source neuron, axon type) pairs feeding it; delays 1-15 ticks; a neuron
  needing more than 256 axons or copies cannot be mapped.
- Loihi: 1,024 compartments, 4,096 fan-in axons (distinct sources), 4,096 fan-out axons (distinct
  (neuron, destination core) pairs), synapse memory (``synapses x synapse_bits <= synapse_memory_bits``).
- DYNAP-CNN: each population is one layer core, chosen by a matching so that sinabs' kernel and neuron
  memory formulas fit that core's memories; kernel, stride, padding, channel and feature-map limits; at
  most 2 destination layers per layer.

Every violation raises one ``MappingError`` naming the limit, the layer and the numbers.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from .expand import HWGraph, MappingError, Population, synapses
from .quantise import QNetwork

SYNAPSE_WORD_BYTES = 4   # sPyNNaker: one 32-bit word per synapse (16-bit weight, delay, type, index)


@dataclass
class PopFit:
    name: str
    n_cores: int
    capacity: int
    bound: str                       # the limit that set the core size
    core_of: np.ndarray              # core (index within the population) of each neuron
    copies: np.ndarray | None = None  # TrueNorth: neurons occupied per neuron (1 + splitters)
    layer_core: int | None = None    # DYNAP-CNN


@dataclass
class Fit:
    target: object
    pops: dict                       # name -> PopFit
    splitters: int = 0
    delay_extension_cores: int = 0
    notes: list = field(default_factory=list)
    partition_methods: dict = field(default_factory=dict)

    @property
    def n_cores(self) -> int:
        return sum(p.n_cores for p in self.pops.values()) + self.delay_extension_cores

    def cores(self):
        """(global core id, population, neuron indices) for every neuron core, population by population."""
        k = 0
        for name, pf in self.pops.items():
            if pf.n_cores == 0:
                continue
            order = np.argsort(pf.core_of, kind="stable")
            bounds = np.searchsorted(pf.core_of[order], np.arange(pf.n_cores + 1))
            for c in range(pf.n_cores):
                yield k, name, order[bounds[c]:bounds[c + 1]]
                k += 1


# ----------------------------------------------------------------------------------------------------
# neuron orders

def spatial_order(shape: tuple, capacity: int) -> np.ndarray:
    """Flat neuron indices of a ``(C, H, W)`` population ordered in tiles (see the module docstring)."""
    C, H, W = shape
    if C >= capacity:
        # one pixel per core group: pixel-major, channel-minor
        return (np.arange(C)[None, :] * H * W + np.arange(H * W)[:, None]).reshape(-1)
    px = max(1, capacity // C)
    th = max(1, int(math.isqrt(px)))
    tw = max(1, px // th)
    th, tw = min(th, H), min(tw, W)
    ys, xs = np.arange(H), np.arange(W)
    ty, tx = ys // th, xs // tw
    ntx = (W + tw - 1) // tw
    tile = ty[:, None] * ntx + tx[None, :]                                       # [H, W]
    # sort pixels by (tile, y, x), then channels inside each pixel
    pix = np.lexsort((xs[None, :].repeat(H, 0).ravel(), ys[:, None].repeat(W, 1).ravel(), tile.ravel()))
    return (np.arange(C)[None, :] * H * W + pix[:, None]).reshape(-1)


def default_order(pop: Population, capacity: int) -> np.ndarray:
    return spatial_order(pop.shape, capacity) if pop.spatial else np.arange(pop.size)


def chunks(order: np.ndarray, capacity: int) -> np.ndarray:
    core_of = np.empty(order.size, np.int64)
    core_of[order] = np.arange(order.size) // capacity
    return core_of


def balanced_chunks(order: np.ndarray, capacity: int, pop: Population) -> np.ndarray:
    """Consecutive runs of ``order`` of at most ``capacity``; for spatial populations whole tiles."""
    if pop.spatial and pop.shape[0] < capacity:
        C = pop.shape[0]
        per = (capacity // C) * C
        return chunks(order, per)
    if pop.spatial and pop.shape[0] >= capacity:
        C = pop.shape[0]
        groups = -(-C // capacity)
        per = -(-C // groups)
        core_of = np.empty(order.size, np.int64)
        pix = np.arange(order.size) // C
        ch = np.arange(order.size) % C
        core_of[order] = pix * groups + ch // per
        return core_of
    return chunks(order, capacity)


# ----------------------------------------------------------------------------------------------------
# incoming synapses per population (for TrueNorth / Loihi packing)

def _global_offsets(graph: HWGraph):
    off, k = {}, 0
    for name, p in graph.populations.items():
        off[name] = k
        k += p.size
    return off, k


def _tick_delay(qnet, proj, dl):
    sch = qnet.schedule
    return sch.ticks_per_step * dl + sch.stage[proj.dst] - sch.stage[proj.src]


def incoming_keys(graph: HWGraph, qnet: QNetwork | None, pop: str, typed: bool):
    """(dst, key) of every synapse into ``pop``: key = global source index; ``typed`` (TrueNorth): one key
    per (source, axon type, delay in ticks) - what a TrueNorth axon is."""
    off, _ = _global_offsets(graph)
    ds, ks = [], []
    for proj in graph.incoming(pop):
        s, d, w, dl = synapses(proj)
        key = off[proj.src] + s
        if typed:
            t = _types_of(proj, qnet, s, d)
            keep = t >= 0
            key = (key[keep] * 4 + t[keep]) * 64 + np.minimum(_tick_delay(qnet, proj, dl[keep]), 63)
            d = d[keep]
        ds.append(d)
        ks.append(key)
    if not ds:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(ds), np.concatenate(ks)


def _types_of(proj, qnet, s, d):
    """TrueNorth axon type of each synapse (s -> d) from the quantised projection (all synapses of the
    projection, in ``synapses`` order, are cached inside ``expand.caching``)."""
    from .expand import cache_get, cache_put
    key = ("types", id(proj), id(qnet), s.size)
    hit = cache_get(key)
    if hit is not None:
        return hit
    return cache_put(key, _types_of_uncached(proj, qnet, s, d))


def _types_of_uncached(proj, qnet, s, d):
    from .expand import per_synapse
    return per_synapse(proj, qnet.projs[proj.name].types, s, d)


def _csr(n, dst, key):
    order = np.lexsort((key, dst))
    dst, key = dst[order], key[order]
    ptr = np.zeros(n + 1, np.int64)
    np.add.at(ptr, dst + 1, 1)
    return np.cumsum(ptr), key


@numba.njit(cache=True)
def _pack(order, ptr, keys, slots, fan, n_keys, max_slots, max_keys, max_syn, max_fan, core_of, stats):
    """Greedy packing of neurons (in ``order``) into cores: a neuron joins the current core unless that
    would exceed ``max_slots`` neurons, ``max_keys`` distinct input keys (axons), ``max_syn`` synapses or
    ``max_fan`` summed fan-out.
    Returns the number of cores; ``stats`` = (max slots, max keys, max synapses over cores, the first
    neuron that alone exceeds a limit or -1)."""
    marker = np.full(n_keys, -1, np.int64)
    core = 0
    used_slots = 0
    used_keys = 0
    used_syn = 0
    used_fan = 0
    stats[:] = 0
    stats[3] = -1
    for t in range(order.shape[0]):
        i = order[t]
        new_keys = 0
        for q in range(ptr[i], ptr[i + 1]):
            if marker[keys[q]] != core:
                marker[keys[q]] = core
                new_keys += 1
        nsyn = ptr[i + 1] - ptr[i]
        if used_slots > 0 and (used_slots + slots[i] > max_slots or used_keys + new_keys > max_keys
                               or used_syn + nsyn > max_syn or used_fan + fan[i] > max_fan):
            core += 1
            used_slots = 0
            used_keys = 0
            used_syn = 0
            used_fan = 0
            new_keys = 0
            for q in range(ptr[i], ptr[i + 1]):
                if marker[keys[q]] != core:
                    marker[keys[q]] = core
                    new_keys += 1
        if (slots[i] > max_slots or new_keys > max_keys or nsyn > max_syn or fan[i] > max_fan) and stats[3] < 0:
            stats[3] = i
        used_fan += fan[i]
        used_slots += slots[i]
        used_keys += new_keys
        used_syn += nsyn
        core_of[i] = core
        stats[0] = max(stats[0], used_slots)
        stats[1] = max(stats[1], used_keys)
        stats[2] = max(stats[2], used_syn)
    return core + 1


def core_loads(core_of: np.ndarray, n_cores: int, ptr, keys, slots):
    """(slots, distinct keys, synapses) per core of an assignment (vectorised)."""
    n = core_of.size
    sl = np.bincount(core_of, weights=slots, minlength=n_cores).astype(np.int64)
    cnt = np.diff(ptr)
    syn = np.bincount(core_of, weights=cnt, minlength=n_cores).astype(np.int64)
    if keys.size:
        owner = np.repeat(core_of, cnt)
        pair = np.unique(owner * (int(keys.max()) + 1) + keys)
        ax = np.bincount(pair // (int(keys.max()) + 1), minlength=n_cores)
    else:
        ax = np.zeros(n_cores, np.int64)
    return sl, ax, syn


# ----------------------------------------------------------------------------------------------------

def _fit_spinnaker(graph, qnet, target, capacity_of):
    from .expand import dst_counts
    pops = {}
    counts = {}
    sdram_core = (target.sdram_bytes_per_chip or 0) // max(1, target.cores_per_chip)
    for name, pop in graph.populations.items():
        cap = capacity_of(name)
        bound = "neurons_per_core"
        order = default_order(pop, cap)
        core_of = balanced_chunks(order, cap, pop)
        n_cores = int(core_of.max()) + 1 if core_of.size else 0
        if sdram_core and name != "input":
            for _ in range(16):
                syn = np.zeros(n_cores, np.int64)
                for proj in graph.incoming(name):
                    per = counts.get(proj.name)
                    if per is None:
                        per = counts[proj.name] = dst_counts(proj)
                    syn += np.bincount(core_of, weights=per, minlength=n_cores).astype(np.int64)
                need = int(syn.max()) * SYNAPSE_WORD_BYTES if syn.size else 0
                if need <= sdram_core:
                    break
                if cap == 1:
                    raise MappingError(f"layer {name!r}: one neuron's synaptic matrix needs {need} bytes, more "
                                       f"than a core's share of SDRAM ({sdram_core} bytes)")
                cap = max(1, cap // 2)
                bound = "sdram_bytes_per_chip (synaptic matrix)"
                order = default_order(pop, cap)
                core_of = balanced_chunks(order, cap, pop)
                n_cores = int(core_of.max()) + 1
        pops[name] = PopFit(name, n_cores, cap, bound, core_of)
    ext = 0
    ext_src = set()
    lim = target.max_delay_ticks
    lim_ext = lim + (target.max_delay_ext_ticks or 0)
    for proj in graph.projections:
        lo, hi = qnet.schedule.delay_ticks[proj.name]
        if hi > lim_ext:
            raise MappingError(f"projection {proj.name!r}: delay of {hi} ticks exceeds {target.name}'s maximum of "
                               f"{lim_ext} ticks (max_delay_ticks {lim} + max_delay_ext_ticks "
                               f"{target.max_delay_ext_ticks or 0})")
        if hi > lim and proj.src not in ext_src:
            ext_src.add(proj.src)
            ext += pops[proj.src].n_cores
    fit = Fit(target, pops, 0, ext)
    if ext:
        fit.notes.append(f"{ext} delay extension core(s) for delays over {lim} ticks (sources: {sorted(ext_src)})")
    return fit


def _fanout_copies(graph, qnet, fit_pops, name, typed):
    """Axons each neuron of ``name`` drives: distinct (destination core, axon type) over its synapses."""
    pop = graph.populations[name]
    keys_all, src_all = [], []
    for proj in graph.outgoing(name):
        if proj.dst not in fit_pops:
            continue
        s, d, _, dl = synapses(proj)
        dcore = fit_pops[proj.dst].core_of[d] + _pop_core_base(fit_pops, proj.dst)
        t = _types_of(proj, qnet, s, d) if typed else np.zeros(d.size, np.int64)
        keep = t >= 0
        if typed:
            keys_all.append((dcore[keep] * 4 + t[keep]) * 64 + np.minimum(_tick_delay(qnet, proj, dl[keep]), 63))
        else:
            keys_all.append(dcore[keep])
        src_all.append(s[keep])
    copies = np.ones(pop.size, np.int64)
    if keys_all:
        k = np.concatenate(keys_all)
        s = np.concatenate(src_all)
        pair = np.unique(s * (int(k.max()) + 1) + k)
        cnt = np.bincount(pair // (int(k.max()) + 1), minlength=pop.size)
        copies = np.maximum(1, cnt)
    return copies


def _pop_core_base(fit_pops, name):
    base = 0
    for n, pf in sorted(fit_pops.items(), key=lambda kv: kv[0] != "input"):
        if n == name:
            return base
        base += pf.n_cores
    return base


def _fit_packed(graph, qnet, target, capacity_of):
    """TrueNorth / Loihi: greedy packing against neurons (+ copies), axons and synapse memory."""
    tn = target.family == "truenorth"
    off, n_total = _global_offsets(graph)
    max_keys = target.axons_per_core or (1 << 60)
    max_syn = (target.synapse_memory_bits // target.synapse_bits) if target.synapse_memory_bits else (1 << 60)
    names = list(graph.populations)
    pops: dict = {}
    csr = {}
    n_keys = 1
    for name in names:
        d, k = incoming_keys(graph, qnet, name, typed=tn)
        uk, k = np.unique(k, return_inverse=True)    # compact key ids
        n_keys = max(n_keys, uk.size)
        csr[name] = _csr(graph.populations[name].size, d, k.astype(np.int64))
    for _pass in range(2):
        new = {}
        for name in reversed(names):
            pop = graph.populations[name]
            if pop.kind == "input":  # off-chip spikes are sent straight to the axons; no core
                new[name] = PopFit(name, 0, 0, "external input", np.full(pop.size, -1, np.int64))
                continue
            cap = capacity_of(name)
            ptr, keys = csr[name]
            copies = _fanout_copies(graph, qnet, {**pops, **new}, name, tn)
            fan = np.zeros(pop.size, np.int64) if tn else copies
            slots = copies if tn else np.ones(pop.size, np.int64)
            max_fan = target.fanout_axons_per_core or (1 << 60)
            order = default_order(pop, cap)
            core_of = np.empty(pop.size, np.int64)
            stats = np.zeros(4, np.int64)
            n_cores = _pack(order, ptr, keys, slots, fan, n_keys, cap, max_keys, max_syn, max_fan, core_of, stats)
            if stats[3] >= 0:
                i = int(stats[3])
                nk = len(np.unique(keys[ptr[i]:ptr[i + 1]]))
                if not tn and fan[i] > max_fan:
                    raise MappingError(f"layer {name!r}: neuron {i} sends to {int(fan[i])} cores, more than "
                                       f"{target.name}'s {max_fan} fan-out axons per core")
                if copies[i] > cap:
                    raise MappingError(f"layer {name!r}: neuron {i} drives {int(copies[i])} axons (destination "
                                       f"cores x axon types) and needs as many copies, more than "
                                       f"{target.name}'s {cap} neurons per core")
                if nk > max_keys:
                    raise MappingError(f"layer {name!r}: neuron {i} has {nk} distinct inputs"
                                       f"{' (source, axon type)' if tn else ''}, more than {target.name}'s "
                                       f"{max_keys} axons per core")
                raise MappingError(f"layer {name!r}: neuron {i} has {int(ptr[i + 1] - ptr[i])} synapses, more than "
                                   f"a core's synapse memory holds ({max_syn} x {target.synapse_bits} bits)")
            bound = "neurons_per_core"
            if stats[1] >= max_keys:
                bound = "axons_per_core"
            elif stats[2] >= max_syn:
                bound = "synapse_memory_bits"
            new[name] = PopFit(name, int(n_cores), cap, bound, core_of, copies if tn else None)
        pops = {n: new[n] for n in names}
    splitters = int(sum(int((p.copies - 1).sum()) for p in pops.values() if p.copies is not None))
    fit = Fit(target, pops, splitters, 0)
    lim = target.max_delay_ticks
    for proj in graph.projections:
        lo, hi = qnet.schedule.delay_ticks[proj.name]
        if hi > lim:
            raise MappingError(f"projection {proj.name!r}: delay of {hi} ticks exceeds {target.name}'s maximum of "
                               f"{lim} ticks (max_delay_ticks)")
    if target.fanout_axons_per_core:
        for name, pf in pops.items():
            if pf.n_cores == 0:
                continue
            copies = _fanout_copies(graph, qnet, pops, name, False)
            fan = np.bincount(pf.core_of, weights=copies, minlength=pf.n_cores)
            if fan.size and fan.max() > target.fanout_axons_per_core:
                raise MappingError(f"layer {name!r}: a core drives {int(fan.max())} fan-out axons, more than "
                                   f"{target.name}'s {target.fanout_axons_per_core} (fanout_axons_per_core)")
    if splitters:
        fit.notes.append(f"{splitters} splitter neuron(s) inserted: a TrueNorth neuron has one target axon")
    return fit


def _fit_dynapcnn(graph, qnet, target):
    from ..targets.dynapcnn import kernel_memory, neuron_memory
    layers = [n for n, p in graph.populations.items() if p.kind != "input"]
    if len(layers) > len(target.layer_cores):
        raise MappingError(f"the network has {len(layers)} layers, more than {target.name}'s "
                           f"{len(target.layer_cores)} layer cores")
    need = {}
    for name in layers:
        pop = graph.populations[name]
        ins = graph.incoming(name)
        if len(ins) != 1:
            raise MappingError(f"layer {name!r}: {len(ins)} incoming projections; a DYNAP-CNN layer core has one "
                               "input convolution")
        proj = ins[0]
        if pop.kind not in ("if", "lif"):
            raise MappingError(f"layer {name!r}: {pop.kind} neurons; DYNAP-CNN layer cores are integrate-and-fire")
        if proj.kind == "conv":
            co, ci_g, kh, kw = proj.weight.shape
            ci = ci_g * proj.groups
            _, ho, wo = proj.out_shape
            for what, val, lim in (("kernel size", max(kh, kw), target.max_kernel),
                                   ("padding", max(proj.padding), target.max_padding),
                                   ("output channels", co, target.max_channels),
                                   ("input feature map size", max(proj.in_shape[1:]), target.max_input_size)):
                if lim is not None and val > lim:
                    raise MappingError(f"layer {name!r}: {what} {val} exceeds {target.name}'s limit of {lim}")
            for st in proj.stride:
                if target.strides and st not in target.strides:
                    raise MappingError(f"layer {name!r}: stride {st} is not one of {target.name}'s {target.strides}")
        else:
            # a dense layer is a convolution whose kernel covers the whole input (sinabs' conversion)
            co = proj.n_dst
            src_shape = graph.populations[proj.src].shape
            if proj.kind == "pool_dense":
                src_shape = proj.pool_shape
            if len(src_shape) == 3:
                ci, kh, kw = src_shape
            else:
                ci, kh, kw = src_shape[0], 1, 1
            ho = wo = 1
            if max(kh, kw) > (target.max_kernel or 10 ** 9):
                raise MappingError(f"layer {name!r}: a dense layer over a {kh}x{kw} input needs a {kh}x{kw} kernel; "
                                   f"{target.name} allows at most {target.max_kernel}x{target.max_kernel}")
        need[name] = (kernel_memory(ci, co, kh, kw), neuron_memory(co, ho, wo))
    for name in layers:
        outs = {p.dst for p in graph.outgoing(name)}
        if len(outs) > (target.destinations_per_layer or 10 ** 9):
            raise MappingError(f"layer {name!r} feeds {len(outs)} layers; a {target.name} layer core has at most "
                               f"{target.destinations_per_layer} destinations (destinations_per_layer)")
    # bipartite matching of layers to layer cores (augmenting paths)
    cores = target.layer_cores
    ok = {n: [c for c, lc in enumerate(cores) if need[n][0] <= lc.kernel_memory and need[n][1] <= lc.neuron_memory]
          for n in layers}
    match_core: dict[int, str] = {}

    def augment(n, seen):
        for c in ok[n]:
            if c in seen:
                continue
            seen.add(c)
            if c not in match_core or augment(match_core[c], seen):
                match_core[c] = n
                return True
        return False

    for n in sorted(layers, key=lambda n: len(ok[n])):
        if not ok[n]:
            km, nm = need[n]
            big_k = max(c.kernel_memory for c in cores)
            big_n = max(c.neuron_memory for c in cores)
            raise MappingError(f"layer {n!r}: needs {km} kernel-memory and {nm} neuron-memory entries; no "
                               f"{target.name} layer core has both (largest: {big_k} kernel, {big_n} neuron)")
        if not augment(n, set()):
            raise MappingError(f"layers {layers}: no assignment to {target.name}'s layer cores fits every layer's "
                               "kernel and neuron memory")
    core_for = {n: c for c, n in match_core.items()}
    pops = {}
    for name, pop in graph.populations.items():
        if pop.kind == "input":   # the sensor / external events feed the first layer core directly
            pops[name] = PopFit(name, 0, 0, "external input", np.full(pop.size, -1, np.int64))
            continue
        pops[name] = PopFit(name, 1, pop.size, "layer core", np.zeros(pop.size, np.int64),
                            layer_core=core_for.get(name))
    fit = Fit(target, pops)
    fit.notes.append("layer cores: " + ", ".join(f"{n} -> core {c} (kernel {need[n][0]}, neuron {need[n][1]})"
                                                 for n, c in sorted(core_for.items(), key=lambda x: x[1])))
    return fit


def fit(graph: HWGraph, qnet: QNetwork, target, neurons_per_core=None) -> Fit:
    """Split populations into cores (see the module docstring). ``neurons_per_core``: an int for every layer,
    or ``{layer: int}`` (at most the target's limit)."""
    limit = target.neuron_limit

    def capacity_of(name):
        v = neurons_per_core.get(name) if isinstance(neurons_per_core, dict) else neurons_per_core
        cap = int(v) if v else target.neurons_per_core
        if cap > limit or cap < 1:
            raise MappingError(f"layer {name!r}: {cap} neurons per core requested; {target.name} allows 1..{limit}")
        return cap

    if target.family == "spinnaker":
        return _fit_spinnaker(graph, qnet, target, capacity_of)
    if target.family in ("truenorth", "loihi"):
        return _fit_packed(graph, qnet, target, capacity_of)
    return _fit_dynapcnn(graph, qnet, target)
