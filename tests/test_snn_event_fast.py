"""The event engine's fused paths give exactly what its general path gives.

``EventEngine(..., fast=False)`` sends every projection through the operator chain and buffers and
computes every decay with ``math.exp``; the default walks a single conv / pool's tap table straight into
its targets and memoises LIF decay factors. Both must produce the same spikes (times, order, indices),
the same counts and bit-identical membranes, on networks that exercise every branch: strides, dilation,
groups, pooling, refractoriness, subtractive reset, chained convolutions (spikes of a hidden layer take
the fused path too), LI readouts, elapsed times on and off the microsecond grid and beyond the memo table,
tiny queue/output buffers (resumption inside the loops); the benchmark's network against the clocked
engine; the one-pass camera-event indices against hand-computed ones.
"""
import math

import numpy as np
import pytest

import snn
from encoders.errors import TimeOrderError
from encoders.events import make_events
from snn.bridge import spikes_to_raster, to_input
from snn.engines import _event_exact as ex
from snn.engines.event import EventEngine, make_spikes


def _net(rng):
    net = snn.Network(input_shape=(2, 11, 13))
    net.add("c1", snn.Conv2d(weight=rng.uniform(-0.3, 1.0, (4, 2, 3, 3)), bias=None, padding=1))
    net.add("l1", snn.LIF(tau=5e-3, r=5e-3, threshold=1.2, refractory=1e-3))
    net.add("c2", snn.Conv2d(weight=rng.uniform(-0.2, 0.8, (4, 2, 3, 3)), bias=None, padding=2, stride=2,
                             dilation=2, groups=2))
    net.add("l2", snn.LIF(tau=4e-3, r=4e-3, threshold=0.9, reset="subtract"))
    net.add("pool", snn.SumPool2d(2, stride=1))
    net.add("if1", snn.IF(r=0.5, threshold=1.5))
    net.add("ro", snn.LI(tau=3e-3, r=3e-3))
    net.add("c3", snn.Conv2d(weight=rng.uniform(0.0, 1.0, (2, 4, 3, 3)), bias=None))
    # the benchmark's case: input -> conv -> refractory LIF with no projection out (here subtractive,
    # so a membrane left above threshold queues a crossing check for the end of refractoriness)
    net.add("c4", snn.Conv2d(weight=rng.uniform(-0.2, 1.0, (3, 2, 3, 3)), bias=None, padding=(0, 1)))
    net.add("l3", snn.LIF(tau=6e-3, r=6e-3, threshold=0.6, refractory=2e-3, reset="subtract"))
    for a, b in [("input", "c1"), ("c1", "l1"), ("l1", "c2"), ("c2", "l2"), ("l2", "pool"), ("pool", "if1"),
                 ("if1", "output"), ("l1", "c3"), ("c3", "ro"), ("input", "c4"), ("c4", "l3")]:
        net.connect(a, b)
    return net


def _both(net, events, until, record="all", **kw):
    fast = EventEngine(net, record=record, **kw)
    gen = EventEngine(net, record=record, fast=False, **kw)
    return fast, fast.run(events, until_t=until), gen, gen.run(events, until_t=until)


def test_fast_paths_are_taken():
    net = _net(np.random.default_rng(0))
    for mode in ("exact", "clocked"):
        paths = EventEngine(net, mode=mode, dt=1e-3).paths
        assert paths == {"input -> c1 -> l1": "taps", "input -> c4 -> l3": "taps", "l1 -> c2 -> l2": "taps",
                         "l1 -> c3 -> ro": "taps", "l2 -> pool -> if1": "taps"}
    assert set(EventEngine(net, fast=False).paths.values()) == {"general"}
    assert EventEngine(net).program.n_memo == 4 and EventEngine(net, fast=False).program.n_memo == 0


@pytest.mark.parametrize("mode", ["exact", "clocked"])
def test_fast_equals_general_on_a_camera_stream(mode):
    rng = np.random.default_rng(1)
    net = _net(rng)
    n = 6000
    t = np.sort(rng.integers(0, 80_000, n))
    t[3000:] += 40_000  # a 40 ms silence: elapsed times beyond the decay memo (16 ms)
    t[500:540] = t[500]  # simultaneous events
    ev = make_events(t, rng.integers(0, 13, n), rng.integers(0, 11, n), rng.integers(0, 2, n))
    kw = dict(mode=mode, dt=1e-3) if mode == "clocked" else {}
    fast, a, gen, b = _both(net, ev, 125_000, **kw)
    assert len(a) > 200 and len(np.unique(a["node"])) == 4
    np.testing.assert_array_equal(a, b)
    assert fast.counts == gen.counts
    for name in ("l1", "l2", "l3", "ro"):
        np.testing.assert_array_equal(fast.potential(name), gen.potential(name))


def test_fast_equals_general_off_the_microsecond_grid_and_with_tiny_buffers():
    rng = np.random.default_rng(2)
    net = _net(rng)
    n = 3000
    t = np.sort(rng.uniform(0, 30_000, n))  # fractional microseconds: the memo is bypassed
    t[::3] = np.floor(t[::3])  # and some on it
    t = np.sort(t)
    spikes = make_spikes(t, rng.integers(0, 2 * 11 * 13, n))
    fast, a, gen, b = _both(net, spikes, 35_000, heap_capacity=16, out_capacity=8)
    assert len(a) > 100
    np.testing.assert_array_equal(a, b)
    assert fast.counts == gen.counts
    np.testing.assert_array_equal(fast.potential("l1", t=36_000), gen.potential("l1", t=36_000))


def test_decay_memo_holds_what_exp_returns():
    rng = np.random.default_rng(3)
    net = snn.Sequential(snn.Conv2d(weight=rng.uniform(0.1, 0.3, (2, 1, 3, 3)), bias=None, padding=1),
                         snn.LIF(tau=7e-3, r=7e-3, threshold=1e9), input_shape=(1, 6, 6))
    eng = EventEngine(net)
    t = np.array([0, 3, 250, 251, 9_000, 40_000])
    eng.run(make_spikes(t, np.full(t.size, 14)))
    tab = eng._memo[0]
    filled = np.flatnonzero(~np.isnan(tab))
    assert set(filled.tolist()) >= {3, 247, 1, 8_749}  # elapsed whole microseconds seen (< 16384)
    for k in filled:
        assert tab[k] == math.exp(-(k * 1_000_000 * 1e-12) / 7e-3)


def _input_conv_net(rng, kind):
    """The input's only projection is one conv / pool into a terminal LIF (the camera front end)."""
    if kind == "conv":  # the benchmark's case, with a subtractive reset: queued crossing checks too
        layer = snn.Conv2d(weight=rng.uniform(-0.3, 1.0, (3, 2, 3, 3)), bias=None, padding=1)
        pop = snn.LIF(tau=5e-3, r=5e-3, threshold=1.1, refractory=1e-3, reset="subtract")
    elif kind == "strided":
        layer = snn.Conv2d(weight=rng.uniform(-0.2, 0.9, (4, 1, 3, 3)), bias=None, padding=2, stride=2,
                           dilation=2, groups=2)
        pop = snn.LIF(tau=4e-3, r=2e-3, threshold=0.8, refractory=0.5e-3)
    elif kind == "pool":
        layer = snn.SumPool2d(2, stride=1)
        pop = snn.LIF(tau=3e-3, r=3e-3, threshold=1.5, refractory=2e-3)
    else:  # not the plain LIF that run_exact specialises the loop for (_event_exact._plain_lif)
        layer = snn.Conv2d(weight=rng.uniform(-0.3, 1.0, (3, 2, 3, 3)), bias=None, padding=1)
        pop = (snn.IF(r=0.5, threshold=1.5, refractory=1e-3) if kind == "if" else
               snn.LIF(tau=5e-3, r=5e-3, threshold=rng.uniform(0.8, 1.4, (3, 11, 13)), refractory=1e-3))
    return snn.Sequential(layer, pop, input_shape=(2, 11, 13))


@pytest.mark.parametrize("kind", ["conv", "strided", "pool", "if", "per_neuron"])
def test_input_group_loop_equals_general_fed_in_chunks_with_tiny_buffers(kind):
    rng = np.random.default_rng(5)
    net = _input_conv_net(rng, kind)
    n = 5000
    t = np.sort(rng.integers(0, 40_000, n)).astype(np.float64)
    t[2500:] += 30_000  # a silence beyond the decay memo
    t[700:760] = t[700]  # a burst of simultaneous events (more targets than the 8-entry output buffer)
    t[4000:] += rng.uniform(0, 0.9, n - 4000)  # and times off the microsecond grid
    t = np.sort(t)
    ev = make_spikes(t, rng.integers(0, 2 * 11 * 13, n))
    gen = EventEngine(net, fast=False)
    b = gen.run(ev, until_t=80_000)
    assert len(b) > 300
    cuts = np.unique(np.append(rng.choice(np.arange(1, n), 12, replace=False), 730))  # one inside the burst
    # 16/8 entries: the loops stop and resume inside groups; 64/64 sometimes; default: hardly ever
    for heap, out in [(16, 8), (64, 64), (1 << 16, 1 << 16)]:
        fast = EventEngine(net, heap_capacity=heap, out_capacity=out)
        a = np.concatenate([fast.feed(c) for c in np.split(ev, cuts)] + [fast.flush(80_000)])
        np.testing.assert_array_equal(a, b)
        assert fast.counts == gen.counts
        np.testing.assert_array_equal(fast.potential("1", t=81_000), gen.potential("1", t=81_000))
    if kind == "conv":  # spikes at the end of refractoriness, between inputs: the queue interleaved
        spike_ps = (b["t"] - fast.t0) * 1_000_000 + b["t_ps"]
        assert not np.all(np.isin(spike_ps, np.rint((t - fast.t0) * 1e6).astype(np.int64)))


def test_small_live_feeds_equal_one_run():
    """Camera events fed a few at a time (0, 1, 2, ... events per call, float step ends), as a controller
    does, give one run's spikes: the kernels called without type dispatch (``snn._jit.Specialised``) see the
    types they were resolved for, whatever the chunk."""
    rng = np.random.default_rng(8)
    net = _input_conv_net(rng, "conv")
    n = 3000
    t = np.sort(rng.integers(1, 30_000, n))
    ev = make_events(t, rng.integers(0, 13, n), rng.integers(0, 11, n), rng.integers(0, 2, n))
    ref_eng = EventEngine(net, t0=0)
    ref = ref_eng.run(ev, until_t=30_000)
    live = EventEngine(net, t0=0)
    got, k, step = [], 0, 0
    while k < n:
        end = 250.0 * (step + 1)
        m = int(np.searchsorted(t, end, side="right"))
        got.append(live.run(ev[k:m], until_t=end) if m > k else live.flush(end))
        k, step = m, step + 1
    got.append(live.flush(30_000))
    np.testing.assert_array_equal(np.concatenate(got), ref)
    np.testing.assert_array_equal(live.potential("1", t=30_000.5), ref_eng.potential("1", t=30_000.5))
    assert live.counts == ref_eng.counts


def test_run_equals_feed_then_flush_on_both_sides_of_the_last_event():
    """``run(chunk, until_t)`` (one kernel pass when ``until_t`` is at or after the chunk's last event) gives
    ``feed(chunk)`` + ``flush(until_t)``'s spikes, potentials and counts; so does an ``until_t`` before it."""
    rng = np.random.default_rng(9)
    net = _input_conv_net(rng, "conv")
    t = np.sort(rng.integers(1, 20_000, 2000))
    ev = make_events(t, rng.integers(0, 13, t.size), rng.integers(0, 11, t.size), rng.integers(0, 2, t.size))
    for cut, until in ((1000, 10_000.25), (1000, float(t[999]) - 500), (2000, 25_000)):
        a, b = EventEngine(net, t0=0), EventEngine(net, t0=0)
        got = a.run(ev[:cut], until_t=until)
        want = np.concatenate([b.feed(ev[:cut]), b.flush(until)])
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(a.potential("1", t=25_000), b.potential("1", t=25_000))
        assert a.counts == b.counts


def test_input_group_loop_on_grid_matches_the_clocked_engine():
    """The benchmark's network with inputs on a 1 ms grid: the exact engine's spikes are the clocked
    engine's (dyadic weights: sums exact in any order; LIF without input has no sub-step dynamics)."""
    import torch

    from snn.engines.clocked import ClockedEngine

    rng = np.random.default_rng(6)
    net = snn.Sequential(snn.Conv2d(weight=rng.integers(-4, 12, (4, 2, 3, 3)) / 16, bias=None, padding=1),
                         snn.LIF(tau=8e-3, r=8e-3, threshold=1.3, refractory=2e-3), input_shape=(2, 10, 12))
    n, steps, dt = 3000, 40, 1e-3
    t = np.sort(rng.integers(0, steps - 1, n)) * 1000
    ev = make_events(t, rng.integers(0, 12, n), rng.integers(0, 10, n), rng.integers(0, 2, n))
    eng = EventEngine(net, t0=0)
    got = spikes_to_raster(eng.run(ev, until_t=(steps - 1) * 1000), eng, "1", steps, dt=dt)
    x = to_input(ev, net, dt, t0=0, n_steps=steps)
    with torch.no_grad():
        _, rec = ClockedEngine(net, dt=dt).run(x.tensor(), record=["1"])
    ref = rec["1"]["output"][:, 0].numpy()
    assert ref.sum() > 100
    np.testing.assert_array_equal(got, ref)


@pytest.mark.parametrize("shape", [(2, 7, 9), (1, 7, 9), (7, 9)])
def test_camera_event_indices_in_one_pass(shape):
    """``input_indices``' numba pass for integer camera events: ps after the origin and C-order indices
    ``(p, y, x)`` / ``(y, x)`` as computed here by hand, the numpy path's errors."""
    from snn.engines.event import input_indices

    rng = np.random.default_rng(7)
    n = 500
    t = np.sort(rng.integers(0, 10 ** 7, n))
    x, y, p = rng.integers(0, 9, n), rng.integers(0, 7, n), rng.integers(0, 2, n)
    ev = make_events(t, x, y, p)
    t_ps, idx = input_indices(ev, shape, origin=int(t[0]))
    want = (p * 63 + y * 9 + x) if len(shape) == 3 and shape[0] == 2 else (y * 9 + x)
    assert t_ps.dtype == np.int64 and idx.dtype == np.int64
    np.testing.assert_array_equal(t_ps, (t - t[0]) * 1_000_000)
    with pytest.raises(TimeOrderError, match="origin"):
        input_indices(ev, shape, origin=int(t[0]) + 1)  # an event before the origin
    with pytest.raises(ValueError, match="53 days"):
        input_indices(ev, shape, origin=int(t[0]) - 60 * 86_400 * 10**6)
    np.testing.assert_array_equal(idx, want)
    bad = ev.copy()
    bad["x"][10] = 9
    with pytest.raises(ValueError, match="outside"):
        input_indices(bad, shape)
    bad = ev.copy()
    bad["t"][20] = bad["t"][19] - 1
    with pytest.raises(TimeOrderError):
        input_indices(bad, shape)
    bad["y"][5] = 7  # both: the coordinates are reported first, as on the numpy path
    with pytest.raises(ValueError, match="outside"):
        input_indices(bad, shape)
