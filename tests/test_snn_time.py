"""One time convention (``encoders.timeline``, docs/time.md): engines keep the input's clock, epoch
timestamps included, exactly (integer microseconds plus a picosecond remainder), through feed, flush,
potential and chunked runs, in both modes; the bridge bins and converts back on the same grid.

The real recordings carry epoch times: the DVXplorer AEDAT 4 file (1,605,537,493 s) and the libcaer MCAP
(1,744,227,144 s). Each is run as it is and rebased to start at 0; the spikes must be the same, shifted.
"""
import numpy as np
import pytest

import encoders
import snn
from conftest import data_file
from encoders import timeline
from encoders.events import make_events
from snn.bridge import spikes_to_events, spikes_to_raster, to_input
from snn.engines import EventEngine


def epoch_net(w, h):
    """Conv -> refractory LIF (spikes at input times) -> CubaLIF (spikes between inputs, off the
    microsecond grid) and an LI readout."""
    rng = np.random.default_rng(0)
    net = snn.Network(input_shape=(2, h, w), dt=1e-3)
    net.add("conv", snn.Conv2d(weight=rng.uniform(0.0, 0.6, (2, 2, 3, 3)), bias=None, padding=1))
    net.add("lif", snn.LIF(tau=10e-3, threshold=1.0, refractory=1e-3))
    net.add("syn", snn.Conv2d(weight=np.full((1, 2, 2, 2), 0.5), bias=None, stride=2))
    net.add("cuba", snn.CubaLIF(tau_syn=2e-3, tau_mem=5e-3, w_in=5e-2, threshold=0.15))
    net.add("ro", snn.LI(tau=20e-3))
    for name in ("out_cuba", "out_ro"):  # outputs of different shapes: one Output node each
        net.add(name, snn.Output())
    for a, b in [("input", "conv"), ("conv", "lif"), ("lif", "syn"), ("syn", "cuba"), ("cuba", "out_cuba"),
                 ("syn", "ro"), ("ro", "out_ro"), ("lif", "output")]:
        net.connect(a, b)
    return net


@pytest.fixture(scope="module", params=["inivation/dvxplorer.aedat4", "ros/libcaer_cmp_events.mcap"])
def recording(request):
    rec = encoders.read(data_file(request.param))
    ev = rec.events[:20_000]
    ev = ev[ev["t"] < ev["t"][0] + 40_000]  # inside every test's run window (feed takes all it is given)
    return ev, rec.width, rec.height, request.param


def test_epoch_times_give_the_rebased_spikes_shifted(recording):
    ev, w, h, name = recording
    t_first = int(ev["t"][0])
    assert t_first > 1.6e15  # epoch microseconds
    rebased = ev.copy()
    rebased["t"] -= t_first
    net = epoch_net(w, h)
    until = t_first + 60_000
    a_eng, b_eng = EventEngine(net, record="all"), EventEngine(net, record="all")
    a, b = a_eng.run(ev, until_t=until), b_eng.run(rebased, until_t=until - t_first)
    assert a_eng.t0 == t_first and b_eng.t0 == 0
    nodes = {a_eng.node_names[k] for k in np.unique(a["node"])}
    assert {"lif", "cuba"} <= nodes
    np.testing.assert_array_equal(a["t"] - t_first, b["t"])
    np.testing.assert_array_equal(a["t_ps"], b["t_ps"])
    np.testing.assert_array_equal(a["node"], b["node"])
    np.testing.assert_array_equal(a["index"], b["index"])
    # on the input's clock: within the recording (the old failure put them at 670,759 s)
    assert a["t"].min() >= t_first and a["t"].max() <= until
    cuba = a[a["node"] == a_eng.node_names.index("cuba")]
    assert np.any(cuba["t_ps"] != 0)  # crossings between inputs, kept to the picosecond
    # the membrane at an epoch time is the rebased one at the rebased time
    for t in (t_first + 12_345, until):
        np.testing.assert_array_equal(a_eng.potential("ro", t=t), b_eng.potential("ro", t=t - t_first))
        np.testing.assert_array_equal(a_eng.potential("cuba", t=t), b_eng.potential("cuba", t=t - t_first))


def test_epoch_times_chunked_feed_and_flush_equal_one_shot(recording):
    ev, w, h, _ = recording
    net = epoch_net(w, h)
    t_first = int(ev["t"][0])
    until = t_first + 60_000
    ref = EventEngine(net, record="all").run(ev, until_t=until)
    eng = EventEngine(net, record="all", heap_capacity=16, out_capacity=8)
    cuts = np.searchsorted(ev["t"], t_first + np.array([1_000, 7_777, 20_000, 35_000]))
    parts = []
    for k, chunk in enumerate(np.split(ev, cuts)):
        parts.append(eng.feed(chunk))
        if k == 2:  # a flush up to the next chunk's first time, then go on
            parts.append(eng.flush(int(ev["t"][cuts[2]]) - 1))
    parts.append(eng.flush(until))
    got = np.concatenate(parts)
    np.testing.assert_array_equal(got, ref)


def test_epoch_times_in_clocked_mode(recording):
    ev, w, h, _ = recording
    net = epoch_net(w, h)
    t_first = int(ev["t"][0])
    rebased = ev.copy()
    rebased["t"] -= t_first
    until = t_first + 40_000
    a_eng, b_eng = EventEngine(net, mode="clocked", record="all"), EventEngine(net, mode="clocked", record="all")
    a, b = a_eng.run(ev, until_t=until), b_eng.run(rebased, until_t=until - t_first)
    assert len(a) > 0
    np.testing.assert_array_equal(a["t"] - t_first, b["t"])
    np.testing.assert_array_equal(a["t_ps"], b["t_ps"])
    np.testing.assert_array_equal(a["index"], b["index"])
    # grid times: t0 + k dt with t0 the first event
    assert np.all((a["t"] - t_first) % 1000 == 0) and np.all(a["t_ps"] == 0)
    # the bridge bins on the same grid: epoch and rebased give the same counts, origins the first events
    xa, xb = to_input(ev, net, n_steps=40), to_input(rebased, net, n_steps=40)
    assert xa.t0 == t_first and xb.t0 == 0
    np.testing.assert_array_equal(xa.values, xb.values)
    assert xa.values.sum() == np.sum(ev["t"] < t_first + 40_000)
    ra = spikes_to_raster(a, a_eng, "lif", 40)
    rb = spikes_to_raster(b, b_eng, "lif", 40)
    np.testing.assert_array_equal(ra, rb)
    assert ra.sum() == np.sum(a["node"] == a_eng.node_names.index("lif"))


def test_timeline_helpers_are_exact_on_epoch_times():
    t0 = 1_605_537_493_718_345
    t = np.array([t0, t0 + 1, t0 + 999, t0 + 1000, t0 + 2_000_001])
    np.testing.assert_array_equal(timeline.grid_steps(t, t0, timeline.seconds_to_ps(1e-3)), [0, 0, 0, 1, 2000])
    assert timeline.seconds_to_ps(1e-3 / 3) == 333_333_333  # rounded to the picosecond
    us, ps = timeline.step_times([0, 1, 3], t0, 333_333_334)
    assert us.tolist() == [t0, t0 + 333, t0 + 1000] and ps.tolist() == [0, 333_334, 2]
    us, ps = timeline.split_ps([1, 1_000_000, 2_500_000], t0)
    assert us.tolist() == [t0, t0 + 1, t0 + 2] and ps.tolist() == [1, 0, 500_000]
    assert timeline.seconds([t0 + 1500], [250_000], since=t0)[0] == pytest.approx(1.50025e-3, abs=1e-15)
    with pytest.raises(ValueError, match="picoseconds"):
        timeline.seconds_to_ps(1e-13)
    assert timeline.grid_origin(None, 12.7) == 12 and timeline.grid_origin(5) == 5


def test_spikes_become_events_a_recording_and_an_mcap(tmp_path):
    from encoders import scenes
    sc = scenes.get("square", width=24, height=24, duration=0.1, seed=1)
    ev = sc.events(seed=0).read().events
    ev["t"] += 1_700_000_000_000_000  # an epoch clock
    from tasks.corners import SpikingCorners
    det = SpikingCorners(24, 24)
    mask = det.process(ev)
    eng = EventEngine(det.network())
    spikes = eng.run(ev)
    corners = spikes_to_events(spikes, eng, "corner")
    assert corners.dtype == encoders.EVENT_DTYPE and len(corners) == mask.sum() > 10
    # the network's corner events are the detector's, on the input's clock, time-ordered
    key = (lambda e: set(zip(e["t"].tolist(), e["x"].tolist(), e["y"].tolist(), e["p"].tolist())))
    assert key(corners) == key(ev[mask])
    assert np.all(np.diff(corners["t"]) >= 0)
    rec = spikes_to_events(spikes, eng, "corner", recording=True, meta={"job": "test"})
    assert (rec.width, rec.height) == (24, 24) and rec.meta["node"] == "corner"
    out = encoders.write(tmp_path / "corners.mcap", rec)
    back = encoders.read(out["path"])
    np.testing.assert_array_equal(back.events, corners)


def test_clocked_rasters_become_events_on_the_input_clock():
    import torch
    t0 = 1_744_227_144_732_712
    rng = np.random.default_rng(2)
    n = 400
    ev = make_events(np.sort(t0 + rng.integers(0, 30_000, n)), rng.integers(0, 6, n), rng.integers(0, 5, n),
                     rng.integers(0, 2, n))
    net = snn.Sequential(snn.Conv2d(weight=np.full((2, 2, 1, 1), 0.5), bias=None), snn.IF(threshold=0.9),
                         input_shape=(2, 5, 6), dt=1e-3)
    x = to_input(ev, net)
    assert x.t0 == ev["t"][0] and x.n_steps == (ev["t"][-1] - ev["t"][0]) // 1000 + 1
    with torch.no_grad():
        out = snn.ClockedEngine(net).run(x.tensor())
    got = spikes_to_events(out, t0=x, shape=(2, 5, 6))
    eng = EventEngine(net, mode="clocked")
    ref = spikes_to_events(eng.run(ev), eng)
    assert len(got) > 50
    np.testing.assert_array_equal(np.sort(got, order=["t", "p", "y", "x"]), np.sort(ref, order=["t", "p", "y", "x"]))
    with pytest.raises(ValueError, match="t0"):
        spikes_to_events(out)
