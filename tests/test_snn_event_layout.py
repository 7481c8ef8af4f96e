"""The exact event engine's channels-last state layout changes where values live, nothing else.

With ``fast=True`` (the default) a ``(C, H, W)`` population keeps its state as ``pixel * C + channel``
(``_event_compile.state_slots``, ``_event_exact.state_slot``); ``fast=False`` keeps flat C order. On networks
whose multi-channel populations are reached by every delivery the kernel has (a fused conv walk, the
general operator chain, delayed queue entries, predicted crossings of CubaLIF / ALIF / biased neurons, per-
neuron and per-channel parameter rows), both must give the same spikes, counts and membranes bit for bit.
"""
import numpy as np
import pytest

import snn
from encoders.events import make_events
from snn.engines import _event_compile as ec
from snn.engines.event import EventEngine


@pytest.fixture(autouse=True)
def _every_multichannel_population(monkeypatch):
    """The layout is chosen for populations of >= ``CHANNELS_LAST_MIN`` channels; these small networks get it
    for every multi-channel population (the kernels are the same)."""
    monkeypatch.setattr(ec, "CHANNELS_LAST_MIN", 2)


def _net(rng):
    net = snn.Network(input_shape=(2, 9, 10), dt=1e-4)
    net.add("c1", snn.Conv2d(weight=rng.uniform(-0.2, 1.0, (5, 2, 3, 3)), bias=rng.uniform(0, 30, 5), padding=1))
    net.add("cuba", snn.CubaLIF(tau_syn=2e-3, tau_mem=4e-3, threshold=rng.uniform(0.05, 0.2, (5, 1, 1)),
                                refractory=5e-4))
    net.add("c2", snn.Conv2d(weight=rng.uniform(-0.3, 1.0, (3, 5, 3, 3)), bias=None, padding=1))
    net.add("d2", snn.Delay(steps=rng.integers(0, 3, (3, 9, 10))))  # per-element delays: the general path
    net.add("alif", snn.ALIF(tau=3e-3, tau_adapt=20e-3, beta=0.3, threshold=rng.uniform(0.3, 0.6, (3, 9, 10))))
    net.add("c3", snn.Conv2d(weight=rng.uniform(0.0, 1.0, (4, 3, 3, 3)), bias=None, stride=2))
    net.add("c4", snn.Conv2d(weight=rng.uniform(-0.5, 1.0, (4, 4, 1, 1)), bias=None))  # conv -> conv: general
    net.add("lif", snn.LIF(tau=5e-3, r=5e-3, threshold=0.8, reset="subtract", refractory=3e-4))
    net.add("back", snn.Conv2d(weight=rng.uniform(0.0, 0.3, (5, 3, 3, 3)), bias=None, padding=1))
    for a, b in [("input", "c1"), ("c1", "cuba"), ("cuba", "c2"), ("c2", "d2"), ("d2", "alif"), ("alif", "c3"),
                 ("c3", "c4"), ("c4", "lif"), ("lif", "output")]:
        net.connect(a, b)
    net.connect("alif", "back")
    net.connect("back", "cuba", recurrent=True)
    return net


def test_state_slots_are_a_permutation_channels_last():
    net = _net(np.random.default_rng(0))
    pr = EventEngine(net).program
    slots = ec.state_slots(pr.arrays)
    assert np.array_equal(np.sort(slots), np.arange(int(pr.pop_off[-1])))
    k = pr.pop_names.index("cuba")
    off, (c, h, w) = int(pr.pop_off[k]), pr.pop_shapes[k]
    assert int(pr.pop_cl[k]) == c == 5
    # neuron (channel 3, y 2, x 7) lives at pixel (2, 7) times C plus channel 3
    assert slots[off + (3 * h + 2) * w + 7] == off + (2 * w + 7) * c + 3
    assert not np.any(EventEngine(net, fast=False).program.pop_cl)
    assert not np.any(EventEngine(net, mode="clocked").program.pop_cl)  # the clocked state is untouched


def test_channels_last_only_from_the_threshold_on(monkeypatch):
    monkeypatch.setattr(ec, "CHANNELS_LAST_MIN", 5)
    pr = EventEngine(_net(np.random.default_rng(0))).program
    assert [int(pr.pop_cl[pr.pop_names.index(n)]) for n in ("cuba", "alif", "lif")] == [5, 0, 0]


def test_channels_last_equals_c_order_bit_for_bit():
    rng = np.random.default_rng(1)
    net = _net(rng)
    n = 4000
    t = np.sort(rng.integers(0, 40_000, n))
    t[100:130] = t[100]
    ev = make_events(t, rng.integers(0, 10, n), rng.integers(0, 9, n), rng.integers(0, 2, n))
    fast = EventEngine(net, record="all", heap_capacity=16, out_capacity=8)
    gen = EventEngine(net, record="all", fast=False)
    assert fast.paths != gen.paths  # the fused conv walk and the general chain both run in `fast`
    a = np.concatenate([fast.feed(ev[:1500]), fast.feed(ev[1500:]), fast.flush(45_000)])
    b = gen.run(ev, until_t=45_000)
    assert len(a) > 300 and set(np.unique(a["node"])) == {1, 2, 3}
    np.testing.assert_array_equal(a, b)
    assert fast.counts == gen.counts
    for name in ("cuba", "alif", "lif"):
        np.testing.assert_array_equal(fast.potential(name), gen.potential(name))
        np.testing.assert_array_equal(fast.potential(name, t=47_000), gen.potential(name, t=47_000))
