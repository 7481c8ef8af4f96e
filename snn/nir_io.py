"""NIR import and export: ``to_nir(net)`` -> ``nir.NIRGraph`` and ``from_nir(graph, dt=...)`` -> ``Network``.

The mapping is one node to one node, names kept:

=============  =========================================================================
snn            NIR
=============  =========================================================================
Input/Output   ``Input`` / ``Output`` (the input node is renamed ``"input"`` on import)
Linear         ``Affine(weight, bias)`` with a bias, ``Linear(weight)`` without
Conv2d         ``Conv2d`` (NIR ``padding="same"/"valid"`` are converted on import)
SumPool2d      ``SumPool2d``;  Flatten: ``Flatten`` (dims of the per-sample shape)
Delay          ``Delay`` (seconds; a step-valued Delay needs ``dt``)
LIF / CubaLIF  ``LIF`` (``tau, r, v_leak, v_threshold, v_reset``) / ``CubaLIF`` (+ ``w_in``)
IF / LI        ``IF`` (``r, v_threshold, v_reset``) / ``LI`` (``tau, r, v_leak``)
=============  =========================================================================

Parameters are written as arrays of the population's shape (weights float32, neuron parameters
float64), so values round-trip exactly. What NIR cannot say — reset by subtraction, refractory
periods, the surrogate, ALIF's adaptation, per-connection delays of a Linear, which edges are
recurrent, ``dt`` — is refused by ``to_nir(strict=True)`` when it changes the dynamics (subtract reset,
refractory, ALIF, Linear delays) and otherwise kept by ``snn.save`` in its own metadata. On import,
edges that close a cycle (found by depth-first search from the input, in node order) are marked
recurrent (one-step delay in the clocked engine).
"""
from __future__ import annotations

import numpy as np

from .graph import GraphError, Input, Network, Output
from .layers import Conv2d, Delay, Flatten, Linear, SumPool2d
from .neurons import ALIF, IF, LI, LIF, CubaLIF, Neuron


def _f64(neuron: Neuron, name: str) -> np.ndarray:
    return neuron.param(name).reshape(neuron.shape)


def _node_to_nir(name, node, net, shapes, dt, strict):
    import nir

    if isinstance(node, Input):
        return nir.Input(input_type={"input": np.array(node.shape)})
    if isinstance(node, Output):
        return nir.Output(output_type={"output": np.array(shapes[name])})
    if isinstance(node, Linear):
        if node.delay is not None and strict:
            raise GraphError(f"{name!r}: NIR cannot express per-connection delays (use strict=False / snn.save)")
        if node.bias is not None:
            return nir.Affine(weight=node.weight.copy(), bias=node.bias.copy())
        return nir.Linear(weight=node.weight.copy())
    if isinstance(node, Conv2d):
        in_shape = net.input_shape_of(name)
        bias = node.bias.copy() if node.bias is not None else np.zeros(node.out_channels, np.float32)
        return nir.Conv2d(input_shape=tuple(in_shape[1:]), weight=node.weight.copy(), stride=node.stride,
                          padding=node.padding, dilation=node.dilation, groups=node.groups, bias=bias)
    if isinstance(node, SumPool2d):
        return nir.SumPool2d(kernel_size=np.array(node.kernel_size), stride=np.array(node.stride),
                             padding=np.array(node.padding))
    if isinstance(node, Flatten):
        return nir.Flatten(input_type={"input": np.array(net.input_shape_of(name))},
                           start_dim=node.start_dim, end_dim=node.end_dim)
    if isinstance(node, Delay):
        secs = np.broadcast_to(node.seconds_at(dt), shapes[name]).astype(np.float64).copy()
        return nir.Delay(delay=secs)
    if isinstance(node, Neuron):
        if strict:
            if isinstance(node, ALIF):
                raise GraphError(f"{name!r}: NIR has no adaptive LIF (use strict=False to export it as LIF)")
            if getattr(node, "reset", "value") != "value":
                raise GraphError(f"{name!r}: NIR resets to v_reset; reset='subtract' is not expressible "
                                 "(use strict=False to export anyway)")
            if getattr(node, "refractory", 0.0) > 0:
                raise GraphError(f"{name!r}: NIR has no refractory period (use strict=False)")
        if isinstance(node, (LIF, ALIF)):
            return nir.LIF(tau=_f64(node, "tau"), r=_f64(node, "r"), v_leak=_f64(node, "v_leak"),
                           v_threshold=_f64(node, "threshold"), v_reset=_f64(node, "v_reset"))
        if isinstance(node, CubaLIF):
            return nir.CubaLIF(tau_syn=_f64(node, "tau_syn"), tau_mem=_f64(node, "tau_mem"), r=_f64(node, "r"),
                               v_leak=_f64(node, "v_leak"), v_threshold=_f64(node, "threshold"),
                               v_reset=_f64(node, "v_reset"), w_in=_f64(node, "w_in"))
        if isinstance(node, IF):
            return nir.IF(r=_f64(node, "r"), v_threshold=_f64(node, "threshold"), v_reset=_f64(node, "v_reset"))
        if isinstance(node, LI):
            return nir.LI(tau=_f64(node, "tau"), r=_f64(node, "r"), v_leak=_f64(node, "v_leak"))
    raise GraphError(f"{name!r}: no NIR mapping for {type(node).__name__}")


def to_nir(net: Network, dt: float | None = None, strict: bool = True, for_simulator: str | None = None,
           method: str = "exact"):
    """Export ``net`` as a ``nir.NIRGraph`` (see the module docstring). ``dt`` (default ``net.dt``) is
    needed to express step-valued Delays in seconds.

    ``for_simulator`` (``"snntorch"``, ``"norse"``, ``"sinabs"``, ``"rockpool"``, ``"spyx"``) writes the
    graph that this simulator's NIR reader runs as ``ClockedEngine(net, dt, method)``: time constants
    chosen so that its decay factors equal ours, its input convention (a current held one step, a
    per-step charge, ``r`` ignored or fixed to ``tau/dt``) folded into the weights and biases, Flatten dims
    and thresholds written as it reads them (``snn.nir_peers``). It needs ``dt``; what the simulator
    computes differently from NIR and no graph can fix raises ``GraphError`` (docs/nir.md). Without it
    the graph is plain NIR (the simulator-independent meaning)."""
    import nir

    dt = net.dt if dt is None else dt
    if for_simulator is not None:
        from .nir_peers import export_graph
        return export_graph(net, for_simulator, dt, method)
    shapes = net.validate()
    nodes = {name: _node_to_nir(name, node, net, shapes, dt, strict) for name, node in net.nodes.items()}
    edges = [(e.src, e.dst) for e in net.edges]
    return nir.NIRGraph(nodes=nodes, edges=edges, type_check=False)


def _neuron_from_nir(node):
    import nir

    def p(x):
        return np.asarray(x, dtype=np.float64)

    if isinstance(node, nir.LIF):
        shape = p(node.tau).shape
        return LIF(tau=p(node.tau), r=p(node.r), v_leak=p(node.v_leak), threshold=p(node.v_threshold),
                   v_reset=p(node.v_reset), shape=shape or None)
    if isinstance(node, nir.CubaLIF):
        return CubaLIF(tau_syn=p(node.tau_syn), tau_mem=p(node.tau_mem), r=p(node.r), v_leak=p(node.v_leak),
                       threshold=p(node.v_threshold), v_reset=p(node.v_reset), w_in=p(node.w_in),
                       shape=p(node.tau_mem).shape or None)
    if isinstance(node, nir.IF):
        return IF(r=p(node.r), threshold=p(node.v_threshold), v_reset=p(node.v_reset), shape=p(node.r).shape or None)
    if isinstance(node, nir.LI):
        return LI(tau=p(node.tau), r=p(node.r), v_leak=p(node.v_leak), shape=p(node.tau).shape or None)
    return None


def _padding_from_nir(padding, kernel, dilation):
    if isinstance(padding, str):
        if padding == "valid":
            return (0, 0)
        if any(k % 2 == 0 for k in kernel):
            raise GraphError("NIR Conv2d padding='same' with an even kernel has no symmetric equivalent")
        return tuple(int(d * (k - 1) // 2) for k, d in zip(kernel, dilation))
    return padding


def _layer_from_nir(name, node):
    import nir

    if isinstance(node, nir.Affine):
        return Linear(weight=np.asarray(node.weight, np.float32), bias=np.asarray(node.bias, np.float32))
    if isinstance(node, nir.Linear):
        return Linear(weight=np.asarray(node.weight, np.float32), bias=None)
    if isinstance(node, nir.Conv2d):
        w = np.asarray(node.weight, np.float32)
        dil = tuple(np.broadcast_to(np.asarray(node.dilation), (2,)).tolist())
        pad = _padding_from_nir(node.padding, w.shape[2:], dil)
        bias = None if node.bias is None else np.asarray(node.bias, np.float32)
        return Conv2d(weight=w, bias=bias, stride=node.stride, padding=pad, dilation=dil, groups=int(node.groups))
    if isinstance(node, nir.SumPool2d):
        return SumPool2d(node.kernel_size, node.stride, node.padding)
    if isinstance(node, nir.Flatten):
        return Flatten(int(node.start_dim), int(node.end_dim))
    if isinstance(node, nir.Delay):
        return Delay(seconds=np.asarray(node.delay, np.float64))
    neuron = _neuron_from_nir(node)
    if neuron is not None:
        return neuron
    raise GraphError(f"NIR node {name!r} ({type(node).__name__}) has no snn equivalent")


def _back_edges(names, edges, start):
    """Edges closing a cycle in a depth-first search from ``start`` (then from any unvisited node)."""
    succ = {n: [] for n in names}
    for e in edges:
        succ[e[0]].append(e[1])
    state, back = {}, set()
    for root in [start] + list(names):
        if root in state:
            continue
        stack = [(root, iter(succ[root]))]
        state[root] = 1
        while stack:
            node, it = stack[-1]
            nxt = next(it, None)
            if nxt is None:
                state[node] = 2
                stack.pop()
            elif state.get(nxt) == 1:
                back.add((node, nxt))
            elif nxt not in state:
                state[nxt] = 1
                stack.append((nxt, iter(succ[nxt])))
    return back


def from_nir(graph, dt: float | None = None, recurrent_edges=None, from_simulator: str | None = None) -> Network:
    """Build a ``Network`` from a ``nir.NIRGraph`` (flat; one ``Input``). ``dt`` becomes ``net.dt``.
    ``recurrent_edges``: the set of ``(src, dst)`` edges to mark recurrent (default: the back edges).

    ``from_simulator`` (``"snntorch"``, ``"norse"``, ``"sinabs"``, ``"rockpool"``, ``"spyx"``) reads a
    graph that this simulator's exporter wrote with the meaning that simulator gives it (its time step,
    input convention, reset and threshold test; ``snn.nir_peers.import_network``), so that both engines
    (method ``"exact"``) reproduce the exporter's own spikes. ``dt``: the exporting model's step
    (snnTorch: 1e-4 s by default)."""
    import nir

    if from_simulator is not None:
        from .nir_peers import import_network
        return import_network(graph, from_simulator, dt)

    inputs = [n for n, node in graph.nodes.items() if isinstance(node, nir.Input)]
    if len(inputs) != 1:
        raise GraphError(f"a NIR graph with exactly one Input is needed, found {inputs}")
    src_in = inputs[0]
    shape = np.asarray(graph.nodes[src_in].input_type["input"]).astype(int).tolist()
    net = Network(input_shape=tuple(shape), dt=dt)
    rename = {src_in: "input"}
    for name, node in graph.nodes.items():
        if name == src_in:
            continue
        if isinstance(node, nir.NIRGraph):
            raise GraphError(f"nested NIR subgraph {name!r} is not supported; flatten the graph first")
        new = "input_" if name == "input" else name
        rename[name] = new
        net.add(new, Output() if isinstance(node, nir.Output) else _layer_from_nir(name, node))
    edges = [(rename[a], rename[b]) for a, b in graph.edges]
    rec = _back_edges(list(net.nodes), edges, "input") if recurrent_edges is None else \
        {(rename[a], rename[b]) for a, b in recurrent_edges}
    for a, b in edges:
        net.connect(a, b, recurrent=(a, b) in rec)
    net.validate()
    return net
