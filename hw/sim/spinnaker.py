"""A core-level, integer, tick-based simulator of a network mapped onto SpiNNaker.

It runs what the mapping put on the machine, the way sPyNNaker's neuron and synapse code runs it:

- per core, every tick (``neuron_impl_standard.h``): the ring-buffer slot of this tick is read and
  cleared; the excitatory and inhibitory sums become s16.15 inputs by their left shifts
  (``synapse_row_convert_weight_to_input``: ``weight << shift`` reinterpreted as s16.15), the delta input
  type scales them by ``1 / time_step`` (1 for 1 ms); then the neuron model updates the membrane
  (``lif_closed_form``: ``alpha = I R + V_rest``, ``V = alpha - exp_TC (alpha - V)``; ``if_delta``:
  ``V += I R``, floored at ``V_reset`` for IF_trunc), the static threshold fires at ``V >= V_thresh``
  and resets ``V = V_reset`` (with the refractory count-down of sPyNNaker); s16.15 products are
  ``(a b) >> 15`` (floor), the membrane saturates at the 32-bit range (counted);
- a spike leaves its core as a multicast packet with the core's key; it is routed by *the routing
  tables given* - first match on each chip's (compressed) table, default routing to the opposite link
  when nothing matches, dropped when a packet from a local core matches nothing - so a routing bug
  changes the output; packets that loop or leave the machine are counted as dropped;
- at each destination core the master population table (sorted keys, binary search) finds the synaptic
  rows of the source core, and each synaptic word adds its 16-bit weight to the ring buffer slot
  ``tick + delay`` of its type and neuron. A spike emitted at tick ``t`` is applied at ``t + delay``.

Routes are resolved once per source core by walking the tables with the core's key (every table entry
is checked to leave the neuron bits of the key unmasked, so one walk holds for all neurons of the
core); the tick loop is a numba kernel over flat arrays (one group per concern: neurons, synapses,
deliveries). Counts: spikes, packets, router traversals, link traversals per (chip, link), synaptic
events, saturations, dropped and unexpected packets - the inputs of ``hw.sim.estimates``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np

from ..mapping import tables as T
from ..mapping.expand import per_synapse, synapses
from ..mapping.partition import fit_core_bases
from ..mapping.place import HEX_DIRS
from ..mapping.quantise import FRAC, ONE, STATE_MAX
from ._spikes import run_growing, split_by_population

LIF, IF, LI, SOURCE = 0, 1, 2, 3
EXC, INH = 0, 1


@dataclass
class SimResult:
    spikes: dict                      # population -> (steps int64, neuron int64) of every spike
    n_steps: int
    n_ticks: int
    counts: dict = field(default_factory=dict)
    link_traversals: dict = field(default_factory=dict)   # (chip, link) -> packets
    membrane: dict = field(default_factory=dict)           # LI readouts: population -> [steps, neurons] (state units)

    def raster(self, pop: str, size: int) -> np.ndarray:
        r = np.zeros((self.n_steps, size), np.uint8)
        k, n = self.spikes[pop]
        keep = (k >= 0) & (k < self.n_steps)
        r[k[keep], n[keep]] = 1
        return r


@dataclass
class _Program:
    model: np.ndarray
    core_of_h: np.ndarray
    params: tuple           # exp_tc, v_rest, i_offset, r, v_reset, v_thresh, floor, t_refract, shift_e, shift_i
    h_pop: np.ndarray
    h_neuron: np.ndarray
    syn: tuple              # mpt_ptr, mpt_key, mpt_row0, row_ptr, syn_dst, syn_w, syn_type, syn_delay
    deliv: tuple            # dl_ptr, dl_core, hops_per_packet
    core_key: np.ndarray
    core_h0: np.ndarray
    n_ring: int


def _walk(routing, placement, src_core, core_by_chip_slot, W, H):
    """Cores a packet of ``src_core`` reaches by following the compressed tables, the chips it passes and
    the links it crosses; ``dropped`` counts packets lost on the way."""
    key = int(routing.core_key[src_core])
    start = int(placement.core_chip[src_core])
    out_cores, links, chips = [], [], []
    dropped = 0
    seen = set()
    stack = [(start, -1)]
    while stack:
        chip, arrive = stack.pop()
        if chip in seen:
            dropped += 1          # a loop: the hardware would deliver twice; we count and stop
            continue
        seen.add(chip)
        chips.append(chip)
        table = routing.compressed.get(chip)
        route = T.route_of(table, key, arrive) if table is not None else (1 << ((arrive + 3) % 6) if arrive >= 0 else 0)
        if route == 0:
            dropped += 1
            continue
        x, y = chip % W, chip // W
        for l in range(6):
            if route >> l & 1:
                dx, dy = HEX_DIRS[l]
                nx, ny = x + dx, y + dy
                if not placement.wrap and not (0 <= nx < W and 0 <= ny < H):
                    dropped += 1
                    continue
                nchip = (nx % W) + (ny % H) * W
                links.append((chip, l))
                stack.append((nchip, (l + 3) % 6))
        for slot in range(18):
            if route >> (T.CORE_BIT0 + slot) & 1:
                c = core_by_chip_slot.get((chip, slot))
                if c is None:
                    dropped += 1
                else:
                    out_cores.append(c)
    return out_cores, links, chips, dropped


def build(mapping) -> _Program:
    """Flatten a SpiNNaker mapping into the simulator's arrays."""
    g, fit, q, pl, r = mapping.graph, mapping.fit, mapping.qnet, mapping.placement, mapping.routing
    cores = list(fit.cores())
    bases = fit_core_bases(fit)
    n_cores = len(cores)
    core_h0 = np.zeros(n_cores + 1, np.int64)
    for k, _, nrn in cores:
        core_h0[k + 1] = core_h0[k] + nrn.size
    n_h = int(core_h0[-1])
    model = np.empty(n_h, np.int64)
    core_of_h = np.empty(n_h, np.int64)
    h_pop = np.empty(n_h, np.int64)
    h_neuron = np.empty(n_h, np.int64)
    names = list(g.populations)
    pidx = {n: i for i, n in enumerate(names)}
    par = {k: np.zeros(n_h, np.int64) for k in ("exp_tc", "v_rest", "i_offset", "r", "v_reset", "v_thresh", "floor",
                                                 "t_refract", "v_init")}
    par["floor"][:] = -STATE_MAX - 1
    shift_e = np.zeros(n_cores, np.int64)
    shift_i = np.zeros(n_cores, np.int64)
    h_of = {}  # population -> global h of every neuron
    for k, name, nrn in cores:
        sl = slice(core_h0[k], core_h0[k + 1])
        qp = q.pops[name]
        code = {"spike_source": SOURCE, "lif_closed_form": LIF, "li_readout": LI}.get(qp.model, IF)
        model[sl] = code
        core_of_h[sl] = k
        h_pop[sl] = pidx[name]
        h_neuron[sl] = nrn
        for p in par:
            if p in qp.params:
                par[p][sl] = np.asarray(qp.params[p])[nrn]
        if code == LIF or code == LI:
            par["floor"][sl] = -STATE_MAX - 1
        shift_e[k] = qp.params.get("shift_exc", 0)
        shift_i[k] = qp.params.get("shift_inh", 0)
        h_of.setdefault(name, np.empty(g.populations[name].size, np.int64))[nrn] = np.arange(sl.start, sl.stop)
    # synaptic words per (destination core, source core, source local neuron)
    local_of = {}
    for k, name, nrn in cores:
        arr = local_of.setdefault(name, np.empty(g.populations[name].size, np.int64))
        arr[nrn] = np.arange(nrn.size)
    parts = []
    m = q.schedule.ticks_per_step
    for proj in g.projections:
        qp = q.projs[proj.name]
        s, d, _, dl = synapses(proj)
        wq = per_synapse(proj, qp.q, s, d)
        keep = wq != 0
        s, d, dl, wq = s[keep], d[keep], dl[keep], wq[keep]
        delay = m * dl + q.schedule.stage[proj.dst] - q.schedule.stage[proj.src]
        src_core = fit.pops[proj.src].core_of[s] + bases[proj.src]
        dst_core = fit.pops[proj.dst].core_of[d] + bases[proj.dst]
        parts.append(np.stack([dst_core, src_core, local_of[proj.src][s], h_of[proj.dst][d], np.abs(wq),
                               (wq < 0).astype(np.int64), delay], axis=1))
    allw = np.concatenate(parts) if parts else np.zeros((0, 7), np.int64)
    order = np.lexsort((allw[:, 2], allw[:, 1], allw[:, 0]))
    allw = allw[order]
    # blocks (dst core, src core) -> rows per source local neuron
    blk_key = allw[:, 0] * (n_cores + 1) + allw[:, 1]
    ublk, blk_start = np.unique(blk_key, return_index=True)
    mpt_ptr = np.zeros(n_cores + 1, np.int64)
    np.add.at(mpt_ptr, ublk // (n_cores + 1) + 1, 1)
    mpt_ptr = np.cumsum(mpt_ptr)
    blk_src = ublk % (n_cores + 1)
    mpt_key = r.core_key[blk_src]          # core keys grow with the core id: sorted within each destination
    # one row per neuron of the source core in every block
    src_sizes = np.diff(core_h0)[blk_src]
    mpt_row0 = np.r_[0, np.cumsum(src_sizes)[:-1]].astype(np.int64)
    n_rows = int(src_sizes.sum())
    blk_index = np.searchsorted(ublk, blk_key)
    row = mpt_row0[blk_index] + allw[:, 2]
    row_ptr = np.zeros(n_rows + 1, np.int64)
    np.add.at(row_ptr, row + 1, 1)
    row_ptr = np.cumsum(row_ptr)
    o2 = np.argsort(row, kind="stable")
    syn_dst, syn_w, syn_type, syn_delay = (allw[o2, 3], allw[o2, 4], allw[o2, 5], allw[o2, 6])
    n_ring = 1 << int(np.ceil(np.log2(max(int(syn_delay.max()) + 1 if syn_delay.size else 2, 2))))
    # deliveries from the tables
    W, H = pl.machine
    by_slot = {(int(pl.core_chip[c]), int(pl.core_slot[c])): c for c in range(n_cores)}
    mask_bits = (1 << r.key_bits) - 1
    for t in r.compressed.values():
        if np.any(t.masks & mask_bits):
            raise ValueError(f"table of chip {t.chip} looks at neuron bits of the keys; per-neuron routes are not "
                             "simulated")
    dl_ptr = np.zeros(n_cores + 1, np.int64)
    dl_core = []
    hops = np.zeros(n_cores, np.int64)
    walks = {}
    for c in range(n_cores):
        out, links, chips, dropped = _walk(r, pl, c, by_slot, W, H)
        walks[c] = (links, chips, dropped)
        dl_core.append(np.asarray(sorted(out), np.int64))
        dl_ptr[c + 1] = dl_ptr[c] + len(out)
        hops[c] = len(chips)
    prog = _Program(model, core_of_h, tuple(par[k] for k in ("exp_tc", "v_rest", "i_offset", "r", "v_reset",
                                                             "v_thresh", "floor", "t_refract", "v_init")) +
                    (shift_e, shift_i), h_pop, h_neuron,
                    (mpt_ptr, mpt_key, mpt_row0, row_ptr, syn_dst, syn_w, syn_type, syn_delay),
                    (dl_ptr, np.concatenate(dl_core) if dl_core else np.zeros(0, np.int64), hops),
                    r.core_key.astype(np.int64), core_h0, n_ring)
    prog.walks = walks
    prog.h_of = h_of
    prog.names = names
    return prog


@numba.njit(cache=True)
def _find_block(mpt_ptr, mpt_key, dst_core, key):
    lo = mpt_ptr[dst_core]
    hi = mpt_ptr[dst_core + 1]
    while lo < hi:
        mid = (lo + hi) // 2
        if mpt_key[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    if lo < mpt_ptr[dst_core + 1] and mpt_key[lo] == key:
        return lo
    return -1


@numba.njit(cache=True)
def _run(n_ticks, model, core_of_h, params, syn, deliv, core_key, core_h0, n_ring, input_h, input_tick,
         input_count, scale_raw, out_tick, out_h, counts, rec_h, rec_every, rec_offset, rec_v, spikes_h):
    exp_tc, v_rest, i_off, rmem, v_reset, v_thresh, floor, t_refract, v_init, shift_e, shift_i = params
    mpt_ptr, mpt_key, mpt_row0, row_ptr, syn_dst, syn_w, syn_type, syn_delay = syn
    dl_ptr, dl_core, hops = deliv
    n_h = model.shape[0]
    v = v_init.copy()
    refract = np.zeros(n_h, np.int64)
    ring = np.zeros((n_ring, n_h, 2), np.int64)
    n_out = 0
    vmax = np.int64(STATE_MAX)
    vmin = -vmax - 1
    ip = 0
    n_rec = 0
    for t in range(n_ticks):
        slot = t & (n_ring - 1)
        ns = 0
        # spike sources (input): count packets of this tick
        while ip < input_tick.shape[0] and input_tick[ip] == t:
            h = input_h[ip]
            for _ in range(input_count[ip]):
                spikes_h[ns] = h
                ns += 1
            ip += 1
        # neuron updates
        for h in range(n_h):
            mdl = model[h]
            if mdl == 3:
                continue
            c = core_of_h[h]
            exc = ring[slot, h, 0]
            inh = ring[slot, h, 1]
            ring[slot, h, 0] = 0
            ring[slot, h, 1] = 0
            inp = (exc << shift_e[c]) - (inh << shift_i[c])
            if scale_raw != (1 << 15):
                inp = (inp * scale_raw) >> 15
            if refract[h] > 0:
                refract[h] -= 1
                continue
            total = inp + i_off[h]
            if mdl == 1:
                nv = v[h] + ((total * rmem[h]) >> 15)
                if nv < floor[h]:
                    nv = floor[h]
            else:
                alpha = ((total * rmem[h]) >> 15) + v_rest[h]
                nv = alpha - ((exp_tc[h] * (alpha - v[h])) >> 15)
            if nv > vmax:
                nv = vmax
                counts[4] += 1
            elif nv < vmin:
                nv = vmin
                counts[4] += 1
            v[h] = nv
            if mdl != 2 and nv >= v_thresh[h]:
                v[h] = v_reset[h]
                refract[h] = t_refract[h]
                spikes_h[ns] = h
                ns += 1
                if n_out < out_tick.shape[0]:
                    out_tick[n_out] = t
                    out_h[n_out] = h
                n_out += 1
        # recording of readout membranes on their network steps
        if rec_h.shape[0] and t >= rec_offset and (t - rec_offset) % rec_every == 0 and n_rec < rec_v.shape[0]:
            for q in range(rec_h.shape[0]):
                rec_v[n_rec, q] = v[rec_h[q]]
            n_rec += 1
        # packets: deliver through the resolved routes to the master population tables
        for q in range(ns):
            h = spikes_h[q]
            c = core_of_h[h]
            key = core_key[c] | (h - core_h0[c])
            counts[0] += 1
            counts[1] += hops[c]
            for e in range(dl_ptr[c], dl_ptr[c + 1]):
                dc = dl_core[e]
                b = _find_block(mpt_ptr, mpt_key, dc, core_key[c])
                if b < 0:
                    counts[3] += 1          # a packet nobody here expects
                    continue
                row = mpt_row0[b] + (key - core_key[c])
                for w in range(row_ptr[row], row_ptr[row + 1]):
                    ring[(t + syn_delay[w]) & (n_ring - 1), syn_dst[w], syn_type[w]] += syn_w[w]
                    counts[2] += 1
    return n_out, n_rec


def simulate(mapping, raster: np.ndarray, n_steps: int | None = None, prog: _Program | None = None) -> SimResult:
    """Run ``raster`` ``[T, *input_shape]`` (event counts per network step) through the mapped network."""
    prog = prog or build(mapping)
    g, sch = mapping.graph, mapping.schedule
    m = sch.ticks_per_step
    raster = np.asarray(raster)
    T_steps = raster.shape[0] if n_steps is None else int(n_steps)
    n_ticks = m * T_steps + sch.depth_ticks + 1
    flat = raster.reshape(raster.shape[0], -1)
    k, i = np.nonzero(flat[:T_steps])
    cnt = flat[k, i].astype(np.int64)
    h_in = prog.h_of["input"][i]
    tick = m * k + sch.stage["input"]
    o = np.lexsort((h_in, tick))
    scale_raw = int(round(ONE / (mapping.target.tick_s * 1e3)))
    cap = max(1 << 16, int(cnt.sum()) * 64)
    counts = np.zeros(8, np.int64)
    li = [n for n, p in g.populations.items() if p.kind == "li"]
    rec_h = np.concatenate([prog.h_of[n] for n in li]) if li else np.zeros(0, np.int64)
    rec_every = m
    rec_offset = sch.stage[li[0]] if li else 0
    rec_v = np.zeros((T_steps if li else 0, rec_h.size), np.int64)
    per_tick = np.bincount(tick, weights=cnt).max() if tick.size else 0
    spikes_h = np.empty(prog.model.size + int(per_tick) + 1, np.int64)

    def run(out_tick, out_h):
        counts[:] = 0
        return _run(n_ticks, prog.model, prog.core_of_h, prog.params, prog.syn, prog.deliv, prog.core_key,
                    prog.core_h0, prog.n_ring, h_in[o], tick[o], cnt[o], scale_raw, out_tick, out_h, counts,
                    rec_h, rec_every, rec_offset, rec_v, spikes_h)

    ot, oh, (n_out, n_rec) = run_growing(run, cap)
    spikes, off_grid = split_by_population(prog.names, sch.stage, m, ot, prog.h_pop[oh], prog.h_neuron[oh])
    links = {}
    # link traversals: packets of each core x its walk's links
    n_per_core = np.bincount(prog.core_of_h[oh], minlength=prog.core_h0.size - 1)
    n_in_core = np.bincount(prog.core_of_h[h_in], weights=cnt, minlength=prog.core_h0.size - 1) if h_in.size else 0
    per_core = n_per_core + n_in_core
    dropped = 0
    for c, (lks, _chips, d) in prog.walks.items():
        if per_core[c]:
            for key in lks:
                links[key] = links.get(key, 0) + int(per_core[c])
            dropped += d * int(per_core[c])
    membrane = {}
    if li:
        vv = rec_v[:n_rec].astype(np.float64) / ONE
        o0 = 0
        for n in li:
            sz = g.populations[n].size
            membrane[n] = vv[:, o0:o0 + sz] / mapping.qnet.pops[n].scale
            o0 += sz
    res = SimResult(spikes, T_steps, n_ticks,
                    {"spikes": int(n_out), "packets": int(counts[0]), "router_traversals": int(counts[1]),
                     "synaptic_events": int(counts[2]), "unexpected_packets": int(counts[3]),
                     "saturations": int(counts[4]), "dropped_packets": int(dropped), "off_grid_spikes": off_grid,
                     "link_traversals": int(sum(links.values())), "ticks": n_ticks,
                     "active_cores": int(np.count_nonzero(per_core)), "cores": int(prog.core_h0.size - 1)},
                    links, membrane)
    return res
