"""Routing tables: ordered covering against rig (the oracle), first-match verification, default routes."""
import numpy as np
import pytest

from hw.mapping import tables as T

rig = pytest.importorskip("rig")
from rig.routing_table.ordered_covering import ordered_covering as rig_oc  # noqa: E402
from rig.routing_table.remove_default_routes import minimise as rig_rdr  # noqa: E402

E, NE, N, W, SW, S = range(6)


def random_table(n, seed, n_routes=6, key_bits=8):
    rng = np.random.default_rng(seed)
    cores = np.sort(rng.choice(4096, n, replace=False))
    routes = rng.integers(1, 1 << 24, n_routes)
    routes[:2] = [1 << E, 1 << W]            # single-link routes: some are default-routable
    src = np.array([1 << int(rng.integers(0, 7)) for _ in range(n)], np.int64)
    return T.RoutingTable((0, 0), (cores << key_bits).astype(np.int64), np.full(n, (T.FULL << key_bits) & T.FULL,
                          np.int64), routes[rng.integers(0, n_routes, n)].astype(np.int64), src)


def as_set(t):
    return sorted(zip(t.keys.tolist(), t.masks.tolist(), t.routes.tolist()))


@pytest.mark.parametrize("n,target", [(40, None), (80, 20), (150, None), (300, 60)])
@pytest.mark.parametrize("seed", [0, 1])
def test_same_tables_as_rig(n, target, seed):
    t = random_table(n, seed)
    ours = T.minimise(t, target)
    theirs = T.RoutingTable.from_rig(rig_rdr(rig_oc(t.to_rig(), target, no_raise=True)[0], None))
    assert as_set(ours) == as_set(theirs)
    assert len(ours) < n
    assert T.verify(t, ours) == [] and T.verify(t, theirs) == []


def test_merge_of_rig_docstring_example():
    # 0000 -> N, 0001 -> N merge into 000X -> N; 0010 -> S stays
    t = T.RoutingTable((0, 0), np.array([0b0000, 0b0001, 0b0010]), np.array([0xF, 0xF, 0xF]),
                       np.array([1 << N, 1 << N, 1 << S]), np.full(3, T.LOCAL_SOURCE))
    c = T.ordered_covering(t)
    assert (0b0000, 0b1110, 1 << N) in as_set(c) and len(c) == 2


def test_verify_catches_a_wrong_table():
    t = random_table(120, 3)
    c = T.minimise(t)
    assert T.verify(t, c) == []
    wrong = c.copy()
    wrong.routes[0] ^= 1 << (T.CORE_BIT0 + 5)
    assert T.verify(t, wrong)
    missing = c.copy()
    keep = np.ones(len(c), bool)
    keep[np.argmax(c.sources & T.LOCAL_SOURCE)] = False   # a locally sourced entry cannot be dropped
    missing = T.RoutingTable(c.chip, c.keys[keep], c.masks[keep], c.routes[keep], c.sources[keep])
    assert T.verify(t, missing)


def test_default_routes():
    keys = np.array([0x100, 0x200, 0x300])
    masks = np.full(3, 0xFFFFFF00)
    routes = np.array([1 << E, 1 << E, 1 << E])
    sources = np.array([1 << W, 1 << N, T.LOCAL_SOURCE])
    t = T.RoutingTable((0, 0), keys, masks, routes, sources)
    r = T.remove_default_routes(t)
    assert r.keys.tolist() == [0x200, 0x300]          # only W -> E is straight through
    assert T.verify(t, r) == []
    assert T.route_of(r, 0x1FF & ~0xFF | 0x100, src_link=W) == 1 << E   # default routed
    assert T.route_of(r, 0x100, src_link=-1) == 0                       # from a core: dropped
