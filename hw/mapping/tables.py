"""SpiNNaker multicast routing tables: key/mask entries, ordered-covering compression, first-match checks.

A table is a ``RoutingTable`` of ``n`` entries held as arrays (one numba-friendly group):

- ``keys``, ``masks``: 32-bit key and mask (int64 arrays). A packet with key ``k`` matches an entry when
  ``k & mask == key``; the first matching entry routes it (TCAM order).
- ``routes``: bit set of outputs, bits 0-5 the links (east, north-east, north, west, south-west, south,
  SpiNNaker's and rig's link numbering), bits 6-23 the chip's cores 0-17.
- ``sources``: bit set of where packets of the entry arrive from: bits 0-5 the links, bit 6 a core of this
  chip (a packet that starts here). A packet that matches no entry is *default routed*: it leaves on the
  link opposite to the one it came in on; a packet from a local core that matches nothing is dropped.

``minimise(table, target_length)`` is Mundy, Heathcote and Garside's *ordered covering* ("On-chip
order-exploiting routing table minimization for a multicast supercomputer network", HPSR 2016) followed by
the removal of entries that default routing makes redundant - the same algorithm and the same tie-breaking
as ``rig.routing_table.ordered_covering.minimise`` (rig 2.4.1), written here as numba kernels on flat
arrays: merges are proposed per route, refined by the down-check (a merge must not cover an entry, or an
original entry hidden in a merged one, below its insertion point) and the up-check (an entry must not be
covered by the entries it would move below), and the merge joining most entries is applied until the
table fits. The benchmark ``benchmarks/bench_hw_tables.py`` measures both on the same tables.

``verify(original, compressed)`` proves first-match equivalence over every key the original routes: each
original entry's key/mask block (all neuron bits) is pushed through the compressed table with exact
ternary logic (a block that an entry covers only partly is split), and for each source link the result -
the first covering entry's route, or the default route - must equal the original route.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np

N_LINKS = 6
LINK_NAMES = ("E", "NE", "N", "W", "SW", "S")
CORE_BIT0 = 6            # route bit of core 0
LOCAL_SOURCE = 1 << 6    # source bit: a core of this chip
FULL = 0xFFFFFFFF


def opposite(link: int) -> int:
    return (link + 3) % 6


@dataclass
class RoutingTable:
    """One chip's multicast table (see the module docstring)."""

    chip: tuple = (0, 0)
    keys: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    masks: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    routes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    sources: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def __len__(self):
        return int(self.keys.shape[0])

    def copy(self) -> "RoutingTable":
        return RoutingTable(self.chip, self.keys.copy(), self.masks.copy(), self.routes.copy(), self.sources.copy())

    def entries(self):
        """Rows as ``(key, mask, [route names], [source names])``."""
        for k, m, r, s in zip(self.keys, self.masks, self.routes, self.sources):
            yield int(k), int(m), route_names(int(r)), source_names(int(s))

    def to_rig(self):
        """The same table as rig ``RoutingTableEntry`` objects (rig must be installed)."""
        from rig.routing_table import RoutingTableEntry, Routes
        out = []
        for k, m, r, s in zip(self.keys.tolist(), self.masks.tolist(), self.routes.tolist(), self.sources.tolist()):
            route = {Routes(b) for b in range(24) if r >> b & 1}
            src = {Routes(b) for b in range(6) if s >> b & 1}
            if s & LOCAL_SOURCE or not src:
                src.add(None)
            out.append(RoutingTableEntry(route, k, m, src))
        return out

    @classmethod
    def from_rig(cls, entries, chip=(0, 0)) -> "RoutingTable":
        keys = np.array([e.key for e in entries], np.int64)
        masks = np.array([e.mask for e in entries], np.int64)
        routes = np.array([sum(1 << int(r) for r in e.route) for e in entries], np.int64)
        sources = np.array([sum((1 << int(s)) if s is not None else LOCAL_SOURCE for s in e.sources)
                            for e in entries], np.int64)
        return cls(chip, keys, masks, routes, sources)


def route_names(r: int) -> list[str]:
    return [LINK_NAMES[b] for b in range(6) if r >> b & 1] + [f"core{b - CORE_BIT0}" for b in range(6, 24) if r >> b & 1]


def source_names(s: int) -> list[str]:
    return [LINK_NAMES[b] for b in range(6) if s >> b & 1] + (["local"] if s & LOCAL_SOURCE else [])


# ----------------------------------------------------------------------------------------------------
# ordered covering (numba)

@numba.njit(cache=True, inline="always")
def _popcount(x):
    n = 0
    while x:
        x &= x - 1
        n += 1
    return n


@numba.njit(cache=True, inline="always")
def _intersect(ka, ma, kb, mb):
    return (ka & mb) == (kb & ma)


@numba.njit(cache=True, inline="always")
def _generality(key, mask):
    return _popcount((~key) & (~mask) & FULL)


@numba.njit(cache=True)
def _merge_keymask(keys, masks, members, n):
    """Key, mask and generality of the entry that merges ``members`` (bool per table index)."""
    any_ones = np.int64(0)
    all_ones = np.int64(FULL)
    all_sel = np.int64(FULL)
    count = 0
    for i in range(n):
        if members[i]:
            any_ones |= keys[i]
            all_ones &= keys[i]
            all_sel &= masks[i]
            count += 1
    consistent = (any_ones ^ ((~all_ones) & FULL)) & FULL
    mask = all_sel & consistent
    key = all_ones & mask
    return key, mask, _generality(key, mask), count


@numba.njit(cache=True, inline="always")
def _insertion_index(gens, n, generality):
    """First table index whose generality is >= ``generality`` (the table is sorted by generality)."""
    lo, hi = 0, n
    while lo < hi:
        mid = (lo + hi) // 2
        if gens[mid] < generality:
            lo = mid + 1
        else:
            hi = mid
    return lo


@numba.njit(cache=True)
def _downcheck(keys, masks, gens, n, members, okeys, omasks, owner, n_orig, min_goodness, bits_buf, vals_buf):
    """Remove entries from ``members`` until the merge covers no (original) entry below its insertion
    point; returns the goodness (-1 for an abandoned merge)."""
    while True:
        mkey, mmask, mgen, count = _merge_keymask(keys, masks, members, n)
        goodness = count - 1
        if goodness <= min_goodness:
            return -1
        ins = _insertion_index(gens, n, mgen)
        most = 33
        nbv = 0
        any_covered = False
        for o in range(n_orig):
            if owner[o] < ins:
                continue
            if not _intersect(mkey, mmask, okeys[o], omasks[o]):
                continue
            any_covered = True
            settable = omasks[o] & (~mmask) & FULL
            ns = _popcount(settable)
            if ns <= most:
                if ns < most:
                    most = ns
                    nbv = 0
                for b in range(32):
                    bit = np.int64(1) << b
                    if settable & bit:
                        val = 0 if (okeys[o] & bit) else 1
                        dup = False
                        for q in range(nbv):
                            if bits_buf[q] == b and vals_buf[q] == val:
                                dup = True
                                break
                        if not dup:
                            bits_buf[nbv] = b
                            vals_buf[nbv] = val
                            nbv += 1
        if not any_covered:
            return goodness
        if most == 0:
            return -1
        # options in rig's order: sorted((bit, val), reverse=True): higher bit first, val True first
        best_count = -1
        best_b = -1
        best_v = -1
        for b in range(31, -1, -1):
            for v in (1, 0):
                present = False
                for q in range(nbv):
                    if bits_buf[q] == b and vals_buf[q] == v:
                        present = True
                        break
                if not present:
                    continue
                bit = np.int64(1) << b
                wr = 0
                for i in range(n):
                    if members[i]:
                        kb = 1 if (keys[i] & bit) else 0
                        if (masks[i] & bit) == 0 or kb == (1 - v):
                            wr += 1
                if best_count <= 0 or wr < best_count:
                    best_count = wr
                    best_b = b
                    best_v = v
        bit = np.int64(1) << best_b
        for i in range(n):
            if members[i]:
                kb = 1 if (keys[i] & bit) else 0
                if (masks[i] & bit) == 0 or kb == (1 - best_v):
                    members[i] = False


@numba.njit(cache=True)
def _upcheck(keys, masks, gens, n, members, min_goodness):
    """Remove entries that would be covered by entries between them and the insertion point.
    Returns (goodness, changed); goodness -1 for an abandoned merge."""
    changed = False
    order = np.empty(n, np.int64)
    m = 0
    for i in range(n - 1, -1, -1):
        if members[i]:
            order[m] = i
            m += 1
    for t in range(m):
        i = order[t]
        mkey, mmask, mgen, count = _merge_keymask(keys, masks, members, n)
        ins = _insertion_index(gens, n, mgen)
        hit = False
        for j in range(i + 1, ins):
            if _intersect(keys[i], masks[i], keys[j], masks[j]):
                hit = True
                break
        if hit:
            members[i] = False
            changed = True
            if count - 2 <= min_goodness:
                return -1, changed
    mkey, mmask, mgen, count = _merge_keymask(keys, masks, members, n)
    return count - 1, changed


@numba.njit(cache=True)
def _best_merge(keys, masks, routes, gens, n, okeys, omasks, owner, n_orig, best_members, members, considered,
                bits_buf, vals_buf):
    best_goodness = 0
    for i in range(n):
        considered[i] = False
    for i in range(n):
        if considered[i]:
            continue
        count = 0
        for j in range(n):
            members[j] = False
        for j in range(i, n):
            if routes[j] == routes[i]:
                members[j] = True
                considered[j] = True
                count += 1
        if count - 1 <= best_goodness:
            continue
        g = _downcheck(keys, masks, gens, n, members, okeys, omasks, owner, n_orig, best_goodness, bits_buf, vals_buf)
        if g > best_goodness:
            g, changed = _upcheck(keys, masks, gens, n, members, best_goodness)
            if changed and g > best_goodness:
                g = _downcheck(keys, masks, gens, n, members, okeys, omasks, owner, n_orig, best_goodness,
                               bits_buf, vals_buf)
        if g > best_goodness:
            best_goodness = g
            for j in range(n):
                best_members[j] = members[j]
    return best_goodness


@numba.njit(cache=True)
def _ordered_covering(keys, masks, routes, sources, target):
    """In-place ordered covering of a table already sorted by generality; returns the new length."""
    n = keys.shape[0]
    n_orig = n
    okeys = keys.copy()
    omasks = masks.copy()
    owner = np.arange(n)
    gens = np.empty(n, np.int64)
    for i in range(n):
        gens[i] = _generality(keys[i], masks[i])
    best = np.zeros(n, np.bool_)
    members = np.zeros(n, np.bool_)
    considered = np.zeros(n, np.bool_)
    bits_buf = np.empty(64, np.int64)
    vals_buf = np.empty(64, np.int64)
    remap = np.empty(n, np.int64)
    nk = np.empty(n, np.int64)
    nm = np.empty(n, np.int64)
    nr = np.empty(n, np.int64)
    ns = np.empty(n, np.int64)
    ng = np.empty(n, np.int64)
    while target < 0 or n > target:
        g = _best_merge(keys, masks, routes, gens, n, okeys, omasks, owner, n_orig, best, members, considered,
                        bits_buf, vals_buf)
        if g <= 0:
            break
        mkey, mmask, mgen, count = _merge_keymask(keys, masks, best, n)
        ins = _insertion_index(gens, n, mgen)
        route = np.int64(0)
        src = np.int64(0)
        for i in range(n):
            if best[i]:
                route = routes[i]
                src |= sources[i]
        w = 0
        new_index = -1
        for i in range(n):
            if i == ins:
                nk[w] = mkey
                nm[w] = mmask
                nr[w] = route
                ns[w] = src
                ng[w] = mgen
                new_index = w
                w += 1
            if not best[i]:
                nk[w] = keys[i]
                nm[w] = masks[i]
                nr[w] = routes[i]
                ns[w] = sources[i]
                ng[w] = gens[i]
                remap[i] = w
                w += 1
        if ins == n:
            nk[w] = mkey
            nm[w] = mmask
            nr[w] = route
            ns[w] = src
            ng[w] = mgen
            new_index = w
            w += 1
        for i in range(n):
            if best[i]:
                remap[i] = new_index
        for o in range(n_orig):
            owner[o] = remap[owner[o]]
        n = w
        for i in range(n):
            keys[i] = nk[i]
            masks[i] = nm[i]
            routes[i] = nr[i]
            sources[i] = ns[i]
            gens[i] = ng[i]
            best[i] = False
    return n


@numba.njit(cache=True)
def _defaultable(keys, masks, routes, sources, n, check_aliases, keep):
    """Mark (keep[i] = False) the entries that default routing replaces; returns the new length."""
    w = 0
    for i in range(n):
        keep[i] = True
        r = routes[i]
        s = sources[i]
        if _popcount(s) == 1 and s < (1 << 6) and _popcount(r) == 1 and r < (1 << 6):
            src_link = 0
            while (s >> src_link) & 1 == 0:
                src_link += 1
            out_link = 0
            while (r >> out_link) & 1 == 0:
                out_link += 1
            if (src_link + 3) % 6 == out_link:
                aliased = False
                if check_aliases:
                    for j in range(i + 1, n):
                        if _intersect(keys[i], masks[i], keys[j], masks[j]):
                            aliased = True
                            break
                if not aliased:
                    keep[i] = False
        if keep[i]:
            w += 1
    return w


def remove_default_routes(table: RoutingTable) -> RoutingTable:
    """Drop the entries default routing replaces (one source link in, the opposite link out, no later
    entry overlapping them), as rig's ``remove_default_routes.minimise``."""
    n = len(table)
    if n == 0:
        return table.copy()
    check = not (np.unique(table.masks).size == 1 and np.unique(table.keys).size == n)
    keep = np.zeros(n, np.bool_)
    _defaultable(table.keys, table.masks, table.routes, table.sources, n, check, keep)
    return RoutingTable(table.chip, table.keys[keep], table.masks[keep], table.routes[keep], table.sources[keep])


def sort_by_generality(table: RoutingTable) -> RoutingTable:
    gens = np.array([bin((~int(k)) & (~int(m)) & FULL).count("1") for k, m in zip(table.keys, table.masks)], np.int64)
    order = np.argsort(gens, kind="stable")
    return RoutingTable(table.chip, table.keys[order], table.masks[order], table.routes[order], table.sources[order])


def ordered_covering(table: RoutingTable, target_length: int | None = None) -> RoutingTable:
    """Ordered covering alone (no default-route removal): merge until ``target_length`` (None: as far as
    possible). The input must be orthogonal (no key matched by two entries), as rig requires."""
    t = sort_by_generality(table)
    keys, masks, routes, sources = (a.astype(np.int64).copy() for a in (t.keys, t.masks, t.routes, t.sources))
    if keys.size:
        n = _ordered_covering(keys, masks, routes, sources, -1 if target_length is None else int(target_length))
    else:
        n = 0
    return RoutingTable(table.chip, keys[:n], masks[:n], routes[:n], sources[:n])


def minimise(table: RoutingTable, target_length: int | None = None) -> RoutingTable:
    """Ordered covering down to ``target_length`` (None: as small as possible), then default-route removal
    - rig's ``ordered_covering.minimise`` (see the module docstring). The caller checks the length."""
    return remove_default_routes(ordered_covering(table, target_length))


# ----------------------------------------------------------------------------------------------------
# first-match semantics

@numba.njit(cache=True)
def _route_block(ckeys, cmasks, croutes, n, bkey, bmask, src_link, stack_k, stack_m, out_routes):
    """Routes given to every key of the block (bkey, bmask) arriving on ``src_link`` (-1: a local core),
    with first-match and default routing; distinct results are written to ``out_routes``; returns their
    count (-1 on overflow). A route of 0 means dropped."""
    top = 0
    stack_k[0] = bkey
    stack_m[0] = bmask
    top = 1
    n_out = 0
    while top > 0:
        top -= 1
        k = stack_k[top]
        m = stack_m[top]
        result = np.int64(-1)
        for e in range(n):
            if not _intersect(k, m, ckeys[e], cmasks[e]):
                continue
            extra = cmasks[e] & (~m) & FULL
            if extra == 0:
                result = croutes[e]
                break
            # the entry covers part of the block: split on its lowest extra bit
            b = 0
            while (extra >> b) & 1 == 0:
                b += 1
            bit = np.int64(1) << b
            if top + 2 > stack_k.shape[0]:
                return -1
            stack_k[top] = k & ~bit
            stack_m[top] = m | bit
            stack_k[top + 1] = k | bit
            stack_m[top + 1] = m | bit
            top += 2
            result = np.int64(-2)
            break
        if result == -2:
            continue
        if result == -1:
            result = np.int64(1) << ((src_link + 3) % 6) if src_link >= 0 else np.int64(0)
        found = False
        for q in range(n_out):
            if out_routes[q] == result:
                found = True
        if not found:
            if n_out >= out_routes.shape[0]:
                return -1
            out_routes[n_out] = result
            n_out += 1
    return n_out


@numba.njit(cache=True)
def _verify(okeys, omasks, oroutes, osources, ckeys, cmasks, croutes, bad):
    n = okeys.shape[0]
    stack_k = np.empty(4096, np.int64)
    stack_m = np.empty(4096, np.int64)
    outs = np.empty(64, np.int64)
    n_bad = 0
    for i in range(n):
        for s in range(7):
            if (osources[i] >> s) & 1 == 0:
                continue
            link = s if s < 6 else -1
            k = _route_block(ckeys, cmasks, croutes, ckeys.shape[0], okeys[i] & omasks[i], omasks[i], link,
                             stack_k, stack_m, outs)
            ok = k > 0
            for q in range(max(k, 0)):
                if outs[q] != oroutes[i]:
                    ok = False
            if not ok:
                if n_bad < bad.shape[0]:
                    bad[n_bad] = i
                n_bad += 1
    return n_bad


def verify(original: RoutingTable, compressed: RoutingTable) -> list[int]:
    """Indices of original entries (with at least one source) whose keys the compressed table routes
    differently (first match, default routing); empty when the tables are equivalent."""
    bad = np.empty(max(len(original), 1), np.int64)
    n = _verify(original.keys, original.masks, original.routes, original.sources,
                compressed.keys, compressed.masks, compressed.routes, bad)
    return bad[:min(n, bad.shape[0])].tolist()


def route_of(table: RoutingTable, key: int, src_link: int = -1) -> int:
    """Route bits the table gives one key arriving on ``src_link`` (-1: a local core; 0: dropped)."""
    for k, m, r in zip(table.keys.tolist(), table.masks.tolist(), table.routes.tolist()):
        if key & m == k:
            return r
    return 1 << opposite(src_link) if src_link >= 0 else 0
