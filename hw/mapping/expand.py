"""Stage 1, expand: a ``snn.Network`` (or a NIR graph) -> populations and projections.

A *population* is a neuron node of the network (or the input); a *projection* is every path of
stateless nodes from one population to another: the synapses it makes, their weights and their delay
in network steps (each ``Delay`` node adds its steps, a recurrent edge one step). Structure is kept:

=============  ============================================================================================
kind           what it holds
=============  ============================================================================================
``conv``       a 2-D convolution (``weight [out, in/groups, kh, kw]``, stride, padding, dilation, groups);
               a ``SumPool2d`` is a depthwise convolution of ones; a pooling after a convolution is folded
               into it (exact when the pooling has no padding)
``dense``      a weight matrix ``[n_dst, n_src]`` (``Linear``), with optional per-synapse delays
``one_to_one`` an edge through ``Flatten`` / ``Delay`` only: neuron i -> neuron i, weight 1
``pool_dense`` ``Linear . Flatten . SumPool2d`` kept factorised: synapse (s -> j) has weight
               ``W[j, pool(s)]`` (the matrix ``W @ P`` is never formed)
=============  ============================================================================================

``Flatten`` is free (C-order flat indices do not change). A bias of a Linear/Conv2d is a constant current
into the population (``Population.bias``), computed by running the path on a zero input as the engines do.
Synapses are produced on demand (``synapses(proj)``, vectorised numpy per kernel tap), never stored.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SUPPORTED = ("lif", "if", "li")


class MappingError(ValueError):
    """A network cannot be mapped onto a target: the message names the limit, the layer and the numbers."""


@dataclass
class Population:
    name: str
    kind: str                      # "input", "lif", "if", "li"
    shape: tuple
    params: dict = field(default_factory=dict)   # float64 flat per-neuron arrays
    bias: np.ndarray | None = None  # constant current per neuron (float64) or None
    reset: str = "value"
    refractory_steps: int = 0
    record: bool = False           # feeds an Output

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    @property
    def spatial(self) -> bool:
        return len(self.shape) == 3

    @property
    def spiking(self) -> bool:
        return self.kind != "li"


@dataclass
class Projection:
    name: str
    src: str
    dst: str
    kind: str                      # "conv", "dense", "pool_dense", "one_to_one"
    weight: np.ndarray             # float64
    delay: int = 0                 # network steps (uniform part)
    syn_delay: np.ndarray | None = None   # dense only: per-synapse extra steps [n_dst, n_src]
    in_shape: tuple = ()
    out_shape: tuple = ()
    stride: tuple = (1, 1)
    padding: tuple = (0, 0)
    dilation: tuple = (1, 1)
    groups: int = 1
    pool: tuple | None = None      # pool_dense: (kernel, stride, padding) of the SumPool2d
    pool_shape: tuple | None = None  # pool_dense: shape after pooling
    path: tuple = ()

    @property
    def n_src(self) -> int:
        return int(np.prod(self.in_shape))

    @property
    def n_dst(self) -> int:
        return int(np.prod(self.out_shape))

    @property
    def min_delay(self) -> int:
        return self.delay + (int(self.syn_delay.min()) if self.syn_delay is not None and self.syn_delay.size else 0)

    @property
    def max_delay(self) -> int:
        return self.delay + (int(self.syn_delay.max()) if self.syn_delay is not None and self.syn_delay.size else 0)

    def n_synapses(self) -> int:
        """Synapses with a non-zero weight."""
        if self.kind == "dense":
            return int(np.count_nonzero(self.weight))
        if self.kind == "one_to_one":
            return self.n_src
        if self.kind == "pool_dense":
            pidx = _pool_index(self.in_shape, self.pool)
            per_pool = np.bincount(pidx[pidx >= 0], minlength=self.weight.shape[1])
            return int((per_pool * np.count_nonzero(self.weight, axis=0)).sum())
        # per kernel offset: non-zero taps x valid output rows x valid output columns (no arrays formed)
        w = self.weight
        _, H, W = self.in_shape
        _, Ho, Wo = self.out_shape
        (sy, sx), (py, px), (dy, dx) = self.stride, self.padding, self.dilation
        oy, ox = np.arange(Ho), np.arange(Wo)
        total = 0
        taps = np.count_nonzero(w, axis=(0, 1))
        for ky in range(w.shape[2]):
            iy = oy * sy - py + ky * dy
            ny = int(((iy >= 0) & (iy < H)).sum())
            for kx in range(w.shape[3]):
                if taps[ky, kx]:
                    ix = ox * sx - px + kx * dx
                    total += int(taps[ky, kx]) * ny * int(((ix >= 0) & (ix < W)).sum())
        return total


@dataclass
class HWGraph:
    """The expanded network: populations in topological order and the projections between them."""

    populations: dict
    projections: list
    dt: float
    outputs: dict                  # Output node name -> population name
    name: str = "network"

    def order(self) -> list[str]:
        return list(self.populations)

    def incoming(self, pop: str) -> list[Projection]:
        return [p for p in self.projections if p.dst == pop]

    def outgoing(self, pop: str) -> list[Projection]:
        return [p for p in self.projections if p.src == pop]

    @property
    def n_neurons(self) -> int:
        return sum(p.size for p in self.populations.values() if p.kind != "input")

    def n_synapses(self) -> int:
        return sum(p.n_synapses() for p in self.projections)


# ----------------------------------------------------------------------------------------------------
# building

def _neuron_population(name, node):
    from snn.neurons import IF, LI, LIF
    if isinstance(node, LIF) and type(node) is LIF:
        kind, names = "lif", ("tau", "threshold", "v_reset", "v_leak", "r")
    elif isinstance(node, IF):
        kind, names = "if", ("threshold", "v_reset", "r")
    elif isinstance(node, LI):
        kind, names = "li", ("tau", "v_leak", "r")
    else:
        raise MappingError(f"layer {name!r}: {type(node).__name__} neurons are not supported by the hardware "
                           f"mapping (supported: LIF, IF, LI)")
    params = {n: node.param(n) for n in names}
    return Population(name, kind, tuple(node.shape), params, None, getattr(node, "reset", "value"),
                      0, False)


def _op_of(node):
    from snn.layers import Conv2d, Flatten, Linear, SumPool2d
    if isinstance(node, Flatten):
        return None
    if isinstance(node, Linear):
        return ("dense", node)
    if isinstance(node, Conv2d):
        return ("conv", node)
    if isinstance(node, SumPool2d):
        return ("pool", node)
    raise MappingError(f"no hardware mapping for layer {type(node).__name__}")


def _conv_from_pool(pool, in_shape):
    c = in_shape[0]
    kh, kw = pool.kernel_size
    w = np.zeros((c, 1, kh, kw))
    w[:, 0] = 1.0
    return {"weight": w, "stride": tuple(pool.stride), "padding": tuple(pool.padding), "dilation": (1, 1),
            "groups": c, "bias": None}


def _compose_conv(a, b, name, in_shape=(0, 0, 0)):
    """b . a for two convolutions (b without padding); exact for linear maps."""
    if tuple(a["dilation"]) != (1, 1) or tuple(b["dilation"]) != (1, 1):
        raise MappingError(f"projection {name!r}: two convolutions in a row with dilation cannot be folded; put a "
                           "neuron population between them")
    if tuple(b["padding"]) != (0, 0):
        # zero padding of the intermediate map = zero padding of the input scaled by the first stride, exactly
        # when the first layer's windows tile its (padded) input without a remainder
        for i in range(2):
            span = in_shape[1 + i] + 2 * a["padding"][i] - a["weight"].shape[2 + i]
            if span % a["stride"][i] or a["weight"].shape[2 + i] != a["stride"][i] and b["padding"][i]:
                raise MappingError(f"projection {name!r}: a padded convolution after a convolution / pooling "
                                   "whose windows overlap or leave a remainder cannot be folded exactly; put a "
                                   "neuron population between them")
    wa, wb = a["weight"], b["weight"]
    ga, gb = a["groups"], b["groups"]
    # dense channel forms
    ca_out, ca_in = wa.shape[0], wa.shape[1] * ga
    cb_out = wb.shape[0]
    Wa = np.zeros((ca_out, ca_in) + wa.shape[2:])
    for g in range(ga):
        o0, i0 = g * (ca_out // ga), g * wa.shape[1]
        Wa[o0:o0 + ca_out // ga, i0:i0 + wa.shape[1]] = wa[o0:o0 + ca_out // ga]
    Wb = np.zeros((cb_out, ca_out) + wb.shape[2:])
    for g in range(gb):
        o0, i0 = g * (cb_out // gb), g * wb.shape[1]
        Wb[o0:o0 + cb_out // gb, i0:i0 + wb.shape[1]] = wb[o0:o0 + cb_out // gb]
    sa = a["stride"]
    kah, kaw = wa.shape[2:]
    kbh, kbw = wb.shape[2:]
    kh = (kbh - 1) * sa[0] + kah
    kw = (kbw - 1) * sa[1] + kaw
    K = np.zeros((cb_out, ca_in, kh, kw))
    for by in range(kbh):
        for bx in range(kbw):
            blk = np.einsum("om,mi...->oi...", Wb[:, :, by, bx], Wa)
            K[:, :, by * sa[0]:by * sa[0] + kah, bx * sa[1]:bx * sa[1] + kaw] += blk
    # keep groups when the composition is block-diagonal (depthwise pool after a grouped conv)
    groups = 1
    for g in (ga, gb):
        if g > 1 and cb_out % g == 0 and ca_in % g == 0:
            co_g, ci_g = cb_out // g, ca_in // g
            mask = np.zeros((cb_out, ca_in), bool)
            for q in range(g):
                mask[q * co_g:(q + 1) * co_g, q * ci_g:(q + 1) * ci_g] = True
            if not np.any(K[~mask]):
                groups = max(groups, g)
    if groups > 1:
        co_g, ci_g = cb_out // groups, ca_in // groups
        K = np.stack([K[q * co_g:(q + 1) * co_g, q * ci_g:(q + 1) * ci_g] for q in range(groups)]).reshape(
            cb_out, ci_g, kh, kw)
    pad = tuple(a["padding"][i] + b["padding"][i] * sa[i] for i in range(2))
    return {"weight": K, "stride": (sa[0] * b["stride"][0], sa[1] * b["stride"][1]),
            "padding": pad, "dilation": (1, 1), "groups": groups, "bias": None}


def _path_bias(ops_nodes, in_shape):
    """Constant output of the stateless chain on a zero input (the bias current it carries), or None."""
    import torch
    import torch.nn.functional as F

    from snn.layers import Conv2d, Flatten, Linear, SumPool2d
    if not any(getattr(n, "bias", None) is not None for n in ops_nodes):
        return None
    x = torch.zeros((1,) + tuple(in_shape), dtype=torch.float64)
    for n in ops_nodes:
        if isinstance(n, Linear):
            x = F.linear(x.reshape(1, -1), torch.as_tensor(n.weight, dtype=torch.float64),
                         None if n.bias is None else torch.as_tensor(n.bias, dtype=torch.float64))
        elif isinstance(n, Conv2d):
            x = F.conv2d(x, torch.as_tensor(n.weight, dtype=torch.float64),
                         None if n.bias is None else torch.as_tensor(n.bias, dtype=torch.float64),
                         n.stride, n.padding, n.dilation, n.groups)
        elif isinstance(n, SumPool2d):
            k = n.kernel_size
            x = F.avg_pool2d(x, k, n.stride, n.padding) * (k[0] * k[1])
        elif isinstance(n, Flatten):
            x = x.reshape(1, -1)
    out = x.reshape(-1).numpy().astype(np.float64)
    return out if np.any(out) else None


def _make_projection(name, src, dst, nodes, delay, in_shape, out_shape, dt):
    from snn.layers import Conv2d, Linear, SumPool2d

    ops = []
    shape = tuple(in_shape)
    for n in nodes:
        if isinstance(n, Conv2d):
            ops.append(("conv", {"weight": n.weight.astype(np.float64), "stride": tuple(n.stride),
                                 "padding": tuple(n.padding), "dilation": tuple(n.dilation), "groups": n.groups},
                        shape))
            shape = n.output_shape(shape)
        elif isinstance(n, SumPool2d):
            ops.append(("conv", _conv_from_pool(n, shape), shape))
            ops[-1][1]["pool_node"] = n
            shape = n.output_shape(shape)
        elif isinstance(n, Linear):
            ops.append(("dense", n, shape))
            shape = (n.out_features,)
        else:  # Flatten
            shape = n.output_shape(shape)
    common = dict(name=name, src=src, dst=dst, delay=int(delay), in_shape=tuple(in_shape),
                  out_shape=tuple(out_shape), path=tuple(getattr(n, "_hw_name", "") for n in nodes))
    if not ops:  # an edge (through Flatten / Delay only): one synapse of weight 1 per neuron
        return Projection(kind="one_to_one", weight=np.ones(1), **common)
    # fold: conv . conv -> conv
    folded = [ops[0]]
    for op in ops[1:]:
        prev = folded[-1]
        if prev[0] == "conv" and op[0] == "conv":
            folded[-1] = ("conv", _compose_conv(prev[1], op[1], name, prev[2]), prev[2])
        else:
            folded.append(op)
    kinds = [o[0] for o in folded]
    if kinds == ["conv"]:
        c = folded[0][1]
        return Projection(kind="conv", weight=np.asarray(c["weight"], np.float64), stride=tuple(c["stride"]),
                          padding=tuple(c["padding"]), dilation=tuple(c["dilation"]), groups=int(c["groups"]),
                          **common)
    if kinds == ["dense"]:
        lin = folded[0][1]
        syn = lin.delay_steps(dt) if lin.delay is not None else None
        return Projection(kind="dense", weight=lin.weight.astype(np.float64), syn_delay=syn, **common)
    if kinds == ["conv", "dense"]:
        c, lin = folded[0][1], folded[1][1]
        if lin.delay is not None:
            raise MappingError(f"projection {name!r}: per-synapse delays after a pooling are not supported")
        pool_node = c.get("pool_node")
        if pool_node is not None and tuple(c["padding"]) == (0, 0) and c["groups"] == in_shape[0]:
            return Projection(kind="pool_dense", weight=lin.weight.astype(np.float64),
                              pool=(tuple(pool_node.kernel_size), tuple(pool_node.stride), (0, 0)),
                              pool_shape=tuple(pool_node.output_shape(tuple(in_shape))), **common)
        # a general conv before a dense layer: materialise the (small) product
        n_mid = int(np.prod(pool_node.output_shape(tuple(in_shape)) if pool_node is not None else
                            _conv_out(in_shape, c)))
        if lin.weight.shape[0] * int(np.prod(in_shape)) > 20_000_000:
            raise MappingError(f"projection {name!r}: a Conv2d followed by a Linear with no neurons between "
                               "them is too large to fold; put a neuron population between them")
        tmp = Projection(kind="conv", weight=np.asarray(c["weight"], np.float64), stride=tuple(c["stride"]),
                         padding=tuple(c["padding"]), dilation=tuple(c["dilation"]), groups=int(c["groups"]),
                         name=name, src=src, dst=dst, in_shape=tuple(in_shape),
                         out_shape=tuple(_conv_out(in_shape, c)))
        M = np.zeros((n_mid, int(np.prod(in_shape))))
        s, d, w, _ = synapses(tmp)
        np.add.at(M, (d, s), w)
        return Projection(kind="dense", weight=lin.weight.astype(np.float64) @ M, **common)
    if kinds == ["dense", "dense"]:
        a, b = folded[0][1], folded[1][1]
        if a.delay is not None or b.delay is not None:
            raise MappingError(f"projection {name!r}: two Linear layers in a row with per-synapse delays")
        return Projection(kind="dense", weight=b.weight.astype(np.float64) @ a.weight.astype(np.float64), **common)
    raise MappingError(f"projection {name!r}: the chain {kinds} between {src!r} and {dst!r} has no hardware "
                       "form; put a neuron population between its layers")


def _conv_out(in_shape, c):
    w = c["weight"]
    out = [w.shape[0]]
    for i in range(2):
        n = (in_shape[1 + i] + 2 * c["padding"][i] - c["dilation"][i] * (w.shape[2 + i] - 1) - 1) // c["stride"][i] + 1
        out.append(n)
    return tuple(out)


def expand(net, dt: float | None = None) -> HWGraph:
    """Expand a ``snn.Network`` or a ``nir.NIRGraph`` (see the module docstring)."""
    import snn
    from snn.graph import Output
    from snn.layers import Delay, Layer
    from snn.neurons import Neuron

    if not isinstance(net, snn.Network):
        try:
            import nir
        except ImportError:  # pragma: no cover
            nir = None
        if nir is not None and isinstance(net, nir.NIRGraph):
            net = snn.from_nir(net, dt=dt)
        else:
            raise TypeError(f"expand needs an snn.Network or a nir.NIRGraph, got {type(net).__name__}")
    dt = net.dt if dt is None else dt
    if dt is None:
        raise MappingError("the network has no time step (net.dt); give dt=")
    shapes = net.validate()
    order = net.order()
    pops: dict[str, Population] = {"input": Population("input", "input", tuple(net.input_shape))}
    for name in order:
        node = net.nodes[name]
        if isinstance(node, Neuron):
            p = _neuron_population(name, node)
            p.refractory_steps = node.refractory_steps(dt)
            pops[name] = p
    for name, node in net.nodes.items():
        if isinstance(node, Layer):
            node._hw_name = name
    projections: list[Projection] = []
    outputs: dict[str, str] = {}
    # walk every path: population -> stateless nodes -> population / output
    for src in pops:
        stack = [(src, [], 0, tuple(shapes[src]))]
        while stack:
            at, nodes, delay, _shape = stack.pop()
            for e in net.out_edges(at):
                d = delay + (1 if e.recurrent else 0)
                node = net.nodes[e.dst]
                if isinstance(node, Output):
                    if nodes:
                        raise MappingError(f"output {e.dst!r} is fed through layers {[n._hw_name for n in nodes]} "
                                           "without neurons; end the network on a neuron population")
                    pops[src].record = True
                    outputs[e.dst] = src
                elif isinstance(node, Neuron):
                    label = "->".join([src] + [n._hw_name for n in nodes] + [e.dst]) + (" (rec)" if e.recurrent else "")
                    proj = _make_projection(label, src, e.dst, nodes, d, shapes[src], shapes[e.dst], dt)
                    if nodes:
                        b = _path_bias(nodes, shapes[src])
                        if b is not None:
                            dst = pops[e.dst]
                            dst.bias = b if dst.bias is None else dst.bias + b
                    projections.append(proj)
                elif isinstance(node, Delay):
                    steps = np.unique(np.broadcast_to(node.steps_at(dt), shapes[e.dst]))
                    if steps.size != 1:
                        raise MappingError(f"layer {e.dst!r}: element-wise different Delay values are not "
                                           "supported by the hardware mapping (use one delay per Delay node)")
                    stack.append((e.dst, nodes, d + int(steps[0]), tuple(shapes[e.dst])))
                else:
                    stack.append((e.dst, nodes + [node], d, tuple(shapes[e.dst])))
    for name, node in net.nodes.items():
        if isinstance(node, Layer) and hasattr(node, "_hw_name"):
            del node._hw_name
    for p in projections:
        p.path = tuple(x for x in p.path if x)
    return HWGraph(pops, projections, float(dt), outputs)


# ----------------------------------------------------------------------------------------------------
# synapses on demand

def _conv_taps(proj: Projection, count=False):
    """(co, ci (global input channel), ky, kx, w, n_valid) for every non-zero kernel tap."""
    w = proj.weight
    cout, cin_g, kh, kw = w.shape
    g = proj.groups
    co_g = cout // g
    _, H, W = proj.in_shape
    _, Ho, Wo = proj.out_shape
    (sy, sx), (py, px), (dy, dx) = proj.stride, proj.padding, proj.dilation
    co, ci, ky, kx = np.nonzero(w)
    for a, b, c, d in zip(co.tolist(), ci.tolist(), ky.tolist(), kx.tolist()):
        cig = (a // co_g) * cin_g + b
        n = None
        if count:
            oy = np.arange(Ho) * sy - py + c * dy
            ox = np.arange(Wo) * sx - px + d * dx
            n = int(((oy >= 0) & (oy < H)).sum() * ((ox >= 0) & (ox < W)).sum())
        yield a, cig, c, d, float(w[a, b, c, d]), n


def per_synapse(proj: Projection, values: np.ndarray, s: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``values`` (an array shaped like the projection's weights: its quantised weights, TrueNorth axon
    types, ...) read at each synapse ``s -> d`` of :func:`synapses`: for a convolution, the tap that links
    them."""
    if proj.kind == "one_to_one":
        return values.reshape(-1)[d]
    if proj.kind == "dense":
        return values[d, s]
    if proj.kind == "pool_dense":
        return values[d, _pool_index(proj.in_shape, proj.pool)[s]]
    cout, cin_g, _, _ = proj.weight.shape
    _, H, W = proj.in_shape
    _, Ho, Wo = proj.out_shape
    co = d // (Ho * Wo)
    oy = (d // Wo) % Ho
    ox = d % Wo
    ci = s // (H * W)
    iy = (s // W) % H
    ix = s % W
    ky = (iy - oy * proj.stride[0] + proj.padding[0]) // proj.dilation[0]
    kx = (ix - ox * proj.stride[1] + proj.padding[1]) // proj.dilation[1]
    return values[co, ci - (co // (cout // proj.groups)) * cin_g, ky, kx]


def _pool_index(in_shape, pool):
    """Pooled flat index of every pre-pool neuron (-1: outside every window). Needs stride == kernel."""
    (kh, kw), (sh, sw), _ = pool
    C, H, W = in_shape
    Ho, Wo = (H - kh) // sh + 1, (W - kw) // sw + 1
    if (kh, kw) != (sh, sw):
        raise MappingError(f"pooling with stride {pool[1]} != kernel {pool[0]} before a dense layer is not supported")
    y = np.arange(H) // kh
    x = np.arange(W) // kw
    vy = y < Ho
    vx = x < Wo
    idx = (np.arange(C)[:, None, None] * Ho + y[None, :, None]) * Wo + x[None, None, :]
    ok = vy[None, :, None] & vx[None, None, :]
    return np.where(ok, idx, -1).reshape(-1)


def _conv_groups(proj: Projection):
    """Per kernel offset (ky, kx): the synapses of all its non-zero taps over all valid output positions,
    as arrays ``dst [taps, positions]``, ``src [taps, positions]`` and ``w [taps]`` (vectorised)."""
    w = proj.weight
    cout, cin_g, kh, kw = w.shape
    co_g = cout // proj.groups
    _, H, W = proj.in_shape
    _, Ho, Wo = proj.out_shape
    (sy, sx), (py, px), (dy, dx) = proj.stride, proj.padding, proj.dilation
    oy_all, ox_all = np.arange(Ho), np.arange(Wo)
    for ky in range(kh):
        iy = oy_all * sy - py + ky * dy
        vy = (iy >= 0) & (iy < H)
        if not vy.any():
            continue
        for kx in range(kw):
            co, ci = np.nonzero(w[:, :, ky, kx])
            if not co.size:
                continue
            ix = ox_all * sx - px + kx * dx
            vx = (ix >= 0) & (ix < W)
            if not vx.any():
                continue
            pos_out = (oy_all[vy][:, None] * Wo + ox_all[vx][None, :]).reshape(-1)
            pos_in = (iy[vy][:, None] * W + ix[vx][None, :]).reshape(-1)
            cig = (co // co_g) * cin_g + ci
            yield (co[:, None] * (Ho * Wo) + pos_out[None, :], cig[:, None] * (H * W) + pos_in[None, :],
                   w[co, ci, ky, kx].astype(np.float64))


_CACHE: dict | None = None


class caching:
    """``with caching(): ...`` keeps each projection's synapse arrays for the stages run inside (the
    mapping pipeline asks for them several times); off by default to bound memory."""

    def __enter__(self):
        global _CACHE
        self._outer = _CACHE
        if _CACHE is None:
            _CACHE = {}
        return self

    def __exit__(self, *exc):
        global _CACHE
        _CACHE = self._outer
        return False


def cache_get(key):
    return None if _CACHE is None else _CACHE.get(key)


def cache_put(key, value):
    if _CACHE is not None:
        _CACHE[key] = value
    return value


def synapses(proj: Projection, dst_mask: np.ndarray | None = None):
    """All non-zero synapses of a projection: (src, dst, weight, delay) flat arrays (int64, int64, float64,
    int64). ``dst_mask`` (bool per destination neuron) keeps only the synapses onto those neurons."""
    if dst_mask is None and _CACHE is not None:
        hit = _CACHE.get(("syn", id(proj)))
        if hit is None:
            hit = _CACHE[("syn", id(proj))] = _synapses(proj, None)
        return hit
    return _synapses(proj, dst_mask)


def _synapses(proj: Projection, dst_mask: np.ndarray | None = None):
    if proj.kind == "one_to_one":
        d = s = np.arange(proj.n_src, dtype=np.int64)
        w = np.ones(proj.n_src)
        dl = np.full(d.shape, proj.delay, np.int64)
    elif proj.kind == "dense":
        W = proj.weight
        d, s = np.nonzero(W)
        w = W[d, s]
        dl = np.full(d.shape, proj.delay, np.int64) if proj.syn_delay is None else proj.delay + proj.syn_delay[d, s]
    elif proj.kind == "pool_dense":
        pidx = _pool_index(proj.in_shape, proj.pool)
        src = np.nonzero(pidx >= 0)[0]
        W = proj.weight
        rows = np.arange(W.shape[0]) if dst_mask is None else np.nonzero(dst_mask)[0]
        sub = W[rows][:, pidx[src]]
        r, c = np.nonzero(sub)
        d, s, w = rows[r], src[c], sub[r, c]
        dl = np.full(d.shape, proj.delay, np.int64)
    else:
        parts_s, parts_d, parts_w = [], [], []
        for dst, src, wv in _conv_groups(proj):
            parts_d.append(dst.reshape(-1))
            parts_s.append(src.reshape(-1))
            parts_w.append(np.broadcast_to(wv[:, None], dst.shape).reshape(-1))
        if parts_d:
            d, s, w = np.concatenate(parts_d), np.concatenate(parts_s), np.concatenate(parts_w)
        else:
            d = s = np.zeros(0, np.int64)
            w = np.zeros(0)
        dl = np.full(d.shape, proj.delay, np.int64)
    d = d.astype(np.int64)
    s = s.astype(np.int64)
    if dst_mask is not None and proj.kind != "pool_dense":
        keep = dst_mask[d]
        s, d, w, dl = s[keep], d[keep], w[keep], dl[keep]
    return s, d, np.asarray(w, np.float64), dl.astype(np.int64)


_PAIRS: dict = {}


def core_pairs_of(proj: Projection, src_core: np.ndarray, dst_core: np.ndarray):
    """(source core, destination core, synapses) arrays of a projection for given neuron -> core maps,
    without forming all synapses at once (per kernel offset for convolutions; analytically for
    ``pool_dense``). Results are memoised on (projection, core maps)."""
    import hashlib
    key = (id(proj), hashlib.blake2b(src_core.tobytes() + b"|" + dst_core.tobytes(), digest_size=16).digest())
    hit = _PAIRS.get(key)
    if hit is not None and hit[0] is proj:
        return hit[1]
    out = _core_pairs(proj, src_core, dst_core)
    if len(_PAIRS) > 256:
        _PAIRS.clear()
    _PAIRS[key] = (proj, out)
    return out


def _core_pairs(proj, src_core, dst_core):
    if proj.kind == "pool_dense":
        pidx = _pool_index(proj.in_shape, proj.pool)
        cov = pidx >= 0
        n_pool = proj.weight.shape[1]
        m_d = int(dst_core.max()) + 1
        # covered source neurons per (source core, pooled index)
        uk, ucnt = np.unique(src_core[cov] * n_pool + pidx[cov], return_counts=True)
        uc, up = uk // n_pool, uk % n_pool
        # non-zero weights per (destination core, pooled index)
        nz = (proj.weight != 0).astype(np.float64)
        per_dst = np.zeros((m_d, n_pool))
        order = np.argsort(dst_core, kind="stable")
        bounds = np.searchsorted(dst_core[order], np.arange(m_d + 1))
        for dc in range(m_d):
            rows = order[bounds[dc]:bounds[dc + 1]]
            if rows.size:
                per_dst[dc] = nz[rows].sum(0)
        starts = np.r_[0, np.nonzero(np.diff(uc))[0] + 1]
        src_ids = uc[starts]
        out_a, out_b, out_c = [], [], []
        for d0 in range(0, m_d, 32):
            blk = per_dst[d0:d0 + 32][:, up].T * ucnt[:, None]       # [pairs, <=32]
            tot = np.add.reduceat(blk, starts, axis=0)               # [source cores, <=32]
            a, b = np.nonzero(tot)
            out_a.append(src_ids[a])
            out_b.append(b + d0)
            out_c.append(np.rint(tot[a, b]).astype(np.int64))
        return np.concatenate(out_a), np.concatenate(out_b), np.concatenate(out_c)
    if proj.kind == "conv":
        m = int(dst_core.max()) + 1
        keys, cnts = [], []
        for dst, src, _ in _conv_groups(proj):
            k, c = np.unique(src_core[src.reshape(-1)] * m + dst_core[dst.reshape(-1)], return_counts=True)
            keys.append(k)
            cnts.append(c)
        if not keys:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
        k = np.concatenate(keys)
        c = np.concatenate(cnts)
        uk, inv = np.unique(k, return_inverse=True)
        tot = np.bincount(inv, weights=c).astype(np.int64)
        return uk // m, uk % m, tot
    s, d, _, _ = synapses(proj)
    m = int(dst_core.max()) + 1 if d.size else 1
    uk, c = np.unique(src_core[s] * m + dst_core[d], return_counts=True)
    return uk // m, uk % m, c


def dst_counts(proj: Projection) -> np.ndarray:
    """Synapses onto every destination neuron (without forming all synapses at once)."""
    if proj.kind == "pool_dense":
        pidx = _pool_index(proj.in_shape, proj.pool)
        per_pool = np.bincount(pidx[pidx >= 0], minlength=proj.weight.shape[1])
        return ((proj.weight != 0) * per_pool[None, :]).sum(1).astype(np.int64)
    if proj.kind == "conv":
        out = np.zeros(proj.n_dst, np.int64)
        for dst, _, _ in _conv_groups(proj):
            out += np.bincount(dst.reshape(-1), minlength=proj.n_dst)
        return out
    _, d, _, _ = synapses(proj)
    return np.bincount(d, minlength=proj.n_dst)
