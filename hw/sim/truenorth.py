"""A core-level, integer, tick-based simulator of a network mapped onto TrueNorth.

Each core has up to 256 axons, a binary crossbar and up to 256 neurons; each axon has a type ``G`` and
each neuron a signed weight per type ``s^G``. Per tick (Cassidy et al. 2013, as NeMo's ``tn_neuron.c``
implements it, deterministic settings only):

1. every axon that received a spike for this tick adds ``s_j^{G(axon)}`` to each neuron it connects to;
2. leak: ``V += lambda`` (``epsilon = 0``) or ``V += sgn(V) lambda`` (leak reversal, ``epsilon = 1``), and
   with leak reversal a leak that would change the sign of ``V`` stops at 0;
3. the membrane saturates at +-393,216 (NeMo ``overUnderflowCheck``; an overflow fires);
4. ``V >= alpha``: spike, reset by ``gamma`` (0: ``V = R``; 1: ``V = V - alpha``; 2: no reset);
   else ``V < -beta``: ``kappa = 1`` saturates at ``-beta``, ``kappa = 0`` resets to ``-R`` / ``V + beta`` / ``V``.

A spike goes to the targets the mapping gave the neuron and its splitter copies: the axon on the
destination core and the delivery tick (``delay`` ticks later, 1-15). The copies share the neuron's
crossbar column and parameters, so they fire together; the simulator updates the neuron once and sends
to every copy's target (exactly what the copies do). Axon inputs are binary per tick: two spikes for one
axon in one tick are one event (as on the chip); network inputs with counts > 1 are counted when clipped.
"""
from __future__ import annotations

import numba
import numpy as np

from ..mapping.expand import synapses
from ..mapping.fit import _global_offsets, _types_of
from ._spikes import run_growing, split_by_population
from ..mapping.partition import fit_core_bases
from ..targets.truenorth import MEMBRANE_LIMIT
from .spinnaker import SimResult


def build(mapping):
    g, fit, q, r = mapping.graph, mapping.fit, mapping.qnet, mapping.routing
    off, n_total = _global_offsets(g)
    names = list(g.populations)
    bases = fit_core_bases(fit)
    sch = q.schedule
    # neuron parameters per global neuron (inputs: sources only)
    par = {k: np.zeros(n_total, np.int64) for k in ("leak", "epsilon", "alpha", "beta", "kappa", "gamma", "reset")}
    weights = np.zeros((n_total, 4), np.int64)
    is_src = np.zeros(n_total, np.bool_)
    for n in names:
        sl = slice(off[n], off[n] + g.populations[n].size)
        qp = q.pops[n]
        if qp.model == "spike_source":
            is_src[sl] = True
            continue
        for k in par:
            par[k][sl] = qp.params[k]
        weights[sl] = qp.params["weights"]
    # axons: global axon id = (core, axon index); crossbar rows = (axon -> neurons)
    n_cores = int(r.axons_per_core.size)
    ax_base = np.r_[0, np.cumsum(r.axons_per_core)].astype(np.int64)
    n_axons = int(ax_base[-1])
    ax_type = np.zeros(n_axons, np.int64)
    rows = []
    for proj in g.projections:
        s, d, _, dl = synapses(proj)
        t = _types_of(proj, q, s, d)
        keep = t >= 0
        s, d, t, dl = s[keep], d[keep], t[keep], dl[keep]
        delay = sch.ticks_per_step * dl + sch.stage[proj.dst] - sch.stage[proj.src]
        dcore = fit.pops[proj.dst].core_of[d] + bases[proj.dst]
        rows.append(np.stack([dcore, off[proj.src] + s, t, delay, off[proj.dst] + d], axis=1))
    allr = np.concatenate(rows) if rows else np.zeros((0, 5), np.int64)
    # axon index of each synapse: its (src, type, delay) in the destination core's sorted axon keys
    ax_of = np.full(allr.shape[0], -1, np.int64)
    order = np.lexsort((allr[:, 3], allr[:, 2], allr[:, 1], allr[:, 0]))
    allr = allr[order]
    ck = ((allr[:, 0] * (n_total + 1) + allr[:, 1]) * 4 + allr[:, 2]) * 64 + allr[:, 3]
    akeys = []
    for c in range(n_cores):
        k = r.axon_key.get(c)
        if k is None:
            continue
        akeys.append(((c * (n_total + 1) + k[:, 0]) * 4 + k[:, 1]) * 64 + k[:, 2])
    akeys = np.concatenate(akeys) if akeys else np.zeros(0, np.int64)
    # the routing numbered axons core by core in sorted (src, type, delay) order: global id = rank in akeys
    srt = np.argsort(akeys, kind="stable")
    ax_of = srt[np.searchsorted(akeys[srt], ck)] if akeys.size else ax_of
    if akeys.size and not np.array_equal(akeys[ax_of], ck):
        raise ValueError("a synapse has no axon in the routing's axon table")
    ax_type[ax_of] = allr[:, 2]
    # crossbar: axon -> destination neurons (unique)
    pair = np.unique(ax_of * (n_total + 1) + allr[:, 4])
    xb_ax, xb_nrn = pair // (n_total + 1), pair % (n_total + 1)
    xb_ptr = np.zeros(n_axons + 1, np.int64)
    np.add.at(xb_ptr, xb_ax + 1, 1)
    xb_ptr = np.cumsum(xb_ptr)
    # targets of every source neuron (its copies): (global axon, delay)
    pop_off = np.array([off[n] for n in names], np.int64)
    tg_src = pop_off[r.src_pop] + r.src_neuron if r.src_pop.size else np.zeros(0, np.int64)
    valid = r.dst_core >= 0
    tg_ax = np.where(valid, ax_base[np.maximum(r.dst_core, 0)] + np.maximum(r.axon, 0), -1)
    o = np.argsort(tg_src, kind="stable")
    tg_src, tg_ax, tg_dl = tg_src[o], tg_ax[o], r.delay[o]
    tg_ptr = np.zeros(n_total + 1, np.int64)
    np.add.at(tg_ptr, tg_src + 1, 1)
    tg_ptr = np.cumsum(tg_ptr)
    return {"par": tuple(par[k] for k in ("leak", "epsilon", "alpha", "beta", "kappa", "gamma", "reset")),
            "weights": weights, "is_src": is_src, "ax_type": ax_type, "xb": (xb_ptr, xb_nrn),
            "targets": (tg_ptr, tg_ax, tg_dl), "off": off, "n_total": n_total, "names": names,
            "n_axons": n_axons}


@numba.njit(cache=True)
def _run(n_ticks, par, weights, is_src, ax_type, xb, targets, n_axons, in_g, in_tick, out_tick, out_g, counts):
    leak, eps, alpha, beta, kappa, gamma, reset = par
    xb_ptr, xb_nrn = xb
    tg_ptr, tg_ax, tg_dl = targets
    n = leak.shape[0]
    v = np.zeros(n, np.int64)
    buf = np.zeros((16, n_axons), np.bool_)
    fired = np.empty(n, np.int64)
    n_out = 0
    ip = 0
    lim = MEMBRANE_LIMIT
    for t in range(n_ticks):
        slot = t & 15
        nf = 0
        while ip < in_tick.shape[0] and in_tick[ip] == t:
            fired[nf] = in_g[ip]
            nf += 1
            ip += 1
        # 1. integrate the axons active this tick
        for a in range(n_axons):
            if buf[slot, a]:
                buf[slot, a] = False
                counts[1] += 1
                ty = ax_type[a]
                for e in range(xb_ptr[a], xb_ptr[a + 1]):
                    j = xb_nrn[e]
                    v[j] += weights[j, ty]
                    counts[2] += 1
        # 2.-4. leak, saturation, threshold and reset
        for j in range(n):
            if is_src[j]:
                continue
            old = v[j]
            if eps[j]:
                sg = 1 if old > 0 else (-1 if old < 0 else 0)
                nv = old + sg * leak[j]
                if sg != 0 and ((old > 0 and nv < 0) or (old < 0 and nv > 0)):
                    nv = 0
            else:
                nv = old + leak[j]
            spike = False
            if nv > lim:
                nv = lim
                spike = True
                counts[3] += 1
            elif nv < -lim:
                nv = -lim
                counts[3] += 1
            if spike or nv >= alpha[j]:
                spike = True
                if gamma[j] == 0:
                    nv = reset[j]
                elif gamma[j] == 1:
                    nv = nv - alpha[j]
            elif nv < -beta[j]:
                if kappa[j]:
                    nv = -beta[j]
                elif gamma[j] == 0:
                    nv = -reset[j]
                elif gamma[j] == 1:
                    nv = nv + beta[j]
            v[j] = nv
            if spike:
                fired[nf] = j
                nf += 1
                if n_out < out_tick.shape[0]:
                    out_tick[n_out] = t
                    out_g[n_out] = j
                n_out += 1
        # 5. spikes to their targets
        for q in range(nf):
            j = fired[q]
            counts[0] += 1
            for e in range(tg_ptr[j], tg_ptr[j + 1]):
                a = tg_ax[e]
                if a >= 0:
                    buf[(t + tg_dl[e]) & 15, a] = True
                    counts[4] += 1
    return n_out


def simulate(mapping, raster: np.ndarray, n_steps: int | None = None, prog=None) -> SimResult:
    prog = prog or build(mapping)
    g, sch = mapping.graph, mapping.schedule
    m = sch.ticks_per_step
    raster = np.asarray(raster)
    T_steps = raster.shape[0] if n_steps is None else int(n_steps)
    n_ticks = m * T_steps + sch.depth_ticks + 1
    flat = raster.reshape(raster.shape[0], -1)[:T_steps]
    k, i = np.nonzero(flat)
    clipped = int((flat[k, i] > 1).sum())
    tick = m * k + sch.stage["input"]
    o = np.lexsort((i, tick))
    counts = np.zeros(8, np.int64)
    src = (prog["off"]["input"] + i[o]).astype(np.int64)

    def run(out_tick, out_g):
        counts[:] = 0
        return _run(n_ticks, prog["par"], prog["weights"], prog["is_src"], prog["ax_type"], prog["xb"],
                    prog["targets"], prog["n_axons"], src, tick[o].astype(np.int64), out_tick, out_g, counts)

    ot, og, n_out = run_growing(run, 1 << 20)
    names = list(g.populations)
    start = np.array([prog["off"][n] for n in names], np.int64)
    size = np.array([g.populations[n].size for n in names], np.int64)
    pop = np.full(og.size, -1, np.int64)              # -1: a neuron of no population (e.g. a splitter)
    for pi in range(len(names)):
        pop[(og >= start[pi]) & (og < start[pi] + size[pi])] = pi
    spikes, off_grid = split_by_population(names, sch.stage, m, ot, pop, og - start[np.maximum(pop, 0)])
    links = {}
    for (a, b), rr in mapping.routing.link_load.items():
        links[(a, b)] = rr
    return SimResult(spikes, T_steps, n_ticks,
                     {"spikes": int(n_out), "axon_events": int(counts[1]), "synaptic_events": int(counts[2]),
                      "saturations": int(counts[3]), "packets": int(counts[4]), "clipped_input_counts": clipped,
                      "off_grid_spikes": off_grid, "ticks": n_ticks,
                      "active_cores": int(np.count_nonzero(mapping.routing.axons_per_core)),
                      "cores": int(mapping.placement.core_chip.size)}, {}, {})
