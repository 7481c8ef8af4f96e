"""The clocked engine: runs a ``snn.Network`` on a fixed time grid with torch, batched and
differentiable (BPTT with surrogate gradients), on CPU or CUDA.

``ClockedEngine(net, dt, device="cpu", method="exact"|"euler")`` is a ``torch.nn.Module`` whose
parameters are the weights and biases of the network's Linear/Conv2d layers. There is one copy of them:
on the CPU each Parameter is a view of the layer's numpy array, so training changes the network itself;
on another device the layer reads the Parameter back whenever its array is read (``layers.base.
TrainableArray``). Saving, exporting or building an ``EventEngine`` after training sees the trained
values, with no ``write_back()`` (kept as a no-op that returns the network). The engine works on
``net.resolved()`` and does not change the network's graph. ``run(x)`` takes ``x`` shaped ``[T, B, *input_shape]``
(per step: the total spike weight arriving at each input, e.g. event counts of the bin) and returns the
Output node's signal ``[T, B, ...]`` (a dict when the network has several outputs);
``run(x, record=[names])`` also returns ``{name: {"output": ..., "v": ...}}``.

Execution: without recurrent edges every node runs once over all ``T`` steps — stateless layers on
``[T*B, ...]``, each neuron population as one fused recursion (``clocked_neurons``), ``Delay`` and
delayed ``Linear`` by indexing a history-padded time axis. With recurrent edges the graph runs step by
step (each node on one step at a time; recurrent edges deliver the previous step's signal).
``smooth_spikes=True`` (CPU; LIF/IF/ALIF without refractoriness) replaces the Heaviside by the
surrogate's smooth primitive in the forward pass too, and differentiates through the reset: a smooth
model whose gradients are exact (used by the gradient tests; also a "soft spike" relaxation).
State (membranes, delay lines, the last step of recurrent sources) persists across ``run`` calls when
``keep_state=True`` and is cleared by ``reset()`` (and by a change of batch size).
"""
from __future__ import annotations

import re

import numpy as np
import torch
import torch.nn.functional as F

from ..graph import Input, Network, Output
from ..layers import Conv2d, Delay, Flatten, Linear, SumPool2d
from ..neurons import Neuron
from .clocked_neurons import Population


def _key(i: int, name: str) -> str:
    return f"n{i}_" + re.sub(r"[^0-9A-Za-z_]", "_", name)


class ClockedEngine(torch.nn.Module):
    def __init__(self, net: Network, dt: float | None = None, device="cpu", method: str = "exact",
                 keep_state: bool = False, impl: str = "auto", smooth_spikes: bool = False):
        super().__init__()
        dt = net.dt if dt is None else float(dt)
        if dt is None or not dt > 0:
            raise ValueError("ClockedEngine needs a time step dt > 0 (argument or net.dt)")
        self.net, self.dt, self.method, self.keep_state = net, dt, method, keep_state
        self.device = torch.device(device)
        self.graph = net = net.resolved()  # a copy with every shape set (the same layer objects)
        self.shapes = net.validate()
        self._in_shapes = {name: net._input_shape_of(name, self.shapes) for name in net.nodes}
        self.order = net.order()
        self.stepwise = bool(net.recurrent_edges)
        self.weights = torch.nn.ParameterDict()
        self.biases = torch.nn.ParameterDict()
        self._keys: dict[str, str] = {}
        self._pops: dict[str, Population] = {}
        self._hist_len: dict[str, int] = {}
        self._aux: dict[str, dict] = {}
        for i, name in enumerate(self.order):
            node = net.nodes[name]
            key = self._keys[name] = _key(i, name)
            if isinstance(node, (Linear, Conv2d)):
                self.weights[key] = self._shared(node, "weight")
                if node.bias is not None:
                    self.biases[key] = self._shared(node, "bias")
            if isinstance(node, Linear) and node.delay is not None:
                steps = node.delay_steps(dt)
                values = np.unique(steps)
                self._aux[name] = {"delays": [(int(d), torch.as_tensor(steps == d, device=self.device))
                                              for d in values]}
                self._hist_len[name] = int(values.max())
            elif isinstance(node, Delay):
                n = int(np.prod(self.shapes[name]))
                steps = np.broadcast_to(node.steps_at(dt), self.shapes[name]).reshape(-1).copy()
                self._aux[name] = {"steps": torch.as_tensor(steps, device=self.device), "n": n}
                self._hist_len[name] = int(steps.max()) if n else 0
            elif isinstance(node, Neuron):
                self._pops[name] = Population(node, dt, method, self.device, impl, smooth_spikes)
        self._state = None

    def _shared(self, layer, name):
        """A Parameter that is the layer's array (CPU) or a copy the layer reads back (other devices)."""
        arr = getattr(layer, name)
        if self.device.type == "cpu":
            param = torch.nn.Parameter(torch.from_numpy(arr))
        else:
            param = torch.nn.Parameter(torch.as_tensor(arr, device=self.device))
        layer.bind(name, param)
        return param

    # --- state -----------------------------------------------------------------------------------
    def reset(self):
        """Forget all state (membranes, delay lines, recurrent signals)."""
        self._state = None

    def _fresh_state(self, batch: int) -> dict:
        st = {"batch": batch, "pop": {n: p.initial_state(batch) for n, p in self._pops.items()}, "hist": {},
              "prev": {}}
        for name, h in self._hist_len.items():
            shape = self._in_shapes[name]
            st["hist"][name] = torch.zeros((h, batch, *shape), device=self.device)
        for e in self.graph.recurrent_edges:
            st["prev"][e.src] = torch.zeros((1, batch, *self.shapes[e.src]), device=self.device)
        return st

    def _detached(self, st: dict) -> dict:
        return {"batch": st["batch"], "pop": {n: {k: v.detach() for k, v in s.items()} for n, s in st["pop"].items()},
                "hist": {n: v.detach() for n, v in st["hist"].items()},
                "prev": {n: v.detach() for n, v in st["prev"].items()}}

    # --- running ---------------------------------------------------------------------------------
    def forward(self, x, record=()):
        return self.run(x, record=record)

    def run(self, x, record=()):
        """Run ``x`` ``[T, B, *input_shape]``; see the module docstring for what is returned."""
        x = torch.as_tensor(x, dtype=torch.float32, device=self.device)
        if tuple(x.shape[2:]) != self.graph.input_shape or x.dim() < 3:
            raise ValueError(f"input must be [T, B, *{self.graph.input_shape}], got {tuple(x.shape)}")
        T, B = x.shape[:2]
        record = [record] if isinstance(record, str) else list(record)
        for name in record:
            if name not in self.graph.nodes:
                raise KeyError(f"cannot record unknown node {name!r}")
        state = self._state if (self.keep_state and self._state is not None and self._state["batch"] == B) \
            else self._fresh_state(B)
        consts = self._constants()
        if self.stepwise:
            signals, rec, state = self._run_stepwise(x, consts, state, record)
        else:
            signals, rec, state = self._run_block(x, consts, state, record)
        self._state = self._detached(state) if self.keep_state else None
        outs = {n: signals[n] for n in self.graph.outputs}
        out = outs[self.graph.outputs[0]] if len(outs) == 1 else outs
        return (out, rec) if record else out

    def _constants(self) -> dict:
        """Per node, the constant (bias-current) part of its output, shape ``[1, 1, *shape]`` or None."""
        consts: dict = {}
        for name in self.order:
            node = self.graph.nodes[name]
            if isinstance(node, (Input, Neuron)):
                consts[name] = None
                continue
            parts = [consts[e.src] for e in self.graph.in_edges(name) if consts.get(e.src) is not None]
            cin = sum(parts) if parts else None
            has_bias = isinstance(node, (Linear, Conv2d)) and node.bias is not None
            if cin is None and not has_bias:
                consts[name] = None
            elif isinstance(node, (Output, Delay)):
                consts[name] = cin  # a delayed constant is the same constant
            else:
                if cin is None:
                    cin = torch.zeros((1, 1, *self._in_shapes[name]), device=self.device)
                consts[name] = self._layer(name, node, cin, bias=True, state=None)
        return consts

    def _neuron_current(self, name, consts):
        parts = [consts[e.src] for e in self.graph.in_edges(name) if consts.get(e.src) is not None]
        pop = self._pops[name]
        if not parts:
            return torch.zeros(pop.n, device=self.device)
        return sum(parts).reshape(-1)

    def _layer(self, name, node, x, bias: bool, state):
        """Apply a stateless node to ``x`` ``[T, B, *in]`` (``state``: the run state for history)."""
        T, B = x.shape[:2]
        key = self._keys[name]
        if name in self._hist_len and state is not None:
            h = self._hist_len[name]
            xe = torch.cat([state["hist"][name], x], 0)
            state["hist"][name] = xe[xe.shape[0] - h:] if h else xe[:0]
        else:
            h, xe = 0, x
        if isinstance(node, Linear):
            w = self.weights[key]
            b = self.biases[key] if (bias and node.bias is not None) else None
            if node.delay is None or state is None:
                return F.linear(xe, w, b)
            y = None
            for d, m in self._aux[name]["delays"]:
                part = F.linear(xe[h - d:h - d + T], w * m)
                y = part if y is None else y + part
            return y if b is None else y + b
        if isinstance(node, Conv2d):
            w = self.weights[key]
            b = self.biases[key] if (bias and node.bias is not None) else None
            y = F.conv2d(x.reshape(T * B, *x.shape[2:]), w, b, node.stride, node.padding, node.dilation, node.groups)
            return y.reshape(T, B, *y.shape[1:])
        if isinstance(node, SumPool2d):
            xx = x.reshape(T * B, *x.shape[2:])
            y = F.avg_pool2d(xx, node.kernel_size, node.stride, node.padding, count_include_pad=True)
            y = y * float(node.kernel_size[0] * node.kernel_size[1])
            return y.reshape(T, B, *y.shape[1:])
        if isinstance(node, Flatten):
            return x.reshape(T, B, *self.shapes[name])
        if isinstance(node, Delay):
            if state is None:
                return x
            aux = self._aux[name]
            n = aux["n"]
            idx = (torch.arange(T, device=self.device)[:, None] + h - aux["steps"][None, :])
            y = torch.gather(xe.reshape(h + T, B, n), 0, idx[:, None, :].expand(T, B, n))
            return y.reshape(T, B, *self.shapes[name])
        raise TypeError(f"no clocked rule for {type(node).__name__}")

    def _node(self, name, x, consts, state, rec, record):
        node = self.graph.nodes[name]
        if isinstance(node, Neuron):
            T, B = x.shape[:2]
            pop = self._pops[name]
            z, u, state["pop"][name] = pop.run(x.reshape(T, B * pop.n), self._neuron_current(name, consts),
                                               state["pop"][name])
            y = z.reshape(T, B, *self.shapes[name])
            if name in record:
                v = pop.membrane_after(u, z.detach()).reshape(y.shape)
                rec.setdefault(name, {"output": [], "v": []})
                rec[name]["output"].append(y)
                rec[name]["v"].append(v if not pop.spiking else v.detach())
            return y
        if isinstance(node, Output):
            y = x if consts[name] is None else x + consts[name]
        else:
            y = self._layer(name, node, x, bias=False, state=state)
        if name in record:
            rec.setdefault(name, {"output": []})["output"].append(y)
        return y

    def _gather_input(self, name, signals, prev):
        parts = []
        for e in self.graph.in_edges(name):
            parts.append(prev[e.src] if e.recurrent else signals[e.src])
        return parts[0] if len(parts) == 1 else sum(parts)

    def _run_block(self, x, consts, state, record):
        signals, rec = {"input": x}, {}
        for name in self.order:
            if name == "input":
                if name in record:
                    rec[name] = {"output": [x]}
                continue
            signals[name] = self._node(name, self._gather_input(name, signals, None), consts, state, rec, record)
        return signals, _cat(rec), state

    def _run_stepwise(self, x, consts, state, record):
        steps = {n: [] for n in self.graph.outputs}
        rec: dict = {}
        prev = state["prev"]
        for k in range(x.shape[0]):
            signals = {"input": x[k:k + 1]}
            for name in self.order:
                if name != "input":
                    signals[name] = self._node(name, self._gather_input(name, signals, prev), consts, state,
                                               rec, record)
            prev = {e.src: signals[e.src] for e in self.graph.recurrent_edges}
            for n in steps:
                steps[n].append(signals[n])
            if "input" in record:
                rec.setdefault("input", {"output": []})["output"].append(x[k:k + 1])
        state["prev"] = prev
        return {n: torch.cat(v, 0) for n, v in steps.items()}, _cat(rec), state

    # --- parameters and the network --------------------------------------------------------------
    def write_back(self):
        """The network (kept for older code): its layers already hold the trained values (see the module
        docstring)."""
        return self.net


def _cat(rec: dict) -> dict:
    return {n: {k: torch.cat(v, 0) for k, v in d.items()} for n, d in rec.items()}
