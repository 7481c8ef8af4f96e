"""A spiking direction- and speed-selective flow network (time-difference encoders), its event-driven
kernel and its population read-out.

The network (``build_network``) is made of the framework's own layers only (Conv2d, Delay, IF) and every
reset is to a value, so it saves, exports to plain NIR and maps to hardware like any other. For each pixel,
polarity and neighbour ``k`` (an offset ``delta_k`` in the ``N x N`` window, ``N^2 - 1`` directions and
distances) it answers, at each event of the pixel, "how long ago did neighbour ``k`` last fire?", as one
of ``S`` time bands ``(D_s, D_{s+1}]`` - a time-difference encoder (TDE) tuned to the direction of
``delta_k`` and to the speeds ``|delta_k| / D_{s+1} .. |delta_k| / D_s``:

    relay (IF)     one spike per pixel, polarity and time step (dt = 1 us) with an event.
    latch (IF)     per (polarity, neighbour k, band edge D_s, s = 1..S), threshold gate - 1/2, reset to 0:
                   a *counter* of the neighbour's events of the last D_s: -1 from each spike of k (one step
                   late), +1 from the same spike delayed by D_s + one step (Delay in seconds), so its
                   membrane is minus the number of k's spikes in (t - D_s - dt, t - dt]. The centre's own
                   spike adds the gate: the latch fires exactly when the count is 0 ("k has not fired
                   within D_s"), and then the reset to 0 is the count itself, so nothing is lost. The gate is
                   taken back one step later (relay -> 1x1 conv -gate -> Delay 1 step), and a latch that
                   fired gets it back (latch -> 1x1 conv +gate, recurrent), as in the spiking corner network.
    band (IF)      per (polarity, k, band s = 0..S-1), threshold 1/2: +1 from latch (k, D_s) (band 0: from the
                   centre's relay), -1 from latch (k, D_{s+1}): fires at the centre's event
                   exactly when D_s < t - t_k <= D_{s+1}, t_k being k's last event before this time step.
                   These are the direction- and speed-selective units: ``N^2 - 1`` directions x ``S`` bands.

The TDEs come at two scales (``scales``, default 1 and 2 px): the ``N x N`` window and the same window
with 2 px between its points (``N = 7``: 48 neighbours each, 88 distinct, reaching 6 px; 16 directions).

The population read-out (in the kernel, per event) turns the band units that fired at an event into a flow
vector: each active unit (k, s) says "the edge reached me about c_s = sqrt(D_s D_{s+1}) after it reached
delta_k", i.e. a point (delta_k, -c_s) of the local time surface. Per scale, of its units the newer half
(smallest bands) is kept; a plane ``t = a x + b y + c`` through the event is chosen by RANSAC (seeded, as in
``planefit``) and refitted by least squares on the units within ``mu`` of it; fewer than ``min_units``
agreeing units: no flow. The event gets a flow only where every coarser scale's gradient lies within
``agree`` times the finest one's of it (a multi-scale consensus); the finest scale's gradient is used.
Why two scales: on a smooth (band-limited) texture each pixel fires when the intensity crosses its own
reference levels, and over a region where the gradient is nearly uniform neighbouring pixels fire almost
together whatever the motion - the 1-px time surface is too flat (the speed comes out ~1.3x too high, with a
long tail), while on sharp edges both scales see the same plane. The region read-out then averages the time
gradients decoded in the 3 x 3 neighbourhood (same polarity) within ``pool_lifetimes`` lifetimes:
``v = g / |g|^2``, lifetime ``|g|``. ``scales=(1,)`` is the single-scale network.

``SpikingFlow`` is the network's event-driven evaluation as one numba kernel: per event it reads, for
each neighbour, the time of its last relay spike before the event's step (which is all the latches hold:
their counts answer "none within D_s") and finds its band by comparing with the thresholds, then decodes
(the coarser scales' own neighbours only once the finest scale has given a plane); no fan-out through the
2 x K x S latch synapses. The framework's generic ``EventEngine`` runs the
same network to the same band spikes (tested), so does the network after a plain NIR round trip.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numba
import numpy as np

from ._planes import fit_plane, inlier_band, keep_newest, mark_inliers_and_origin, new_rng_state, ransac_through_origin
from .base import NEVER, FlowEstimator

NO_BAND = -1


def default_thresholds(first_us: int = 200, last_us: int = 100_000, bands: int = 64) -> tuple:
    """``(D_1, .., D_S)`` in whole microseconds, log-spaced from ``first_us`` to ``last_us`` (``D_0 = 0``)."""
    d = np.unique(np.round(np.geomspace(first_us, last_us, bands)).astype(np.int64))
    return tuple(int(v) for v in d)


@dataclass(frozen=True)
class SpikingFlowParams:
    """Parameters of the spiking flow network and its read-out (docs/flow.md shows what they do).

    n: window side (odd): the TDEs look at the ``n^2 - 1`` neighbours of each scale. scales: the windows'
    spacings (px, increasing; the union of their neighbours is the network's). agree: the multi-scale
    consensus, relative gradient difference. thresholds_us: ``D_1 < .. < D_S``,
    whole microseconds; band 0 is ``(0, D_1]``, band s ``(D_s, D_{s+1}]``; neighbours older than ``D_S``
    give nothing. dt: the network's time step (s; gate cancel / restore one step later). gate: the centre
    event's weight on the latches. Read-out: keep (the newest ``keep`` units; default ``n^2 // 2``), mu (us:
    RANSAC inlier distance; at least mu_rel times the kept units' mean time), min_units (agreeing units, the event included, for a flow), iterations
    (RANSAC draws), pool_lifetimes (region read-out: the 3 x 3 neighbourhood's estimates younger than this
    many lifetimes are averaged; 0: per-event read-out), max_speed (px/s), seed.
    """

    n: int = 7
    scales: tuple = (1, 2)
    agree: float = 0.3
    thresholds_us: tuple = field(default_factory=default_thresholds)
    dt: float = 1e-6
    gate: float = 1.0
    keep: int | None = None
    mu: float = 1000.0
    mu_rel: float = 0.2
    min_units: int | None = None
    iterations: int = 8
    pool_lifetimes: float = 2.0
    max_speed: float = 10_000.0
    seed: int = 0

    def __post_init__(self):
        d = tuple(int(v) for v in self.thresholds_us)
        object.__setattr__(self, "thresholds_us", d)
        if self.n < 3 or self.n % 2 == 0:
            raise ValueError(f"window side n must be odd and >= 3, not {self.n}")
        sc = tuple(int(v) for v in self.scales)
        object.__setattr__(self, "scales", sc)
        if not sc or any(v < 1 for v in sc) or any(b <= a for a, b in zip(sc, sc[1:])):
            raise ValueError(f"scales: increasing whole pixel spacings >= 1, not {self.scales}")
        if not self.agree > 0:
            raise ValueError(f"agree must be > 0, not {self.agree}")
        if len(d) < 3 or d[0] < 1 or any(b <= a for a, b in zip(d, d[1:])):
            raise ValueError("thresholds_us: at least 3 increasing whole microseconds >= 1 (3 speed bands)")
        if abs(self.dt - 1e-6) > 1e-12:
            raise ValueError("dt must be 1e-6 s (the event timestamps' resolution)")
        if not (self.gate > 0.5 and self.mu > 0 and self.mu_rel >= 0 and self.iterations >= 1 and self.pool_lifetimes >= 0
                and self.max_speed > 0):
            raise ValueError(f"bad spiking flow parameters {self}")

    def as_dict(self):
        return asdict(self)

    @property
    def n_bands(self) -> int:
        return len(self.thresholds_us)

    @property
    def reach(self) -> int:
        """How far (px, along x or y) the farthest neighbour is: ``max(scales) * (n // 2)``."""
        return self.scales[-1] * (self.n // 2)

    def offsets(self) -> np.ndarray:
        """The TDEs' neighbours (K, 2), raster order: the union of the scales' windows."""
        return window_offsets(self.n, self.scales)[0]

    @property
    def keep_units(self) -> int:
        return self.keep if self.keep is not None else self.n * self.n // 2

    @property
    def min_agree(self) -> int:
        return self.min_units if self.min_units is not None else int(math.ceil(self.n * self.n / 4))

    def band_edges_us(self) -> np.ndarray:
        """``D_0 = 0, D_1, .., D_S`` (int64 us)."""
        return np.array((0,) + self.thresholds_us, np.int64)

    def band_centres_us(self) -> np.ndarray:
        """The read-out's time for each band: ``D_1 / 2`` for band 0, ``sqrt(D_s D_{s+1})`` above."""
        d = self.band_edges_us().astype(np.float64)
        c = np.sqrt(d[:-1] * d[1:])
        c[0] = d[1] / 2
        return c


def neighbour_offsets(n: int, spacing: int = 1) -> np.ndarray:
    """(K, 2) int64 offsets (dx, dy) of the window's neighbours, raster order, centre excluded: the
    ``n x n`` grid with ``spacing`` px between its points."""
    r = n // 2
    return spacing * np.array([(dx, dy) for dy in range(-r, r + 1) for dx in range(-r, r + 1) if dx or dy],
                              np.int64)


def window_offsets(n: int, scales=(1,)):
    """``(offsets (K, 2), member (K, len(scales)) bool)``: the union of the ``n x n`` windows of spacing
    ``scales`` (raster order, each neighbour once) and which scale's window each neighbour is in."""
    sets = [{tuple(v) for v in neighbour_offsets(n, d).tolist()} for d in scales]
    union = sorted(set().union(*sets), key=lambda v: (v[1], v[0]))
    offs = np.array(union, np.int64).reshape(-1, 2)
    member = np.array([[tuple(v) in st for st in sets] for v in union], np.bool_).reshape(-1, len(scales))
    return offs, member


def band_units(n: int, n_bands: int):
    """The band population's channels, per polarity: (neighbour index k, band s), k-major."""
    return [(k, s) for k in range(n * n - 1) for s in range(n_bands)]


def build_network(width: int, height: int, params: SpikingFlowParams = SpikingFlowParams()):
    """The flow network for a ``width`` x ``height`` sensor: input (2, H, W) event counts (channel =
    polarity), output the band units (2 (n^2 - 1) S, H, W): channel ``pol * K * S + k * S + s``."""
    import snn

    offs = params.offsets()
    K, S = len(offs), params.n_bands
    r = params.reach
    side = 2 * r + 1
    g = np.float32(params.gate)
    # per polarity: latch channel k * S + j counts neighbour k's spikes of the last D_{j+1} (j = 0..S-1);
    # band channel k * S + s is band s of neighbour k
    n_ch = K * S
    w_count = np.zeros((n_ch, 1, side, side), np.float32)
    w_expire = np.zeros((n_ch, 1, side, side), np.float32)
    for k, (dx, dy) in enumerate(offs):
        w_count[k * S:(k + 1) * S, 0, dy + r, dx + r] = -1.0
        w_expire[k * S:(k + 1) * S, 0, dy + r, dx + r] = 1.0
    expire_s = np.tile(np.array(params.thresholds_us, np.float64) * 1e-6, 2 * K)[:, None, None]  # (2KS, 1, 1)
    w_band = np.zeros((n_ch, S, 1, 1), np.float32)       # groups = 2K: one neighbour's S latches -> S bands
    for s in range(S):
        if s >= 1:
            w_band[s::S, s - 1, 0, 0] = 1.0              # age > D_s
        w_band[s::S, s, 0, 0] = -1.0                     # not age > D_{s+1}
    w_band0 = np.zeros((2 * n_ch, 1, 1, 1), np.float32)  # band 0: the centre's own spike stands for "age > 0"
    w_band0[0::S] = 1.0
    ones = np.ones((2 * n_ch, 1, 1, 1), np.float32)

    net = snn.Network(input_shape=(2, height, width), dt=params.dt)
    net.add("relay", snn.IF(threshold=0.5, reset="value"))
    net.add("late", snn.Delay(steps=1))                   # a neighbour's spike counts from the next step on
    net.add("count_conv", snn.Conv2d(weight=np.concatenate([w_count, w_count]), padding=r, groups=2, bias=False))
    net.add("expire_conv", snn.Conv2d(weight=np.concatenate([w_expire, w_expire]), padding=r, groups=2, bias=False))
    net.add("expire", snn.Delay(seconds=expire_s))        # ... and stops counting D later
    net.add("gate_conv", snn.Conv2d(weight=g * ones, groups=2, bias=False))
    net.add("gate_cancel", snn.Conv2d(weight=-g * ones, groups=2, bias=False))
    net.add("next_step", snn.Delay(steps=1))
    net.add("latch", snn.IF(threshold=params.gate - 0.5, v_reset=0.0, reset="value"))
    net.add("gate_restore", snn.Conv2d(weight=g * ones, groups=2 * n_ch, bias=False))
    net.add("band_conv", snn.Conv2d(weight=np.concatenate([w_band, w_band]), groups=2 * K, bias=False))
    net.add("band0_conv", snn.Conv2d(weight=w_band0, groups=2, bias=False))
    net.add("band", snn.IF(threshold=0.5, reset="value"))
    for a, b in (("input", "relay"), ("relay", "late"), ("late", "count_conv"), ("count_conv", "latch"),
                 ("late", "expire_conv"), ("expire_conv", "expire"), ("expire", "latch"),
                 ("relay", "gate_conv"), ("gate_conv", "latch"),
                 ("relay", "gate_cancel"), ("gate_cancel", "next_step"), ("next_step", "latch"),
                 ("latch", "band_conv"), ("band_conv", "band"), ("relay", "band0_conv"), ("band0_conv", "band"),
                 ("band", "output")):
        net.connect(a, b)
    net.connect("latch", "gate_restore")
    net.connect("gate_restore", "latch", recurrent=True)
    return net


# ---------------------------------------------------------------------------------------------------
# event-driven evaluation. Per pixel and polarity: ``newest`` = time of its last relay spike, ``before``
# = the one before (a neighbour's time as the latches see it at step t is newest, or before when newest
# is t itself: the count path is one step late).

def band_table(edges: np.ndarray) -> np.ndarray:
    """int8 lookup ``table[age]`` = the band s with ``edges[s] < age <= edges[s + 1]`` for whole-us ages
    1 .. edges[-1] (``table[0]``: NO_BAND); ages beyond the table have no band."""
    ages = np.arange(int(edges[-1]) + 1)
    tab = (np.searchsorted(edges, ages, side="left") - 1).astype(np.int8)
    tab[0] = NO_BAND
    return tab


@numba.njit(cache=True, inline="always")
def pooled_gradient(grad, grad_t, pol, ex, ey, te, horizon):
    """The region read-out: the mean of the gradients decoded in the 3 x 3 neighbourhood of (ex, ey) on
    polarity ``pol`` within ``horizon`` us of ``te`` (the event's own, just stored, included)."""
    h, w = grad.shape[1], grad.shape[2]
    sa = sb = 0.0
    cnt = 0
    for dy in range(-1, 2):
        yy = ey + dy
        if yy < 0 or yy >= h:
            continue
        for dx in range(-1, 2):
            xx = ex + dx
            if xx < 0 or xx >= w:
                continue
            if math.isfinite(grad[pol, yy, xx, 0]) and te - grad_t[pol, yy, xx] <= horizon:
                sa += grad[pol, yy, xx, 0]
                sb += grad[pol, yy, xx, 1]
                cnt += 1
    return sa / cnt, sb / cnt


@numba.njit(cache=True, inline="always")
def fit_units(n, keep, iterations, mu, mu_rel, min_units, rng, dxs, dys, dts, key, use, res):
    """The read-out of one scale from its ``n`` active units (offsets ``dxs, dys``, band times ``dts``, band
    indices ``key``): the plane through the event fitted by RANSAC on the newer half of the units, then least
    squares on the agreeing ones. Writes the gradient into ``res``; False where fewer than ``min_units``
    agree."""
    n = keep_newest(n, keep, dxs, dys, dts, key)
    mu_k = inlier_band(n, dts, mu, mu_rel)
    if not (n >= 2 and n + 1 >= min_units):
        return False
    best_in, ba, bb = ransac_through_origin(n, dxs, dys, dts, iterations, mu_k, rng, min_units)
    if best_in < min_units:
        return False
    mark_inliers_and_origin(n, dxs, dys, dts, ba, bb, mu_k, use)
    return fit_plane(n + 1, dxs, dys, dts, use, 0.0, 0.0, 0.0, res)


@numba.njit(cache=True, inline="always")
def scale_units(bj, offs, idx, centres, dxs, dys, dts, key):
    """The active units among a scale's neighbours ``idx`` (indices into ``offs``, raster order; ``bj``: each
    neighbour's band, NO_BAND where none fired) as points for ``fit_units``; returns their number."""
    n = 0
    for i in range(idx.shape[0]):
        j = idx[i]
        b = bj[j]
        if b != NO_BAND:
            dxs[n] = offs[j, 0]
            dys[n] = offs[j, 1]
            dts[n] = -centres[b]
            key[n] = b
            n += 1
    return n


@numba.njit(cache=True)
def spiking_flow_kernel(t, x, y, p, times, offs, scale_idx, coarse_only, table, centres, keep, iterations, mu, mu_rel, min_units,
                        agree, pool, min_gradient, grad, grad_t, rng, vx, vy, life, bands_out, record):
    """One chunk: TDE bands of every event (into ``bands_out[k, :]`` when ``record``), then the read-out
    (``fit_units`` for every scale; with several, a flow only where each coarser scale's gradient is
    within ``agree`` times the finest one's of it). State (updated in place): ``times`` (2, H, W, 2) per
    pixel the last relay time and the one before; ``grad`` (2, H, W, 2) the last decoded gradient per
    pixel (NaN: none) and ``grad_t`` its time; ``rng``. Returns the number of flows."""
    h, w = times.shape[1], times.shape[2]
    nk = offs.shape[0]
    n_scales = scale_idx.shape[0]
    reach = 0
    flat_off = np.empty(nk, np.int64)          # neighbour offsets in the flat times array (interior pixels)
    for j in range(nk):
        reach = max(reach, abs(offs[j, 0]), abs(offs[j, 1]))
        flat_off[j] = (offs[j, 1] * w + offs[j, 0]) * 2
    flat = times.reshape(-1)
    max_age = table.shape[0] - 1
    bj = np.empty(nk, np.int8)
    in_finest = np.zeros(nk, np.bool_)
    for i in range(scale_idx.shape[1]):
        in_finest[scale_idx[0, i]] = True
    dxs = np.empty(nk + 1)
    dys = np.empty(nk + 1)
    dts = np.empty(nk + 1)
    key = np.empty(nk + 1, np.int64)
    use = np.zeros(nk + 1, np.bool_)
    res = np.empty(3)
    n_flow = 0
    for k in range(t.shape[0]):
        te = t[k]
        ex = np.int64(x[k])
        ey = np.int64(y[k])
        pol = 1 if p[k] > 0 else 0
        if times[pol, ey, ex, 0] != te:       # the relay fires once per step
            times[pol, ey, ex, 1] = times[pol, ey, ex, 0]
            times[pol, ey, ex, 0] = te
        interior = reach <= ex < w - reach and reach <= ey < h - reach
        base = ((pol * h + ey) * w + ex) * 2
        n = 0
        for i in range(nk if record else scale_idx.shape[1]):   # the finest scale's bands (all when recording)
            j = i if record else scale_idx[0, i]
            b = NO_BAND
            if interior:                          # no bounds to check: one flat load
                q = base + flat_off[j]
                tq = flat[q]
                if tq == te:
                    tq = flat[q + 1]
            else:
                qx, qy = ex + offs[j, 0], ey + offs[j, 1]
                tq = NEVER
                if 0 <= qx < w and 0 <= qy < h:
                    tq = times[pol, qy, qx, 0]
                    if tq == te:
                        tq = times[pol, qy, qx, 1]
            age = te - tq
            if age <= max_age:
                b = table[age]
            bj[j] = b
            if record:
                bands_out[k, j] = b
            if b != NO_BAND and (not record or in_finest[j]):
                dxs[n] = offs[j, 0]
                dys[n] = offs[j, 1]
                dts[n] = -centres[b]
                key[n] = b
                n += 1
        # --- read-out: robust plane through the event on the band times, per scale
        if not fit_units(n, keep, iterations, mu, mu_rel, min_units, rng, dxs, dys, dts, key, use, res):
            continue
        ga, gb = res[0], res[1]
        g2 = ga * ga + gb * gb
        if not (g2 >= min_gradient * min_gradient and math.isfinite(g2)):
            continue                          # faster than max_speed (e.g. a burst of simultaneous events)
        if not record:                        # the coarser scales' own neighbours, only now
            for i in range(coarse_only.shape[0]):
                j = coarse_only[i]
                b = NO_BAND
                if interior:                          # no bounds to check: one flat load
                    q = base + flat_off[j]
                    tq = flat[q]
                    if tq == te:
                        tq = flat[q + 1]
                else:
                    qx, qy = ex + offs[j, 0], ey + offs[j, 1]
                    tq = NEVER
                    if 0 <= qx < w and 0 <= qy < h:
                        tq = times[pol, qy, qx, 0]
                        if tq == te:
                            tq = times[pol, qy, qx, 1]
                age = te - tq
                if age <= max_age:
                    b = table[age]
                bj[j] = b
        ok = True
        for s in range(1, n_scales):          # the coarser scales must agree with the finest
            n = scale_units(bj, offs, scale_idx[s], centres, dxs, dys, dts, key)
            if not fit_units(n, keep, iterations, mu, mu_rel, min_units, rng, dxs, dys, dts, key, use, res) or \
                    (res[0] - ga) ** 2 + (res[1] - gb) ** 2 > agree * agree * (ga * ga + gb * gb):
                ok = False
                break
        if not ok:
            continue
        grad[pol, ey, ex, 0] = ga
        grad[pol, ey, ex, 1] = gb
        grad_t[pol, ey, ex] = te
        if pool > 0.0:                      # the region read-out
            ga, gb = pooled_gradient(grad, grad_t, pol, ex, ey, te, pool * math.sqrt(g2))
            g2 = ga * ga + gb * gb
            if not g2 > 0.0:
                continue
        vx[k] = ga / g2 * 1e6
        vy[k] = gb / g2 * 1e6
        life[k] = math.sqrt(g2) * 1e-6
        n_flow += 1
    return n_flow


class SpikingFlow(FlowEstimator):
    """Stateful event-driven run of the spiking flow network (``build_network``) and its read-out.

    ``process(chunk)`` -> ``FLOW_DTYPE`` rows; ``bands(chunk)`` -> the band units' answer per event and
    neighbour ((M, n^2 - 1) int8, -1 = no unit fired), which is what the network's spikes say."""

    name = "snn"

    def __init__(self, width: int, height: int, params: SpikingFlowParams | None = None, **overrides):
        super().__init__(width, height)
        base = params or SpikingFlowParams()
        self.params = SpikingFlowParams(**{**base.as_dict(), **overrides})
        q = self.params
        self.offsets, member = window_offsets(q.n, q.scales)
        self.scale_idx = np.stack([np.flatnonzero(m) for m in member.T]).astype(np.int64)   # (scales, n^2 - 1)
        self.coarse_only = np.flatnonzero(~member[:, 0]).astype(np.int64)
        self.edges = q.band_edges_us()
        self.centres = q.band_centres_us()
        self.table = band_table(self.edges)
        self._record = None
        self.reset()

    def reset(self):
        shape = (2, self.height, self.width)
        self.times = np.full(shape + (2,), NEVER, np.int64)
        self.grad = np.full(shape + (2,), np.nan)
        self.grad_t = np.zeros(shape, np.int64)
        self.rng = new_rng_state(self.params.seed)
        self._restart()

    def network(self):
        """The network this estimator evaluates (``snn.Network``)."""
        return build_network(self.width, self.height, self.params)

    def _run(self, t, x, y, p, base, out):
        q = self.params
        rec = self._record if self._record is not None else np.empty((0, len(self.offsets)), np.int8)
        return spiking_flow_kernel(t, x, y, p, self.times, self.offsets, self.scale_idx, self.coarse_only, self.table, self.centres,
                                   q.keep_units, q.iterations, float(q.mu), float(q.mu_rel), q.min_agree,
                                   float(q.agree), float(q.pool_lifetimes),
                                   1e6 / q.max_speed, self.grad, self.grad_t, self.rng, out["vx"], out["vy"],
                                   out["lifetime"], rec, self._record is not None)

    def bands(self, events) -> np.ndarray:
        """Process ``events`` (as ``process``) and return the band of every (event, neighbour): the index s
        of the band unit (k, s) that fired at the event, -1 where none did."""
        n = len(events)
        self._record = np.full((n, len(self.offsets)), NO_BAND, np.int8)
        try:
            self.process(events)
            return self._record
        finally:
            self._record = None


def spiking_flow(events, width: int, height: int, params: SpikingFlowParams | None = None, **overrides):
    """``FLOW_DTYPE`` rows of the spiking flow network over a whole, time-ordered event array."""
    return SpikingFlow(width, height, params, **overrides).process(events)
