"""The event engine in exact mode: hand-computed and analytic spike times, counts, chunked feeding,
convergence to the clocked engine as dt shrinks, queue and buffer growth, bad input.

Spike times are microseconds on the input's clock (``t``) plus picoseconds (``t_ps``);
``encoders.timeline.seconds`` turns them into float seconds for the analytic comparisons."""
import math

import numpy as np
import pytest
import torch
from scipy.optimize import brentq

import snn
from encoders.errors import TimeOrderError
from encoders.events import make_events
from encoders.timeline import seconds
from snn.bridge import to_input
from snn.engines import _event_heap as eh
from snn.engines.clocked import ClockedEngine
from snn.engines.event import EventEngine, make_spikes


def one_to_n(weights, neuron, **kw):
    w = np.asarray(weights, np.float64).reshape(-1, 1)
    return snn.Sequential(snn.Linear(weight=w, bias=kw.pop("bias", None)), neuron, input_shape=(1,))


def test_lif_spike_times_and_potential_by_hand():
    tau = 10e-3
    net = one_to_n([0.625, 0.3125, 1.5], snn.LIF(tau=tau, r=tau))  # r = tau: input of weight w jumps v by w
    eng = EventEngine(net)
    sp = eng.run(make_spikes([1000, 2000, 3000], [0, 0, 0]))
    d = math.exp(-1e-3 / tau)
    # neuron 0: 0.625, then 0.625 d + 0.625 = 1.19 > 1 fires at 2 ms, then 0.625 at 3 ms
    # neuron 1: 0.3125 (1 + d + d^2) = 0.848: never; neuron 2 fires at every input
    want = {(1000, 2), (2000, 0), (2000, 2), (3000, 2)}
    assert {(int(t), int(i)) for t, i in zip(sp["t"], sp["index"])} == want
    assert np.all(sp["t_ps"] == 0) and eng.t0 == 1000  # the origin: the first input's time
    assert eng.node_names[sp["node"][0]] == "1"
    v1 = 0.3125 * (1 + d + d * d) * math.exp(-0.5e-3 / tau)
    np.testing.assert_allclose(eng.potential("1", t=3500), [0.625 * math.exp(-0.5e-3 / tau), v1, 0.0],
                               rtol=1e-12)


def test_counts_one_input_to_n_synapses():
    n = 7
    eng = EventEngine(one_to_n(np.full(n, 0.1), snn.LIF(tau=1.0, r=1.0, threshold=100.0)))
    eng.run(make_spikes(np.arange(5) * 100, np.zeros(5, np.int64)))
    c = eng.counts
    assert c["input_events"] == 5 and c["synaptic_events"] == 5 * n and c["spikes"] == 0
    assert c["per_node"]["1"] == {"synaptic_events": 5 * n, "spikes": 0}
    # conv fan-out: 2 output channels x 3x3 in the interior, 2 x 2x2 at a padded corner
    net = snn.Sequential(snn.Conv2d(weight=np.ones((2, 1, 3, 3)), bias=None, padding=1),
                         snn.IF(threshold=0.5), input_shape=(1, 5, 5))
    eng = EventEngine(net)
    sp = eng.run(make_events([10, 20], [2, 0], [2, 0], [0, 0]))
    assert eng.counts["synaptic_events"] == 18 + 8
    assert eng.counts["spikes"] == len(sp) == 18 + 8  # IF, threshold 0.5: every input makes a spike
    assert sorted(sp["index"][sp["t"] == 20] % 25) == [0, 0, 1, 1, 5, 5, 6, 6]


def test_cubalif_crossing_between_inputs_matches_the_closed_form_root():
    ts_, tm, r, w_in, th = 4e-3, 9e-3, 2.0, 1.0, 0.5
    net = one_to_n([1 / 64], snn.CubaLIF(tau_syn=ts_, tau_mem=tm, r=r, w_in=w_in, threshold=th))
    sp = EventEngine(net).run(make_spikes([1000], [0]), until_t=50_000)
    i0 = w_in / 64 / ts_  # the current jumps by w_in * w / tau_syn

    def v(s, i):  # tau_mem v' = -v + r i,  i(s) = i e^{-s/tau_syn},  v(0) = 0 (rest, then reset)
        return r * i * ts_ / (ts_ - tm) * (math.exp(-s / ts_) - math.exp(-s / tm))

    # the current keeps charging v after each reset: the neuron fires while v's peak exceeds threshold
    s_peak = math.log(ts_ / tm) / (1 / tm - 1 / ts_)
    want, t, i = [], 1e-3, i0
    while v(s_peak, i) > th:
        s = brentq(lambda x: v(x, i) - th, 0.0, s_peak, xtol=1e-16)
        t += s
        i *= math.exp(-s / ts_)
        want.append(t)
    assert len(want) >= 3
    np.testing.assert_allclose(seconds(sp["t"], sp["t_ps"]), want, rtol=0, atol=1e-11)


def test_alif_fires_again_when_its_threshold_relaxes():
    tau, ta, beta = 1.0, 5e-3, 1.5
    net = one_to_n([3.0], snn.ALIF(tau=tau, r=tau, tau_adapt=ta, beta=beta, threshold=1.0, reset="subtract"))
    sp = EventEngine(net).run(make_spikes([1000], [0]), until_t=40_000)
    # fires at 1 ms (v = 3), keeps v = 2 and a = 1; fires again once 2 e^{-s/tau} > 1 + 1.5 e^{-s/ta}
    s2 = brentq(lambda s: 2 * math.exp(-s / tau) - 1 - beta * math.exp(-s / ta), 1e-6, 0.1, xtol=1e-15)
    t = seconds(sp["t"], sp["t_ps"])
    assert t[0] == pytest.approx(1e-3, abs=1e-12)
    assert t[1] == pytest.approx(1e-3 + s2, abs=1e-11)


def test_bias_current_makes_a_lif_fire_periodically_without_input():
    tau = 10e-3
    net = one_to_n([0.0], snn.LIF(tau=tau, r=1.0, threshold=1.0), bias=np.array([2.0]))
    eng = EventEngine(net, t0=0)  # at rest at t = 0: no input fixes the origin here
    sp = eng.run(make_spikes(np.zeros(0, np.int64), np.zeros(0, np.int64)), until_t=50_000)
    period = tau * math.log(2.0 / (2.0 - 1.0))  # v relaxes to v_inf = r * c = 2 from 0
    np.testing.assert_allclose(seconds(sp["t"], sp["t_ps"]), period * np.arange(1, 8), atol=1e-11)
    # without t0 the first flush starts the network: at rest at 10 ms, the same train 10 ms later
    late = EventEngine(net).run(make_spikes(np.zeros(0, np.int64), np.zeros(0, np.int64)), until_t=10_000)
    assert len(late) == 0
    shifted = EventEngine(net)
    shifted.flush(10_000)
    sp2 = shifted.flush(60_000)
    np.testing.assert_array_equal(sp2["t"] - 10_000, sp["t"])
    np.testing.assert_array_equal(sp2["t_ps"], sp["t_ps"])


def test_refractory_period_drops_inputs():
    net = one_to_n([1.2], snn.LIF(tau=1.0, r=1.0, refractory=2e-3))
    sp = EventEngine(net).run(make_spikes([1000, 2000, 3000, 3001, 6000], [0] * 5))
    # 1 ms fires; 2 ms and 3 ms (2 ms after, inclusive) are dropped; 3.001 ms fires; 6 ms fires
    np.testing.assert_array_equal(sp["t"], [1000, 3001, 6000])


def _rich_net(rng):
    net = snn.Network(input_shape=(2, 12, 12))
    net.add("conv", snn.Conv2d(weight=rng.uniform(-0.2, 0.6, (3, 2, 3, 3)), bias=None, padding=1))
    net.add("cuba", snn.CubaLIF(tau_syn=3e-3, tau_mem=6e-3, r=1.0, w_in=3e-3, threshold=0.3, refractory=1e-3))
    net.add("fb", snn.Conv2d(weight=rng.uniform(-0.3, 0.1, (3, 3, 3, 3)), bias=None, padding=1))
    net.add("dly", snn.Delay(seconds=rng.integers(0, 4, (3, 12, 12)) * 1e-3))
    net.add("pool", snn.SumPool2d(2))
    net.add("flat", snn.Flatten())
    net.add("fc", snn.Linear(weight=rng.uniform(-0.1, 0.4, (8, 3 * 36)), bias=None,
                             delay=rng.integers(0, 4, (8, 3 * 36)) * 1e-3))
    net.add("alif", snn.ALIF(tau=5e-3, r=5e-3, tau_adapt=20e-3, beta=0.3, threshold=0.7))
    for a, b in [("input", "conv"), ("conv", "cuba"), ("cuba", "dly"), ("dly", "pool"), ("pool", "flat"),
                 ("flat", "fc"), ("fc", "alif"), ("alif", "output")]:
        net.connect(a, b)
    net.connect("cuba", "fb")
    net.connect("fb", "cuba", recurrent=True)
    return net


def _stream(rng, n=3000, t_max=60_000, shape=(2, 12, 12)):
    t = np.sort(rng.integers(0, t_max, n))
    t[100:140] = t[100]  # a burst of simultaneous events
    return make_events(t, rng.integers(0, shape[2], n), rng.integers(0, shape[1], n), rng.integers(0, 2, n))


@pytest.mark.parametrize("mode", ["exact", "clocked"])
def test_chunked_feeding_equals_one_shot(mode):
    rng = np.random.default_rng(5)
    net = _rich_net(rng)
    ev = _stream(rng)
    kw = dict(mode=mode, dt=1e-3, record="all")
    ref = EventEngine(net, **kw).run(ev, until_t=70_000)
    assert len(ref) > 100 and len(np.unique(ref["node"])) == 2
    eng = EventEngine(net, heap_capacity=16, out_capacity=8, **kw)  # tiny: the queue and outputs must grow
    cuts = np.sort(np.concatenate([rng.integers(0, len(ev), 12), [101, 120]]))
    parts = [eng.feed(c) for c in np.split(ev, cuts)]
    parts.append(eng.flush(30_000))  # a flush in the middle of nothing new is harmless
    parts.append(eng.flush(70_000))
    got = np.concatenate(parts)
    np.testing.assert_array_equal(got, ref)
    assert eng.counts["spikes"] == len(ref)
    with pytest.raises(TimeOrderError):
        eng.feed(ev[:5])  # earlier than what was flushed


def _first_spike_error(net, ev, dts, until_us):
    exact = EventEngine(net, record="all", t0=0).run(ev, until_t=until_us)
    t_exact = seconds(exact["t"], exact["t_ps"])
    errs = []
    for dt in dts:
        n = int(round(until_us * 1e-6 / dt)) + 1
        x = to_input(ev, net, dt, t0=0, n_steps=n)
        with torch.no_grad():
            out = ClockedEngine(net, dt=dt).run(x.tensor())[:, 0].numpy()
        d = []
        for j in range(out.shape[1]):
            tc = np.nonzero(out[:, j])[0] * dt
            te = t_exact[exact["index"] == j]
            m = min(len(tc), len(te))
            d.extend(np.abs(tc[:m] - te[:m]))
            d.extend([dt * 10] * abs(len(tc) - len(te)))  # a missing / extra spike counts as a big error
        errs.append(float(np.mean(d)))
    return errs


@pytest.mark.parametrize("neuron", [snn.LIF(tau=8e-3, r=8e-3, threshold=1.0),
                                    snn.CubaLIF(tau_syn=3e-3, tau_mem=8e-3, r=1.0, w_in=3e-3, threshold=0.6)])
def test_exact_spike_times_converge_to_clocked_as_dt_shrinks(neuron):
    rng = np.random.default_rng(6)
    w = rng.uniform(0.1, 0.5, (6, 3))
    net = snn.Sequential(snn.Linear(weight=w, bias=None), neuron, input_shape=(3,))
    t = np.sort(rng.integers(0, 40_000, 300))
    ev = make_spikes(t, rng.integers(0, 3, 300))
    errs = _first_spike_error(net, ev, [1e-3, 2.5e-4, 6.25e-5], 45_000)
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < errs[0] / 4


def test_heap_pops_in_time_then_insertion_order():
    rng = np.random.default_rng(7)
    q = eh.new_queue(16)
    keys = rng.integers(0, 50, 300)
    pushed = []
    for k, t in enumerate(keys):
        if eh.free(q) == 0:
            q = eh.grow(q)
        assert eh.push(q, int(t), k, 0, 0, float(k))
        pushed.append((int(t), k))
    assert not eh.push(eh.new_queue(16)._replace(size=np.array([16, 0])), 0, 0, 0, 0, 0.0)  # full: refused
    out = [eh.pop(q)[:2] for _ in range(len(keys))]
    assert [(int(t), int(a)) for t, a in out] == sorted(pushed)
    assert q.size[0] == 0 and eh.top_time(q) == eh.EMPTY


def test_bad_input_is_refused_clearly():
    net = snn.Sequential(snn.Conv2d(weight=np.ones((1, 2, 1, 1)), bias=None), snn.LIF(), input_shape=(2, 4, 4))
    eng = EventEngine(net)
    with pytest.raises(TimeOrderError):
        eng.feed(make_events([5, 3], [0, 0], [0, 0], [0, 0]))
    with pytest.raises(ValueError, match="outside"):
        eng.feed(make_events([5], [4], [0], [0]))
    rec = snn.Sequential(snn.Recurrent(snn.LIF(), snn.Linear(weight=np.eye(4), bias=None)), input_shape=(4,))
    with pytest.raises(snn.GraphError, match="dt"):
        EventEngine(rec)  # a recurrent edge is one step late: exact mode needs dt to know how long
    assert len(EventEngine(rec, dt=1e-3).run(make_spikes([0], [1]))) == 0
    with pytest.raises(ValueError, match="dt"):
        EventEngine(net, mode="clocked")


def test_li_readout_potential_decays_between_samples():
    tau = 5e-3
    net = one_to_n([0.5, -0.25], snn.LI(tau=tau, r=tau))
    eng = EventEngine(net)
    assert len(eng.run(make_spikes([1000, 1000, 3000], [0, 0, 0]))) == 0  # a readout never spikes
    v3 = np.array([0.5, -0.25]) * (2 * math.exp(-2e-3 / tau) + 1)  # two simultaneous inputs, then one
    np.testing.assert_allclose(eng.potential("1"), v3, rtol=1e-12)
    np.testing.assert_allclose(eng.potential("1", t=7000), v3 * math.exp(-4e-3 / tau), rtol=1e-12)
    assert eng.counts["synaptic_events"] == 6
