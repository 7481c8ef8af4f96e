"""Compile a ``snn.Network`` into the event engine's program: flat numpy arrays for the kernels.

Spike sources are the network input and the spiking populations. Every path from a source through
stateless nodes (Linear, Conv2d, SumPool2d, Flatten, Delay; recurrent edges add one step) to a
neuron population becomes a *projection*: a chain of operators (``_event_fanout``) applied to one
presynaptic spike at a time, with the scalar part of its delay folded into one number. Per-element
delays stay in the chain as DELAY stages, per-connection Linear delays as a delay table beside the
weights. Biases become the constant current ``c`` of each population: the stateless graph evaluated
on a zero input (as in ``snn.neurons``), computed here with numpy (the event engine needs no torch).

Parameters: each population's rows of the exact-mode table ``par`` (float64, ``P_*`` columns, from
``Neuron.event_parameters``) and of the clocked table ``cpar`` (float32, ``C_*`` columns, from
``Neuron.clocked_coefficients``) are stored once per distinct value: one row for a uniform population
(``ROW_SHARED``), one per channel when only the channel matters (``ROW_CHANNEL``, e.g. per-channel
thresholds), else one per neuron. Neuron ``j`` of population ``p`` reads row ``pop_row[p]``,
``pop_row[p] + j // pop_rdiv[p]`` or ``pop_row[p] + j``.

Times: exact mode counts picoseconds (int64), clocked mode steps of ``dt``.
"""
from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass, field

import numpy as np

from encoders.timeline import PS_PER_S

from .. import layers as L
from ..graph import GraphError, Input, Output
from ..neurons import Neuron
from ..neurons import base as nb
from ..neurons.rules import MODEL_CODES
from . import _event_fanout as fo

MAX_CHAIN_FANOUT = 1 << 24
ROW_SHARED, ROW_CHANNEL, ROW_NEURON = 0, 1, 2
PATH_GENERAL, PATH_TAPS = 0, 1  # a projection through the operator chain + buffers, or one fused conv walk
# exact mode, fast=True: a (C, H, W) population with at least this many channels keeps its state channels-last
# (``state_slots``). Measured with benchmarks/bench_engine_compare.py, CPU time, same run: 2.2x faster on the
# spiking corner network (328 and 1312 channels), 0.9x on bench_event_engine.py's 4-channel LIF, so below 16
# channels (two cache lines of float64 per pixel) the state stays in C order.
CHANNELS_LAST_MIN = 16

# What the kernels get: one namedtuple of arrays (numba takes it as one argument, cheaply).
Arrays = namedtuple("Arrays", [
    "pop_model",   # model code (``neurons.base``), 0 = the input
    "pop_off",     # first state index of each population (npop + 1 entries)
    "pop_n",       # neurons per population (the input's: its size)
    "pop_row",     # first parameter row
    "pop_rmode",   # ROW_SHARED / ROW_CHANNEL / ROW_NEURON
    "pop_rdiv",    # neurons per channel (ROW_CHANNEL)
    "pop_memo",    # row of the decay memo (LIF/LI with one tau), -1 without
    "pop_drift",   # 1 when the free evolution changes the state (0: IF without bias current)
    "pop_cross",   # 1: crossings between inputs possible; 2: only when refractoriness ends; 0: never
    "pop_record",  # 1 when the population's spikes are returned
    "pop_cl",      # exact mode: C when a (C, H, W) population's state is channels-last (CHANNELS_LAST_MIN), else 0
    "pop_hw",      # H * W of such a population (1 otherwise)
    "pp_ptr",      # out-projections of population p: pp_list[pp_ptr[p]:pp_ptr[p + 1]]
    "pp_list",
    "proj_dst", "proj_delay", "proj_op0", "proj_op1",
    "proj_path",   # PATH_GENERAL / PATH_TAPS
    "op_ip", "W", "iaux",
    "D",           # int64 delays of DELAY stages / per-connection delays (ps or steps)
    "par",         # exact-mode parameter rows [rows, N_EVENT_PARAMS] float64
    "cpar",        # clocked coefficient rows [rows, N_CLOCKED_COEFS] float32
])


@dataclass
class Program:
    mode: str
    dt: float | None
    arrays: Arrays
    pop_names: list
    pop_shapes: list
    init: dict               # initial state arrays v, i, a (float64)
    buf_size: int            # longest fan-out of one spike through a chain (the general path's buffers)
    max_push: int            # most queue entries one delivery or one spike can push
    n_memo: int = 0          # rows of the decay memo
    proj_desc: list = field(default_factory=list)

    def __getattr__(self, name):  # program.pop_model etc.
        arrays = self.__dict__.get("arrays")
        if arrays is not None and name in Arrays._fields:
            return getattr(arrays, name)
        raise AttributeError(name)


def _delay_units(mode, dt, steps=None, seconds=None, what="delay"):
    """A delay (scalar or array) in the mode's integer units."""
    if mode == "clocked":
        if steps is not None:
            return np.asarray(steps, np.int64)
        return L.linear.seconds_to_steps(seconds, dt, what)
    if steps is not None:
        if dt is None:
            raise GraphError(f"a {what} given in steps needs dt in exact mode (EventEngine(..., dt=...))")
        seconds = np.asarray(steps, np.float64) * dt
    return np.rint(np.asarray(seconds, np.float64) * PS_PER_S).astype(np.int64)


class _Builder:
    def __init__(self, mode, dt):
        self.mode, self.dt = mode, dt
        self.W, self.iaux, self.D = [], [], []
        self.nw = self.naux = self.nd = 0

    def add_w(self, w):
        off = self.nw
        self.W.append(np.asarray(w, np.float64).ravel())
        self.nw += self.W[-1].size
        return off

    def add_aux(self, a):
        off = self.naux
        self.iaux.append(np.asarray(a, np.int64).ravel())
        self.naux += self.iaux[-1].size
        return off

    def add_d(self, d):
        off = self.nd
        self.D.append(np.asarray(d, np.int64).ravel())
        self.nd += self.D[-1].size
        return off

    def conv(self, c_in, h, w, weight, **geometry):
        ip, wts, aux = fo.make_conv_op(c_in, h, w, weight, woff=self.nw, aux=self.naux, **geometry)
        self.add_w(wts)
        self.add_aux(aux)
        return ip

    def op_for(self, node, in_shape, sparse):
        """Operator rows for one stateless node, plus its scalar delay (mode units)."""
        if isinstance(node, L.Flatten):
            return [], 0
        if isinstance(node, L.Delay):
            d = _delay_units(self.mode, self.dt, node.steps, node.seconds, "Delay")
            if d.ndim == 0 or np.all(d == d.ravel()[0]):
                return [], int(d.ravel()[0])
            ip = np.zeros(fo.NIP, np.int64)
            n = int(np.prod(in_shape))
            ip[fo.K_KIND] = fo.DELAY
            ip[fo.K_NIN] = ip[fo.K_NOUT] = n
            ip[fo.K_MAXFAN] = 1
            ip[fo.K_AUX] = self.add_d(np.broadcast_to(d, in_shape))
            return [ip], 0
        if isinstance(node, L.Linear):
            w = node.weight.astype(np.float64)
            if node.delay is not None:
                ip, wt = fo.make_dense_op(w, self.nw)
                self.add_w(wt)
                d = _delay_units(self.mode, self.dt, seconds=node.delay, what="Linear delay")
                ip[fo.K_AUX] = self.add_d(np.ascontiguousarray(d.T))
                ip[fo.K_DLY] = 1
                return [ip], 0
            if sparse and np.count_nonzero(w) < 0.25 * w.size:
                ip, wv, aux = fo.make_csr_op(w, self.nw, self.naux)
                self.add_w(wv)
                self.add_aux(aux)
                return [ip], 0
            ip, wt = fo.make_dense_op(w, self.nw)
            self.add_w(wt)
            return [ip], 0
        if isinstance(node, L.Conv2d):
            c, h, wd = in_shape
            return [self.conv(c, h, wd, node.weight, stride=node.stride, padding=node.padding,
                              dilation=node.dilation, groups=node.groups)], 0
        if isinstance(node, L.SumPool2d):
            c, h, wd = in_shape
            return [self.conv(c, h, wd, fo.pool_weight(c, node.kernel_size), stride=node.stride,
                              padding=node.padding, groups=c)], 0
        raise GraphError(f"the event engine does not support node {node!r}")


# --- bias currents: the stateless graph on a zero input (numpy) ----------------------------------

def _conv2d(x, weight, stride, padding, dilation, groups):
    """A plain float64 conv2d (cross-correlation, as torch) of ``x`` [C, H, W]; run once per network."""
    c_out, cin_g, kh, kw = weight.shape
    c, h, w = x.shape
    xp = np.zeros((c, h + 2 * padding[0], w + 2 * padding[1]))
    xp[:, padding[0]:padding[0] + h, padding[1]:padding[1] + w] = x
    ho = fo.conv_out_size(h, kh, stride[0], padding[0], dilation[0])
    wo = fo.conv_out_size(w, kw, stride[1], padding[1], dilation[1])
    out = np.zeros((c_out, ho, wo))
    cout_g = c_out // groups
    for g in range(groups):
        xg = xp[g * cin_g:(g + 1) * cin_g]
        wg = weight[g * cout_g:(g + 1) * cout_g]
        for ky in range(kh):
            for kx in range(kw):
                y0, x0 = ky * dilation[0], kx * dilation[1]
                patch = xg[:, y0:y0 + stride[0] * (ho - 1) + 1:stride[0], x0:x0 + stride[1] * (wo - 1) + 1:stride[1]]
                out[g * cout_g:(g + 1) * cout_g] += np.tensordot(wg[:, :, ky, kx], patch, axes=(1, 0))
    return out


def _bias_currents(net, shapes):
    """Constant current into every population: the stateless graph evaluated on a zero input."""
    memo = {}

    def value(name):
        if name in memo:
            return memo[name]
        node = net.nodes[name]
        if isinstance(node, (Input, Neuron)):
            memo[name] = None  # spikes, zero here
            return None
        memo[name] = None  # guards cycles through stateless nodes (they cannot exist in a valid graph)
        ins = [value(e.src) for e in net.in_edges(name)]
        ins = [x for x in ins if x is not None]
        x = sum(ins) if ins else None
        out = None
        if isinstance(node, (L.Linear, L.Conv2d)) and node.bias is not None or x is not None:
            in_shape = net._input_shape_of(name, shapes)
            xt = np.zeros(in_shape) if x is None else x
            bias = None if getattr(node, "bias", None) is None else node.bias.astype(np.float64)
            if isinstance(node, L.Linear):
                out = node.weight.astype(np.float64) @ xt + (0.0 if bias is None else bias)
            elif isinstance(node, L.Conv2d):
                out = _conv2d(xt, node.weight.astype(np.float64), node.stride, node.padding, node.dilation,
                              node.groups)
                if bias is not None:
                    out += bias[:, None, None]
            elif isinstance(node, L.SumPool2d):
                out = _conv2d(xt, fo.pool_weight(xt.shape[0], node.kernel_size), node.stride, node.padding,
                              (1, 1), xt.shape[0])
            elif isinstance(node, L.Flatten):
                out = xt.reshape(shapes[name])
            else:  # Delay: a constant stays constant
                out = xt
        memo[name] = out
        return out

    currents = {}
    for name, node in net.neurons().items():
        ins = [value(e.src) for e in net.in_edges(name)]
        ins = [x for x in ins if x is not None]
        currents[name] = (np.asarray(sum(ins), np.float64).reshape(-1) if ins
                          else np.zeros(int(np.prod(shapes[name]))))
    return currents


# --- parameters ----------------------------------------------------------------------------------

def _event_table(node, c):
    table = np.zeros((node.size, nb.N_EVENT_PARAMS))
    for col, values in node.event_parameters(c).items():
        table[:, col] = np.broadcast_to(np.asarray(values, np.float64), (node.size,))
    return table


def _clocked_table(node, c, dt, method):
    n = node.size
    cp = np.zeros((n, nb.N_CLOCKED_COEFS), np.float32)
    co = node.clocked_coefficients(dt, method)
    f32 = {k: np.broadcast_to(np.asarray(v, np.float64), (n,)).astype(np.float32) for k, v in co.items()}
    for k, col in nb.CLOCKED_COLUMNS.items():
        if k in f32:
            cp[:, col] = f32[k]
    c32 = np.asarray(c, np.float64).astype(np.float32)
    cp[:, nb.C_C] = c32
    if "b0" in f32 and "kc" in f32:  # the constant part of LIF/IF/LI/ALIF's step, formed as the ClockedEngine does
        cp[:, nb.C_CONST] = f32["b0"] + f32["kc"] * c32
    cp[:, nb.C_RESET] = node.reset_code if node.spiking else nb.RESET_VALUE
    cp[:, nb.C_REFSTEPS] = node.refractory_steps(dt) if node.spiking else 0
    return cp


def _row_mode(shape, rows):
    """How a population's parameter rows can be shared: (mode, rows kept, neurons per channel)."""
    n = rows.shape[0]
    if n == 0 or np.all(rows == rows[0]):
        return ROW_SHARED, rows[:1], max(n, 1)
    if len(shape) == 3 and shape[0] > 1:
        per = int(shape[1] * shape[2])
        by_channel = rows.reshape(shape[0], per, -1)
        if np.all(by_channel == by_channel[:, :1]):
            return ROW_CHANNEL, by_channel[:, 0], per
    return ROW_NEURON, rows, 1


def state_slots(pr: Arrays) -> np.ndarray:
    """Where each neuron's state lives (exact mode): ``slots[pop_off[p] + j]`` is the index into the state
    arrays of neuron ``j`` (flat C order) of population ``p``. A population with ``pop_cl[p] = C`` keeps its
    state channels-last, ``(pixel * C + channel)``: a conv's targets at one pixel (all its output channels)
    then share cache lines instead of lying ``H W`` apart (``_event_exact.state_slot``; the spiking corner network's
    1312 latch channels otherwise miss the cache on nearly every synaptic event). Layout only: values and
    the order of every operation are the same."""
    n = int(pr.pop_off[-1])
    slots = np.arange(n, dtype=np.int64)
    for p in range(1, pr.pop_model.shape[0]):
        c = int(pr.pop_cl[p])
        if c:
            off, hw = int(pr.pop_off[p]), int(pr.pop_hw[p])
            j = np.arange(int(pr.pop_n[p]), dtype=np.int64)
            slots[off:off + j.size] = off + (j % hw) * c + j // hw
    return slots


def compile_network(net, mode="exact", dt=None, method="exact", record=None, sparse=True, fast=True) -> Program:
    """Flatten ``net`` (shapes resolved) into a :class:`Program` for ``mode`` ("exact" or "clocked").
    ``fast=False`` sends every projection along the general path and disables the decay memo (the
    reference the fused paths are tested against)."""
    if mode not in ("exact", "clocked"):
        raise ValueError(f"mode must be 'exact' or 'clocked', got {mode!r}")
    if mode == "clocked" and not dt:
        raise ValueError("clocked mode needs dt (seconds)")
    shapes = net.validate()
    order = net.order()
    pops = ["input"] + [n for n in order if isinstance(net.nodes[n], Neuron)]
    pid = {n: k for k, n in enumerate(pops)}
    for n in pops[1:]:
        if net.nodes[n].kind not in MODEL_CODES:
            raise GraphError(f"the event engine does not support neuron {net.nodes[n]!r}")
    if record is None:  # populations that feed an Output
        record = [n for n in pops[1:] if any(isinstance(net.nodes[d], Output) for d in net.successors(n))]
    elif record == "all":
        record = list(pops[1:])
    for r in record:
        if r not in pid or r == "input":
            raise GraphError(f"cannot record {r!r}: not a neuron population ({pops[1:]})")

    b = _Builder(mode, dt)
    projections = []  # (src, dst, ops, delay, description)

    def walk(src, name, ops, delay, desc):
        for e in net.out_edges(name):
            d = delay
            if e.recurrent:
                d += int(_delay_units(mode, dt, steps=1, what="recurrent edge (one step)"))
            node = net.nodes[e.dst]
            if isinstance(node, (Output, Input)):
                continue
            if isinstance(node, Neuron):
                projections.append((src, e.dst, list(ops), d, desc + [e.dst]))
                continue
            new_ops, extra = b.op_for(node, net._input_shape_of(e.dst, shapes), sparse)
            walk(src, e.dst, ops + new_ops, d + extra, desc + [e.dst])

    for src in pops:
        if src == "input" or net.nodes[src].spiking:
            walk(src, src, [], 0, [src])

    # flatten the operator chains
    op_rows, proj_op0, proj_op1, proj_path = [], [], [], []
    buf_size, max_push = 1, 1
    chain_push = []
    for src, dst, ops, d, _ in projections:
        proj_op0.append(len(op_rows))
        op_rows.extend(ops)
        proj_op1.append(len(op_rows))
        bound, pushes = 1, 0
        for ip in ops:
            if ip[fo.K_KIND] == fo.DELAY:
                pushes += bound
                continue
            bound *= max(1, int(ip[fo.K_MAXFAN]))
            if ip[fo.K_KIND] == fo.DENSE and ip[fo.K_DLY]:
                pushes += bound
        if bound > MAX_CHAIN_FANOUT:
            raise GraphError(f"projection {src} -> {dst}: one spike reaches up to {bound} synapses; "
                             "too many for the event engine's buffers")
        buf_size = max(buf_size, bound)
        chain_push.append(pushes + (1 if d > 0 else 0))
        max_push = max(max_push, pushes + 1)
        if mode == "exact" and d == 0 and pid[dst] <= pid[src]:
            raise GraphError(f"projection {src} -> {dst} loops back without delay")
        one_conv = len(ops) == 1 and ops[0][fo.K_KIND] == fo.CONV
        fits = one_conv and int(ops[0][fo.K_NOUT]) == int(np.prod(shapes[dst]))
        proj_path.append(PATH_TAPS if fast and fits else PATH_GENERAL)

    nq = len(projections)
    proj_src = np.array([pid[p[0]] for p in projections], np.int64)
    npop = len(pops)
    pp_ptr = np.zeros(npop + 1, np.int64)
    for q in range(nq):
        pp_ptr[proj_src[q] + 1] += 1
    pp_ptr = np.cumsum(pp_ptr)
    pp_list = np.argsort(proj_src, kind="stable").astype(np.int64)
    push_bound = np.ones(npop, np.int64)
    for q in range(nq):
        push_bound[proj_src[q]] += chain_push[q]

    # populations
    currents = _bias_currents(net, shapes)
    i64 = (lambda: np.zeros(npop, np.int64))
    pop_model, pop_n, pop_row, pop_rmode, pop_rdiv, pop_cross, pop_record, pop_drift = (i64() for _ in range(8))
    pop_memo = np.full(npop, -1, np.int64)
    pop_cl, pop_hw = np.zeros(npop, np.int64), np.ones(npop, np.int64)
    pop_off = np.zeros(npop + 1, np.int64)
    pop_n[0] = int(np.prod(net.input_shape))
    par_rows, cpar_rows = [], []
    init = {"v": [], "i": [], "a": []}
    n_rows = n_memo = 0
    for k, name in enumerate(pops[1:], start=1):
        node = net.nodes[name]
        pop_model[k] = MODEL_CODES[node.kind]
        pop_n[k] = node.size
        c = currents[name]
        par = _event_table(node, c)
        cpar = (_clocked_table(node, c, dt, method) if mode == "clocked"
                else np.zeros((node.size, nb.N_CLOCKED_COEFS), np.float32))
        both = np.concatenate([par, cpar.astype(np.float64)], axis=1)
        rmode, kept, per = _row_mode(shapes[name], both)
        pop_row[k], pop_rmode[k], pop_rdiv[k] = n_rows, rmode, per
        n_rows += kept.shape[0]
        par_rows.append(kept[:, :nb.N_EVENT_PARAMS])
        cpar_rows.append(kept[:, nb.N_EVENT_PARAMS:].astype(np.float32))
        st = node.initial_state()
        for s in ("v", "i", "a"):
            init[s].append(st.get(s, np.zeros(node.size)).astype(np.float64))
        if fast and mode == "exact" and node.kind in ("lif", "li") and np.all(par[:, nb.P_TAU] == par[0, nb.P_TAU]):
            pop_memo[k] = n_memo
            n_memo += 1
        pop_drift[k] = int(node.kind != "if" or np.any(c != 0))
        if mode == "exact" and node.spiking:
            # 1: the free trajectory can cross threshold after any input; 2: only when refractoriness
            # ends (LIF/IF without bias: a reset-by-subtraction can leave v above threshold)
            if node.kind in ("cubalif", "alif") or np.any(c != 0):
                pop_cross[k] = 1
            elif float(getattr(node, "refractory", 0.0)) > 0 and (
                    node.reset_code != nb.RESET_VALUE or np.any(node.param("v_reset") > node.param("threshold"))):
                pop_cross[k] = 2  # (a reset to a value at or below threshold never leaves v above it)
        pop_record[k] = int(name in record)
        shape = tuple(shapes[name])
        if fast and mode == "exact" and len(shape) == 3 and shape[0] >= CHANNELS_LAST_MIN and shape[1] * shape[2] > 1:
            pop_cl[k], pop_hw[k] = shape[0], shape[1] * shape[2]
    pop_off[1:] = np.concatenate([[0], np.cumsum(pop_n[1:])])  # input (pop 0) has no state
    par = np.concatenate(par_rows) if par_rows else np.zeros((0, nb.N_EVENT_PARAMS))
    cpar = np.concatenate(cpar_rows) if cpar_rows else np.zeros((0, nb.N_CLOCKED_COEFS), np.float32)
    init = {s: (np.concatenate(v) if v else np.zeros(0)) for s, v in init.items()}
    op_ip = np.array(op_rows, np.int64).reshape(-1, fo.NIP) if op_rows else np.zeros((0, fo.NIP), np.int64)

    def flat(xs, dtype):
        return np.concatenate(xs).astype(dtype) if xs else np.zeros(1, dtype)

    arrays = Arrays(
        pop_model=pop_model, pop_off=pop_off, pop_n=pop_n, pop_row=pop_row, pop_rmode=pop_rmode,
        pop_rdiv=np.maximum(pop_rdiv, 1), pop_memo=pop_memo, pop_drift=pop_drift, pop_cross=pop_cross,
        pop_record=pop_record, pop_cl=pop_cl, pop_hw=pop_hw, pp_ptr=pp_ptr, pp_list=pp_list,
        proj_dst=np.array([pid[p[1]] for p in projections], np.int64),
        proj_delay=np.array([p[3] for p in projections], np.int64),
        proj_op0=np.array(proj_op0, np.int64), proj_op1=np.array(proj_op1, np.int64),
        proj_path=np.array(proj_path, np.int64), op_ip=op_ip, W=flat(b.W, np.float64),
        iaux=flat(b.iaux, np.int64), D=flat(b.D, np.int64), par=np.ascontiguousarray(par),
        cpar=np.ascontiguousarray(cpar))
    prog = Program(mode=mode, dt=dt, arrays=arrays, pop_names=pops, pop_shapes=[tuple(shapes[n]) for n in pops],
                   init=init, buf_size=int(buf_size), max_push=int(max(max_push, push_bound.max()) + 1),
                   n_memo=n_memo, proj_desc=[" -> ".join(p[4]) for p in projections])
    return prog
