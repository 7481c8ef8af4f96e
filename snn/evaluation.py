"""Classifying event samples with a trained network on either engine.

``evaluate_clocked`` runs batches of binned samples through the ``ClockedEngine`` (what training optimised).
``evaluate_events`` deploys the same network event-driven: each sample's raw events go to the ``EventEngine``
as they are (no binning by us), bin by bin of the training grid, and the class is read where the clocked
readout is read: the ``LI`` readout's membrane sampled once per grid step and averaged (``"readout"``), or
the output population's spike count (``"count"``).

- ``mode="clocked"`` (default): the engine's own grid ``t_start + k dt`` (the same spikes as the
  ``ClockedEngine``, bit for bit), still fed one event at a time.
- ``mode="exact"``: continuous time; each input event arrives at its own microsecond. The readout is
  sampled at the end of each grid step, ``t_start + (k + 1) dt - 1 us``. This differs from the clocked
  engine, which delivers a step's events together at its start: within a step, earlier events have decayed
  by the time later ones arrive, so hidden neurons can fire a little differently.

Both return ``{"accuracy", "loss", "samples", "skipped", "seconds", "engine", "predictions", "labels",
"synaptic_events_per_sample", ...}``.
"""
from __future__ import annotations

import time

import numpy as np
import torch
import torch.nn.functional as F

from encoders.datasets import Skipped, pad_collate
from encoders.slicing import time_window

from .neurons import Neuron


def readout_node(net) -> str:
    """The population feeding the network's (first) Output."""
    out = net.outputs[0]
    src = [e.src for e in net.in_edges(out)]
    if len(src) != 1 or not isinstance(net.nodes[src[0]], Neuron):
        raise ValueError(f"the output {out!r} must be fed by one neuron population (an LI readout or spiking "
                         f"population), not {src}")
    return src[0]


def _bar(it, total, desc, progress):
    if progress is False:
        return it
    from tqdm.auto import tqdm
    return tqdm(it, total=total, desc=desc, leave=False, disable=None if progress is None else False)


def _summary(logits, labels, skipped, seconds, engine, extra=None):
    if len(labels):
        lg = torch.as_tensor(np.asarray(logits), dtype=torch.float32)
        y = torch.as_tensor(np.asarray(labels), dtype=torch.long)
        loss = float(F.cross_entropy(lg, y))
        pred = lg.argmax(1).numpy()
        acc = float((pred == np.asarray(labels)).mean())
    else:
        loss, acc, pred = float("nan"), 0.0, np.empty(0, np.int64)
    res = {"accuracy": acc, "loss": loss, "samples": int(len(labels)), "skipped": int(skipped),
           "engine": engine, "seconds": float(seconds), "predictions": [int(p) for p in pred],
           "labels": [int(v) for v in labels]}
    res.update(extra or {})
    return res


@torch.no_grad()
def evaluate_clocked(net, data, batch_size: int = 64, loss: str = "readout", device="cpu", progress=None,
                     engine=None) -> dict:
    """Accuracy of ``net`` on ``data`` (items ``(x [T, ...], label)``) with the ``ClockedEngine``."""
    from .engines import ClockedEngine
    from .trainer import logits_fn
    t0 = time.perf_counter()
    eng = engine or ClockedEngine(net, device=device)
    fn = logits_fn(loss)
    logits, labels, skipped = [], [], 0
    order = range(0, len(data), batch_size)
    for start in _bar(order, len(order), "clocked engine", progress):
        batch = pad_collate([data[i] for i in range(start, min(start + batch_size, len(data)))])
        skipped += len(batch.skipped)
        if not len(batch.y):
            continue
        eng.reset()
        out = eng.run(batch.x.to(eng.device))
        logits.append(fn(out.float(), batch.lengths.to(eng.device)).cpu().numpy())
        labels += batch.y.tolist()
    lg = np.concatenate(logits) if logits else np.zeros((0, 1), np.float32)
    return _summary(lg, labels, skipped, time.perf_counter() - t0, "clocked")


def evaluate_events(net, data, dt: float, n_steps: int, t_start: int = 0, mode: str = "clocked",
                    loss: str = "readout", progress=None) -> dict:
    """Accuracy of ``net`` on ``data`` (items ``(events, label)``: the event record) with the ``EventEngine``;
    the input grid is ``n_steps`` steps of ``dt`` seconds from ``t_start`` us (events outside it are not
    fed), as in training. See the module docstring."""
    from .engines.event import EventEngine
    t0 = time.perf_counter()
    dt_us = int(round(dt * 1e6))
    if abs(dt_us - dt * 1e6) > 1e-6:
        raise ValueError(f"dt={dt} s is not a whole number of microseconds")
    node = readout_node(net)
    spiking = net.nodes[node].spiking
    if loss == "readout" and spiking:
        raise ValueError(f"the readout loss needs an LI readout; {node!r} spikes (use loss='count')")
    eng = EventEngine(net, mode=mode, dt=dt if mode == "clocked" else None, t0=t_start, record=[node] if spiking else [])
    k_out = eng.node_names.index(node) if spiking else None
    edges = t_start + dt_us * np.arange(n_steps + 1, dtype=np.int64)
    logits, labels, skipped, syn = [], [], 0, 0
    for i in _bar(range(len(data)), len(data), f"event engine ({mode})", progress):
        s = data[i]
        if isinstance(s, Skipped):
            skipped += 1
            continue
        ev, label = s
        ev = time_window(np.asarray(ev), int(edges[0]), int(edges[-1]))
        cuts = np.searchsorted(ev["t"], edges, "left")
        eng.reset()
        v = []
        counts = None
        for k in range(n_steps):
            chunk = ev[cuts[k]:cuts[k + 1]]
            spikes = [eng.feed(chunk)] if len(chunk) else []
            until = int(edges[k]) if mode == "clocked" else int(edges[k + 1]) - 1
            spikes.append(eng.flush(until))
            if spiking:
                sp = np.concatenate(spikes) if len(spikes) > 1 else spikes[0]
                sp = sp[sp["node"] == k_out]
                c = np.bincount(sp["index"], minlength=int(np.prod(net.nodes[node].shape)))
                counts = c if counts is None else counts + c
            else:
                v.append(eng.potential(node, None if mode == "clocked" else until).reshape(-1).copy())
        logits.append(counts.astype(np.float32) if spiking else np.mean(v, axis=0).astype(np.float32))
        labels.append(int(label))
        syn += eng.counts["synaptic_events"]
    lg = np.stack(logits) if logits else np.zeros((0, 1), np.float32)
    return _summary(lg, labels, skipped, time.perf_counter() - t0, "event",
                    {"mode": mode, "synaptic_events_per_sample": syn / max(len(labels), 1)})
