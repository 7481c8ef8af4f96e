"""Activity of a network on a batch: spikes and firing rate per population, synaptic operations per sample.

**Synaptic operations** (SynOps) count what an event-driven machine does: every unit of signal that enters a
``Linear`` / ``Conv2d`` (an input event, a spike, or a spike summed by pooling on its way) costs one operation
per synapse it reaches, so a layer costs ``sum over steps and inputs of |x| * fanout``, ``fanout`` being the
number of non-zero weights leaving that input (for a convolution it depends on the position: fewer at a
padded border). This is the count the ``EventEngine`` reports as ``counts["synaptic_events"]`` for the same
network and input, which a test checks.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from .graph import Network
from .layers import Conv2d, Linear
from .neurons import Neuron


def fanout(node, in_shape) -> torch.Tensor:
    """Non-zero synapses leaving each input element of a ``Linear`` / ``Conv2d`` (shape ``in_shape``)."""
    w = torch.as_tensor(np.asarray(node.weight))
    nz = (w != 0).to(torch.float32)
    if isinstance(node, Linear):
        return nz.sum(0).reshape(in_shape)
    with torch.enable_grad():
        x = torch.zeros((1, *in_shape), requires_grad=True)
        y = F.conv2d(x, nz, None, node.stride, node.padding, node.dilation, node.groups)
        (g,) = torch.autograd.grad(y.sum(), x)
    return g[0]


class Activity:
    """Accumulates spikes per population and synaptic operations over batches run by a ``ClockedEngine``.

    ``names()`` lists the nodes to record (``engine.run(x, record=activity.names())``); ``add(rec, lengths)``
    adds a batch (``lengths``: valid steps per sample, or None for all); ``summary()`` gives
    ``{"spike_rate_hz": {population: Hz}, "spikes_per_sample": {...}, "synops_per_sample": total,
    "synops_per_layer": {layer: ops}}`` averaged over the samples added."""

    def __init__(self, engine):
        self.engine = engine
        net: Network = engine.net
        self.dt = float(engine.dt)
        self.populations = [n for n, node in net.nodes.items() if isinstance(node, Neuron) and node.spiking]
        self.synapses = {}          # layer -> (source node to record, fanout tensor)
        shapes = net.shapes()
        for name, node in net.nodes.items():
            if isinstance(node, (Linear, Conv2d)):
                src = [e.src for e in net.in_edges(name) if not e.recurrent]
                self.synapses[name] = (src[0], fanout(node, shapes[src[0]]))
        self.sizes = {n: int(np.prod(net.nodes[n].shape)) for n in self.populations}
        self.reset()

    def names(self) -> list[str]:
        return sorted(set(self.populations) | {src for src, _ in self.synapses.values()})

    def reset(self):
        self.samples = 0
        self.steps = 0.0
        self.spikes = {n: 0.0 for n in self.populations}
        self.ops = {n: 0.0 for n in self.synapses}

    @torch.no_grad()
    def add(self, rec: dict, lengths=None):
        some = rec[next(iter(rec))]["output"]
        T, B = some.shape[:2]
        if lengths is None:
            mask = torch.ones((T, B), device=some.device)
        else:
            lengths = torch.as_tensor(lengths, device=some.device)
            mask = (torch.arange(T, device=some.device)[:, None] < lengths[None, :]).to(torch.float32)
        self.samples += B
        self.steps += float(mask.sum())
        for n in self.populations:
            z = rec[n]["output"].detach().float().reshape(T, B, -1)
            self.spikes[n] += float((z.sum(2) * mask).sum())
        for n, (src, fo) in self.synapses.items():
            x = rec[src]["output"].detach().float().abs().reshape(T, B, -1)
            f = fo.to(x.device).reshape(1, 1, -1)
            self.ops[n] += float(((x * f).sum(2) * mask).sum())

    def summary(self) -> dict:
        b = max(self.samples, 1)
        seconds = max(self.steps, 1.0) * self.dt         # sample-seconds simulated
        return {"spike_rate_hz": {n: self.spikes[n] / (self.sizes[n] * seconds) for n in self.populations},
                "spikes_per_sample": {n: self.spikes[n] / b for n in self.populations},
                "synops_per_sample": sum(self.ops.values()) / b,
                "synops_per_layer": {n: v / b for n, v in self.ops.items()}}

    def state(self) -> torch.Tensor:
        """The sums as one tensor (to ``all_reduce`` across processes); ``load(state)`` puts them back."""
        return torch.tensor([self.samples, self.steps] + [self.spikes[n] for n in self.populations]
                            + [self.ops[n] for n in self.synapses], dtype=torch.float64)

    def load(self, t: torch.Tensor):
        v = t.tolist()
        self.samples, self.steps = int(round(v[0])), v[1]
        k = 2
        for n in self.populations:
            self.spikes[n] = v[k]
            k += 1
        for n in self.synapses:
            self.ops[n] = v[k]
            k += 1
