"""The network graph: named nodes and directed edges, one-to-one with NIR.

Data model (what both engines and the NIR/IO code read)
-------------------------------------------------------
``Network``:

- ``nodes``: ``dict[str, node]`` in insertion order. A node is an ``Input`` (name ``"input"``,
  exactly one), an ``Output`` (one or more; the default one is named ``"output"``), a layer from
  ``snn.layers`` (``Linear``, ``Conv2d``, ``SumPool2d``, ``Flatten``, ``Delay``) or a neuron population
  from ``snn.neurons`` (``LIF``, ``CubaLIF``, ``IF``, ``ALIF``, ``LI``). ``node.kind`` is a short string
  (``"input"``, ``"output"``, ``"linear"``, ``"conv2d"``, ``"sumpool2d"``, ``"flatten"``, ``"delay"``,
  ``"lif"``, ``"cubalif"``, ``"if"``, ``"alif"``, ``"li"``).
- ``edges``: ``list[Edge]``, ``Edge(src, dst, recurrent)``. A node's input at a time step is the sum of
  its incoming edges' signals (shapes must agree). A feed-forward edge delivers within the same time
  step; a recurrent edge (``recurrent=True``) delivers one step (``dt``) later and is how cycles are
  allowed: the graph without recurrent edges must be acyclic.
- ``dt``: optional default time step (s) for engines, NIR export of step-valued ``Delay``s and save.
- ``shapes()``: ``dict[name, shape]`` of every node's output (per sample: no batch, no time), inferred
  from ``Input.shape``; it also sets ``shape`` on neuron populations created without one.
- ``order()``: node names in topological order of the feed-forward edges (``"input"`` first).
- ``in_edges(name)``, ``out_edges(name)``, ``predecessors(name)``, ``successors(name)``,
  ``outputs`` (names of Output nodes), ``recurrent_edges``, ``neurons()`` (name -> population),
  ``input_shape_of(name)`` (shape of the signal arriving at a node), ``validate()`` (``shapes()`` plus
  checks: an Output exists, LI readouts feed only Outputs).
- Node objects are shared, not copied: ``shapes()`` (a building step, called by the user) sets the shape
  of a neuron created without one, in place. Engines never change the network they are given: they work
  on ``resolved()``, a copy of the graph whose populations all have their shapes (layers, and so their
  weights, stay the same objects: a ``ClockedEngine`` trains the network's own weight arrays).

Building
--------
``snn.Sequential(Flatten(), Linear(784, 100), LIF(tau=10e-3), Linear(100, 10), LI(), input_shape=(1, 28, 28))``
names the nodes ``"0"``, ``"1"``, ... and chains ``input -> 0 -> 1 -> ... -> output``. A
``Recurrent(neuron, Linear)`` item at position ``k`` becomes nodes ``"k"`` and ``"k_rec"``.
Explicitly::

    net = snn.Network(input_shape=(2, 32, 32))
    net.add("conv", snn.Conv2d(2, 8, 3, padding=1))
    net.add("lif", snn.LIF(tau=5e-3))
    net.connect("input", "conv"); net.connect("conv", "lif"); net.connect("lif", "output")
    net.add("fb", snn.Conv2d(8, 8, 3, padding=1, bias=False))
    net.connect("lif", "fb"); net.connect("fb", "conv", recurrent=True)   # a loop, delayed one step

``connect(..., "output")`` creates the default ``Output`` node when it does not exist yet.
Maps onto NIR with ``net.to_nir()`` / ``snn.from_nir(graph, dt=...)`` (``snn.nir_io``).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from .layers import Layer, Recurrent
from .neurons import Neuron

RESERVED = ("input", "output")


class Input:
    """The network's input: ``shape`` per sample (e.g. ``(2, H, W)`` ON/OFF spike counts)."""

    kind = "input"

    def __init__(self, shape):
        self.shape = None if shape is None else tuple(int(s) for s in shape)

    def __repr__(self):
        return f"Input(shape={self.shape})"


class Output:
    """An output of the network; its value is the sum of its incoming edges."""

    kind = "output"

    def __repr__(self):
        return "Output()"


@dataclass(frozen=True)
class Edge:
    src: str
    dst: str
    recurrent: bool = False


class GraphError(ValueError):
    """The network graph is malformed (unknown node, cycle without a recurrent edge, shape mismatch)."""


class Network:
    """A graph of named nodes and edges (see the module docstring)."""

    def __init__(self, input_shape=None, dt: float | None = None):
        self.nodes: dict = {"input": Input(input_shape)}
        self.edges: list[Edge] = []
        self.dt = dt

    # --- building --------------------------------------------------------------------------------
    def add(self, name: str, node) -> str:
        """Add ``node`` under ``name``; returns ``name``. A ``Recurrent`` adds two nodes (see module doc)."""
        name = str(name)
        if isinstance(node, Recurrent):
            self.add(name, node.neuron)
            self.add(name + "_rec", node.feedback)
            self.connect(name, name + "_rec")
            self.connect(name + "_rec", name, recurrent=True)
            return name
        if name in self.nodes:
            raise GraphError(f"node {name!r} already exists")
        if isinstance(node, Input):
            raise GraphError("a network has exactly one Input, named 'input'")
        if name == "input" or (name == "output" and not isinstance(node, Output)):
            raise GraphError(f"node name {name!r} is reserved")
        if not isinstance(node, (Layer, Neuron, Output)):
            raise TypeError(f"cannot add {type(node).__name__} to a network")
        self.nodes[name] = node
        return name

    def connect(self, src: str, dst: str, recurrent: bool = False) -> Edge:
        """Add the edge ``src -> dst`` (``recurrent=True``: delivered one time step later)."""
        if dst == "output" and "output" not in self.nodes:
            self.nodes["output"] = Output()
        for n in (src, dst):
            if n not in self.nodes:
                raise GraphError(f"unknown node {n!r}; nodes: {list(self.nodes)}")
        if isinstance(self.nodes[src], Output):
            raise GraphError(f"an Output ({src!r}) cannot feed other nodes")
        if dst == "input":
            raise GraphError("nothing can feed the input node")
        edge = Edge(src, dst, bool(recurrent))
        if edge in self.edges or Edge(src, dst, not edge.recurrent) in self.edges:
            raise GraphError(f"edge {src!r} -> {dst!r} already exists")
        self.edges.append(edge)
        return edge

    # --- queries ---------------------------------------------------------------------------------
    @property
    def input_shape(self):
        return self.nodes["input"].shape

    @input_shape.setter
    def input_shape(self, shape):
        self.nodes["input"].shape = None if shape is None else tuple(int(s) for s in shape)

    @property
    def outputs(self) -> list[str]:
        return [n for n, node in self.nodes.items() if isinstance(node, Output)]

    @property
    def recurrent_edges(self) -> list[Edge]:
        return [e for e in self.edges if e.recurrent]

    def in_edges(self, name: str) -> list[Edge]:
        return [e for e in self.edges if e.dst == name]

    def out_edges(self, name: str) -> list[Edge]:
        return [e for e in self.edges if e.src == name]

    def predecessors(self, name: str) -> list[str]:
        return [e.src for e in self.in_edges(name)]

    def successors(self, name: str) -> list[str]:
        return [e.dst for e in self.out_edges(name)]

    def neurons(self) -> dict[str, Neuron]:
        return {n: node for n, node in self.nodes.items() if isinstance(node, Neuron)}

    def order(self) -> list[str]:
        """Topological order of the feed-forward edges (Kahn; ties in insertion order)."""
        indeg = {n: 0 for n in self.nodes}
        for e in self.edges:
            if not e.recurrent:
                indeg[e.dst] += 1
        ready = [n for n in self.nodes if indeg[n] == 0]
        out = []
        while ready:
            n = ready.pop(0)
            out.append(n)
            for e in self.out_edges(n):
                if not e.recurrent:
                    indeg[e.dst] -= 1
                    if indeg[e.dst] == 0:
                        ready.append(e.dst)
        if len(out) != len(self.nodes):
            stuck = [n for n in self.nodes if n not in out]
            raise GraphError(f"the graph has a cycle through {stuck}; mark an edge back to an earlier "
                             "node with connect(..., recurrent=True)")
        return out

    def shapes(self) -> dict[str, tuple]:
        """Per-sample output shape of every node; sets ``shape`` on neurons created without one."""
        if self.input_shape is None:
            raise GraphError("the network's input shape is not set (Network(input_shape=...))")
        order = self.order()
        shapes: dict[str, tuple] = {"input": self.input_shape}
        for name in order[1:] if order[0] == "input" else order:
            node = self.nodes[name]
            ins = self.in_edges(name)
            fwd = [shapes[e.src] for e in ins if not e.recurrent]
            if not fwd:
                if name == "input":
                    continue
                raise GraphError(f"node {name!r} has no feed-forward input")
            if any(s != fwd[0] for s in fwd):
                raise GraphError(f"inputs of {name!r} have different shapes {fwd}")
            try:
                shapes[name] = self._node_output_shape(name, node, fwd[0])
            except ValueError as exc:
                raise GraphError(f"node {name!r}: {exc}") from None
        for e in self.recurrent_edges:
            want = self._input_shape_of(e.dst, shapes)
            if shapes[e.src] != want:
                raise GraphError(f"recurrent edge {e.src!r} -> {e.dst!r}: shape {shapes[e.src]} != "
                                 f"input shape {want}")
        return shapes

    def resolved(self, input_shape=None) -> "Network":
        """A copy of the graph with every shape known, for engines: the same layer objects, the same edges,
        populations created without a shape replaced by copies that have one; ``input_shape`` overrides
        the input's. This network is not changed."""
        net = Network(input_shape=self.input_shape if input_shape is None else input_shape, dt=self.dt)
        for name, node in self.nodes.items():
            if name != "input":
                net.nodes[name] = dataclasses.replace(node) if isinstance(node, Neuron) and node.shape is None \
                    else node
        net.edges = list(self.edges)
        net.validate()
        return net

    def input_shape_of(self, name: str) -> tuple:
        """Per-sample shape of the signal arriving at node ``name``."""
        return self._input_shape_of(name, self.shapes())

    def _input_shape_of(self, name, shapes):
        for e in self.in_edges(name):
            if not e.recurrent:
                return shapes[e.src]
        return shapes[name]

    def _node_output_shape(self, name, node, in_shape):
        if isinstance(node, Neuron):
            if node.shape is None:
                node.shape = tuple(in_shape)
                node.__post_init__()
            elif tuple(node.shape) != tuple(in_shape):
                raise ValueError(f"population shape {node.shape} != input shape {tuple(in_shape)}")
            return tuple(in_shape)
        if isinstance(node, Output):
            return tuple(in_shape)
        return tuple(node.output_shape(tuple(in_shape)))

    def validate(self) -> dict[str, tuple]:
        """Check the graph (shapes, reachability, LI only feeding outputs); returns ``shapes()``."""
        shapes = self.shapes()
        if not self.outputs:
            raise GraphError("the network has no Output (connect(..., 'output'))")
        for name, node in self.nodes.items():
            if isinstance(node, Neuron) and not node.spiking:
                bad = [d for d in self.successors(name) if not isinstance(self.nodes[d], Output)]
                if bad:
                    raise GraphError(f"{type(node).__name__} {name!r} is a readout; it cannot feed {bad}")
        return shapes

    def __repr__(self):
        lines = [f"Network(input_shape={self.input_shape}, dt={self.dt})"]
        for name, node in self.nodes.items():
            if name != "input":
                src = ", ".join(e.src + (" (rec)" if e.recurrent else "") for e in self.in_edges(name))
                lines.append(f"  {name}: {node!r} <- {src}")
        return "\n".join(lines)

    def to_nir(self, dt: float | None = None, strict: bool = True, for_simulator: str | None = None,
               method: str = "exact"):
        """Export as ``nir.NIRGraph`` (see ``snn.nir_io.to_nir``; ``for_simulator`` writes the graph that
        simulator's reader needs)."""
        from .nir_io import to_nir
        return to_nir(self, dt=dt, strict=strict, for_simulator=for_simulator, method=method)


def Sequential(*layers, input_shape=None, dt: float | None = None) -> Network:  # noqa: N802 (torch-like)
    """Chain ``layers`` as ``input -> "0" -> "1" -> ... -> output`` (see the module docstring)."""
    net = Network(input_shape=input_shape, dt=dt)
    prev = "input"
    for i, layer in enumerate(layers):
        name = net.add(str(i), layer)
        net.connect(prev, name)
        prev = name
    net.connect(prev, "output")
    return net
