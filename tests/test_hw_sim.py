"""Core-level simulators against hand arithmetic, the float model and deliberately broken routes."""
import math

import numpy as np
import pytest

import snn
from hw.mapping import map_network
from hw.mapping import tables as T
from hw.sim import spinnaker as S
from hw.sim import truenorth as TN
from hw.sim.compare import compare, float_spikes


def lossless_net(seed=0):
    rng = np.random.default_rng(seed)
    w1 = rng.choice([-1.0, 0.0, 1.0, 2.0], size=(30, 20), p=[0.2, 0.4, 0.2, 0.2]).astype(np.float32)
    w2 = rng.choice([-1.0, 0.0, 1.0, 2.0], size=(10, 30), p=[0.2, 0.4, 0.2, 0.2]).astype(np.float32)
    return snn.Sequential(snn.Linear(weight=w1, bias=None), snn.IF(threshold=2.5),
                          snn.Linear(weight=w2, bias=None), snn.IF(threshold=1.5, v_reset=-1.0),
                          input_shape=(20,), dt=1e-3)


def poisson(shape, steps, p, seed):
    return (np.random.default_rng(seed).random((steps,) + shape) < p).astype(np.float32)


@pytest.mark.parametrize("target", ["spinnaker1", "truenorth"])
def test_lossless_network_is_exact(target):
    net = lossless_net()
    x = poisson((20,), 80, 0.3, 1)
    m = map_network(net, target)
    assert m.qnet.lossless
    res = compare(m, x)
    assert res["per_population"]["3"]["float_spikes"] > 20       # the test has something to compare
    assert res["exact"] and res["agreement_pct"] == 100.0


def test_spinnaker_lif_is_sPyNNaker_fixed_point():
    """An LI readout in s16.15: the simulator's membrane equals the closed form of neuron_model_lif_impl.h
    computed here with Python integers, and stays within the s16.15 resolution of the float model."""
    tau, w, dt = 5e-3, 0.3, 1e-3
    net = snn.Sequential(snn.Linear(weight=np.array([[w]], np.float32), bias=None), snn.LI(tau=tau),
                         input_shape=(1,), dt=dt)
    x = np.zeros((30, 1), np.float32)
    x[[2, 3, 10, 20], 0] = [1, 2, 1, 1]
    m = map_network(net, "spinnaker1")
    res = S.simulate(m, x)
    hw_v = res.membrane["1"][:, 0]
    # hand arithmetic: I = q << shift (s16.15 raw), alpha = I * R + V_rest, V = alpha - exp_TC (alpha - V)
    e_raw = round(math.exp(-dt / tau) * 32768)
    q = int(m.qnet.projs["input->0->1"].q.ravel()[0])
    shift = m.qnet.pops["1"].params["shift_exc"]
    assert q == round(w / tau * tau * 32768 / (1 - e_raw / 32768) / 2 ** shift)
    V, expect = 0, []
    pending = {}
    for k in range(30):
        inp = pending.pop(k, 0)
        alpha = ((inp * 32768) >> 15) + 0
        V = alpha - ((e_raw * (alpha - V)) >> 15)
        expect.append(V / 32768)
        if x[k, 0]:
            pending[k + 1] = pending.get(k + 1, 0) + int(x[k, 0]) * (q << shift)   # one tick of delay
    stage = m.schedule.stage["1"] - m.schedule.stage["input"]
    assert stage == 1
    got = hw_v[:29]
    assert np.array_equal(np.round(got * 32768), np.round(np.array(expect[1:30]) * 32768))
    fl, vm = float_spikes(net, x, dt)
    assert np.abs(got - vm["1"][:29, 0]).max() < 1e-3


def test_a_routing_bug_changes_the_output():
    net = lossless_net(2)
    x = poisson((20,), 60, 0.3, 3)
    m = map_network(net, "spinnaker1")
    good = S.simulate(m, x)
    r = m.routing
    # drop the destination cores from the input core's entry on the chip where it is delivered
    chip, t = next((c, t) for c, t in r.compressed.items() if np.any(t.routes >> T.CORE_BIT0))
    i = int(np.nonzero(t.routes >> T.CORE_BIT0)[0][0])
    broken = t.copy()
    broken.routes[i] &= (1 << T.CORE_BIT0) - 1
    assert T.verify(r.tables[chip], broken)
    r.compressed[chip] = broken
    bad = S.simulate(m, x)
    r.compressed[chip] = t
    assert sum(len(v[0]) for v in bad.spikes.values()) < sum(len(v[0]) for v in good.spikes.values())


def _tn_single(weights, leak, eps, alpha, beta, kappa, gamma, reset, inputs, n_ticks):
    """One neuron, one axon of type 0: the TrueNorth kernel on hand-built arrays."""
    par = tuple(np.array([v], np.int64) for v in (leak, eps, alpha, beta, kappa, gamma, reset))
    par = tuple(np.r_[0, p] for p in par)   # neuron 0 is the source, neuron 1 the one under test
    w = np.zeros((2, 4), np.int64)
    w[1, 0] = weights
    is_src = np.array([True, False])
    xb = (np.array([0, 1], np.int64), np.array([1], np.int64))
    targets = (np.array([0, 1, 1], np.int64), np.array([0], np.int64), np.array([1], np.int64))  # source -> axon 0
    ticks = np.array(inputs, np.int64)
    out_t = np.zeros(64, np.int64)
    out_g = np.zeros(64, np.int64)
    counts = np.zeros(8, np.int64)
    n = TN._run(n_ticks, par, w, is_src, np.zeros(1, np.int64), xb, targets, 1, np.zeros(ticks.size, np.int64),
                ticks, out_t, out_g, counts)
    return out_t[:n].tolist()


def test_truenorth_neuron_modes():
    # plain integrate and fire, reset to R: input 3 per tick, alpha 5 -> fires every second tick
    assert _tn_single(3, 0, 0, 5, 100, 1, 0, 0, [0, 1, 2, 3], 6) == [2, 4]
    # linear reset (gamma 1): V - alpha keeps the excess: 3, 6->1, 4, 7->2
    assert _tn_single(3, 0, 0, 5, 100, 1, 1, 0, [0, 1, 2, 3], 6) == [2, 4]
    # non-reset (gamma 2): once over alpha it fires every tick
    assert _tn_single(6, 0, 0, 5, 100, 1, 2, 0, [0], 6) == [1, 2, 3, 4, 5]
    # leak reversal stops at zero: +3 then leak -5 towards 0 would give -2, gives 0; a second +3 stays under 5
    assert _tn_single(3, -5, 1, 5, 100, 1, 0, 0, [0, 2], 6) == []
    # without reversal the same leak keeps going down, saturating at -beta (kappa 1)
    assert _tn_single(3, -5, 0, 5, 7, 1, 0, 0, [0], 8) == []
    # a positive leak drives a neuron with no input: 0 -> 2 -> 4 -> 6 >= 5 fires at tick 2 (then reset)
    assert _tn_single(0, 2, 0, 5, 100, 1, 0, 0, [], 7)[:2] == [2, 5]


def _corner_crop(size=9, dt_us=200, window_us=100_000, seed=0):
    """Events of a size x size window of the 'shapes' scene in which the spiking corner detector (its exact
    event-driven kernel, on the window's events alone) finds a corner at the centre. The detector compares
    event orders, not ages, so the events are re-timed to one grid step per distinct timestamp (order kept),
    which keeps the float run short."""
    from encoders import scenes
    from tasks.corners.spiking import detect_spiking
    ev = scenes.get("shapes", duration=0.3).events(seed=seed).read().events
    cand = ev[detect_spiking(ev, 240, 180)]
    h = size // 2
    for c in cand[::5]:
        sel = (ev["x"] >= c["x"] - h) & (ev["x"] <= c["x"] + h) & (ev["y"] >= c["y"] - h) & \
              (ev["y"] <= c["y"] + h) & (ev["t"] <= c["t"]) & (ev["t"] > c["t"] - window_us)
        e = ev[sel].copy()
        if len(e) > 80:
            continue
        e["x"] -= c["x"] - h
        e["y"] -= c["y"] - h
        e["t"] = np.unique(e["t"], return_inverse=True)[1] * dt_us
        if detect_spiking(e, size, size, dt=dt_us * 1e-6).any():
            return e
    raise AssertionError("no corner window found")


@pytest.mark.slow
def test_spiking_corner_detector_maps_exactly():
    from snn.bridge import to_input
    from tasks.corners.spiking import SpikingParams, build_network
    dt = 2e-4
    e = _corner_crop(dt_us=200)
    steps = int(e["t"][-1]) // 200 + 2
    x = to_input(e, (2, 9, 9), dt=dt, t0=0, n_steps=steps).values
    net = build_network(9, 9, SpikingParams(dt=dt))
    fl = float_spikes(net, x, dt)
    assert fl[0]["corner"].sum() >= 1                     # the centre pixel is a corner in the float model
    for target in ("spinnaker1", "truenorth"):
        m = map_network(net, target)
        res = compare(m, x, float_result=fl)
        assert res["exact"], (target, res["per_population"])
        assert res["per_population"]["corner"]["hw_spikes"] >= 1
