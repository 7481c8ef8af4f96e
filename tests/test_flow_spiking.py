"""The spiking flow network: its event-driven kernel gives the generic EventEngine's band spikes (and the
spikes of the network after a plain NIR round trip), the bands mean what the docstring says (checked
against a direct reading of the event list), and the read-out survives chunking."""
import nir
import numpy as np
import pytest

import snn
from encoders import scenes
from encoders.events import make_events
from snn.engines import EventEngine
from tasks.flow import SpikingFlow, SpikingFlowParams, build_network, has_flow
from tasks.flow.spiking import NO_BAND, band_table, neighbour_offsets, window_offsets

SMALL = SpikingFlowParams(n=5, thresholds_us=(3, 10, 40))


def _random_events(w, h, n, t_max, seed):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, t_max, n))        # many events share a microsecond (and a pixel)
    return make_events(t, rng.integers(0, w, n), rng.integers(0, h, n), rng.integers(0, 2, n))


def _spike_us(spikes):
    """Spike times in whole microseconds on the input's clock: the engine's int64 ``t`` (with a picosecond
    remainder ``t_ps``, zero here: every delay is whole steps of 1 us), or float seconds from older engines."""
    t = spikes["t"]
    if t.dtype.kind in "iu":
        if "t_ps" in spikes.dtype.names:
            assert not spikes["t_ps"].any()
        return t.astype(np.int64)
    return np.rint(t * 1e6).astype(np.int64)


def _spike_set(spikes, w, h, params):
    k_n, s_n = len(params.offsets()), params.n_bands
    c, rem = np.divmod(spikes["index"], h * w)
    y, x = np.divmod(rem, w)
    return set(zip(_spike_us(spikes).tolist(), (c // (k_n * s_n)).tolist(), y.tolist(),
                   x.tolist(), ((c % (k_n * s_n)) // s_n).tolist(), (c % s_n).tolist()))


def _kernel_set(events, bands):
    out = set()
    for i, e in enumerate(events):
        for k in np.flatnonzero(bands[i] != NO_BAND):
            out.add((int(e["t"]), int(e["p"] > 0), int(e["y"]), int(e["x"]), int(k), int(bands[i, k])))
    return out


def _direct_bands(events, w, h, params):
    """The bands by the definition, from the event list alone: for each event and neighbour, the age of
    the neighbour's last event (same polarity) before the event's microsecond, and the band it falls in."""
    edges = params.band_edges_us()
    offs = params.offsets()
    out = np.full((len(events), len(offs)), NO_BAND, np.int8)
    t, x, y, p = (events[f].astype(np.int64) for f in ("t", "x", "y", "p"))
    for i in range(len(events)):
        before = t < t[i]
        for k, (dx, dy) in enumerate(offs):
            m = before & (x == x[i] + dx) & (y == y[i] + dy) & ((p > 0) == (p[i] > 0))
            if m.any():
                age = t[i] - t[m].max()
                if age <= edges[-1]:
                    out[i, k] = int(np.searchsorted(edges, age, side="left") - 1)
    return out


def test_bands_follow_their_definition():
    w, h = 9, 7
    ev = _random_events(w, h, 500, 150, seed=4)
    got = SpikingFlow(w, h, SMALL).bands(ev)
    np.testing.assert_array_equal(got, _direct_bands(ev, w, h, SMALL))
    assert (got >= 0).sum() > 500                                   # every band is used
    assert set(np.unique(got)) == {NO_BAND, 0, 1, 2}
    tab = band_table(SMALL.band_edges_us())
    np.testing.assert_array_equal(tab[[0, 1, 3, 4, 10, 11, 40]], [NO_BAND, 0, 0, 1, 1, 2, 2])


def test_event_engine_gives_the_kernels_band_spikes():
    w, h = 10, 8
    ev = _random_events(w, h, 400, 200, seed=0)
    est = SpikingFlow(w, h, SMALL)
    bands = est.bands(ev)
    net = est.network()
    spikes = EventEngine(net).run(ev)
    got = _spike_set(spikes, w, h, SMALL)
    assert got == _kernel_set(ev, bands)
    assert len(got) > 1000


def test_event_engine_on_a_simulated_edge_fed_in_chunks():
    # a moving bar crop through the simulator, fed to the engine in chunks, with real-size bands
    s = scenes.get("bars", width=16, height=12, duration=0.08, n_bars=1, speed=150.0, seed=5, thickness=4,
                   length=30)
    ev = s.events().read().events
    q = SpikingFlowParams(n=3, thresholds_us=(500, 2000, 6000, 20000))
    bands = SpikingFlow(16, 12, q).bands(ev)
    eng = EventEngine(build_network(16, 12, q))
    parts = [eng.feed(c) for c in np.array_split(ev, 5)] + [eng.flush(int(ev["t"][-1]))]
    got = _spike_set(np.concatenate(parts), 16, 12, q)
    assert got == _kernel_set(ev, bands) and len(got) > 100


def test_plain_nir_round_trip_keeps_the_spikes(tmp_path):
    # every node is a NIR primitive and every reset is to a value: to_nir(strict=True), nir.write, nir.read
    # (type_check=False: nir 1.0.8 infers a grouped Conv2d's input channels from weight.shape[1]), from_nir
    w, h = 8, 6
    ev = _random_events(w, h, 200, 120, seed=9)
    net = build_network(w, h, SMALL)
    nir.write(tmp_path / "flow.nir", net.to_nir(strict=True))
    back = snn.from_nir(nir.read(tmp_path / "flow.nir", type_check=False), dt=1e-6)
    a = _spike_set(EventEngine(net).run(ev), w, h, SMALL)
    b = _spike_set(EventEngine(back).run(ev), w, h, SMALL)
    assert a == b and len(a) > 100
    path = snn.save(net, tmp_path / "flow.h5")
    assert _spike_set(EventEngine(snn.load(path)).run(ev), w, h, SMALL) == a


def test_network_layout():
    net = build_network(20, 15, SpikingFlowParams())
    shapes = net.shapes()
    k, s = 88, 64                   # the 7 x 7 windows at 1 and 2 px spacing share 8 neighbours
    assert shapes["band"] == (2 * k * s, 15, 20) and shapes["latch"] == (2 * k * s, 15, 20)
    kinds = {type(n).__name__ for n in net.nodes.values()}
    assert kinds <= {"IF", "Conv2d", "Delay", "Input", "Output"}
    # at least 8 directions x 3 speed bands, at each scale
    for spacing in (1, 2):
        offs = neighbour_offsets(7, spacing)
        assert len(np.unique(np.round(np.degrees(np.arctan2(offs[:, 1], offs[:, 0])), 6))) >= 8 and s >= 3
    offs, member = window_offsets(7, (1, 2))
    assert offs.shape == (88, 2) and member.sum(0).tolist() == [48, 48] and np.abs(offs).max() == 6
    assert len(SpikingFlowParams(scales=(1,)).offsets()) == 48


def test_read_out_recovers_a_moving_edge_and_survives_chunking():
    s = scenes.get("bars", width=80, height=60, duration=0.2, n_bars=2, speed=120.0, seed=1)
    ev = s.events().read().events
    tr = s.truth.flow_per_event(ev)
    whole = SpikingFlow(80, 60).process(ev)
    est = SpikingFlow(80, 60)
    parts = np.concatenate([est.process(c) for c in np.array_split(ev, 7)])
    for f in ("vx", "vy", "lifetime"):
        np.testing.assert_array_equal(parts[f], whole[f])
    ok = has_flow(whole) & np.isfinite(tr["normal_flow"][:, 0])
    err = np.hypot(whole["vx"][ok] - tr["normal_flow"][ok, 0], whole["vy"][ok] - tr["normal_flow"][ok, 1])
    assert ok.sum() > 1000 and np.median(err) < 0.1 * 120
    # the per-event read-out (no region pooling) is noisier but agrees on the direction
    local = SpikingFlow(80, 60, pool_lifetimes=0).process(ev)
    okl = has_flow(local) & np.isfinite(tr["normal_flow"][:, 0])
    errl = np.hypot(local["vx"][okl] - tr["normal_flow"][okl, 0], local["vy"][okl] - tr["normal_flow"][okl, 1])
    assert np.median(errl) > np.median(err)


def test_parameters():
    q = SpikingFlowParams()
    assert q.n_bands == 64 and q.thresholds_us[0] == 200 and q.thresholds_us[-1] == 100_000
    assert q.keep_units == 24 and q.min_agree == 13
    c = q.band_centres_us()
    assert c[0] == 100 and np.all(np.diff(c) > 0)
    with pytest.raises(ValueError, match="dt"):
        SpikingFlowParams(dt=1e-5)
    with pytest.raises(ValueError, match="at least 3"):
        SpikingFlowParams(thresholds_us=(10, 20))
    assert q.scales == (1, 2) and q.reach == 6
    for bad in ((), (2, 1), (0, 1)):
        with pytest.raises(ValueError, match="scales"):
            SpikingFlowParams(scales=bad)
    with pytest.raises(ValueError, match="agree"):
        SpikingFlowParams(agree=0)


def test_two_scales_fix_the_smooth_plane():
    """On a smooth translating texture the time surface of a 7 x 7 window is nearly flat (neighbouring
    pixels cross their own reference levels almost together), so one scale overestimates the speed; the
    consensus of the 1-px and 2-px windows keeps the estimates that both scales confirm."""
    s = scenes.get("plane", motion="translation", speed=150.0, direction=30.0, duration=0.2, width=64, height=48)
    ev = s.events().read().events
    tr = s.truth.flow_per_event(ev)
    valid = np.isfinite(tr["normal_flow"][:, 0])

    def aee(out):
        ok = has_flow(out) & valid
        return np.hypot(out["vx"][ok] - tr["normal_flow"][ok, 0], out["vy"][ok] - tr["normal_flow"][ok, 1]).mean(), ok.sum()

    one, n_one = aee(SpikingFlow(64, 48, scales=(1,)).process(ev))
    two, n_two = aee(SpikingFlow(64, 48).process(ev))
    assert n_two >= 30 and n_one > n_two
    assert two < 0.75 * one and two < 0.5 * 150.0
