"""Stage 4, partition: which neurons of a population share a core, to cut inter-core spike traffic.

The traffic of a mapping is the number of (spike, destination core) deliveries: a spike of neuron ``s``
is delivered once to every core holding one of its targets (multicast), so

    traffic = sum over source neurons s of  rate(s) x |{cores holding a target of s}|

with ``rate`` the spikes per step measured by running the network on representative input (``rates``;
uniform without one). A population's fit fixes its number of cores and their capacity; the partition
chooses the neurons of each core. Targets that share sources should share a core: for each source
neuron, its targets inside the population are joined in a chain of edges weighted by its rate (the
hypergraph of shared inputs, expanded to a graph linearly in the number of synapses), and the graph is
cut into the population's cores by

- ``"metis"`` (pymetis, multilevel k-way; the ``hw`` extra) or ``"kahip"`` (KaHIP kaffpa, ``hw`` extra);
- ``"greedy"``: the fallback when neither is installed - graph growing: each core starts from the lowest
  unassigned neuron and repeatedly takes the frontier neuron with the largest edge weight into the core
  until it is full (a documented home-made heuristic; the tests compare it with metis);
- ``"tiles"`` / ``"contiguous"``: the fit's spatial tiles / flat runs (no graph); ``"auto"`` uses tiles for
  convolutional populations (the structure a CNN's locality gives for free, and what keeps large maps
  fast) and metis -> kahip -> greedy for the others.

Part sizes from the partitioners are repaired to the core capacity (overfull parts give their weakest
neurons to the part they are most connected to). On TrueNorth / Loihi a partition that breaks an axon
or synapse-memory limit is rejected for that population and the fit's assignment kept (reported).
"""
from __future__ import annotations

import numba
import numpy as np

from .expand import HWGraph, synapses
from .fit import Fit, PopFit, core_loads, incoming_keys, _csr

METHODS = ("auto", "metis", "kahip", "greedy", "tiles", "contiguous")


def available(method: str) -> bool:
    try:
        if method == "metis":
            import pymetis  # noqa: F401
        elif method == "kahip":
            import kahip  # noqa: F401
        return True
    except ImportError:
        return False


# ----------------------------------------------------------------------------------------------------
# the affinity graph of a population

def affinity_graph(graph: HWGraph, pop: str, rates: dict | None = None, max_chain: int = 0):
    """CSR (xadj, adjncy, weights) over the neurons of ``pop``: for every source neuron (of every incoming
    projection) its targets are chained with edges of weight ``rate(source)``; parallel edges summed."""
    n = graph.populations[pop].size
    us, vs, ws = [], [], []
    for proj in graph.incoming(pop):
        s, d, _, _ = synapses(proj)
        if not s.size:
            continue
        r = np.ones(graph.populations[proj.src].size) if not rates or proj.src not in rates else \
            np.maximum(np.asarray(rates[proj.src], np.float64), 1e-3)
        order = np.lexsort((d, s))
        s, d = s[order], d[order]
        same = s[1:] == s[:-1]
        us.append(d[:-1][same])
        vs.append(d[1:][same])
        ws.append(r[s[1:][same]])
    if not us:
        return np.zeros(n + 1, np.int64), np.zeros(0, np.int64), np.zeros(0, np.float64)
    u = np.concatenate(us)
    v = np.concatenate(vs)
    w = np.concatenate(ws)
    keep = u != v
    u, v, w = u[keep], v[keep], w[keep]
    a = np.concatenate([u, v])
    b = np.concatenate([v, u])
    ww = np.concatenate([w, w])
    key = a * n + b
    uk, inv = np.unique(key, return_inverse=True)
    wsum = np.bincount(inv, weights=ww)
    a, b = uk // n, uk % n
    xadj = np.zeros(n + 1, np.int64)
    np.add.at(xadj, a + 1, 1)
    return np.cumsum(xadj), b.astype(np.int64), wsum


def edge_cut(xadj, adjncy, weights, part) -> float:
    src = np.repeat(np.arange(xadj.size - 1), np.diff(xadj))
    return float(weights[part[src] != part[adjncy]].sum() / 2)


def traffic(graph: HWGraph, fit: Fit, rates: dict | None = None, pops=None) -> float:
    """Spike deliveries per step: sum over source neurons of rate x number of distinct target cores."""
    total = 0.0
    bases = fit_core_bases(fit)
    for proj in graph.projections:
        if pops is not None and proj.dst not in pops:
            continue
        pf = fit.pops[proj.dst]
        if pf.n_cores == 0:
            continue
        s, d, _, _ = synapses(proj)
        if not s.size:
            continue
        c = pf.core_of[d] + bases[proj.dst]
        key = np.unique(s * (int(c.max()) + 1) + c)
        src = key // (int(c.max()) + 1)
        r = np.ones(graph.populations[proj.src].size) if not rates or proj.src not in rates else \
            np.asarray(rates[proj.src], np.float64)
        total += float(r[src].sum())
    return total


def fit_core_bases(fit: Fit) -> dict:
    out, k = {}, 0
    for name, pf in fit.pops.items():
        out[name] = k
        k += pf.n_cores
    return out


# ----------------------------------------------------------------------------------------------------
# partitioners

def _metis(xadj, adjncy, w, k, seed):
    import pymetis
    ew = np.maximum(1, np.rint(w / max(w.min(), 1e-9) if w.size else w)).astype(np.int64)
    ew = np.minimum(ew, 1 << 20)
    opts = pymetis.Options(seed=seed, ufactor=1)
    if hasattr(pymetis, "CSRAdjacency"):
        _, parts = pymetis.part_graph(k, adjacency=pymetis.CSRAdjacency(xadj.tolist(), adjncy.tolist()),
                                      eweights=ew.tolist(), options=opts)
    else:  # pragma: no cover - older pymetis
        _, parts = pymetis.part_graph(k, xadj=xadj.tolist(), adjncy=adjncy.tolist(), eweights=ew.tolist(),
                                      options=opts)
    return np.asarray(parts, np.int64)


def _kahip(xadj, adjncy, w, k, seed):
    import kahip
    n = xadj.size - 1
    ew = np.maximum(1, np.rint(w / max(w.min(), 1e-9) if w.size else w)).astype(np.int64)
    ew = np.minimum(ew, 1 << 20)
    _, blocks = kahip.kaffpa([1] * n, xadj.tolist(), ew.tolist(), adjncy.tolist(), int(k), 0.01, True, int(seed),
                             kahip.FAST)
    return np.asarray(blocks, np.int64)


@numba.njit(cache=True)
def _greedy(xadj, adjncy, w, n, k, cap):
    part = np.full(n, -1, np.int64)
    gain = np.zeros(n)
    in_front = np.zeros(n, np.bool_)
    front = np.empty(n, np.int64)
    next_seed = 0
    for p in range(k):
        nf = 0
        size = 0
        while size < cap:
            best = -1
            bg = -1.0
            for q in range(nf):
                v = front[q]
                if part[v] < 0 and gain[v] > bg:
                    bg = gain[v]
                    best = q
            if best < 0:
                while next_seed < n and part[next_seed] >= 0:
                    next_seed += 1
                if next_seed >= n:
                    break
                v = next_seed
            else:
                v = front[best]
                front[best] = front[nf - 1]
                nf -= 1
            part[v] = p
            size += 1
            for e in range(xadj[v], xadj[v + 1]):
                u = adjncy[e]
                if part[u] < 0:
                    gain[u] += w[e]
                    if not in_front[u]:
                        in_front[u] = True
                        front[nf] = u
                        nf += 1
        for q in range(nf):
            in_front[front[q]] = False
            gain[front[q]] = 0.0
    for v in range(n):
        if part[v] < 0:
            part[v] = k - 1
    return part


def repair(part, k, cap, xadj, adjncy, w):
    """Make every part at most ``cap``: move the least-attached neurons of overfull parts to the part
    (with room) they have most edge weight to, else to any part with room."""
    part = part.copy()
    sizes = np.bincount(part, minlength=k)
    if sizes.max() <= cap:
        return part
    n = part.size
    for p in np.nonzero(sizes > cap)[0]:
        members = np.nonzero(part == p)[0]
        inside = np.array([w[xadj[v]:xadj[v + 1]][part[adjncy[xadj[v]:xadj[v + 1]]] == p].sum() for v in members])
        for v in members[np.argsort(inside)][:sizes[p] - cap]:
            nb = part[adjncy[xadj[v]:xadj[v + 1]]]
            wt = w[xadj[v]:xadj[v + 1]]
            score = np.bincount(nb, weights=wt, minlength=k)
            score[sizes >= cap] = -1
            q = int(np.argmax(score)) if score.max() > 0 else int(np.argmin(sizes))
            part[v] = q
            sizes[p] -= 1
            sizes[q] += 1
    assert n == part.size
    return part


def partition_population(graph: HWGraph, pop: str, n_cores: int, capacity: int, method: str, rates=None,
                         seed: int = 0):
    """Core (0..n_cores-1) of each neuron of ``pop`` by ``method`` (a graph method)."""
    n = graph.populations[pop].size
    if n_cores <= 1:
        return np.zeros(n, np.int64)
    xadj, adjncy, w = affinity_graph(graph, pop, rates)
    if method == "metis":
        part = _metis(xadj, adjncy, w, n_cores, seed)
    elif method == "kahip":
        part = _kahip(xadj, adjncy, w, n_cores, seed)
    elif method == "greedy":
        part = _greedy(xadj, adjncy, w if w.size else np.zeros(0), n, n_cores, capacity)
    else:
        raise ValueError(f"unknown graph partitioning method {method!r}")
    return repair(part, n_cores, capacity, xadj, adjncy, w)


def partition(graph: HWGraph, fit: Fit, rates: dict | None = None, method: str = "auto", seed: int = 0,
              qnet=None, max_graph_neurons: int = 200_000, max_graph_synapses: int = 5_000_000) -> Fit:
    """A new ``Fit`` whose populations' neurons are re-assigned to their cores by ``method`` (see the module
    docstring); ``fit.notes`` records the method per population and any rejected partition."""
    if method not in METHODS:
        raise ValueError(f"partition method must be one of {METHODS}, got {method!r}")
    graph_method = None
    if method in ("auto",):
        graph_method = next((m for m in ("metis", "kahip") if available(m)), "greedy")
    elif method in ("metis", "kahip", "greedy"):
        if not available(method):
            raise ImportError(f"partition method {method!r} needs the package "
                              f"{'pymetis' if method == 'metis' else 'kahip'} (pip install mahowald[hw])")
        graph_method = method
    out = Fit(fit.target, dict(fit.pops), fit.splitters, fit.delay_extension_cores, list(fit.notes), {})
    tn = fit.target.family == "truenorth"
    used = {}
    for name, pf in fit.pops.items():
        pop = graph.populations[name]
        if pf.n_cores <= 1 or pf.layer_core is not None:
            continue
        if method in ("tiles", "contiguous") or (method == "auto" and (pop.spatial or pop.size > max_graph_neurons)):
            used[name] = "tiles" if pop.spatial and method != "contiguous" else "contiguous"
            if method == "contiguous":
                core_of = np.arange(pop.size) * pf.n_cores // pop.size
                out.pops[name] = PopFit(name, pf.n_cores, pf.capacity, pf.bound, core_of, pf.copies)
            continue
        if pop.kind == "input" and not graph.incoming(name):
            used[name] = "tiles" if pop.spatial else "contiguous"
            continue
        if sum(p.n_synapses() for p in graph.incoming(name)) > max_graph_synapses:
            used[name] = "contiguous (too many synapses for a graph)"
            continue
        capacity = int(np.bincount(pf.core_of).max())
        core_of = partition_population(graph, name, pf.n_cores, capacity, graph_method, rates, seed)
        if tn or fit.target.family == "loihi":
            d, k = incoming_keys(graph, qnet, name, typed=tn)
            k = np.unique(k, return_inverse=True)[1].astype(np.int64)
            ptr, keys = _csr(pop.size, d, k)
            slots = pf.copies if pf.copies is not None else np.ones(pop.size, np.int64)
            sl, ax, syn = core_loads(core_of, pf.n_cores, ptr, keys, slots)
            max_syn = (fit.target.synapse_memory_bits // fit.target.synapse_bits) if fit.target.synapse_memory_bits \
                else 1 << 60
            if sl.max() > fit.target.neuron_limit or ax.max() > (fit.target.axons_per_core or 1 << 60) \
                    or syn.max() > max_syn:
                out.notes.append(f"{graph_method} partition of {name!r} rejected (it breaks a core limit); the "
                                 "fit's assignment is kept")
                used[name] = "fit"
                continue
        out.pops[name] = PopFit(name, pf.n_cores, pf.capacity, pf.bound, core_of, pf.copies)
        used[name] = graph_method
    if used:
        out.notes.append("partition: " + ", ".join(f"{n}: {m}" for n, m in used.items()))
    out.partition_methods = used
    return out
