"""NIR dialects of other simulators: what each one's NIR reader computes, graphs written for it, the
inverse for graphs its exporter wrote, and runners that measure spike agreement.

NIR's equations are continuous; every simulator that reads a NIR graph discretises them its own way, and
most read parts of the graph differently from the spec. ``snn`` keeps NIR's meaning (an input spike is a
Dirac delta; ``snn.neurons``). This module makes the other readers compute the same spikes where that
can be written into a graph, and says exactly where it cannot.

How each reader discretises a LIF population (``x`` = the value that reaches it in a step, ``v`` its
membrane, ``a = exp(-dt/tau)``; ours: ``u = a v + (1 - a) v_leak + (1 - a) r c + (r / tau) q``)::

    snntorch  dt fixed 1e-4 s, Euler: v = (1 - 1e-4/tau) v + x, threshold v_threshold * tau / (r 1e-4)
              (x is a current held for one step); reset to zero; spike v > threshold; IF read as a
              Leaky with beta = 0.9 and subtractive reset; CubaLIF: syn = alpha syn + x, v = beta v + syn
    norse     dt given to from_nir, Euler: v += dt/tau (v_leak - v + x) (r ignored, v_reset ignored: 0);
              IF: v += x (a delta); CubaLIF: I += dt/tau_syn (v_leak - I + w_in x), v uses the new I
    sinabs    tau in time steps: v = exp(-1/tau) v + x (r, v_reset, v_leak ignored); spikes
              floor(v / threshold) when v >= threshold (several per step), reset by subtraction;
              IF clamps v at -threshold; no CubaLIF, no Linear without bias
    rockpool  CubaLIF only (nir.LIF import fails): dt = min(tau_mem / (1 + r)); isyn = beta (isyn + x),
              v = alpha v + isyn + v_leak; floor(v / threshold) spikes when v >= threshold, subtraction
    spyx      dt given to from_nir, Euler beta = 1 - dt/tau; the spike of step k tests v of step k-1;
              reset by subtraction; r, v_leak, v_reset ignored; a chain of nodes only

``export_graph(net, simulator, dt, method)`` rewrites the network so that the simulator's reader runs
``ClockedEngine(net, dt, method)``: it picks the peer's time constants so that its decay factors equal
ours, folds the peer's input gain into the weights (and the bias current into a per-step bias), and
shifts Flatten dims or thresholds where the reader needs it. What the peer computes differently and no
graph can fix (reset by subtraction, several spikes per step, a membrane that sees a synaptic input in
the same step) is listed in ``CONVENTIONS`` and shown in ``tests/test_nir_peers.py`` with minimal graphs.

``import_graph(graph, simulator, dt)`` is the inverse: it reads a graph that simulator's *exporter*
wrote, with the meaning that simulator gives it, so that both engines reproduce the exporter's spikes.

``run_peer(graph, simulator, x, dt)`` runs a graph in the peer (its own NIR reader) and returns the
Output's spikes ``[T, B, ...]``; ``run_ours(net, x, ...)`` does the same in either engine;
``agreement(ours, theirs)`` gives the spike agreement and the first step at which they differ.
"""
from __future__ import annotations

import contextlib
import copy
import io
import logging
import warnings
from dataclasses import dataclass

import numpy as np

from .graph import GraphError, Input, Network, Output
from .layers import Conv2d, Delay, Flatten, Linear, SumPool2d
from .neurons import IF, LI, LIF, CubaLIF, Neuron

SNNTORCH_DT = 1e-4  # snnTorch's NIR reader and writer hard-code this step (snntorch 0.9 - 1.0)
IF_AS_LIF_TAU = 1e30  # an IF written as a LIF whose Euler decay 1 - dt/tau rounds to exactly 1


@dataclass(frozen=True)
class Convention:
    """How one simulator reads (and writes) NIR; the rows of the convention table in docs/nir.md."""

    name: str
    package: str
    reader: str                 # the call that reads a graph
    time: str                   # where dt comes from
    integration: str            # how the free evolution is stepped
    input: str                  # what an input value means
    r: str                      # how r is used
    reset: str
    threshold: str
    spikes_per_step: str
    cubalif: str
    layers: str                 # what else it reads / does not read
    exporter: str               # what its writer puts in a graph


OURS = Convention(
    "mahowald", "mahowald", "snn.from_nir(graph, dt)", "engine dt (any)", "exact (default) or Euler",
    "Dirac delta: v += r w / tau", "as NIR", "to v_reset (NIR)", "v > threshold (NIR)", "1",
    "v is continuous: an input reaches v from the next step", "all NIR nodes but nested graphs",
    "NIR exactly (r = tau by default)")

CONVENTIONS = {
    "snntorch": Convention(
        "snnTorch", "snntorch", "snntorch.import_nir.import_from_nir(graph)", "fixed 1e-4 s", "Euler",
        "current held one step", "r dt / tau must be 1 or uniform (folded into the threshold); "
        "CubaLIF and recurrent LIF require r = tau/dt", "to zero (v_reset ignored; v_leak must be 0)",
        "v > threshold, one value per layer", "1",
        "syn = alpha syn + x, v = beta v + syn: v sees the input in the same step (one step early)",
        "IF read as Leaky(beta=0.9, subtract reset); Flatten dims taken as torch dims (batch included); "
        "no Delay", "export_to_nir: tau = dt/(1-beta), r = tau/dt with dt = 1e-4; fails nir 1.0.8's type "
        "check unless beta and threshold are per-neuron tensors"),
    "norse": Convention(
        "Norse", "norse", "norse.torch.from_nir(graph, dt=dt)", "argument dt", "Euler",
        "LIF: current (dv = dt/tau (v_leak - v + x)); IF: delta (v += x)", "ignored (warning)",
        "to 0 (v_reset ignored)", "v > threshold", "1",
        "synapse updated first (with the membrane's v_leak), v uses the new current: one step early",
        "Flatten dims taken as torch dims (batch included); SumPool2d padding ignored; no LI, no Delay, "
        "no recurrent edge", "to_nir(dt): LIF tau written as dt * tau (should be tau), r = 1"),
    "sinabs": Convention(
        "sinabs", "sinabs", "sinabs.nir.from_nir(graph, batch_size=B)", "none: tau read in time steps",
        "exact (exp(-1/tau))", "per-step charge (v += x)", "ignored", "subtract threshold", "v >= threshold",
        "floor(v / threshold) (several)", "not read", "IF clamps v at -threshold; Linear without bias not "
        "read; SumPool2d padding ignored; no Delay, no recurrent edge",
        "to_nir: tau in time steps, r = 1, v_reset = 0"),
    "rockpool": Convention(
        "Rockpool", "rockpool", "rockpool.nn.modules.from_nir(graph)", "dt = min(tau_mem / (1 + r))",
        "exact (exp(-dt/tau))", "per-step charge, scaled by the synaptic decay", "only to derive dt",
        "subtract threshold", "v >= threshold", "floor(v / threshold) (several)",
        "isyn = beta (isyn + x), v = alpha v + isyn: one step early; v_leak added as a bias per step",
        "reads only Linear/Affine, CubaLIF, LI (tau cast to int) and a recurrent CubaLIF subgraph; nir.LIF "
        "import fails (reads node.tau_mem)", "to_nir: LIFTorch -> CubaLIF, r = tau e^(-dt/tau)/dt, bias dropped"),
    "spyx": Convention(
        "Spyx", "spyx", "spyx.nir.from_nir(graph, x, dt=dt)", "argument dt", "Euler (beta = 1 - dt/tau)",
        "per-step charge (v = beta v + x)", "ignored", "subtract threshold", "v > threshold",
        "1, from the previous step's v (one step late per layer)", "I = alpha I + x, v = beta v + I",
        "a chain only (follows edges from 'input'); channels-last inputs; no Delay",
        "to_nir: tau = dt/(1-beta), r = beta"),
}
PEERS = tuple(CONVENTIONS)


def _require(simulator, what, ok, why):
    if not ok:
        raise GraphError(f"{simulator} cannot run this graph: {what} ({why})")


def _uniform(simulator, name, arr, what):
    arr = np.asarray(arr, np.float64).reshape(-1)
    if arr.size and not np.allclose(arr, arr[0], rtol=1e-12, atol=0):
        raise GraphError(f"{simulator} cannot run this graph: {name!r} has per-neuron {what}; the gain it "
                         "needs is folded into the weights, so it must be the same for every neuron")
    return float(arr[0]) if arr.size else 1.0


def _next_up(x):
    """The smallest float32 above ``x``: ``v >= next_up(t)`` is ``v > t`` for float32 ``v``."""
    return np.nextafter(np.asarray(x, np.float32), np.float32(np.inf)).astype(np.float64)


def _next_down(x):
    return np.nextafter(np.asarray(x, np.float32), np.float32(-np.inf)).astype(np.float64)


# --- export: a network rewritten for a peer's reader -----------------------------------------------

def _peer_population(simulator, name, node, dt, method):
    """The node that ``simulator`` must read for population ``node`` and the gains to fold upstream:
    ``(new_node, weight_gain, bias_gain)``; the layer feeding it gets ``W * weight_gain``,
    ``b * bias_gain``."""
    shape = node.shape
    p = {k: node.param(k).reshape(shape) for k in node.PARAMS}
    co = node.clocked_coefficients(dt, method)
    full = (lambda v: np.broadcast_to(np.asarray(v, np.float64), shape).copy())
    if getattr(node, "refractory", 0.0) > 0:
        raise GraphError(f"{simulator} cannot run this graph: {name!r} has a refractory period (NIR has none)")
    if isinstance(node, LI):
        _require(simulator, f"{name!r} is an LI readout", simulator == "sinabs" and np.allclose(p["v_leak"], 0),
                 "only sinabs reads nir.LI (as ExpLeak, with v_leak = 0)")
        a = _uniform(simulator, name, co["a"], "time constants")
        return LI(tau=full(-1.0 / np.log(a)), r=full(1.0), v_leak=full(0.0), shape=shape), \
            _uniform(simulator, name, co["g"], "gains"), _uniform(simulator, name, co["kc"], "gains")
    cubalif = isinstance(node, CubaLIF)
    _require(simulator, f"{name!r} resets by subtraction",
             getattr(node, "reset", "value") == "value" or simulator in ("sinabs", "rockpool", "spyx"),
             "its reader resets to a value")
    if cubalif:
        _require(simulator, f"{name!r} is a CubaLIF", simulator in ("snntorch", "norse", "rockpool", "spyx"),
                 "its reader has no CubaLIF")
        a_s = _uniform(simulator, name, co["a_s"], "time constants")
        a_m = _uniform(simulator, name, co["a_m"], "time constants")
        gain = _uniform(simulator, name, co["K"] * co["g"], "gains")  # charge -> v, one step later
        _require(simulator, f"{name!r} has v_leak != 0", np.allclose(p["v_leak"], 0) or simulator == "rockpool",
                 "its reader mixes v_leak into the synapse or ignores it")
        thr = p["threshold"]
        if simulator == "snntorch":
            ts, tm = SNNTORCH_DT / (1 - a_s), SNNTORCH_DT / (1 - a_m)
            new = CubaLIF(tau_syn=full(ts), tau_mem=full(tm), r=full(tm / SNNTORCH_DT), w_in=full(ts / SNNTORCH_DT),
                          threshold=full(thr), v_leak=full(0.0), shape=shape)
        elif simulator == "norse":
            new = CubaLIF(tau_syn=full(dt / (1 - a_s)), tau_mem=full(dt / (1 - a_m)), r=full(1.0), w_in=full(1.0),
                          threshold=full(thr), v_leak=full(0.0), shape=shape)
            gain = gain / ((1 - a_s) * (1 - a_m))
        elif simulator == "rockpool":
            tm, ts = -dt / np.log(a_m), -dt / np.log(a_s)
            new = CubaLIF(tau_syn=full(ts), tau_mem=full(tm), r=full(tm / dt - 1.0), w_in=full(1.0),
                          threshold=_next_up(full(thr)), v_leak=full(co["b0"]), shape=shape)
            gain = gain / a_s
        else:  # spyx
            new = CubaLIF(tau_syn=full(dt / (1 - a_s)), tau_mem=full(dt / (1 - a_m)), r=full(1.0), w_in=full(1.0),
                          threshold=full(thr), v_leak=full(0.0), shape=shape)
        new.reset = node.reset
        return new, gain, None  # bias into a CubaLIF: see _fold
    is_if = isinstance(node, IF)
    a = 1.0 if is_if else _uniform(simulator, name, co["a"], "time constants")
    g = _uniform(simulator, name, co["g"], "gains")
    kc = _uniform(simulator, name, co["kc"], "gains")
    thr, v_reset = p["threshold"], p["v_reset"]
    v_leak = np.zeros(node.size) if is_if else p["v_leak"]
    _require(simulator, f"{name!r} has v_reset != 0", np.allclose(v_reset, 0) or simulator == "spyx",
             "its reader resets to zero or subtracts")
    if simulator == "snntorch":
        _require(simulator, f"{name!r} has v_leak != 0", np.allclose(v_leak, 0), "snnTorch asserts v_leak = 0")
        _uniform(simulator, name, thr, "thresholds")
        tau = IF_AS_LIF_TAU if is_if else SNNTORCH_DT / (1 - a)
        return LIF(tau=full(tau), r=full(tau / SNNTORCH_DT), v_leak=full(0.0), threshold=full(thr),
                   v_reset=full(0.0), shape=shape), g, kc
    if simulator == "norse":
        if is_if:
            return IF(r=full(1.0), threshold=full(thr), v_reset=full(0.0), shape=shape), g, kc
        return LIF(tau=full(dt / (1 - a)), r=full(1.0), v_leak=full(v_leak), threshold=full(thr),
                   v_reset=full(0.0), shape=shape), g / (1 - a), kc / (1 - a)
    if simulator == "sinabs":
        _require(simulator, f"{name!r} has v_leak != 0", np.allclose(v_leak, 0), "sinabs requires v_leak = 0")
        new = (IF(r=full(1.0), threshold=_next_up(full(thr)), shape=shape) if is_if else
               LIF(tau=full(-1.0 / np.log(a)), r=full(1.0), v_leak=full(0.0), threshold=_next_up(full(thr)),
                   shape=shape))
        new.reset = node.reset
        return new, g, kc
    if simulator == "rockpool":
        _require(simulator, f"{name!r} is an {type(node).__name__}", not is_if, "Rockpool reads no nir.IF")
        tau = -dt / np.log(a)
        new = LIF(tau=full(tau), r=full(tau / dt - 1.0), v_leak=full((1 - a) * v_leak), threshold=_next_up(full(thr)),
                  shape=shape)
        new.reset = node.reset
        return new, g, kc
    # spyx: v = beta v + x, beta = 1 - dt/tau
    new = (IF(r=full(1.0), threshold=full(thr), shape=shape) if is_if else
           LIF(tau=full(dt / (1 - a)), r=full(1.0), v_leak=full(0.0), threshold=full(thr), shape=shape))
    new.reset = node.reset
    return new, g, kc


def _downstream(net, name):
    """Follow single feed-forward edges from ``name`` through stateless nodes (Flatten, SumPool2d, Delay)
    to the next node with weights or state; None at a fork."""
    cur = name
    while True:
        edges = net.out_edges(cur)
        if len(edges) != 1:
            return None
        nxt = edges[0].dst
        if not isinstance(net.nodes[nxt], (Flatten, SumPool2d, Delay)):
            return nxt
        cur = nxt


def export_network(net: Network, simulator: str, dt: float, method: str = "exact") -> Network:
    """A copy of ``net`` whose plain NIR export ``simulator`` reads as ``ClockedEngine(net, dt, method)``."""
    if simulator not in CONVENTIONS:
        raise ValueError(f"for_simulator must be one of {PEERS}, got {simulator!r}")
    if not dt or dt <= 0:
        raise ValueError(f"for_simulator={simulator!r} needs dt (the time step the graph is written for)")
    work = copy.deepcopy(net)
    work.validate()
    gains = {}
    for name, node in list(work.nodes.items()):
        if isinstance(node, Neuron):
            new, gain, bias_gain = _peer_population(simulator, name, node, dt, method)
            work.nodes[name] = new
            gains[name] = (gain, bias_gain, node)
    folded = set()
    for name, (gain, bias_gain, old) in gains.items():
        feeders = [e for e in work.in_edges(name)]
        for e in feeders:
            src = e.src
            layer = work.nodes[src]
            while isinstance(layer, (Flatten, Delay, SumPool2d)):
                ins = [x for x in work.in_edges(src) if not x.recurrent]
                if len(ins) != 1:
                    break
                src = ins[0].src
                layer = work.nodes[src]
            if isinstance(layer, (Linear, Conv2d)):
                if _downstream(work, src) != name:
                    raise GraphError(f"{simulator} cannot run this graph: {src!r} feeds more than {name!r}, so "
                                     f"the input gain of {name!r} cannot be folded into its weights")
                if src in folded:
                    continue
                folded.add(src)
                layer.weight = (layer.weight.astype(np.float64) * gain).astype(np.float32)
                if layer.bias is not None:
                    if bias_gain is None:
                        if np.any(layer.bias != 0):
                            raise GraphError(f"{simulator} cannot run this graph: a bias current into CubaLIF "
                                             f"{name!r} cannot be written for its reader")
                    else:
                        layer.bias = (layer.bias.astype(np.float64) * bias_gain).astype(np.float32)
            elif not np.isclose(gain, 1.0, rtol=1e-6):
                raise GraphError(f"{simulator} cannot run this graph: {name!r} is fed by {src!r} without weights, "
                                 f"so its input gain {gain:.6g} cannot be folded into a layer")
    work.dt = dt
    return work


def _pad_flatten(graph, shift=1):
    """snnTorch and Norse build ``torch.nn.Flatten(start_dim, end_dim)`` from NIR's per-sample dims, which
    counts the batch dimension: write them shifted by one (``shift=-1``: read them back)."""
    import nir

    for node in graph.nodes.values():
        if isinstance(node, nir.Flatten):
            node.start_dim = max(node.start_dim + shift, 0) if node.start_dim >= 0 else node.start_dim
            node.end_dim = max(node.end_dim + shift, 0) if node.end_dim >= 0 else node.end_dim


def export_graph(net: Network, simulator: str, dt: float, method: str = "exact", strict: bool = True):
    """The NIR graph that ``simulator``'s reader runs as ``ClockedEngine(net, dt, method)`` (see the
    module docstring); what no graph can fix for that reader raises ``GraphError``."""
    import nir

    from .nir_io import to_nir

    work = export_network(net, simulator, dt, method)
    graph = to_nir(work, dt=dt, strict=False)
    for name, node in list(graph.nodes.items()):
        if isinstance(node, nir.Delay):
            raise GraphError(f"{simulator} cannot run this graph: {name!r} is a Delay (its reader has none)")
        if isinstance(node, nir.Linear) and simulator == "sinabs":
            graph.nodes[name] = nir.Affine(weight=node.weight, bias=np.zeros(node.weight.shape[0], np.float32))
    if simulator in ("snntorch", "norse"):
        _pad_flatten(graph)
    return graph


# --- import: a graph written by a peer's exporter, with the meaning that peer gives it --------------

def import_network(graph, simulator: str, dt: float | None = None) -> Network:
    """``snn.from_nir(graph, from_simulator=simulator, dt=dt)``: the network whose clocked run (method
    ``"exact"``, either engine) reproduces ``simulator``'s own run of the module it exported."""
    import nir

    from .nir_io import from_nir

    if simulator not in CONVENTIONS:
        raise ValueError(f"from_simulator must be one of {PEERS}, got {simulator!r}")
    dt = dt if dt is not None else (SNNTORCH_DT if simulator == "snntorch" else None)
    if dt is None:
        raise ValueError(f"from_simulator={simulator!r} needs dt (the time step of the exporting model)")
    graph = _drop_batch_dim(graph)
    if simulator in ("snntorch", "norse"):
        graph = copy.deepcopy(graph)
        _pad_flatten(graph, -1)
    net = from_nir(graph, dt=dt)
    gains = {}
    for name, node in list(net.nodes.items()):
        if isinstance(node, Neuron):
            new, gain, bias_gain = _ours_from_peer(simulator, name, node, graph.nodes[name], dt)
            net.nodes[name] = new
            gains[name] = (gain, bias_gain)
    for name, (gain, bias_gain) in gains.items():
        for e in net.in_edges(name):
            src = e.src
            layer = net.nodes[src]
            while isinstance(layer, (Flatten, Delay, SumPool2d)):
                src = [x for x in net.in_edges(src) if not x.recurrent][0].src
                layer = net.nodes[src]
            if isinstance(layer, (Linear, Conv2d)):
                _scale_layer(name, src, layer, gain, bias_gain)
            elif not np.allclose(gain, 1.0, rtol=1e-6):
                raise GraphError(f"{name!r} is fed without weights; its input gain cannot be folded")
    net.validate()
    return net


def _drop_batch_dim(graph):
    """Rockpool's writer (nirtorch tracing a batch of one) records the Input as ``(1, N)``."""
    import nir

    nodes = dict(graph.nodes)
    changed = False
    for name, node in nodes.items():
        if isinstance(node, nir.Input):
            shape = np.asarray(node.input_type["input"]).reshape(-1)
            if shape.size == 2 and shape[0] == 1:
                nodes[name] = nir.Input(input_type={"input": shape[1:].copy()})
                changed = True
    if not changed:
        return graph
    g = copy.copy(graph)
    g.nodes = nodes
    return g


def _scale_layer(name, src, layer, gain, bias_gain):
    """``W *= gain``, ``b *= bias_gain`` with per-neuron gains allowed where they are per output row."""
    def per_row(g):
        g = np.asarray(g, np.float64).reshape(-1)
        if np.allclose(g, g[0], rtol=1e-12, atol=0):
            return g[0]
        if g.size != layer.weight.shape[0]:
            raise GraphError(f"{name!r}: per-neuron gains cannot be folded into {src!r} (not one row per neuron)")
        return g.reshape((-1,) + (1,) * (layer.weight.ndim - 1))
    layer.weight = (layer.weight.astype(np.float64) * per_row(gain)).astype(np.float32)
    if bias_gain is None and layer.bias is not None and np.any(layer.bias != 0):
        raise GraphError(f"{src!r}: a per-step bias into CubaLIF {name!r} has no exact equivalent as a current "
                         "(it would reach the membrane through both the synapse and the leak)")
    if layer.bias is not None and bias_gain is not None:
        layer.bias = (layer.bias.astype(np.float64) * np.reshape(per_row(bias_gain), -1)).astype(np.float32)


def _norse_tau(tau, dt, name):
    """Norse 1.1's ``to_nir`` writes ``dt / tau_mem_inv`` = ``dt * tau`` as tau. Its own reader would
    then decay by ``1 - dt/tau < 0``, so no graph meant for Norse has ``tau < dt``: such values are read
    as Norse's writer meant them (``tau / dt``), with a warning."""
    if np.all(tau < dt):
        warnings.warn(f"{name!r}: tau {np.min(tau):.3g} s < dt {dt:g} s, read as Norse 1.1's to_nir writes it "
                      f"(dt * tau): tau = {np.min(tau) / dt:.3g} s", stacklevel=4)
        return tau / dt
    return tau


def _ours_from_peer(simulator, name, ours, peer_node, dt):
    """Our population (for method "exact") reproducing ``simulator``'s reading of ``peer_node``, and the
    gains for the layer feeding it: ``W_ours = W * gain`` (a peer value x becomes a delta of weight
    ``W x * gain``) and ``b_ours = b * bias_gain`` (a per-step bias becomes a current)."""
    import nir

    shape = ours.shape
    f = (lambda v: np.broadcast_to(np.asarray(v, np.float64), shape).reshape(shape).copy())
    if isinstance(peer_node, nir.LIF):
        tau, r = f(peer_node.tau), f(peer_node.r)
        thr = f(peer_node.v_threshold)
        if simulator == "snntorch":
            beta = 1 - SNNTORCH_DT / tau          # mem = beta mem + x, threshold thr / (r dt / tau)
            thr = thr / (r * SNNTORCH_DT / tau)
            if np.all(beta == 1.0):               # no leak (how for_simulator writes an IF)
                return IF(threshold=thr, shape=shape), 1.0, 1.0 / dt
            reset, v_reset = "value", 0.0
        elif simulator == "norse":
            tau = _norse_tau(tau, dt, name)
            beta = 1 - dt / tau                   # v += dt/tau (x - v): charge per x is dt/tau
            reset, v_reset = "value", 0.0
        elif simulator in ("sinabs",):
            beta = np.exp(-1.0 / tau)             # tau in steps, v = beta v + x, v >= thr, subtract
            reset, v_reset = "subtract", None
        elif simulator == "spyx":
            beta = 1 - dt / tau
            reset, v_reset = "subtract", 0.0
        else:
            raise GraphError(f"{simulator}'s reader cannot read nir.LIF ({name!r})")
        tau_ours = -dt / np.log(beta)
        step_gain = (1 - beta) if simulator == "norse" else 1.0
        a = beta
        kc = (1 - a) * tau_ours                   # our bias current c adds kc c per step (r = tau)
        if simulator == "sinabs":
            t_ours = _next_down(thr)
            v_reset = t_ours - thr                # subtract exactly thr
            new = LIF(tau=tau_ours, threshold=t_ours, v_reset=v_reset, reset="subtract", shape=shape)
        else:
            new = LIF(tau=tau_ours, threshold=thr, v_reset=v_reset, reset=reset, shape=shape)
        return new, step_gain, step_gain / kc
    if isinstance(peer_node, nir.IF):
        thr = f(peer_node.v_threshold)
        if simulator == "sinabs":
            t_ours = _next_down(thr)
            return IF(threshold=t_ours, v_reset=t_ours - thr, reset="subtract", shape=shape), 1.0, 1.0 / dt
        if simulator == "spyx":
            return IF(threshold=thr, reset="subtract", shape=shape), 1.0, 1.0 / dt
        return IF(threshold=thr, shape=shape), 1.0, 1.0 / dt
    if isinstance(peer_node, nir.CubaLIF):
        ts, tm = f(peer_node.tau_syn), f(peer_node.tau_mem)
        thr = f(peer_node.v_threshold)
        if simulator == "rockpool":
            # the exporting module's dt (its reader would derive min(tau_mem / (1 + r)), an approximation)
            a_s, a_m = np.exp(-dt / ts), np.exp(-dt / tm)
            t_ours = _next_down(thr)
            new = CubaLIF(tau_syn=-dt / np.log(a_s), tau_mem=-dt / np.log(a_m), threshold=t_ours, v_reset=t_ours - thr,
                          reset="subtract", shape=shape)
            co = new.clocked_coefficients(dt)
            return new, a_s / (co["K"] * co["g"]), None
        if simulator == "snntorch":
            a_s, a_m = 1 - SNNTORCH_DT / ts, 1 - SNNTORCH_DT / tm
            thr = thr / (f(peer_node.w_in) * SNNTORCH_DT / ts)
            new = CubaLIF(tau_syn=-dt / np.log(a_s), tau_mem=-dt / np.log(a_m), threshold=thr, shape=shape)
            co = new.clocked_coefficients(dt)
            return new, 1.0 / (co["K"] * co["g"]), None
        if simulator == "norse":
            ts, tm = _norse_tau(ts, dt, name), _norse_tau(tm, dt, name)
            a_s, a_m = 1 - dt / ts, 1 - dt / tm
            new = CubaLIF(tau_syn=-dt / np.log(a_s), tau_mem=-dt / np.log(a_m), threshold=thr, shape=shape)
            co = new.clocked_coefficients(dt)
            return new, (1 - a_s) * (1 - a_m) * f(peer_node.r) * f(peer_node.w_in) / (co["K"] * co["g"]), None
        raise GraphError(f"{simulator}'s reader cannot read nir.CubaLIF ({name!r})")
    if isinstance(peer_node, nir.LI):
        return ours, 1.0, 1.0
    raise GraphError(f"no {simulator} reading for {type(peer_node).__name__} ({name!r})")


# --- running both sides ----------------------------------------------------------------------------

@contextlib.contextmanager
def _quiet():
    """Peers print and log warnings on every import; keep the caller's output clean."""
    logger = logging.getLogger()
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            yield
    finally:
        logger.setLevel(level)


def run_peer(graph, simulator: str, x, dt: float) -> np.ndarray:
    """Run NIR ``graph`` with ``simulator``'s own NIR reader on ``x`` ``[T, B, *input_shape]`` (per step
    input values, e.g. spike counts) and return its Output ``[T, B, ...]`` as float32 numpy."""
    import torch

    x = torch.as_tensor(np.asarray(x), dtype=torch.float32)
    T, B = x.shape[:2]
    g = copy.deepcopy(graph)
    with _quiet(), torch.no_grad():
        if simulator == "snntorch":
            from snntorch.import_nir import import_from_nir
            mod = import_from_nir(g)
            state, outs = None, []
            for t in range(T):
                o, state = mod(x[t], state)  # nirtorch keeps the recurrent signals in ``state``
                outs.append(o)
            return torch.stack(outs).numpy()
        if simulator == "norse":
            import norse.torch as norse
            mod = norse.from_nir(g, dt=dt)
            state, outs = None, []
            for t in range(T):
                o, state = mod(x[t], state)
                outs.append(o)
            return torch.stack(outs).numpy()
        if simulator == "sinabs":
            import sinabs.nir
            mod = sinabs.nir.from_nir(g, batch_size=B)
            xb = x.transpose(0, 1).reshape(B * T, *x.shape[2:])
            y = mod(xb)
            y = y[0] if isinstance(y, tuple) else y
            return y.reshape(B, T, *y.shape[1:]).transpose(0, 1).numpy()
        if simulator == "rockpool":
            from rockpool.nn.modules import from_nir as rp_from_nir
            mod = rp_from_nir(g)
            y = mod(x.transpose(0, 1).reshape(B, T, -1))
            y = y[0] if isinstance(y, tuple) else y
            return y.transpose(0, 1).numpy()
        if simulator == "spyx":
            import jax.numpy as jnp
            import spyx.nir
            xs = x.numpy()
            if xs.ndim == 5:  # NIR (C, H, W) -> spyx channels-last
                xs = xs.transpose(0, 1, 3, 4, 2)
            _, y = spyx.nir.from_nir(g, jnp.asarray(xs), dt=dt)
            y = np.asarray(y)
            if y.ndim == 5:
                y = y.transpose(0, 1, 4, 2, 3)
            return y.astype(np.float32)
    raise ValueError(f"simulator must be one of {PEERS}, got {simulator!r}")


def run_ours(net: Network, x, dt: float | None = None, method: str = "exact", engine: str = "clocked"):
    """Run ``net`` on ``x`` ``[T, B, *input_shape]`` (spike counts per step) and return the Output
    ``[T, B, ...]`` as float32 numpy. ``engine``: ``"clocked"`` (``ClockedEngine``), ``"event"``
    (``EventEngine`` on the same grid, mode ``"clocked"``: the same spikes) or ``"event-exact"``
    (continuous time, inputs at ``t_k = k dt``; a crossing between grid steps fires at its exact time, so
    CubaLIF and biased populations may differ from any clocked simulator)."""
    import torch

    from .engines import ClockedEngine

    x = np.asarray(x, np.float32)
    dt = net.dt if dt is None else dt
    if engine == "clocked":
        with torch.no_grad():
            return ClockedEngine(net, dt=dt, method=method).run(torch.from_numpy(x)).numpy()
    from .bridge import spikes_to_raster
    from .engines.event import EventEngine, make_spikes

    out_src = [e.src for e in net.in_edges(net.outputs[0])]
    if len(out_src) != 1 or not isinstance(net.nodes[out_src[0]], Neuron):
        raise GraphError("run_ours(engine='event') needs an Output fed by one spiking population")
    if np.any(x != np.round(x)) or np.any(x < 0):
        raise ValueError("the event engine takes spike counts (non-negative integers)")
    if engine not in ("event", "event-exact"):
        raise ValueError(f"engine must be 'clocked', 'event' or 'event-exact', got {engine!r}")
    mode = "exact" if engine == "event-exact" else "clocked"
    T, B = x.shape[:2]
    dt_us = dt * 1e6
    if abs(dt_us - round(dt_us)) > 1e-9:
        raise ValueError("engine='event' needs dt in whole microseconds")
    res = []
    for b in range(B):
        flat = x[:, b].reshape(T, -1).astype(np.int64)
        t_idx, i_idx = np.nonzero(flat)
        reps = flat[t_idx, i_idx]
        t_us = np.repeat(t_idx * int(round(dt_us)), reps)
        idx = np.repeat(i_idx, reps)
        eng = EventEngine(net, mode=mode, dt=dt, method=method, record=[out_src[0]], t0=0)  # step k at k dt
        spikes = eng.run(make_spikes(t_us, idx), until_t=(T - 1) * dt_us)
        res.append(spikes_to_raster(spikes, eng, out_src[0], T, dt=dt))
    return np.stack(res, 1).astype(np.float32)


def agreement(ours, theirs, lag: int = 0) -> dict:
    """Spike agreement of two rasters ``[T, ...]`` (spike counts per step): ``agree_pct`` = 100 x spikes
    at the same (step, sample, neuron) / the larger of the two totals (100 when both are silent);
    ``first_divergence`` = the first step whose spikes differ (None when identical).
    ``lag`` compares ``theirs[k]`` with ``ours[k + lag]`` (a peer that fires ``lag`` steps early)."""
    a = np.asarray(ours, np.float64)
    b = np.asarray(theirs, np.float64)
    if a.shape != b.shape:
        raise ValueError(f"raster shapes differ: ours {a.shape}, theirs {b.shape}")
    if lag:
        a, b = a[lag:], b[:-lag]
    n_a, n_b = float(a.sum()), float(b.sum())
    both = float(np.minimum(a, b).sum())
    denom = max(n_a, n_b)
    diff = np.nonzero((a != b).reshape(a.shape[0], -1).any(1))[0]
    return {"agree_pct": 100.0 if denom == 0 else 100.0 * both / denom, "first_divergence":
            None if diff.size == 0 else int(diff[0]), "spikes_ours": int(n_a), "spikes_theirs": int(n_b)}


def input_spikes(shape, steps: int = 100, batch: int = 4, p: float = 0.2, seed: int = 0) -> np.ndarray:
    """Seeded Bernoulli input spikes ``[steps, batch, *shape]`` (float32 0/1)."""
    rng = np.random.default_rng(seed)
    return (rng.random((steps, batch, *shape)) < p).astype(np.float32)


def graph_input_shape(graph) -> tuple:
    import nir

    ins = [n for n in graph.nodes.values() if isinstance(n, nir.Input)]
    if len(ins) != 1:
        raise GraphError(f"a NIR graph with exactly one Input is needed, found {len(ins)}")
    return tuple(int(s) for s in np.asarray(ins[0].input_type["input"]).reshape(-1))


def check(graph, against, x=None, dt: float = 1e-3, method: str = "exact", engines=("clocked", "event"),
          steps: int = 100, batch: int = 4, p: float = 0.2, seed: int = 0) -> list[dict]:
    """Run a plain NIR ``graph`` in our engines (``snn.from_nir``) and, through ``export_graph``, in each
    simulator of ``against``; one row per (simulator, engine) with ``agreement``'s figures, or ``error``
    when the simulator cannot run it. ``x``: input ``[T, B, *input_shape]`` (default: random spikes)."""
    from .nir_io import from_nir

    net = from_nir(graph, dt=dt)
    if x is None:
        x = input_spikes(graph_input_shape(graph), steps, batch, p, seed)
    ours = {eng: run_ours(net, x, dt, method, eng) for eng in engines}
    rows = []
    for sim in ([against] if isinstance(against, str) else against):
        row = {"simulator": sim}
        try:
            theirs = run_peer(export_graph(net, sim, dt, method), sim, x, dt)
        except ImportError as exc:
            rows.append({**row, "error": f"not installed ({exc.name or exc})"})
            continue
        except Exception as exc:  # noqa: BLE001 (any failure of the peer is a result here)
            rows.append({**row, "error": f"{type(exc).__name__}: {str(exc).splitlines()[0][:160]}"})
            continue
        for eng, y in ours.items():
            rows.append({**row, "engine": eng, **agreement(y, theirs)})
    return rows


# --- the graphs the agreement matrix is measured on -------------------------------------------------

def reference_networks(dt: float = 1e-4) -> dict[str, Network]:
    """The small networks of the agreement matrix (docs/nir.md), seeded: name -> Network with ``dt``.
    Time constants follow the issue that started this (dt 0.1 ms, tau 5 ms); thresholds are set so that
    every population fires on ``input_spikes(p=0.2)``."""
    tau = 5e-3
    nets = {}
    nets["linear_lif"] = _seq([Linear(20, 16, seed=1), LIF(tau=tau, threshold=0.5), Linear(16, 8, seed=2),
                               LIF(tau=tau, threshold=0.3)], (20,), dt)
    nets["cubalif"] = _seq([Linear(20, 12, bias=False, seed=3), CubaLIF(tau_syn=2e-3, tau_mem=tau, threshold=0.3)],
                           (20,), dt)
    nets["if"] = _seq([Linear(20, 16, seed=4), IF(threshold=0.8), Linear(16, 8, seed=5), IF(threshold=0.5)], (20,), dt)
    nets["conv_sumpool_lif"] = _seq([Conv2d(2, 4, 3, padding=1, seed=6), LIF(tau=tau, threshold=0.4), SumPool2d(2),
                                     Flatten(), Linear(64, 10, seed=7), LIF(tau=tau, threshold=0.5)], (2, 8, 8), dt)
    rec = Network(input_shape=(20,), dt=dt)
    rec.add("fc", Linear(20, 12, seed=8))
    rec.add("lif", LIF(tau=tau, threshold=0.5))
    rec.add("rec", Linear(weight=np.random.default_rng(9).uniform(-0.3, 0.3, (12, 12)), bias=None))
    rec.connect("input", "fc")
    rec.connect("fc", "lif")
    rec.connect("lif", "rec")
    rec.connect("rec", "lif", recurrent=True)
    rec.connect("lif", "output")
    nets["recurrent_lif"] = rec
    return nets


def _seq(layers, shape, dt):
    net = Network(input_shape=shape, dt=dt)
    prev = "input"
    for i, layer in enumerate(layers):
        net.add(str(i), layer)
        net.connect(prev, str(i))
        prev = str(i)
    net.connect(prev, "output")
    return net
