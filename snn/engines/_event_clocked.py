"""The event engine's clocked loop (numba): the clocked engine's time grid, driven by events.

Grid step ``k`` (``t0 + k dt``): (1) queue arrivals due at ``k`` and the input events of bin ``k`` are summed
into each neuron's input accumulator ``acc`` (a projection of one Conv2d / SumPool2d walks its tap table
straight into it, any other goes through the operator chain and buffers); (2) every population, in
topological order, takes one step of its model's clocked rule (``snn.neurons.rules.clocked_step``, the
float32 rule the ``ClockedEngine`` kernels call too, same operands in the same order, so both engines give
the same bits); (3) each spike is recorded and sent along the population's projections (zero-delay ones
into later populations' accumulators within the step, delayed ones and recurrent edges through the queue).

A population with one parameter row and a plain LIF/IF model is stepped by a branch-free loop over
0-based slices that LLVM vectorises (a signed index ``off + j`` makes numba test for negative indices,
which stops the vectorisation: 8 -> 2 ns per neuron and step on ``benchmarks/bench_event_engine.py``), then
its spikes are listed in a second pass. It calls the model's own ``lif_step``; ``tests/test_snn_event_fast.py``
checks it against the general path (``fast=False``) and ``tests/test_snn_parity.py`` against the
``ClockedEngine``. Resumable like the exact loop (``ctl`` slots of ``_event_exact``).
"""
from __future__ import annotations

from collections import namedtuple

import numpy as np

from .._jit import inline, kernel
from ..neurons import rules
from ..neurons.base import (ALIF, CUBALIF, IF, LIF, C_A, C_CONST, C_G, C_REFSTEPS, C_RESET, C_TH, C_VRESET,
                            refractory_after, refractory_tick)
from ..neurons.lif import lif_step
from . import _event_fanout as fo
from . import _event_heap as eh
from ._event_compile import PATH_TAPS, ROW_SHARED
from ._event_exact import (BETWEEN, CTL_CONSUMED, CTL_INPUT, CTL_MAX_PUSH, CTL_NOUT, CTL_PHASE, CTL_POP,
                           CTL_POS, CTL_TIME, DELIVERING, DONE, NEED_HEAP, NEED_OUT, TESTING, row_of, walk)

ClockedState = namedtuple("ClockedState", [
    "v", "i", "a",       # membrane, CubaLIF current, ALIF adaptation (float32, as the ClockedEngine)
    "ref",               # refractory steps left (int32)
    "acc",               # input charge summed for this step (float64, rounded to float32 at the step)
    "fired",             # per population, from pop_off[p]: the neurons that fired this step
    "n_fired",           # per population: how many
    "flag",              # scratch: spiked this step (the vectorised step's first pass)
    "syn", "spikes",     # per population: synaptic events delivered, spikes emitted
])


@inline
def _acc_taps(st, pr, o, src, wscale, p):
    """Spike ``src`` (weight ``wscale``) through conv operator ``o``, summed into population ``p``'s inputs."""
    op_ip, iaux, W = pr.op_ip, pr.iaux, pr.W
    if src < 0 or src >= op_ip[o, fo.K_NIN]:
        return
    off = pr.pop_off[p]
    geo = fo.conv_geometry(op_ip, o)
    _, _, _, _, sy, sx, h_out, w_out, _, ents, woff = geo
    ci, iy, ix = fo.conv_source(geo, src)
    k0, k1, tb = fo.conv_taps(geo, iaux, ci)
    hw_out = h_out * w_out
    acc = st.acc
    u = np.uint64  # unsigned indices: no negative-index test per access
    n = 0
    for k in range(k0, k1):
        at = u(tb + fo.TAP_STRIDE * k)
        pix = fo.tap_pixel(iy, ix, iaux[at], iaux[at + u(1)], sy, sx, h_out, w_out)
        if pix < 0:
            continue
        e0 = iaux[at + u(2)]
        e1 = iaux[at + u(2 + fo.TAP_STRIDE)]
        for e in range(e0, e1):
            acc[u(off + iaux[u(ents + e)] * hw_out + pix)] += W[u(woff + e)] * wscale
        n += e1 - e0
    st.syn[p] += n


@inline
def _acc_buffer(st, pr, idx, wts, n, p):
    off = pr.pop_off[p]
    size = pr.pop_n[p]
    acc = st.acc
    for k in range(n):
        j = idx[k]
        if j >= 0 and j < size:
            acc[off + j] += wts[k]
    st.syn[p] += n


@inline
def _project(st, pr, q, bufs, proj, op, src, w, k):
    dst = pr.proj_dst[proj]
    if pr.proj_path[proj] == PATH_TAPS and op == pr.proj_op0[proj]:
        _acc_taps(st, pr, op, src, w, dst)
    else:
        n, second = walk(pr, q, bufs, proj, op, k, src, w)
        if second:
            _acc_buffer(st, pr, bufs.c_idx, bufs.c_w, n, dst)
        else:
            _acc_buffer(st, pr, bufs.b_idx, bufs.b_w, n, dst)


@inline
def _emit(st, pr, q, bufs, p, j, k):
    for kk in range(pr.pp_ptr[p], pr.pp_ptr[p + 1]):
        proj = pr.pp_list[kk]
        d = pr.proj_delay[proj]
        if d != 0:
            eh.push(q, k + d, pr.proj_op0[proj], proj, j, 1.0)
        else:
            _project(st, pr, q, bufs, proj, pr.proj_op0[proj], j, 1.0, k)


@kernel
def _step_plain(st, pr, p):
    """One step of a LIF/IF population with one parameter row: ``lif_step`` in a branch-free pass over
    0-based slices (it vectorises), then a pass listing the spikes. Returns their number."""
    cp = pr.cpar
    r = pr.pop_row[p]
    off = pr.pop_off[p]
    size = pr.pop_n[p]
    a, cst, g, th, vr = cp[r, C_A], cp[r, C_CONST], cp[r, C_G], cp[r, C_TH], cp[r, C_VRESET]
    reset_code = np.int64(cp[r, C_RESET])
    n_ref = np.int32(cp[r, C_REFSTEPS])
    vs = st.v[off:off + size]
    accs = st.acc[off:off + size]
    refs = st.ref[off:off + size]
    fl = st.flag[off:off + size]
    for j in range(vs.shape[0]):
        qj = np.float32(accs[j])
        accs[j] = 0.0
        masked, rg = refractory_tick(refs[j], n_ref)
        _u, s, vs[j] = lif_step(vs[j], qj, masked, a, cst, g, th, vr, reset_code)
        refs[j] = refractory_after(rg, s, n_ref)
        fl[j] = s
    nf = 0
    for j in range(fl.shape[0]):
        if fl[j]:
            st.fired[off + nf] = j
            nf += 1
    return nf


@kernel
def step_population(st, pr, p):
    """One clocked step of population ``p`` (``rules.clocked_step`` per neuron); lists the neurons that
    fired in ``fired[pop_off[p]:]`` and returns their number."""
    model = pr.pop_model[p]
    if pr.pop_rmode[p] == ROW_SHARED and (model == LIF or model == IF):
        return _step_plain(st, pr, p)
    cp = pr.cpar
    off = pr.pop_off[p]
    nf = 0
    for j in range(pr.pop_n[p]):
        g = off + j
        r = row_of(pr, p, j)
        qg = np.float32(st.acc[g])
        st.acc[g] = 0.0
        n_ref = np.int32(cp[r, C_REFSTEPS])
        masked, rg = refractory_tick(st.ref[g], n_ref)
        i0 = st.i[g] if model == CUBALIF else np.float32(0.0)
        a0 = st.a[g] if model == ALIF else np.float32(0.0)
        _u, s, v1, i1, a1 = rules.clocked_step(model, cp, r, st.v[g], i0, a0, qg, masked)
        st.v[g] = v1
        if model == CUBALIF:
            st.i[g] = i1
        elif model == ALIF:
            st.a[g] = a1
        st.ref[g] = refractory_after(rg, s, n_ref)
        if s:
            st.fired[off + nf] = j
            nf += 1
    return nf


@kernel
def run_clocked(pr, st, q, bufs, out, in_step, in_idx, ctl, k_limit):
    """Run grid steps ``k < k_limit``."""
    n_in = in_step.shape[0]
    npop = pr.pop_model.shape[0]
    n_src = pr.pop_n[0]
    max_push = ctl[CTL_MAX_PUSH]
    cap_out = out.t.shape[0]
    while True:
        if ctl[CTL_PHASE] == BETWEEN:
            if ctl[CTL_TIME] >= k_limit:
                return DONE
            ctl[CTL_PHASE] = DELIVERING
        k = ctl[CTL_TIME]
        if ctl[CTL_PHASE] == DELIVERING:
            while q.size[eh.COUNT] > 0 and q.t[0] <= k:
                if eh.free(q) < max_push:
                    return NEED_HEAP
                _, ea, eb, ec, ew = eh.pop(q)
                if ea >= 0:
                    _project(st, pr, q, bufs, eb, ea, ec, ew, k)
            while ctl[CTL_INPUT] < n_in and in_step[ctl[CTL_INPUT]] <= k:
                if eh.free(q) < max_push:
                    return NEED_HEAP
                j = in_idx[ctl[CTL_INPUT]]
                if j >= 0 and j < n_src and in_step[ctl[CTL_INPUT]] == k:
                    _emit(st, pr, q, bufs, 0, j, k)
                ctl[CTL_INPUT] += 1
                ctl[CTL_CONSUMED] += 1
            ctl[CTL_PHASE] = TESTING
            ctl[CTL_POP] = 1
            ctl[CTL_POS] = -1
        while ctl[CTL_POP] < npop:
            p = ctl[CTL_POP]
            off = pr.pop_off[p]
            if ctl[CTL_POS] < 0:
                nf = step_population(st, pr, p)
                st.n_fired[p] = nf
                st.spikes[p] += nf
                ctl[CTL_POS] = 0
            rec = pr.pop_record[p] != 0
            fans_out = pr.pp_ptr[p] < pr.pp_ptr[p + 1]
            while ctl[CTL_POS] < st.n_fired[p]:
                if eh.free(q) < max_push:
                    return NEED_HEAP
                if rec and ctl[CTL_NOUT] >= cap_out:
                    return NEED_OUT
                j = st.fired[off + ctl[CTL_POS]]
                if rec:
                    kk = ctl[CTL_NOUT]
                    out.t[kk] = k
                    out.pop[kk] = p
                    out.idx[kk] = j
                    ctl[CTL_NOUT] = kk + 1
                if fans_out:
                    _emit(st, pr, q, bufs, p, j, k)
                ctl[CTL_POS] += 1
            ctl[CTL_POP] += 1
            ctl[CTL_POS] = -1
        ctl[CTL_PHASE] = BETWEEN
        ctl[CTL_TIME] += 1
