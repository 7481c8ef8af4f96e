"""Stage 5, place: cores onto chips and chips onto the mesh, so that connected cores sit close.

Every core gets a position in the unit square: a core of a ``(C, H, W)`` population at the centre of the
pixels it holds (normalised), a core of a flat population at the mean position of the cores it exchanges
spikes with (iterated, in the network's order and back). Layers of a convolutional network thus overlap
*retinotopically*: the cores computing one region of the image, in every layer, get nearby positions.
The machine's slots are visited along a Hilbert curve (chips of a SpiNNaker torus, each with its
application cores; TrueNorth's core grid, 64 x 64 per chip, chips side by side), and cores are laid onto
them in the order of their positions along the same curve, so that neighbours in the image end up on the
same or adjacent chips. ``hop_traffic`` scores a placement (spike traffic x hops), the tests compare it
with placing cores in population order.

SpiNNaker machines are tori of ``W x H`` chips (``target.machine``, else the smallest near-square torus
that holds the cores); TrueNorth's 2-D mesh of chips likewise. DYNAP-CNN layers were placed by the fit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .expand import HWGraph, core_pairs_of, synapses
from .fit import Fit

# SpiNNaker link directions (rig / SpiNNaker numbering): E, NE, N, W, SW, S
HEX_DIRS = ((1, 0), (1, 1), (0, 1), (-1, 0), (-1, -1), (0, -1))


@dataclass
class Placement:
    machine: tuple                 # (width, height) in chips (TrueNorth: in cores)
    core_chip: np.ndarray          # chip index (x + y * width) of every core (global core id)
    core_slot: np.ndarray          # core number on its chip (SpiNNaker: 1.. ; TrueNorth: 0)
    core_xy: np.ndarray            # [n_cores, 2] mesh coordinates (SpiNNaker: the chip's; TrueNorth: the core's)
    core_pop: list                 # population of every core
    topology: str
    chips_used: int
    wrap: bool = True

    def chip_xy(self, chip: int):
        return chip % self.machine[0], chip // self.machine[0]


def _hilbert_d2xy(order: int, d: np.ndarray):
    """Hilbert curve index -> (x, y) on a 2^order square (vectorised)."""
    x = np.zeros_like(d)
    y = np.zeros_like(d)
    t = d.copy()
    s = 1
    n = 1 << order
    while s < n:
        rx = 1 & (t // 2)
        ry = 1 & (t ^ rx)
        flip = ry == 0
        sw = flip & (rx == 1)
        x = np.where(sw, s - 1 - x, x)
        y = np.where(sw, s - 1 - y, y)
        x2 = np.where(flip, y, x)
        y2 = np.where(flip, x, y)
        x, y = x2 + s * rx, y2 + s * ry
        t //= 4
        s *= 2
    return x, y


def _hilbert_xy2d(order: int, x: np.ndarray, y: np.ndarray):
    n = 1 << order
    d = np.zeros_like(x)
    x, y = x.copy(), y.copy()
    s = n // 2
    while s > 0:
        rx = ((x & s) > 0).astype(np.int64)
        ry = ((y & s) > 0).astype(np.int64)
        d += s * s * ((3 * rx) ^ ry)
        flip = ry == 0
        sw = flip & (rx == 1)
        x = np.where(sw, n - 1 - x, x)
        y = np.where(sw, n - 1 - y, y)
        x, y = np.where(flip, y, x), np.where(flip, x, y)
        s //= 2
    return d


def grid_curve(w: int, h: int) -> np.ndarray:
    """The cells of a w x h grid (as x + y w) in Hilbert order (of the enclosing power-of-two square)."""
    order = max(1, math.ceil(math.log2(max(w, h, 2))))
    d = np.arange((1 << order) ** 2)
    x, y = _hilbert_d2xy(order, d)
    keep = (x < w) & (y < h)
    return (x[keep] + y[keep] * w).astype(np.int64)


def core_positions(graph: HWGraph, fit: Fit, iterations: int = 2) -> np.ndarray:
    """Position in the unit square of every core (see the module docstring)."""
    cores = list(fit.cores())
    n = len(cores)
    pos = np.full((n, 2), np.nan)
    base = {}
    for k, name, neurons in cores:
        base.setdefault(name, k)
        pop = graph.populations[name]
        if pop.spatial and neurons.size:
            _, H, W = pop.shape
            y = (neurons // W) % H
            x = neurons % W
            pos[k] = ((y.mean() + 0.5) / H, (x.mean() + 0.5) / W)
    flat = np.isnan(pos[:, 0])
    if flat.any():
        # flat cores sit at the synapse-weighted centre of the cores they exchange spikes with
        a, b, cnt = core_pair_arrays(graph, fit)
        u = np.concatenate([a, b])
        v = np.concatenate([b, a])
        w = np.concatenate([cnt, cnt]).astype(np.float64)
        pos[flat] = 0.5
        for _ in range(iterations):
            sel = flat[u]
            acc = np.zeros((n, 2))
            np.add.at(acc, u[sel], w[sel, None] * pos[v[sel]])
            wsum = np.bincount(u[sel], weights=w[sel], minlength=n)
            upd = flat & (wsum > 0)
            pos[upd] = acc[upd] / wsum[upd, None]
    return pos


def core_pair_arrays(graph: HWGraph, fit: Fit):
    """(source core, destination core, synapses) arrays over all projections (global core ids)."""
    from .partition import fit_core_bases
    bases = fit_core_bases(fit)
    out = [], [], []
    for proj in graph.projections:
        ps, pd = fit.pops[proj.src], fit.pops[proj.dst]
        if ps.n_cores == 0 or pd.n_cores == 0:
            continue
        a, b, c = core_pairs_of(proj, ps.core_of + bases[proj.src], pd.core_of + bases[proj.dst])
        for lst, x in zip(out, (a, b, c)):
            lst.append(x)
    if not out[0]:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
    return tuple(np.concatenate(x) for x in out)


def core_pairs(graph: HWGraph, fit: Fit) -> dict:
    """{(source core, destination core): synapses} over all projections (global core ids)."""
    from .partition import fit_core_bases
    bases = fit_core_bases(fit)
    out: dict = {}
    for proj in graph.projections:
        ps, pd = fit.pops[proj.src], fit.pops[proj.dst]
        if ps.n_cores == 0 or pd.n_cores == 0:
            continue
        a, b, cnt = core_pairs_of(proj, ps.core_of + bases[proj.src], pd.core_of + bases[proj.dst])
        for k, c, n in zip(a.tolist(), b.tolist(), cnt.tolist()):
            out[(k, c)] = out.get((k, c), 0) + n
    return out


def machine_size(n_units: int, per_unit: int, fixed=None) -> tuple:
    if fixed:
        return tuple(fixed)
    chips = max(1, -(-n_units // per_unit))
    w = max(1, math.ceil(math.sqrt(chips)))
    h = max(1, -(-chips // w))
    return (w, h)


def place(graph: HWGraph, fit: Fit, target, method: str = "hilbert", seed: int = 0) -> Placement:
    """Place the cores of ``fit`` (``method``: ``"hilbert"`` (retinotopic) or ``"sequential"``: cores in
    population order along the curve, or ``"random"``; the latter two for comparison)."""
    cores = list(fit.cores())
    n = len(cores)
    n_ext = fit.delay_extension_cores
    pops = [name for _, name, _ in cores] + ["delay_extension"] * n_ext
    total = n + n_ext
    if target.family == "dynapcnn":
        lc = np.array([fit.pops[p].layer_core if p in fit.pops else 0 for p in pops[:n]], np.int64)
        return Placement((1, 1), np.zeros(total, np.int64), lc, np.zeros((total, 2), np.int64), pops, "layers", 1, False)
    if target.family == "truenorth":
        gw, gh = target.core_grid
        chips = machine_size(total, gw * gh, target.machine)
        W, H = chips[0] * gw, chips[1] * gh
        per_cell = 1
    else:
        per_chip = target.cores_per_chip
        if target.family == "loihi":
            W, H = machine_size(total, per_chip, target.machine)
        else:
            W, H = machine_size(total, per_chip, target.machine)
        per_cell = per_chip
    curve = grid_curve(W, H)
    if curve.size * per_cell < total:
        raise ValueError(f"{total} cores do not fit a {W} x {H} machine of {target.name}")
    if method == "hilbert":
        pos = core_positions(graph, fit)
        order_bits = max(1, math.ceil(math.log2(max(W, H, 2))))
        side = 1 << order_bits
        gx = np.clip((pos[:, 1] * W).astype(np.int64), 0, W - 1)
        gy = np.clip((pos[:, 0] * H).astype(np.int64), 0, H - 1)
        # rank along the machine's own curve (cells outside the machine never occur)
        rank_of_cell = np.empty(W * H, np.int64)
        rank_of_cell[curve] = np.arange(curve.size)
        key = rank_of_cell[gx + gy * W].astype(np.float64)
        # within a cell, finer order by the continuous position (Hilbert on a finer grid)
        fx = np.clip((pos[:, 1] * side * 16).astype(np.int64), 0, side * 16 - 1)
        fy = np.clip((pos[:, 0] * side * 16).astype(np.int64), 0, side * 16 - 1)
        fine = _hilbert_xy2d(order_bits + 4, fx, fy).astype(np.float64)
        order = np.lexsort((np.arange(n), fine, key))
    elif method == "sequential":
        order = np.arange(n)
    elif method == "random":
        order = np.random.default_rng(seed).permutation(n)
    else:
        raise ValueError(f"placement method must be 'hilbert', 'sequential' or 'random', got {method!r}")
    # spread the cores over the curve: fill cells in curve order
    slots = np.repeat(curve, per_cell)[:total]
    core_cell = np.empty(total, np.int64)
    core_cell[order] = slots[:n]
    core_cell[n:] = slots[n:total]
    slot_in = np.empty(total, np.int64)
    slot_in[order] = np.arange(n) % per_cell
    slot_in[n:] = np.arange(n, total) % per_cell
    if target.family == "spinnaker":
        slot_in = slot_in + (target.monitor_cores or 0)   # core 0 is the monitor
    xy = np.stack([core_cell % W, core_cell // W], axis=1)
    used = int(np.unique(core_cell).size)
    return Placement((W, H), core_cell, slot_in, xy, pops, target.topology, used, target.topology == "hex_torus")


# ----------------------------------------------------------------------------------------------------
# distances

def hex_vector(dx: int, dy: int):
    """Shortest (x, y, z) with dx = x - z, dy = y - z on the hexagonal mesh (z along south-west)."""
    v = sorted((dx, dy, 0))
    med = v[1]
    return dx - med, dy - med, -med


def hex_torus_vector(dx: int, dy: int, w: int, h: int):
    """Shortest hexagonal vector on a w x h torus (tries the wrapped displacements)."""
    best = None
    for ddx in (dx, dx - w, dx + w):
        for ddy in (dy, dy - h, dy + h):
            x, y, z = hex_vector(ddx, ddy)
            length = abs(x) + abs(y) + abs(z)
            if best is None or length < best[0]:
                best = (length, (x, y, z))
    return best[1]


def hops(a_xy, b_xy, machine, topology, wrap=True) -> int:
    dx, dy = int(b_xy[0] - a_xy[0]), int(b_xy[1] - a_xy[1])
    if topology == "hex_torus":
        x, y, z = hex_torus_vector(dx, dy, *machine) if wrap else hex_vector(dx, dy)
        return abs(x) + abs(y) + abs(z)
    return abs(dx) + abs(dy)


def hop_traffic(graph: HWGraph, fit: Fit, placement: Placement, rates=None) -> float:
    """Sum over (source core, destination core) pairs of the source's spike rate x hops between their chips
    (a unicast estimate of link traffic; multicast trees share links and carry less)."""
    from .partition import fit_core_bases
    bases = fit_core_bases(fit)
    total = 0.0
    for proj in graph.projections:
        ps, pd = fit.pops[proj.src], fit.pops[proj.dst]
        if ps.n_cores == 0 or pd.n_cores == 0:
            continue
        s, d, _, _ = synapses(proj)
        a = ps.core_of[s] + bases[proj.src]
        b = pd.core_of[d] + bases[proj.dst]
        r = np.ones(graph.populations[proj.src].size) if not rates or proj.src not in rates else \
            np.asarray(rates[proj.src], np.float64)
        m = int(b.max()) + 1
        key = np.unique(s * m + b)
        src, dcore = key // m, key % m
        score = r[src]
        ac = ps.core_of[src] + bases[proj.src]
        pairs, inv = np.unique(ac * m + dcore, return_inverse=True)
        rate = np.bincount(inv, weights=score)
        for pr, rt in zip(pairs.tolist(), rate.tolist()):
            ca, cb = pr // m, pr % m
            total += rt * hops(placement.core_xy[ca], placement.core_xy[cb], placement.machine, placement.topology,
                               placement.wrap)
    return total
