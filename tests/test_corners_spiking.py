"""The spiking corner detector: its network is made of the framework's own parts, the framework's
engines run it to the same spikes as the detector's kernel, it takes eFAST's decisions whenever no two
events share a time step, and on polygon scenes and real recordings it scores like eFAST."""
import numpy as np
import pytest

import snn
from encoders import make_events
from tasks.corners import (SpikingCorners, SpikingParams, build_network, detect_efast,
                           detect_spiking, evaluate, truth_scores)

C3 = [(0, 3), (1, 3), (2, 2), (3, 1), (3, 0), (3, -1), (2, -2), (1, -3),
      (0, -3), (-1, -3), (-2, -2), (-3, -1), (-3, 0), (-3, 1), (-2, 2), (-1, 3)]
C4 = [(0, 4), (1, 4), (2, 3), (3, 2), (4, 1), (4, 0), (4, -1), (3, -2), (2, -3), (1, -4),
      (0, -4), (-1, -4), (-2, -3), (-3, -2), (-4, -1), (-4, 0), (-4, 1), (-3, 2), (-2, 3), (-1, 4)]
W, H = 40, 30


def sweep(select, cx=20, cy=15, p=1, t_old=0, t_new=1_000_000):
    """All circle pixels fire at t_old (long forgotten at t_new, 20 tau later); those with select(dx, dy)
    fire again together 1 ms before t_new; then the centre fires at t_new."""
    pts = sorted(set(C3) | set(C4))
    rows = [(t_old, cx + dx, cy + dy, p) for dx, dy in pts]
    new = [(dx, dy) for dx, dy in pts if select(dx, dy)]
    rows += [(t_new - 1_000, cx + dx, cy + dy, p) for dx, dy in new]
    rows.append((t_new, cx, cy, p))
    a = np.array(rows, np.int64)
    return make_events(a[:, 0], a[:, 1], a[:, 2], a[:, 3])


def test_network_uses_only_framework_layers_and_neurons():
    net = build_network(24, 20)
    kinds = {node.kind for name, node in net.nodes.items() if name not in ("input", "output")}
    assert kinds <= {"conv2d", "lif", "if", "delay"}
    shapes = net.shapes()
    assert shapes["input"] == (2, 20, 24) and shapes["corner"] == (2, 20, 24)
    # every ordered pair of a circle's pixels and a "fired" latch per circle pixel, per polarity
    assert shapes["latch"] == (2 * (16 * 15 + 20 * 19 + 16 + 20), 20, 24)
    assert shapes["read"] == shapes["latch"]
    assert shapes["arcs"] == (2 * (16 * 4 + 20 * 5), 20, 24)     # every arc of both circles, per polarity
    assert all(isinstance(n, (snn.LIF, snn.IF)) for n in net.neurons().values())


def test_quadrant_is_a_corner_edges_are_not():
    quadrant = sweep(lambda dx, dy: dx < 0 and dy < 0)        # 3 of 16 and 4 of 20 newest: a corner
    half = sweep(lambda dx, dy: dy < 0)                        # 7 of 16: too long an arc
    edge = sweep(lambda dx, dy: dx == 0 or dx == -1)          # the two crossings of a straight edge
    for e, want in ((quadrant, True), (half, False), (edge, False)):
        assert detect_efast(e, W, H)[-1] == want
        assert detect_spiking(e, W, H)[-1] == want
    # the same quadrant, but with OFF on the circle and ON at the centre: polarities are separate
    q = quadrant.copy()
    q["p"][:-1] = 0
    assert not detect_spiking(q, W, H)[-1]


def test_no_time_scale():
    # like eFAST the network compares orders, not ages: an arc 10 s old is still newer than a rest 20 s old
    e = sweep(lambda dx, dy: dx < 0 and dy < 0, t_old=0, t_new=20_000_000)
    e["t"][-1] = e["t"][-2] + 10_000_000
    assert detect_efast(e, W, H)[-1] and detect_spiking(e, W, H)[-1]


def test_one_step_is_seen_at_once_and_slack_tolerates_out_of_order_pairs():
    quadrant = sweep(lambda dx, dy: dx < 0 and dy < 0)
    centre = len(quadrant) - 1
    # a rest pixel of the inner circle fires in the centre's step but after it in the stream: eFAST,
    # event by event, has not seen it yet; the network takes the step at once, so it is not older
    after = np.concatenate([quadrant, make_events([quadrant["t"][-1]], [20 + 3], [15], [1])])
    assert detect_efast(after, W, H)[centre] and not detect_spiking(after, W, H)[centre]
    # the same pixel 0.5 ms after the arc, before the centre: 3 pairs (it, each arc pixel) out of order
    late = np.concatenate([quadrant[:-1], make_events([quadrant["t"][-2] + 500], [23], [15], [1]), quadrant[-1:]])
    assert not detect_efast(late, W, H)[-1]
    assert [bool(detect_spiking(late, W, H, slack=k)[-1]) for k in (0, 2, 3)] == [False, False, True]


def _circle_case(rng):
    """Each of the 36 circle pixels fires or not, its last event at a distinct time within 200 ms before
    the centre event, with up to two earlier events; one random arc of each circle is made the newest
    (so that corners do occur), and sometimes a rest pixel is moved in among it."""
    t_c = 1_000_000
    rows = []
    ages = rng.choice(np.arange(1, 200_000), size=36, replace=False)
    older = iter(rng.choice(np.arange(200_000, 900_000), size=72, replace=False))  # earlier events, distinct
    k = 0
    for circle, n, lmin, lmax in ((C3, 16, 3, 6), (C4, 20, 4, 8)):
        fired = rng.random(n) < rng.uniform(0.3, 1.0)
        a = np.sort(ages[k:k + n])           # youngest first
        k += n
        start, length = rng.integers(0, n), rng.integers(lmin - 1, lmax + 2)
        fired[[(start + j) % n for j in range(length)]] |= rng.random() < 0.8
        order = [(start + j) % n for j in range(length)] + [j for j in rng.permutation(n)
                                                           if (j - start) % n >= length]
        if rng.random() < 0.2:                # a rest pixel younger than part of the arc
            i, j = rng.integers(0, min(length, n)), rng.integers(min(length, n), n)
            order[i], order[j] = order[j], order[i]
        for rank, j in enumerate(order):
            if fired[j]:
                dx, dy = circle[j]
                rows.append((t_c - int(a[rank]), 6 + dx, 6 + dy, 1))
                for _ in range(rng.integers(0, 3)):  # repeats of the pixel before its last event
                    rows.append((t_c - int(next(older)), 6 + dx, 6 + dy, 1))
    rows.sort()
    rows.append((t_c, 6, 6, 1))
    r = np.array(rows, np.int64)
    return make_events(r[:, 0], r[:, 1], r[:, 2], r[:, 3])


def test_distinct_timestamps_give_efast_decisions():
    # when no two events share a time step the latches hold exactly the order of eFAST's SAE, so the
    # network's decision is eFAST's, event for event (eFAST is checked against its reference code in
    # test_corners.py)
    rng = np.random.default_rng(7)
    decisions = []
    for _ in range(1500):
        e = _circle_case(rng)
        assert len(np.unique(e["t"])) == len(e)
        want = bool(detect_efast(e, 13, 13)[-1])
        assert bool(detect_spiking(e, 13, 13)[-1]) == want
        decisions.append(want)
    assert 0.1 < np.mean(decisions) < 0.9  # both answers were tested often


def test_border_margin():
    for cx, want in ((4, True), (3, False), (W - 5, True), (W - 4, False)):
        e = sweep(lambda dx, dy: dx < 0 and dy < 0, cx=cx)
        e = e[e["x"] < W]
        assert detect_spiking(e, W, H)[-1] == want


def test_chunks_split_at_time_steps_give_the_same_answer():
    rng = np.random.default_rng(1)
    n = 30_000
    e = make_events(np.sort(rng.integers(0, 300_000, n)), rng.integers(0, W, n), rng.integers(0, H, n),
                    rng.integers(0, 2, n))
    whole = SpikingCorners(W, H).process(e)
    cuts = np.searchsorted(e["t"], [50_000, 123_457, 200_000])  # a cut never splits one timestamp
    det = SpikingCorners(W, H)
    parts = np.concatenate([det.process(c) for c in np.split(e, cuts)])
    np.testing.assert_array_equal(parts, whole)


def test_repeated_events_in_one_step_are_one_relay_spike():
    e = sweep(lambda dx, dy: dx < 0 and dy < 0)
    dup = np.concatenate([e, e[-1:]])
    m = detect_spiking(dup, W, H)
    assert m[-2] and not m[-1]  # one corner spike, marked on the first of the two events


@pytest.fixture(scope="module")
def square_events():
    from encoders import scenes
    sc = scenes.get("square", width=24, height=24, duration=0.12, seed=1)
    return sc.events(seed=0).read().events


def _spike_set(spikes, engine, w, h, dt_us=1):
    s = spikes[spikes["node"] == engine.node_names.index("corner")]
    idx = s["index"]
    return set(zip((s["t"] // dt_us).tolist(), (idx // (w * h)).tolist(),
                   ((idx // w) % h).tolist(), (idx % w).tolist()))


def _kernel_set(events, mask, dt_us=1):
    c = events[mask]
    return set(zip((c["t"] // dt_us).tolist(), (c["p"] > 0).astype(int).tolist(), c["y"].astype(int).tolist(),
                   c["x"].astype(int).tolist()))


def test_event_engine_runs_the_network_to_the_same_corners(square_events):
    from snn.engines import EventEngine
    w = h = 24
    det = SpikingCorners(w, h)
    mask = det.process(square_events)
    assert mask.sum() > 20
    eng = EventEngine(det.network(), mode="exact")
    spikes = eng.run(square_events)
    assert _spike_set(spikes, eng, w, h) == _kernel_set(square_events, mask)


@pytest.mark.slow
def test_clocked_engine_runs_the_network_to_the_same_corners(square_events):
    import torch
    from snn.bridge import to_input
    from snn.engines import ClockedEngine
    w = h = 24
    ev = square_events
    # a 0.5 ms grid (240 steps) keeps the 1240-channel latch layer affordable on a CPU; the latches hold
    # small integers, so float32 is exact
    dt_us = 500
    params = SpikingParams(dt=dt_us * 1e-6)
    mask = SpikingCorners(w, h, params).process(ev)
    assert mask.sum() > 20
    n_steps = int(ev["t"][-1] // dt_us) + 1
    x = to_input(ev, (2, h, w), params.dt, t0=0, n_steps=n_steps).tensor()
    eng = ClockedEngine(build_network(w, h, params), dt=params.dt, keep_state=True)
    with torch.no_grad():  # in blocks of 60 steps (state kept between them)
        out = np.concatenate([eng.run(x[k:k + 60])[:, 0].numpy() for k in range(0, n_steps, 60)])
    got = set(zip(*[a.tolist() for a in np.nonzero(out)]))
    assert got == _kernel_set(ev, mask, dt_us=dt_us)


@pytest.fixture(scope="module")
def polygon_scene():
    from encoders import scenes
    sc = scenes.get("shapes", duration=0.5, seed=3)
    ev = sc.events(seed=3).read().events
    return sc, ev


def test_polygon_scene_precision_recall_like_efast(polygon_scene):
    sc, ev = polygon_scene
    dist, ids = sc.truth.nearest_corner(ev)
    m_fast = detect_efast(ev, sc.width, sc.height)
    m_snn = detect_spiking(ev, sc.width, sc.height)
    a = truth_scores(ev, m_fast, dist, ids)
    b = truth_scores(ev, m_snn, dist, ids)
    # eFAST on an ideal-sensor polygon scene: straight edges never make an arc, so nearly every corner
    # event lies within the circles' reach (3.5 px) of a true vertex; it keeps 1 event in 10-20
    assert a["precision_pct@3.5"] > 85
    assert 85 < 100 * (1 - m_fast.mean()) < 97
    # the target: the spiking detector within 5 points of eFAST on precision and recall, 10-20x reduction
    for k in ("precision_pct@2", "recall_pct@2", "precision_pct@3.5", "recall_pct@3.5"):
        assert abs(b[k] - a[k]) <= 5.0, (k, a[k], b[k])
    assert 85 < 100 * (1 - m_snn.mean()) < 97
    # and most eFAST corners are spiking corners too
    assert (m_fast & m_snn).sum() >= 0.7 * m_fast.sum()


def test_evaluate_rows(polygon_scene):
    sc, ev = polygon_scene
    rows = evaluate(ev, width=sc.width, height=sc.height, repeats=1)
    assert [r["detector"] for r in rows] == ["snn", "efast", "arc", "harris"]
    for r in rows:
        assert r["events"] == len(ev) and 0 <= r["reduction_pct"] <= 100 and r["events_per_s"] > 0
        assert np.isnan(r["precision_pct"])  # no truth for a bare array


def test_network_saves_and_loads(tmp_path, square_events):
    # save -> load keeps the graph and the loaded network finds the same corners on the event engine
    from snn.engines import EventEngine
    w = h = 24
    net = build_network(w, h)
    path = snn.save(net, tmp_path / "corners.nir")
    back = snn.load(path)
    assert set(back.nodes) == set(net.nodes)
    assert np.all(np.asarray(back.nodes["latch"].v_reset) == 1.0)
    ev = square_events[:400]
    a = EventEngine(net).run(ev)
    b = EventEngine(back).run(ev)
    assert _spike_set(a, EventEngine(net), w, h) == _spike_set(b, EventEngine(back), w, h)


def test_plain_nir_round_trip_keeps_the_corners(tmp_path, square_events):
    # no framework metadata: to_nir (strict: every part is a NIR primitive), nir.write, nir.read, from_nir.
    # (nir 1.0.8 infers a grouped Conv2d's input type from weight.shape[1] alone, so its type check
    # rejects any grouped conv; the graph itself is right, hence type_check=False)
    import nir
    from snn.engines import EventEngine
    w = h = 24
    net = build_network(w, h)
    nir.write(tmp_path / "corners.nir", net.to_nir(strict=True))
    back = snn.from_nir(nir.read(tmp_path / "corners.nir", type_check=False))
    eng_a, eng_b = EventEngine(net), EventEngine(back, dt=1e-6)  # NIR does not record dt
    a, b = eng_a.run(square_events), eng_b.run(square_events)
    assert _spike_set(a, eng_a, w, h) == _spike_set(b, eng_b, w, h)
    mask = SpikingCorners(w, h).process(square_events)
    assert _spike_set(b, eng_b, w, h) == _kernel_set(square_events, mask)


def test_slow_rotation_gives_efasts_corners():
    # polygons rotating in place move their corners at a few px/s: eFAST (no time scale) finds them, and
    # so does the network (no time scale either)
    from encoders import scenes
    sc = scenes.get("shapes_rotation", duration=1.0, seed=0)
    ev = sc.events(seed=0).read().events
    m_fast = detect_efast(ev, sc.width, sc.height)
    m = detect_spiking(ev, sc.width, sc.height)
    assert m.sum() > 50
    assert (m & m_fast).sum() >= 0.95 * max(m.sum(), m_fast.sum())


def test_feature_tracks_on_a_real_recording_like_efast():
    # the target on real recordings: FT within 5 points of eFAST's, reduction like eFAST's
    from conftest import data_file
    from tasks.corners.harness import load_input
    from tasks.corners.metrics import ft_pct
    ev, w, h, _, _ = load_input(data_file("dvs128/walking.aedat"))
    m_fast = detect_efast(ev, w, h)
    m_snn = detect_spiking(ev, w, h)
    assert abs(ft_pct(ev[m_snn]) - ft_pct(ev[m_fast])) <= 5.0
    assert abs(m_snn.mean() - m_fast.mean()) * 100 <= 1.0


@pytest.mark.parametrize("rel", ["prophesee/evt2_gen3.raw", "prophesee/evt3_gen41.raw"])
def test_reduction_on_dense_recordings_like_efast(rel):
    # Prophesee files put many events on one microsecond: the network's step-at-once rule differs from
    # eFAST's event-by-event one there, yet keeps its reduction within a point
    from conftest import data_file
    from tasks.corners.harness import load_input
    ev, w, h, _, _ = load_input(data_file(rel))
    m_fast = detect_efast(ev, w, h)
    m_snn = detect_spiking(ev, w, h)
    assert abs(m_snn.mean() - m_fast.mean()) * 100 <= 1.0
    assert (m_snn & m_fast).sum() >= 0.8 * m_fast.sum()


def test_fast_arc_test_equals_the_general_count():
    # slack 0: eFAST's grown-arc test on the relay steps against the arc neurons' count over every arc
    from tasks.corners._circles import NEVER
    from tasks.corners.spiking import _arc_count, _arc_newest
    import numba

    @numba.njit
    def both(v, n, lmin, lmax):
        return _arc_newest(v, n, lmin, lmax), _arc_count(v, n, lmin, lmax, 0)

    rng = np.random.default_rng(3)
    hits = 0
    for _ in range(20000):
        n, lmin, lmax = (16, 3, 6) if rng.random() < 0.5 else (20, 4, 8)
        v = rng.integers(0, rng.integers(2, 12), n).astype(np.int64)  # few values: many ties
        v[rng.random(n) < 0.2] = NEVER
        if rng.random() < 0.5:  # a newest arc
            s, L = rng.integers(0, n), rng.integers(lmin - 1, lmax + 2)
            v[(s + np.arange(L)) % n] = rng.integers(10, 13, L)
        fast, slow = both(np.tile(v, 3), n, lmin, lmax)
        assert fast == slow, v
        hits += slow
    assert 2000 < hits < 18000
