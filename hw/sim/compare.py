"""The mapped network against the float model: spike agreement, population by population.

``compare(mapping, raster)`` runs the network's float model (``snn.ClockedEngine``, float32, the
network's own time step) and the core simulator of the target on the same input raster, and compares
the spike trains of every spiking population on the network's step grid. Agreement is the Jaccard index
of the (step, neuron) spike sets, in percent (100 when both are empty): it counts a missed and an extra
spike the same, and a network that fires little cannot hide errors behind its silence.
"""
from __future__ import annotations

import numpy as np


def float_spikes(net, raster, dt=None) -> dict:
    """Spike rasters ``[T, n]`` (uint8) of every spiking population of the float model."""
    import torch

    import snn
    from snn.neurons import Neuron
    eng = snn.ClockedEngine(net, dt=dt)
    names = [n for n, node in net.nodes.items() if isinstance(node, Neuron) and node.spiking]
    li = [n for n, node in net.nodes.items() if isinstance(node, Neuron) and not node.spiking]
    with torch.no_grad():
        _, rec = eng.run(torch.as_tensor(np.asarray(raster, np.float32)[:, None]), record=names + li)
    out = {n: rec[n]["output"][:, 0].reshape(raster.shape[0], -1).numpy().astype(np.uint8) for n in names}
    vm = {n: rec[n]["v"][:, 0].reshape(raster.shape[0], -1).double().numpy() for n in li}
    return out, vm


def jaccard_pct(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a.astype(bool), b.astype(bool)
    union = np.logical_or(a, b).sum()
    return 100.0 if union == 0 else 100.0 * np.logical_and(a, b).sum() / union


def simulate(mapping, raster, prog=None):
    fam = mapping.target.family
    if fam == "spinnaker":
        from .spinnaker import simulate as sim
    elif fam == "truenorth":
        from .truenorth import simulate as sim
    else:
        raise ValueError(f"no core simulator for {mapping.target.name} (SpiNNaker and TrueNorth only)")
    return sim(mapping, raster, prog=prog)


def compare(mapping, raster, float_result=None) -> dict:
    """Run both and compare (see the module docstring). Returns ``{"agreement_pct", "exact",
    "per_population": {name: {"float", "hw", "agreement_pct"}}, "hw": SimResult}``."""
    raster = np.asarray(raster)
    fl, vm = float_result if float_result is not None else float_spikes(mapping.net, raster, mapping.graph.dt)
    hw = simulate(mapping, raster)
    per = {}
    inter = union = 0
    for name, fr in fl.items():
        hr = hw.raster(name, fr.shape[1])
        a, b = fr.astype(bool), hr.astype(bool)
        i, u = int(np.logical_and(a, b).sum()), int(np.logical_or(a, b).sum())
        inter += i
        union += u
        per[name] = {"float_spikes": int(a.sum()), "hw_spikes": int(b.sum()),
                     "agreement_pct": 100.0 if u == 0 else 100.0 * i / u}
    for name, v in vm.items():
        hv = hw.membrane.get(name)
        if hv is not None:
            n = min(len(hv), len(v))
            per[name] = {"readout_max_abs_diff": float(np.abs(hv[:n] - v[:n]).max()) if n else 0.0}
    agree = 100.0 if union == 0 else 100.0 * inter / union
    return {"agreement_pct": agree, "exact": inter == union, "per_population": per, "hw": hw,
            "float": fl, "float_membrane": vm}
