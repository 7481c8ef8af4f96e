"""The event engine's exact (continuous-time) loop, in stages (numba).

Times are int64 picoseconds after the engine's origin. Everything that happens at one instant ``t`` is one
*time group*:

1. ``_deliver_queue``: every queue entry due at ``t`` is delivered: an arrival continues its projection
   (``_project``), a predicted crossing touches its neuron without input;
2. ``_deliver_inputs``: every input event at ``t`` is a spike of population 0 (``_emit``);
3. ``_test``: population by population in topological order, each neuron touched at ``t`` is tested once;
   a spike travels at once along zero-delay projections (to later populations) and is queued otherwise.

So simultaneous inputs sum before the threshold test, like one step of the clocked engine. A *touch*
(``_touch``) decays a neuron to ``t`` with its model's rule the first time it is reached at ``t``, marks it
for the test, and applies the input's jump (dropped while refractory). The rules are those of
``snn.neurons.rules``.

The loop is a resumable state machine: ``ctl`` (slots ``CTL_*``) says where it is; when the queue or the
output buffer might overflow it returns ``NEED_HEAP`` / ``NEED_OUT`` *before* changing anything, Python grows
or drains the arrays (by doubling, outside every loop) and calls again.

Queue entries (``_event_heap``): an arrival ``(t, a=operator, b=projection, c=element, w=weight)`` continues
projection ``b`` from operator ``a`` with element ``c`` of weight ``w`` (a delayed spike enters at the first
operator); a crossing check ``(t, a=-1, b=population, c=neuron)`` is a threshold crossing predicted for that
neuron, valid while ``t_pred`` still holds ``t``.

Speed (``benchmarks/bench_event_engine.py``, ``benchmarks/bench_corners.py``): the loop and its stages
are compiled without reference counting (``snn._jit``; with it, the arrays the inlined helpers bind cost
more than the synapses); the stages and what runs per spike or per synapse are inlined, so a time group of
the camera network runs without a call. A projection made of one Conv2d / SumPool2d walks its tap table
and touches each target as it is produced (``PATH_TAPS``); any other goes through the operator chain into
buffers (``walk``) and is then touched target by target (``_deliver_buffer``). The decay factor of a
LIF/LI population with one time constant is reused across consecutive targets that were last updated
together (the output channels of one pixel) and memoised for whole-microsecond elapsed times below
``TAB_N`` us, filled lazily by ``lif.lif_decay`` itself, so it holds exactly what the rule computes. The
refractory drop is a select, not a branch (unpredictable once neurons fire). An IF population without
bias current has no free evolution: its touches skip the last-update time.

State layout (``state_slot``): with ``fast=True`` a ``(C, H, W)`` population of at least
``_event_compile.CHANNELS_LAST_MIN`` (16) channels has its state arrays indexed channels-last, ``pixel * C + channel``, while neuron indices everywhere else (touched lists, queue entries,
output spikes, parameter rows) stay flat C order. A spike walked through a conv touches every output
channel at a few pixels: in C order those targets lie ``H W`` elements apart, each in its own cache line
and, at power-of-two strides, in the same cache sets. A perf profile of ``bench_corners.py``'s
``corners/snn-engine`` (1312 latch channels on a 32x32 crop) put 85 % of the loop's samples on the loads
of ``touched``, ``t_last``, ``v`` and ``t_spike`` that followed; channels-last made the network ~1.9x
faster (CPU time, same run: ``benchmarks/bench_engine_compare.py``). It changes where values live, not
which operations run or in what order, so results are bit-identical to ``fast=False`` (flat C order):
``tests/test_snn_event_layout.py``, ``tests/test_snn_event_fast.py``.
"""
from __future__ import annotations

from collections import namedtuple

import numpy as np

from .._jit import inline, kernel
from ..neurons import rules
from ..neurons.base import ALIF, CUBALIF, LI, LIF, P_GAIN, P_REFRAC_PS, P_TAU, P_VINF, P_VTH, PS
from ..neurons.lif import lif_decay, lif_relax
from . import _event_fanout as fo
from . import _event_heap as eh
from ._event_compile import PATH_TAPS, ROW_CHANNEL, ROW_SHARED

DONE, NEED_HEAP, NEED_OUT = 0, 1, 2
# ctl slots
(CTL_INPUT,      # next input event
 CTL_PHASE,      # BETWEEN / DELIVERING / TESTING
 CTL_POP,        # population being tested
 CTL_POS,        # position in its touched list
 CTL_TIME,       # the current time group (ps)
 CTL_NOUT,       # output spikes written
 CTL_MAX_PUSH,   # most queue entries one delivery or one spike can push
 CTL_CONSUMED,   # input events consumed (all calls)
 ) = range(8)
CTL_SIZE = 8
BETWEEN, DELIVERING, TESTING = 0, 1, 2
TAB_N = 1 << 14          # memoised decay factors per population: elapsed 0 .. TAB_N - 1 us
TAB_UNIT = 1_000_000     # ps per memo entry (1 us)

ExactState = namedtuple("ExactState", [
    "v", "i", "a",       # membrane, CubaLIF current, ALIF adaptation (float64)
    "t_last",            # time each neuron's state refers to (ps)
    "t_spike",           # its last spike (ps; rules.NEVER before the first)
    "t_pred",            # its pending predicted crossing (ps), -1 when none
    "touched",           # 1 while the neuron waits for this instant's threshold test (int8)
    "touched_list",      # per population, from pop_off[p]: the touched neurons in touch order
    "n_touched",         # per population: the list's length
    "syn", "spikes",     # per population: synaptic events delivered, spikes emitted
])
def new_state(v, i, a, npop: int) -> ExactState:
    """The exact state at rest: membranes ``v``, currents ``i``, adaptations ``a`` (in the state's layout,
    ``_event_compile.state_slots``), no spike yet, nothing touched. (One array per field: with the
    channels-last layout the fields of neighbouring channels share cache lines; one 64-byte record per neuron
    measured 1.4x slower on ``bench_corners.py``'s ``corners/snn-engine``.)"""
    n = v.shape[0]
    return ExactState(v=v, i=i, a=a, t_last=np.zeros(n, np.int64), t_spike=np.full(n, rules.NEVER, np.int64),
                      t_pred=np.full(n, -1, np.int64), touched=np.zeros(n, np.int8),
                      touched_list=np.zeros(n, np.int64), n_touched=np.zeros(npop, np.int64),
                      syn=np.zeros(npop, np.int64), spikes=np.zeros(npop, np.int64))


Buffers = namedtuple("Buffers", "b_idx b_w c_idx c_w")   # the general path's two ping-pong target buffers
Outputs = namedtuple("Outputs", "t pop idx")             # output spikes: time (ps), population, neuron


def new_memo(rows: int) -> np.ndarray:
    """Empty (NaN) memo of decay factors, one row per memoised population."""
    return np.full((max(rows, 1), TAB_N), np.nan)


@inline
def _decay(memo, m, e, tau):
    """``lif_decay`` over ``e`` ps, from memo row ``m`` when ``e`` is a whole number of microseconds."""
    k = e // TAB_UNIT
    if k < TAB_N and k * TAB_UNIT == e:
        f = memo[np.uint64(m), np.uint64(k)]
        if f != f:
            f = lif_decay(e * PS, tau)
            memo[np.uint64(m), np.uint64(k)] = f
    else:
        f = lif_decay(e * PS, tau)
    return f


@inline
def row_of(pr, p, j):
    """Parameter row of neuron ``j`` of population ``p``."""
    mode = pr.pop_rmode[p]
    if mode == ROW_SHARED:
        return pr.pop_row[p]
    if mode == ROW_CHANNEL:
        return pr.pop_row[p] + j // pr.pop_rdiv[p]
    return pr.pop_row[p] + j


@inline
def state_slot(pr, p, j):
    """Index into the state arrays of neuron ``j`` (flat C order) of population ``p``: ``pop_off[p] + j``, or
    channels-last ``pop_off[p] + pixel * C + channel`` where ``pop_cl[p] = C`` (``_event_compile.state_slots``)."""
    return slot_at(pr.pop_off[p], pr.pop_cl[p], pr.pop_hw[p], j)


@inline
def slot_at(off, cl, hw, j):
    """``state_slot`` from the population's ``pop_off``, ``pop_cl``, ``pop_hw`` as values (a loop over one
    population reads them once: inside it they are reloaded per neuron, since a store to any int64 state
    array might alias them)."""
    if cl == 0:
        return off + j
    ch = j // hw
    return off + (j - ch * hw) * cl + ch


@inline
def _shared_params(par, row):
    """(tau, v_inf, gain, refractory ps) of parameter row ``row``."""
    return par[row, P_TAU], par[row, P_VINF], par[row, P_GAIN], par[row, P_REFRAC_PS]


@inline
def _touch(v, i, a, t_last, t_spike, touched, touched_list, par, memo, off, model, memo_row, drift, per_row,
           tau, v_inf, gain, refr, j, gj, row, w, t, nd, last_t0, last_f):
    """Input of weight ``w`` at ``t`` into neuron ``j`` (parameter row ``row``) of the population at
    ``off``, its state at ``gj`` (``state_slot``); returns the updated (touched count, cached last-update time,
    cached decay factor). Takes the
    state arrays themselves, and a shared row's parameters (``tau``, ``v_inf``, ``gain``, ``refr``) as
    values: the callers unpack them once, outside their loops (``per_row``: read them from ``row``).
    Indices are unsigned: numba then skips its negative-index test on every access."""
    g = np.uint64(gj)
    if per_row:
        v_inf = par[row, P_VINF]
        gain = par[row, P_GAIN]
        refr = par[row, P_REFRAC_PS]
    if touched[g] == 0:
        if drift != 0:
            t0 = t_last[g]
            if t > t0:
                if memo_row >= 0:  # LIF/LI with one tau: the rule's factor, memoised and reused while t0 repeats
                    if t0 != last_t0:
                        last_t0 = t0
                        last_f = _decay(memo, memo_row, t - t0, tau)
                    v[g] = lif_relax(v[g], last_f, v_inf)
                else:  # (the current and the adaptation are read and written only by the models that have them)
                    i0 = i[g] if model == CUBALIF else 0.0
                    a0 = a[g] if model == ALIF else 0.0
                    v1, i1, a1 = rules.advance(model, par, row, v[g], i0, a0, (t - t0) * PS)
                    v[g] = v1
                    if model == CUBALIF:
                        i[g] = i1
                    elif model == ALIF:
                        a[g] = a1
                t_last[g] = t
        touched[g] = 1
        touched_list[np.uint64(off + nd)] = j
        nd += 1
    if rules.receives_current(model):  # (two branches: a select would load both arrays)
        x = i[g]
        nx = rules.receive(model, gain, x, w)
        if refr != 0.0:  # inputs within the refractory period are dropped (a select: see the module docstring)
            e = t - t_spike[g]
            if (e > 0) & (e <= refr):
                nx = x
        i[g] = nx
    else:
        x = v[g]
        nx = rules.receive(model, gain, x, w)
        if refr != 0.0:
            e = t - t_spike[g]
            if (e > 0) & (e <= refr):
                nx = x
        v[g] = nx
    return nd, last_t0, last_f


@inline
def _target(pr, p):
    """What a delivery into population ``p`` needs, as values: ``(off, model, memo_row, drift, rmode, row0,
    tau, v_inf, gain, refr, cl)`` (``tau`` .. ``refr``: the first parameter row's, all of them for a shared
    row; ``cl``: ``pop_cl``)."""
    row0 = pr.pop_row[p]
    tau, v_inf, gain, refr = _shared_params(pr.par, row0)
    return (pr.pop_off[p], pr.pop_model[p], pr.pop_memo[p], pr.pop_drift[p], pr.pop_rmode[p], row0,
            tau, v_inf, gain, refr, pr.pop_cl[p])


@inline
def _walk_taps(v, i, a, t_last, t_spike, touched, touched_list, par, memo, iaux, W, geo, tgt, src, wscale, t, nd):
    """Spike ``src`` (weight ``wscale``) at ``t`` through a conv (``geo``, ``fo.conv_geometry``) into a
    population (``tgt``, ``_target``): each target is touched as the tap table produces it, in (ky, kx, co)
    order. Returns (touched count, synaptic events)."""
    n_in, _, _, _, sy, sx, h_out, w_out, _, ents, woff = geo
    off, model, memo_row, drift, rmode, row0, tau, v_inf, gain, refr, cl = tgt
    if src < 0 or src >= n_in:
        return nd, 0
    per_row = rmode != ROW_SHARED
    hw_out = h_out * w_out
    ci, iy, ix = fo.conv_source(geo, src)
    k0, k1, tb = fo.conv_taps(geo, iaux, ci)
    last_t0 = np.int64(-1)
    last_f = 1.0
    n = 0
    u = np.uint64
    for k in range(k0, k1):
        at = u(tb + fo.TAP_STRIDE * k)
        pix = fo.tap_pixel(iy, ix, iaux[at], iaux[at + u(1)], sy, sx, h_out, w_out)
        if pix < 0:
            continue
        e0 = iaux[at + u(2)]
        e1 = iaux[at + u(2 + fo.TAP_STRIDE)]
        for e in range(e0, e1):
            co = iaux[u(ents + e)]
            j = co * hw_out + pix
            gj = off + (j if cl == 0 else pix * cl + co)
            row = row0 if rmode == ROW_SHARED else (row0 + co if rmode == ROW_CHANNEL else row0 + j)
            nd, last_t0, last_f = _touch(v, i, a, t_last, t_spike, touched, touched_list, par, memo, off, model,
                                         memo_row, drift, per_row, tau, v_inf, gain, refr, j, gj, row,
                                         W[u(woff + e)] * wscale, t, nd, last_t0, last_f)
        n += e1 - e0
    return nd, n


@inline
def _deliver_taps(st, pr, memo, o, src, wscale, t, p):
    """A spike ``src`` (weight ``wscale``) at ``t`` through conv operator ``o`` into population ``p``."""
    nd, n = _walk_taps(st.v, st.i, st.a, st.t_last, st.t_spike, st.touched, st.touched_list, pr.par, memo, pr.iaux,
                       pr.W, fo.conv_geometry(pr.op_ip, o), _target(pr, p), src, wscale, t, st.n_touched[p])
    st.syn[p] += n
    st.n_touched[p] = nd


@kernel
def _deliver_buffer(st, pr, memo, idx, wts, n, t, p):
    """Targets ``(idx[k], wts[k])`` at ``t`` into population ``p`` (the general path)."""
    off = pr.pop_off[p]
    size = pr.pop_n[p]
    model = pr.pop_model[p]
    memo_row = pr.pop_memo[p]
    drift = pr.pop_drift[p]
    per_row = pr.pop_rmode[p] != ROW_SHARED
    tau, v_inf, gain, refr = _shared_params(pr.par, pr.pop_row[p])
    v, i, a, t_last, t_spike, touched, touched_list = st.v, st.i, st.a, st.t_last, st.t_spike, st.touched, \
        st.touched_list
    par = pr.par
    nd = st.n_touched[p]
    last_t0 = np.int64(-1)
    last_f = 1.0
    for k in range(n):
        j = idx[k]
        if j < 0 or j >= size:
            continue
        nd, last_t0, last_f = _touch(v, i, a, t_last, t_spike, touched, touched_list, par, memo, off, model, memo_row,
                                     drift, per_row, tau, v_inf, gain, refr, j, state_slot(pr, p, j), row_of(pr, p, j),
                                     wts[k], t, nd, last_t0, last_f)
    st.syn[p] += n
    st.n_touched[p] = nd


@kernel
def walk(pr, q, bufs, proj, op, t, src, w0):
    """Carry ``src`` (weight ``w0``) through projection ``proj`` from operator ``op`` on, queueing what a
    delay holds back. Returns ``(n, second)``: ``n`` targets, in ``c_*`` when ``second`` else ``b_*``.
    (Both modes: ``t`` is ps or a step.)"""
    b_idx, b_w, c_idx, c_w = bufs.b_idx, bufs.b_w, bufs.c_idx, bufs.c_w
    op_ip, W, iaux, D = pr.op_ip, pr.W, pr.iaux, pr.D
    cap = b_idx.shape[0]
    second = False
    b_idx[0] = src
    b_w[0] = w0
    n = 1
    op1 = pr.proj_op1[proj]
    while op < op1 and n > 0:
        kind = op_ip[op, fo.K_KIND]
        if kind == fo.DELAY:
            m = 0
            doff = op_ip[op, fo.K_AUX]
            nin = op_ip[op, fo.K_NIN]
            for k in range(n):
                j = b_idx[k]
                if j < 0 or j >= nin:
                    continue
                d = D[doff + j]
                if d == 0:
                    b_idx[m] = j
                    b_w[m] = b_w[k]
                    m += 1
                else:
                    eh.push(q, t + d, op + 1, proj, j, b_w[k])
            n = m
        elif kind == fo.DENSE and op_ip[op, fo.K_DLY] != 0:
            m = 0
            n_out = op_ip[op, fo.K_NOUT]
            nin = op_ip[op, fo.K_NIN]
            woff = op_ip[op, fo.K_WOFF]
            doff = op_ip[op, fo.K_AUX]
            for k in range(n):
                s = b_idx[k]
                if s < 0 or s >= nin:
                    continue
                for j in range(n_out):
                    w = W[woff + s * n_out + j]
                    if w == 0.0:
                        continue
                    d = D[doff + s * n_out + j]
                    if d == 0:
                        if m < cap:
                            c_idx[m] = j
                            c_w[m] = w * b_w[k]
                            m += 1
                    else:
                        eh.push(q, t + d, op + 1, proj, j, w * b_w[k])
            b_idx, c_idx = c_idx, b_idx
            b_w, c_w = c_w, b_w
            second = not second
            n = m
        else:
            m = 0
            for k in range(n):
                m = fo.fanout(op_ip, op, W, iaux, b_idx[k], b_w[k], c_idx, c_w, m)
            b_idx, c_idx = c_idx, b_idx
            b_w, c_w = c_w, b_w
            second = not second
            n = m
        op += 1
    return n, second


@inline
def _project(st, pr, memo, q, bufs, proj, op, src, w, t):
    """Element ``src`` (weight ``w``) continues projection ``proj`` from operator ``op`` at ``t``."""
    dst = pr.proj_dst[proj]
    if pr.proj_path[proj] == PATH_TAPS and op == pr.proj_op0[proj]:
        _deliver_taps(st, pr, memo, op, src, w, t, dst)
    else:
        n, second = walk(pr, q, bufs, proj, op, t, src, w)
        if second:
            _deliver_buffer(st, pr, memo, bufs.c_idx, bufs.c_w, n, t, dst)
        else:
            _deliver_buffer(st, pr, memo, bufs.b_idx, bufs.b_w, n, t, dst)


@inline
def _emit(st, pr, memo, q, bufs, p, j, t):
    """A spike of neuron ``j`` of population ``p`` (0: an input event) at ``t``, along every projection
    out of ``p``: delayed ones are queued, the others delivered now."""
    for k in range(pr.pp_ptr[p], pr.pp_ptr[p + 1]):
        proj = pr.pp_list[k]
        d = pr.proj_delay[proj]
        if d != 0:
            eh.push(q, t + d, pr.proj_op0[proj], proj, j, 1.0)
        else:
            _project(st, pr, memo, q, bufs, proj, pr.proj_op0[proj], j, 1.0, t)


@inline
def _deliver_queue(st, pr, memo, q, bufs, ctl, t):
    """Stage 1: every queue entry due at ``t``."""
    npop = pr.pop_model.shape[0]
    while q.size[eh.COUNT] > 0 and q.t[0] == t:
        if eh.free(q) < ctl[CTL_MAX_PUSH]:
            return NEED_HEAP
        _, ea, eb, ec, ew = eh.pop(q)
        if ea < 0:  # a predicted crossing: touch the neuron without input
            if eb > 0 and eb < npop and ec >= 0 and ec < pr.pop_n[eb] and st.t_pred[state_slot(pr, eb, ec)] == t:
                row = row_of(pr, eb, ec)
                tau, v_inf, gain, refr = _shared_params(pr.par, row)
                st.n_touched[eb] = _touch(st.v, st.i, st.a, st.t_last, st.t_spike, st.touched, st.touched_list,
                                          pr.par, memo, pr.pop_off[eb], pr.pop_model[eb], pr.pop_memo[eb],
                                          pr.pop_drift[eb], False, tau, v_inf, gain, refr, ec,
                                          state_slot(pr, eb, ec), row, 0.0, t, st.n_touched[eb], np.int64(-1),
                                          1.0)[0]
        else:
            _project(st, pr, memo, q, bufs, eb, ea, ec, ew, t)
    return DONE


@inline
def _deliver_inputs(st, pr, memo, q, bufs, ctl, in_t, in_idx, t):
    """Stage 2: every input event at ``t``, a spike of population 0."""
    n_in = in_t.shape[0]
    n_src = pr.pop_n[0]
    while ctl[CTL_INPUT] < n_in and in_t[ctl[CTL_INPUT]] == t:
        if eh.free(q) < ctl[CTL_MAX_PUSH]:
            return NEED_HEAP
        j = in_idx[ctl[CTL_INPUT]]
        if j >= 0 and j < n_src:
            _emit(st, pr, memo, q, bufs, 0, j, t)
        ctl[CTL_INPUT] += 1
        ctl[CTL_CONSUMED] += 1
    return DONE


@inline
def _fires(v, a, t_spike, t_pred, par, model, cross, per_row, th, refr, g, row, t):
    """The threshold test of neuron ``g`` (parameter row ``row``; ``th``, ``refr``: a shared row's) at ``t``:
    above threshold, or its predicted crossing due, and not refractory. On a spike the state is reset
    (``rules.reset``) and ``t_spike`` set. Returns whether it fired."""
    if model == LI:
        return False
    g = np.uint64(g)
    a_g = a[g] if model == ALIF else 0.0
    th_g = rules.threshold(model, par, row, a_g) if per_row or model == ALIF else th
    fired = v[g] > th_g or (cross != 0 and t_pred[g] == t)
    if fired:
        e = t - t_spike[g]
        if e > 0 and e <= (par[row, P_REFRAC_PS] if per_row else refr):
            fired = False
    if fired:
        v[g], a_g = rules.reset(model, par, row, v[g], a_g)
        if model == ALIF:
            a[g] = a_g
        t_spike[g] = t
    return fired


@inline
def _after_test(v, i, a, t_spike, t_pred, touched, par, q, model, cross, p, j, g, row, fired, t, horizon):
    """The end of a neuron's test: it leaves the touched list, and a neuron whose free trajectory can cross
    threshold gets its next crossing queued (``cross == 2``, LIF/IF without bias: only a membrane the reset
    left above threshold, when refractoriness ends)."""
    g = np.uint64(g)
    touched[g] = 0
    if cross == 1 or (cross == 2 and fired and v[g] > par[row, P_VTH]):
        tp = rules.predict_crossing(model, par, row, v[g], i[g], a[g], t, t_spike[g], t + horizon)
        if tp != t_pred[g]:
            t_pred[g] = tp
            if tp > t:
                eh.push(q, tp, -1, p, j, 0.0)


@inline
def _test(st, pr, memo, q, bufs, out, ctl, p, t, horizon):
    """Stage 3, one population: the threshold test of each neuron touched at ``t``, from ``ctl[CTL_POS]``."""
    off = pr.pop_off[p]
    model = pr.pop_model[p]
    cross = pr.pop_cross[p]
    rec = pr.pop_record[p] != 0
    fans_out = pr.pp_ptr[p] < pr.pp_ptr[p + 1]
    par = pr.par
    row0 = pr.pop_row[p]
    per_row = pr.pop_rmode[p] != ROW_SHARED
    th, refr = par[row0, P_VTH], par[row0, P_REFRAC_PS]
    v, i, a, t_spike, t_pred, touched, touched_list = st.v, st.i, st.a, st.t_spike, st.t_pred, st.touched, \
        st.touched_list
    out_t, out_pop, out_idx = out.t, out.pop, out.idx
    nd = st.n_touched[p]
    pos = ctl[CTL_POS]
    nout = ctl[CTL_NOUT]
    cap_out = out_t.shape[0]
    max_push = ctl[CTL_MAX_PUSH]
    # room for the whole rest of the list (one output, one spike's pushes per neuron) spares two tests each
    room = (not rec or cap_out - nout >= nd - pos) and eh.free(q) >= (nd - pos) * max_push
    nspk = 0
    status = DONE
    while pos < nd:
        if not room:
            if eh.free(q) < max_push:
                status = NEED_HEAP
                break
            if rec and nout >= cap_out:
                status = NEED_OUT
                break
        j = touched_list[np.uint64(off + pos)]
        g = state_slot(pr, p, j)
        row = row_of(pr, p, j) if per_row else row0
        fired = _fires(v, a, t_spike, t_pred, par, model, cross, per_row, th, refr, g, row, t)
        if fired:
            nspk += 1
            if rec:
                out_t[nout] = t
                out_pop[nout] = p
                out_idx[nout] = j
                nout += 1
            if fans_out:
                _emit(st, pr, memo, q, bufs, p, j, t)
        _after_test(v, i, a, t_spike, t_pred, touched, par, q, model, cross, p, j, g, row, fired, t, horizon)
        pos += 1
    ctl[CTL_POS] = pos
    ctl[CTL_NOUT] = nout
    st.spikes[p] += nspk
    if status == DONE:
        st.n_touched[p] = 0
    return status


@kernel
def input_group_projection(pr):
    """The projection ``_input_groups`` runs: the input's only one, a zero-delay conv walked by its taps into
    a population that sends nothing on and has no crossings between inputs; -1 when there is none."""
    if pr.pp_ptr[1] - pr.pp_ptr[0] != 1:
        return -1
    q = pr.pp_list[pr.pp_ptr[0]]
    p = pr.proj_dst[q]
    if (pr.proj_path[q] == PATH_TAPS and pr.proj_delay[q] == 0 and pr.pp_ptr[p] == pr.pp_ptr[p + 1]
            and pr.pop_cross[p] != 1):
        return q
    return -1


@inline
def _input_groups(st, pr, memo, q, out, ctl, in_t, in_idx, t_limit, inclusive, horizon, proj, tgt):
    """Whole time groups made of input events alone, for a network whose input's only projection is
    ``proj`` (``input_group_projection``: the camera front end, conv -> LIF and nothing after it): every
    input at ``t`` is delivered, then the population's touched neurons are tested, as the three stages do
    (the same helpers, the same order), with everything the stages read per group read once per run of
    groups. Stops before a group it cannot finish in one go (a queue entry due at or before it, the time
    limit, an output or queue buffer that might fill up) and leaves it to the stages. ``tgt`` is the
    population's ``_target``, or for a plain LIF the same with constants (``_plain_lif``). This fast path is
    what ``benchmarks/bench_event_engine.py`` measures in exact mode (about 1.5x the stages' speed there;
    with the constants as fast as the hand-written LIF loop of the code before issue 10, same run);
    ``tests/test_snn_event_fast.py`` checks it against the general path (``fast=False``), for plain LIF,
    IF and per-neuron-parameter front ends."""
    o = pr.proj_op0[proj]
    p = pr.proj_dst[proj]
    geo = fo.conv_geometry(pr.op_ip, o)
    off, model, rmode, row0, cl = tgt[0], tgt[1], tgt[4], tgt[5], tgt[10]
    hw = pr.pop_hw[p]
    cross = pr.pop_cross[p]
    rec = pr.pop_record[p] != 0
    par, iaux, W = pr.par, pr.iaux, pr.W
    per_row = rmode != ROW_SHARED
    th, refr = par[row0, P_VTH], par[row0, P_REFRAC_PS]
    v, i, a, t_last, t_spike, t_pred, touched, touched_list = (st.v, st.i, st.a, st.t_last, st.t_spike, st.t_pred,
                                                               st.touched, st.touched_list)
    out_t, out_pop, out_idx = out.t, out.pop, out.idx
    n_in = in_t.shape[0]
    cap_out = out_t.shape[0]
    max_push = ctl[CTL_MAX_PUSH]
    fan = pr.op_ip[o, fo.K_MAXFAN]
    k0 = ctl[CTL_INPUT]
    nout = ctl[CTL_NOUT]
    nspk = 0
    nsyn = 0
    while k0 < n_in:
        t = in_t[k0]
        if t > t_limit or (t == t_limit and not inclusive):
            break
        if q.size[eh.COUNT] > 0 and q.t[0] <= t:
            break
        k1 = k0 + 1
        while k1 < n_in and in_t[k1] == t:
            k1 += 1
        bound = (k1 - k0) * fan  # most neurons this group can touch
        if rec and cap_out - nout < bound:
            break
        if cross != 0 and eh.free(q) < bound + max_push:
            break
        nd = st.n_touched[p]
        for k in range(k0, k1):
            nd, n = _walk_taps(v, i, a, t_last, t_spike, touched, touched_list, par, memo, iaux, W, geo, tgt,
                               in_idx[k], 1.0, t, nd)
            nsyn += n
        for pos in range(nd):
            j = touched_list[np.uint64(off + pos)]
            g = slot_at(off, cl, hw, j)
            row = row_of(pr, p, j) if per_row else row0
            fired = _fires(v, a, t_spike, t_pred, par, model, cross, per_row, th, refr, g, row, t)
            if fired:
                nspk += 1
                if rec:
                    slot = np.uint64(nout)
                    out_t[slot] = t
                    out_pop[slot] = p
                    out_idx[slot] = j
                    nout += 1
            _after_test(v, i, a, t_spike, t_pred, touched, par, q, model, cross, p, j, g, row, fired, t, horizon)
        st.n_touched[p] = 0
        ctl[CTL_TIME] = t
        ctl[CTL_CONSUMED] += k1 - k0
        k0 = k1
    ctl[CTL_INPUT] = k0
    ctl[CTL_NOUT] = nout
    st.spikes[p] += nspk
    st.syn[p] += nsyn


@inline
def _plain_lif(tgt):
    """Whether a target (``_target``) is the camera front end's usual LIF population: one shared parameter
    row, a memoised decay, flat C-order state. ``run_exact`` then calls ``_input_groups`` with those
    values fixed as constants (``_fixed_lif``): the same source, but LLVM drops every branch on the model,
    the row mode and the layout from its per-synapse and per-neuron loops. Measured on
    ``benchmarks/bench_event_engine.py`` (exact mode, CPU time, same run as the code before issue 10, which
    had this loop hand-written for LIF): without it the rules' generality cost ~10 %."""
    off, model, memo_row, drift, rmode, row0, tau, v_inf, gain, refr, cl = tgt
    return model == LIF and memo_row >= 0 and drift != 0 and rmode == ROW_SHARED and cl == 0


@inline
def _fixed_lif(tgt):
    """``tgt`` with the values ``_plain_lif`` checked replaced by constants."""
    off, model, memo_row, drift, rmode, row0, tau, v_inf, gain, refr, cl = tgt
    return (off, LIF, memo_row, 1, ROW_SHARED, row0, tau, v_inf, gain, refr, 0)


@kernel
def run_exact(pr, st, q, bufs, out, memo, in_t, in_idx, ctl, t_limit, inclusive, horizon):
    """Process time groups at ``t < t_limit`` (``<=`` when ``inclusive``); times in picoseconds."""
    n_in = in_t.shape[0]
    npop = pr.pop_model.shape[0]
    groups = input_group_projection(pr)
    tgt = _target(pr, pr.proj_dst[groups]) if groups >= 0 else _target(pr, 0)
    plain = _plain_lif(tgt)
    while True:
        if ctl[CTL_PHASE] == BETWEEN:
            if groups >= 0 and ctl[CTL_INPUT] < n_in and (q.size[eh.COUNT] == 0 or q.t[0] > in_t[ctl[CTL_INPUT]]):
                if plain:  # the same code with the model, the row mode and the layout fixed: see _plain_lif
                    _input_groups(st, pr, memo, q, out, ctl, in_t, in_idx, t_limit, inclusive, horizon, groups,
                                  _fixed_lif(tgt))
                else:
                    _input_groups(st, pr, memo, q, out, ctl, in_t, in_idx, t_limit, inclusive, horizon, groups, tgt)
            tin = in_t[ctl[CTL_INPUT]] if ctl[CTL_INPUT] < n_in else eh.EMPTY
            t = min(tin, eh.top_time(q))
            if t == eh.EMPTY or t > t_limit or (t == t_limit and not inclusive):
                return DONE
            ctl[CTL_TIME] = t
            ctl[CTL_PHASE] = DELIVERING
        t = ctl[CTL_TIME]
        if ctl[CTL_PHASE] == DELIVERING:
            status = _deliver_queue(st, pr, memo, q, bufs, ctl, t)
            if status != DONE:
                return status
            status = _deliver_inputs(st, pr, memo, q, bufs, ctl, in_t, in_idx, t)
            if status != DONE:
                return status
            ctl[CTL_PHASE] = TESTING
            ctl[CTL_POP] = 1
            ctl[CTL_POS] = 0
        while ctl[CTL_POP] < npop:
            p = ctl[CTL_POP]
            if st.n_touched[p] > 0:
                status = _test(st, pr, memo, q, bufs, out, ctl, p, t, horizon)
                if status != DONE:
                    return status
            ctl[CTL_POP] += 1
            ctl[CTL_POS] = 0
        ctl[CTL_PHASE] = BETWEEN


@kernel
def advance_all(pr, v, i, a, t_last, t):
    """Decay every neuron to ``t`` (ps) in place: used on copies to sample potentials."""
    for p in range(1, pr.pop_model.shape[0]):
        model = pr.pop_model[p]
        off = pr.pop_off[p]
        for j in range(pr.pop_n[p]):
            g = state_slot(pr, p, j)
            if t > t_last[g]:
                v[g], i[g], a[g] = rules.advance(model, pr.par, row_of(pr, p, j), v[g], i[g], a[g],
                                                 (t - t_last[g]) * PS)
                t_last[g] = t


@kernel
def init_predictions(pr, st, q, horizon):
    """Queue the first threshold crossing of every neuron that can fire without input (a bias current);
    the caller makes room for one entry per neuron."""
    for p in range(1, pr.pop_model.shape[0]):
        if pr.pop_cross[p] != 1:
            continue
        model = pr.pop_model[p]
        off = pr.pop_off[p]
        for j in range(pr.pop_n[p]):
            g = state_slot(pr, p, j)
            tp = rules.predict_crossing(model, pr.par, row_of(pr, p, j), st.v[g], st.i[g], st.a[g], st.t_last[g],
                                        st.t_spike[g], st.t_last[g] + horizon)
            st.t_pred[g] = tp
            if tp > st.t_last[g]:
                eh.push(q, tp, -1, p, j, 0.0)
