"""Parity: the event engine and the torch ClockedEngine give identical spike trains on one time grid.

Weights and biases are small dyadic numbers (k/16), so every sum of synaptic inputs is exact in any
order and precision: the two engines must then agree spike for spike, not just approximately.
"""
import numpy as np
import pytest
import torch

import snn
from encoders.events import make_events
from snn.bridge import spikes_to_raster, to_input
from snn.engines.clocked import ClockedEngine
from snn.engines.event import EventEngine

DT = 1e-3


def dyadic(rng, shape, lo=-6, hi=10, den=16.0):
    return rng.integers(lo, hi, size=shape) / den


def camera_events(rng, shape, n, t_max_us, on_grid=False):
    c, h, w = shape
    t = np.sort(rng.integers(0, t_max_us, n))
    if on_grid:
        t = (t // 1000) * 1000
    return make_events(t, rng.integers(0, w, n), rng.integers(0, h, n), rng.integers(0, c, n))


def compare(net, events, n_steps, names, mode="clocked", method="exact"):
    # both on the grid from the first event's time (the default origin of both)
    x = to_input(events, net, DT, n_steps=n_steps)
    ce = ClockedEngine(net, dt=DT, method=method)
    with torch.no_grad():
        _, rec = ce.run(x.tensor(), record=names)
    ee = EventEngine(net, mode=mode, dt=DT, method=method, record=names)
    sp = ee.run(events, until_t=x.t0 + (n_steps - 1) * 1000)
    assert ee.t0 == x.t0
    total = 0
    for name in names:
        ref = rec[name]["output"][:, 0].numpy()
        got = spikes_to_raster(sp, ee, name, n_steps)
        assert got.shape == ref.shape
        mism = np.argwhere(got != ref)
        assert mism.size == 0, f"{name}: {len(mism)} mismatches, first at (step, ...) {mism[:3].tolist()}"
        total += int(ref.sum())
    return total, ee


def conv_net(rng):
    net = snn.Network(input_shape=(2, 10, 12))
    net.add("conv", snn.Conv2d(weight=dyadic(rng, (4, 2, 3, 3), -4, 12), bias=dyadic(rng, (4,), -2, 3, 64),
                               padding=1))
    net.add("lif", snn.LIF(tau=8e-3, r=8e-3, threshold=1.3, refractory=2e-3))
    net.add("pool", snn.SumPool2d(2))
    net.add("flat", snn.Flatten())
    net.add("fc", snn.Linear(weight=dyadic(rng, (6, 4 * 5 * 6), -3, 6), bias=None))
    net.add("out", snn.LIF(tau=5e-3, r=5e-3, threshold=1.1, reset="subtract"))
    for a, b in [("input", "conv"), ("conv", "lif"), ("lif", "pool"), ("pool", "flat"), ("flat", "fc"),
                 ("fc", "out"), ("out", "output")]:
        net.connect(a, b)
    return net


def conv_delay_recurrent_net(rng):
    net = snn.Network(input_shape=(2, 9, 9))
    net.add("conv", snn.Conv2d(weight=dyadic(rng, (3, 2, 3, 3), -3, 12), bias=None, padding=1, stride=1))
    net.add("lif", snn.LIF(tau=10e-3, r=10e-3, threshold=1.2))
    net.add("fb", snn.Conv2d(weight=dyadic(rng, (3, 3, 3, 3), -6, 6), bias=None, padding=1))
    net.add("dly", snn.Delay(steps=np.array([1, 3, 0])[:, None, None] * np.ones((3, 9, 9), np.int64)))
    net.add("conv2", snn.Conv2d(weight=dyadic(rng, (2, 3, 3, 3), -2, 10), bias=None, stride=2))
    net.add("lif2", snn.CubaLIF(tau_syn=4e-3, tau_mem=8e-3, r=1.0, w_in=4e-3, threshold=0.35))
    net.add("d2", snn.Delay(steps=2))
    net.add("fc", snn.Linear(weight=dyadic(rng, (5, 2 * 4 * 4), -4, 8), bias=None))
    net.add("flat", snn.Flatten())
    net.add("alif", snn.ALIF(tau=6e-3, r=6e-3, tau_adapt=30e-3, beta=0.25, threshold=0.9))
    for a, b in [("input", "conv"), ("conv", "lif"), ("lif", "dly"), ("dly", "conv2"), ("conv2", "lif2"),
                 ("lif2", "d2"), ("d2", "flat"), ("flat", "fc"), ("fc", "alif"), ("alif", "output")]:
        net.connect(a, b)
    net.connect("lif", "fb")
    net.connect("fb", "lif", recurrent=True)
    return net


def all_neurons_net(rng):
    d = rng.integers(0, 4, size=(6, 5)) * DT
    net = snn.Sequential(
        snn.Linear(weight=dyadic(rng, (5, 4), 0, 12), bias=dyadic(rng, (5,), 0, 3, 64)),
        snn.CubaLIF(tau_syn=3e-3, tau_mem=7e-3, r=1.0, w_in=3e-3, threshold=0.4, refractory=1e-3),
        snn.Linear(weight=dyadic(rng, (6, 5), -2, 10), bias=None, delay=d),
        snn.IF(threshold=1.7, r=1.0, reset="subtract"),
        snn.Linear(weight=dyadic(rng, (3, 6), -2, 12), bias=None),
        snn.Recurrent(snn.ALIF(tau=5e-3, r=5e-3, tau_adapt=20e-3, beta=0.25, threshold=0.55),
                      snn.Linear(weight=dyadic(rng, (3, 3), -8, 4), bias=None)),
        snn.Linear(weight=dyadic(rng, (2, 3), 4, 16), bias=None),
        snn.LIF(tau=4e-3, r=4e-3, threshold=0.45),
        input_shape=(4,))
    return net


def index_spikes(rng, n_in, n, t_max_us):
    t = np.sort(rng.integers(0, t_max_us, n))
    a = np.empty(n, [("t", "<i8"), ("index", "<i8")])
    a["t"], a["index"] = t, rng.integers(0, n_in, n)
    return a


@pytest.mark.parametrize("method", ["exact", "euler"])
def test_conv_pool_linear_clocked_parity(method):
    rng = np.random.default_rng(0)
    net = conv_net(rng)
    ev = camera_events(rng, (2, 10, 12), 3000, 60_000)
    total, _ = compare(net, ev, 60, ["lif", "out"], method=method)
    assert total > 50  # the comparison is not vacuous


def test_conv_delay_recurrence_clocked_parity():
    rng = np.random.default_rng(1)
    net = conv_delay_recurrent_net(rng)
    ev = camera_events(rng, (2, 9, 9), 2500, 50_000)
    total, ee = compare(net, ev, 50, ["lif", "lif2", "alif"])
    assert total > 50
    assert ee.counts["per_node"]["lif2"]["spikes"] > 0 and ee.counts["per_node"]["alif"]["spikes"] > 0


def test_every_neuron_model_with_axonal_delays_clocked_parity():
    rng = np.random.default_rng(2)
    net = all_neurons_net(rng)
    sp = index_spikes(rng, 4, 400, 40_000)
    names = ["1", "3", "5", "7"]
    total, ee = compare(net, sp, 45, names)
    for n in names:
        assert ee.counts["per_node"][n]["spikes"] > 0, n


def test_li_readout_potential_matches_clocked_output():
    rng = np.random.default_rng(3)
    net = snn.Sequential(snn.Linear(weight=dyadic(rng, (3, 4), 0, 12), bias=None),
                         snn.LIF(tau=5e-3, r=5e-3, threshold=0.7),
                         snn.Linear(weight=dyadic(rng, (2, 3), -4, 8), bias=dyadic(rng, (2,), 0, 4, 64)),
                         snn.LI(tau=6e-3, r=6e-3), input_shape=(4,))
    sp = index_spikes(rng, 4, 300, 30_000)
    n_steps = 30
    x = to_input(sp, (4,), DT, t0=0, n_steps=n_steps)
    with torch.no_grad():
        out = ClockedEngine(net, dt=DT).run(x.tensor())[:, 0].numpy()
    ee = EventEngine(net, mode="clocked", dt=DT, t0=0)
    got = []
    for k in range(n_steps):  # step by step: sample the readout after each grid step
        chunk = sp[(sp["t"] >= k * 1000) & (sp["t"] < (k + 1) * 1000)]
        ee.feed(chunk)
        ee.flush(k * 1000)
        got.append(ee.potential("3"))
    np.testing.assert_array_equal(np.array(got, np.float32), out)


def test_exact_mode_on_grid_matches_clocked_for_lif_networks():
    """LIF/IF with on-grid inputs (and delays / recurrence in whole steps) have no sub-step dynamics:
    the exact (continuous-time) engine must emit the clocked engine's spikes, at the grid times."""
    rng = np.random.default_rng(4)
    net = snn.Network(input_shape=(2, 8, 8))
    net.add("conv", snn.Conv2d(weight=dyadic(rng, (3, 2, 3, 3), -3, 12), bias=None, padding=1))
    net.add("lif", snn.LIF(tau=10e-3, r=10e-3, threshold=1.05, refractory=2e-3))
    net.add("fb", snn.Conv2d(weight=dyadic(rng, (3, 3, 3, 3), -5, 5), bias=None, padding=1))
    net.add("dly", snn.Delay(steps=2))
    net.add("flat", snn.Flatten())
    net.add("fc", snn.Linear(weight=dyadic(rng, (4, 3 * 64), -2, 6), bias=None))
    net.add("if", snn.IF(threshold=2.1, reset="subtract"))
    for a, b in [("input", "conv"), ("conv", "lif"), ("lif", "dly"), ("dly", "flat"), ("flat", "fc"),
                 ("fc", "if"), ("if", "output")]:
        net.connect(a, b)
    net.connect("lif", "fb")
    net.connect("fb", "lif", recurrent=True)
    ev = camera_events(rng, (2, 8, 8), 2000, 40_000, on_grid=True)
    total, ee = compare(net, ev, 40, ["lif", "if"], mode="exact")
    assert total > 30
    assert ee.counts["per_node"]["if"]["spikes"] > 0
