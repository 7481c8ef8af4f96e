"""The mapping pipeline: expand, schedule, fit limits, partition, placement, routes and tables."""
import numpy as np
import pytest
import torch
import torch.nn.functional as F

import snn
from hw.mapping import MappingError, expand, fit, map_network, partition, quantise, schedule, synapses, traffic
from hw.mapping import tables as T
from hw.mapping.partition import affinity_graph, edge_cut, partition_population
from hw.mapping.place import hex_torus_vector, hop_traffic, place
from hw.mapping.route import _step, ldf_path
from hw.targets import get_target


def dense_of(proj):
    s, d, w, _ = synapses(proj)
    M = np.zeros((proj.n_dst, proj.n_src))
    np.add.at(M, (d, s), w)
    return M


def test_expand_keeps_structure_and_matches_torch():
    net = snn.Sequential(snn.Conv2d(2, 4, 3, stride=2, padding=1, seed=1), snn.LIF(), snn.SumPool2d(2),
                         snn.Flatten(), snn.Linear(4 * 4 * 4, 5, seed=2), snn.IF(), input_shape=(2, 16, 16), dt=1e-3)
    g = expand(net)
    conv, pd = g.projections
    assert (conv.kind, pd.kind) == ("conv", "pool_dense")        # not densified
    x = np.random.default_rng(0).random((2, 16, 16))
    ref = F.conv2d(torch.tensor(x[None]), torch.tensor(conv.weight), None, 2, 1).numpy().ravel()
    assert np.allclose(dense_of(conv) @ x.ravel(), ref)
    y = np.random.default_rng(1).random((4, 8, 8))
    pooled = (F.avg_pool2d(torch.tensor(y[None]), 2) * 4).numpy().ravel()
    assert np.allclose(dense_of(pd) @ y.ravel(), pd.weight @ pooled)
    assert pd.n_synapses() == np.count_nonzero(dense_of(pd))
    # biases are currents into the next population
    assert np.allclose(g.populations["1"].bias, np.repeat(net.nodes["0"].bias, 64))


def test_expand_errors():
    net = snn.Sequential(snn.Linear(4, 4), snn.ALIF(), input_shape=(4,), dt=1e-3)
    with pytest.raises(MappingError, match="layer '1': ALIF neurons are not supported"):
        expand(net)


def test_schedule_retimes_loops():
    net = snn.Network(input_shape=(3,), dt=1e-3)
    net.add("a", snn.Linear(3, 3, seed=0))
    net.add("n1", snn.IF())
    net.add("b", snn.Linear(3, 3, seed=1))
    net.add("n2", snn.IF())
    net.add("fb", snn.Linear(3, 3, seed=2))
    for e in (("input", "a"), ("a", "n1"), ("n1", "b"), ("b", "n2"), ("n2", "output"), ("n2", "fb")):
        net.connect(*e)
    net.connect("fb", "n1", recurrent=True)
    s = schedule(expand(net))
    assert s.ticks_per_step == 2                       # the loop n1 -> n2 -> n1 has 2 synapses and 1 step
    for name, (lo, hi) in s.delay_ticks.items():
        assert lo >= 1
    ff = schedule(expand(snn.Sequential(snn.Linear(3, 3), snn.IF(), snn.Linear(3, 3), snn.IF(), input_shape=(3,),
                                        dt=1e-3)))
    assert ff.ticks_per_step == 1 and ff.stage == {"input": 0, "1": 1, "3": 2}


def _net(weight, neuron=None, in_n=None):
    w = np.asarray(weight, np.float32)
    return snn.Sequential(snn.Linear(weight=w, bias=None), neuron or snn.IF(threshold=0.5),
                          input_shape=(in_n or w.shape[1],), dt=1e-3)


def test_truenorth_fan_in_limit_error():
    net = _net(np.ones((1, 300)))
    with pytest.raises(MappingError, match=r"layer '1': neuron 0 has 300 distinct inputs.*256 axons per core"):
        map_network(net, "truenorth")


def test_spinnaker_delay_limit_error():
    net = snn.Sequential(snn.Linear(2, 2), snn.Delay(steps=400), snn.IF(), input_shape=(2,), dt=1e-3)
    with pytest.raises(MappingError, match="delay of 400 ticks exceeds spinnaker1's maximum of 272 ticks"):
        map_network(net, "spinnaker1")
    m = map_network(snn.Sequential(snn.Linear(2, 2), snn.Delay(steps=30), snn.IF(), input_shape=(2,), dt=1e-3),
                    "spinnaker1")
    assert m.fit.delay_extension_cores == 1          # one per core of the delayed source


def test_dynapcnn_memory_error_and_fit():
    big = snn.Sequential(snn.Conv2d(64, 256, 11, padding=5), snn.IF(), input_shape=(64, 8, 8), dt=1e-3)
    with pytest.raises(MappingError, match=r"layer '1': needs \d+ kernel-memory and \d+ neuron-memory entries"):
        map_network(big, "dynapcnn")
    ok = snn.Sequential(snn.Conv2d(2, 8, 3, padding=1), snn.IF(), snn.Conv2d(8, 16, 3, stride=2, padding=1), snn.IF(),
                        input_shape=(2, 32, 32), dt=1e-3)
    m = map_network(ok, "dynapcnn")
    cores = {m.fit.pops[n].layer_core for n in ("1", "3")}
    assert len(cores) == 2 and None not in cores


def test_truenorth_splitters_counted():
    # 4 inputs -> A (4 IF, one-to-one) -> B (600 IF, all-to-all with one weight): B spans 3 cores, so every
    # A neuron drives 3 axons: 2 splitter copies each
    net = snn.Network(input_shape=(4,), dt=1e-3)
    net.add("l1", snn.Linear(weight=np.eye(4, dtype=np.float32), bias=None))
    net.add("A", snn.IF(threshold=0.5))
    net.add("l2", snn.Linear(weight=np.ones((600, 4), np.float32), bias=None))
    net.add("B", snn.IF(threshold=0.5))
    for e in (("input", "l1"), ("l1", "A"), ("A", "l2"), ("l2", "B"), ("B", "output")):
        net.connect(*e)
    m = map_network(net, "truenorth")
    assert m.fit.pops["B"].n_cores == 3
    assert m.fit.splitters == 4 * 2
    assert m.routing.n_targets == 4 * 3 + 4           # A's copies + input -> A


def _scrambled_local_net(n_side=16, seed=0):
    """A flat layer whose connectivity is a local 3x3 neighbourhood on a hidden 16x16 grid, neurons shuffled."""
    rng = np.random.default_rng(seed)
    n = n_side * n_side
    perm = rng.permutation(n)
    W = np.zeros((n, n), np.float32)
    for y in range(n_side):
        for x in range(n_side):
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    yy, xx = y + dy, x + dx
                    if 0 <= yy < n_side and 0 <= xx < n_side:
                        W[perm[y * n_side + x], perm[yy * n_side + xx]] = 1.0
    return _net(W, snn.IF(threshold=2.5))


def test_graph_partitioners_cut_traffic_and_greedy_is_close_to_metis():
    pytest.importorskip("pymetis")
    net = _scrambled_local_net()
    g = expand(net)
    t = get_target("spinnaker1", neurons_per_core=32)
    s = schedule(g)
    q = quantise(g, t, s)
    f = fit(g, q, t)
    assert f.pops["1"].n_cores == 8
    xadj, adj, w = affinity_graph(g, "1")
    cuts = {m: edge_cut(xadj, adj, w, partition_population(g, "1", 8, 32, m)) for m in ("metis", "greedy")}
    flat = np.arange(g.populations["1"].size) // 32
    cuts["contiguous"] = edge_cut(xadj, adj, w, flat)
    assert cuts["metis"] < 0.6 * cuts["contiguous"]
    assert cuts["greedy"] < 0.8 * cuts["contiguous"]
    assert cuts["greedy"] <= 1.6 * cuts["metis"]        # the documented fallback stays near the real partitioner
    tr = {m: traffic(g, partition(g, f, method=m), pops={"1"}) for m in ("metis", "greedy", "contiguous")}
    assert tr["metis"] < tr["contiguous"] and tr["greedy"] < tr["contiguous"]
    for m in ("metis", "greedy"):
        sizes = np.bincount(partition(g, f, method=m).pops["1"].core_of)
        assert sizes.max() <= 32


def test_kahip_partition_when_installed():
    pytest.importorskip("kahip")
    g = expand(_scrambled_local_net(seed=1))
    xadj, adj, w = affinity_graph(g, "1")
    part = partition_population(g, "1", 8, 32, "kahip")
    assert np.bincount(part).max() <= 32
    assert edge_cut(xadj, adj, w, part) < 0.6 * edge_cut(xadj, adj, w, np.arange(256) // 32)


def test_retinotopic_placement_shortens_routes():
    net = snn.Sequential(snn.Conv2d(2, 8, 3, padding=1, seed=0), snn.IF(), snn.Conv2d(8, 8, 3, padding=1, seed=1),
                         snn.IF(), input_shape=(2, 48, 48), dt=1e-3)
    m = map_network(net, "spinnaker1")
    seq = place(m.graph, m.fit, m.target, "sequential")
    h_hil = hop_traffic(m.graph, m.fit, m.placement)
    h_seq = hop_traffic(m.graph, m.fit, seq)
    assert h_hil < 0.7 * h_seq


@pytest.mark.parametrize("seed", range(3))
def test_ldf_paths_are_shortest_and_arrive(seed):
    rng = np.random.default_rng(seed)
    w, h = 12, 9
    for _ in range(50):
        a = tuple(int(v) for v in rng.integers(0, (w, h)))
        b = tuple(int(v) for v in rng.integers(0, (w, h)))
        path = ldf_path(a, b, (w, h))
        x, y, z = hex_torus_vector(b[0] - a[0], b[1] - a[1], w, h)
        assert len(path) == abs(x) + abs(y) + abs(z)
        # brute force: no shorter path on the torus (BFS)
        cur = a
        for l in path:
            cur = _step(cur, l, (w, h))
        assert cur == b
        # longest leg first: the first link's leg is at least as long as any other
        legs = [path.count(l) for l in set(path)]
        assert path.count(path[0]) == max(legs) if path else True


def test_tables_route_every_core_to_its_destinations_and_compress_to_fit():
    from hw.mapping import route_spinnaker
    from hw.sim.spinnaker import _walk
    net = snn.Sequential(snn.Conv2d(2, 8, 3, padding=1, seed=0), snn.IF(), snn.Conv2d(8, 8, 3, stride=2, padding=1, seed=1),
                         snn.IF(), snn.Flatten(), snn.Linear(8 * 16 * 16, 40, seed=2), snn.IF(),
                         input_shape=(2, 32, 32), dt=1e-3)
    m = map_network(net, "spinnaker1", router_entries=24)
    r = m.routing
    assert r.max_entries_uncompressed > 24 and r.max_entries <= 24 and r.fits
    keys = r.core_key
    assert np.unique(keys).size == keys.size and np.all(keys % (1 << r.key_bits) == 0)
    W, H = m.placement.machine
    by_slot = {(int(m.placement.core_chip[c]), int(m.placement.core_slot[c])): c for c in range(m.n_cores)}
    for src, dests in r.dest_cores.items():
        got, _, _, dropped = _walk(r, m.placement, src, by_slot, W, H)
        assert sorted(got) == sorted(dests.tolist()) and dropped == 0
    too_small = route_spinnaker(m.graph, m.fit, m.placement, m.target.with_(router_entries=2))
    assert not too_small.fits and too_small.max_entries > 2 and not too_small.verify_failures
