"""Stage 2, quantise: per target, weights, thresholds, leaks and delays in the chip's own integers.

Every population gets a state scale ``s`` (hardware membrane = ``s`` x network membrane; per layer, a
power of two chosen automatically or given by ``scale=``) and every synapse an integer weight. What the
chip computes is then fixed, and ``dequantised()`` gives the float network that computes exactly it (the
quantised NIR export). The report lists, per projection, the weight error relative to the destination's
threshold, how many weights were clipped or rounded to zero, and whether the layer is *lossless* (every
parameter represented exactly).

SpiNNaker (sPyNNaker's neuron code in s16.15 ``accum``; ``hw.sim.spinnaker`` runs the same arithmetic):

- LIF ``lif_closed_form`` (``neuron_model_lif_impl.h``): per tick ``alpha = (I + I_offset) R + V_rest``,
  ``V = alpha - exp_TC (alpha - V)``, spike when ``V >= V_thresh`` (``threshold_type_static.h``), then
  ``V = V_reset``. ``exp_TC = exp(-dt/(m tau))`` for ``m`` ticks per network step (``R = 1``). A network
  spike of weight ``w`` must raise ``v`` by ``r w / tau`` after the decay; the synaptic input ``I`` of one
  tick raises it by ``(1 - exp_TC) I``, so the weight stored is ``s r w / tau / (1 - exp_TC)``.
- IF ``if_delta`` (``neuron_model_if_trunc.h``): ``V += (I + I_offset) R``; sPyNNaker's IF_trunc floors
  ``V`` at ``V_reset``. The floor is kept (``if_delta_trunc``) when nothing can push a neuron below its
  reset; otherwise the model is the same without the floor (a one-line custom sPyNNaker model, named
  ``if_delta`` in the report).
- LI readouts: the LIF code with an unreachable threshold (the membrane is recorded).
- weights: 16-bit magnitudes with the sign given by the synapse type (excitatory / inhibitory); one
  left shift per destination population and type (``ring_buffer_to_input_left_shifts``): the weight
  quantum is ``2^shift`` raw units. Jumps larger than ``2^15`` state units (a quarter of the s16.15
  range) saturate the membrane anyway and are clipped to it, so that they do not take the resolution of
  the small weights (the corner detector's 2^24 "set" weight becomes 2^15).
- thresholds: ``V_thresh = floor(s theta 2^15) + 1`` raw, so that ``V >= V_thresh`` is ``v > theta``.

TrueNorth (integer neuron of Cassidy et al. 2013; ``hw.sim.truenorth``):

- integer weights ``round(s w)``; ``s`` is the smallest power of two that makes every weight an integer
  when one exists (the corner detector: ``s = 1``), else the largest with ``|s w| <= 255``; weights
  beyond 64 thresholds saturate and are clipped to +-255.
- at most 4 weight values per neuron (its 4 axon types): more are clustered (1-D k-means) to 4 levels.
  A synapse's axon type is the rank of its level (negative levels from type 0 up, positive from 3 down).
- IF: no leak, ``alpha = floor(s theta) + 1``, reset to ``R = s v_reset`` (``gamma = 0``);
  a membrane floor at ``-393216`` (``kappa = 1``: saturation).
- LIF with a decay that empties the membrane in one step (``exp(-dt/tau) s theta < 1/2``; the corner
  detector's coincidence neurons): *memoryless* - leak ``lambda = -floor(s theta)``, ``alpha = 1``,
  floor at 0 (``beta = 0``, ``kappa = 1``): a neuron fires exactly when the step's integer input sum
  exceeds ``s theta`` and forgets everything else. Other LIF: a linear leak towards 0 (``epsilon = 1``)
  of ``(1 - exp(-dt/(m tau))) s theta`` per tick - an approximation, reported as lossy.

Loihi and DYNAP-CNN: weights to the target's bits with a per-layer max-abs scale (error reported); no
core simulator runs them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .expand import HWGraph, MappingError, Population, Projection
from .schedule import Schedule

ROUNDINGS = ("nearest", "floor", "stochastic")
FRAC = 15                       # s16.15
ONE = 1 << FRAC
STATE_MAX = (1 << 31) - 1
SPINNAKER_CLIP = float(1 << 15)  # jumps beyond this many state units saturate the membrane
TN_WEIGHT_MAX = 255
TN_MEMBRANE = 393216
TN_SATURATING = 64.0             # weights above this many thresholds are "set" weights (clipped)


@dataclass
class QPopulation:
    name: str
    model: str
    scale: float
    params: dict = field(default_factory=dict)   # integer (or float) per-neuron arrays of the hardware model
    exact: bool = True
    notes: list = field(default_factory=list)


@dataclass
class QProjection:
    name: str
    src: str
    dst: str
    q: np.ndarray                  # integer weights, the shape of Projection.weight (signed)
    unit: np.ndarray | float       # state units per integer step (per destination channel / row)
    w_eff: np.ndarray              # the float weight the hardware realises (shape of Projection.weight)
    types: np.ndarray | None = None  # TrueNorth: axon type per weight entry
    delay_ticks: tuple = (1, 1)
    stats: dict = field(default_factory=dict)


@dataclass
class QNetwork:
    target: object
    schedule: Schedule
    pops: dict
    projs: dict
    rounding: str = "nearest"

    def report_rows(self) -> list[dict]:
        rows = []
        for name, qp in self.projs.items():
            r = {"projection": name, **qp.stats}
            rows.append(r)
        return rows

    @property
    def lossless(self) -> bool:
        return all(p.exact for p in self.pops.values()) and all(q.stats.get("exact", False)
                                                                for q in self.projs.values())


# ----------------------------------------------------------------------------------------------------
# helpers

def _round(x, rounding, rng):
    if rounding == "nearest":
        return np.rint(x)
    if rounding == "floor":
        return np.floor(x)
    if rounding == "stochastic":
        f = np.floor(x)
        return f + (rng.random(np.shape(x)) < (x - f))
    raise ValueError(f"rounding must be one of {ROUNDINGS}, got {rounding!r}")


def _rows_param(proj: Projection, values: np.ndarray, what: str, strict: bool = True) -> np.ndarray:
    """Per weight-row value of a destination parameter: conv -> per output channel, else per neuron.
    Raises when a conv's channel has different values (a kernel cannot then be shared); ``strict=False``
    takes the channel's smallest magnitude instead (for error statistics)."""
    if proj.kind == "conv":
        c = proj.out_shape[0]
        v = values.reshape(c, -1)
        if not strict:
            return np.abs(v).min(axis=1)
        if np.any(v != v[:, :1]):
            raise MappingError(f"projection {proj.name!r}: {what} differs within an output channel of {proj.dst!r}; "
                               "a shared convolution kernel needs one value per channel")
        return v[:, 0]
    return values


def _expand_rows(proj: Projection, per_row: np.ndarray) -> np.ndarray:
    """Broadcast a per-row factor to the weight array's shape."""
    w = proj.weight
    if proj.kind == "conv":
        return per_row.reshape(-1, 1, 1, 1) * np.ones_like(w)
    if proj.kind == "one_to_one":
        return per_row.astype(np.float64)
    return per_row.reshape(-1, 1) * np.ones_like(w)


def _weights_full(proj: Projection) -> np.ndarray:
    return np.ones(proj.n_dst) if proj.kind == "one_to_one" else proj.weight


def _jump_factor(pop: Population) -> np.ndarray:
    """Network jump of the membrane per unit weight (per neuron): r / tau (LIF, LI) or r (IF)."""
    if pop.kind in ("lif", "li"):
        return pop.params["r"] / pop.params["tau"]
    return pop.params["r"]


def _stats(proj, w_true, w_eff, q, clipped, theta_ref):
    nz = w_true != 0
    err = np.abs(w_eff - w_true)
    rel = err / np.maximum(np.abs(theta_ref), 1e-12)
    exact = bool(np.all(err[nz & ~clipped] <= 1e-12 * np.maximum(1.0, np.abs(w_true[nz & ~clipped])))) \
        and not clipped.any()
    return {"weights": int(nz.sum()), "max_err_rel_threshold": float(rel[nz].max()) if nz.any() else 0.0,
            "rms_err_rel_threshold": float(np.sqrt((rel[nz] ** 2).mean())) if nz.any() else 0.0,
            "clipped": int((clipped & nz).sum()), "zeroed": int(((q == 0) & nz).sum()), "exact": exact}


# ----------------------------------------------------------------------------------------------------
# SpiNNaker

def _thresh_raw(theta_scaled):
    """s16.15 threshold with ``V >= thr`` meaning ``v > theta``; beyond the range: unreachable."""
    x = np.floor(np.minimum(theta_scaled * ONE, float(STATE_MAX))) + 1
    return np.minimum(x, STATE_MAX).astype(np.int64)


def _spinnaker_pop(pop: Population, sched: Schedule, dt: float, scale: float, inputs_neg: bool) -> QPopulation:
    m = sched.ticks_per_step
    n = pop.size
    qp = QPopulation(pop.name, "", scale)
    if pop.kind == "input":
        qp.model = "spike_source"
        return qp
    p = pop.params
    exact = True
    c = pop.bias if pop.bias is not None else np.zeros(n)
    if pop.kind in ("lif", "li"):
        e = np.exp(-dt / (m * p["tau"]))
        e_raw = np.rint(e * ONE).astype(np.int64)
        if np.any(np.abs(e_raw / ONE - e) > 0):
            exact = False
        qp.model = "lif_closed_form" if pop.kind == "lif" else "li_readout"
        v_rest = np.rint(scale * p["v_leak"] * ONE).astype(np.int64)
        i_off = np.rint(scale * p["r"] * c * ONE).astype(np.int64)  # v_inf = V_rest + I_offset R (R = 1)
        qp.params.update(exp_tc=e_raw, v_rest=v_rest, i_offset=i_off, r=np.full(n, ONE, np.int64),
                         v_init=v_rest.copy())
        if pop.kind == "lif":
            qp.params["v_reset"] = np.rint(scale * p["v_reset"] * ONE).astype(np.int64)
            qp.params["v_thresh"] = _thresh_raw(scale * p["threshold"])
        else:
            qp.params["v_reset"] = v_rest.copy()
            qp.params["v_thresh"] = np.full(n, STATE_MAX, np.int64)
        exact &= not np.any(np.abs(np.rint(scale * p["v_leak"] * ONE) - scale * p["v_leak"] * ONE) > 1e-9)
    else:  # IF
        i_off = np.rint(scale * p["r"] * c * dt / m * ONE).astype(np.int64)
        v_reset = np.rint(scale * p["v_reset"] * ONE).astype(np.int64)
        floor_ok = not inputs_neg and not np.any(c < 0) and np.all(v_reset <= 0)
        qp.model = "if_delta_trunc" if floor_ok else "if_delta"
        if not floor_ok:
            qp.notes.append("IF without sPyNNaker's truncation at V_reset (negative inputs reach it): a custom "
                            "variant of neuron_model_if_trunc.h")
        qp.params.update(v_reset=v_reset, v_thresh=_thresh_raw(scale * p["threshold"]),
                         i_offset=i_off, r=np.full(n, ONE, np.int64), v_init=np.zeros(n, np.int64),
                         floor=v_reset.copy() if floor_ok else np.full(n, -STATE_MAX - 1, np.int64))
        if pop.bias is not None and np.any(np.abs(scale * p["r"] * c * dt / m * ONE - i_off) > 1e-6):
            exact = False
    if pop.reset == "subtract":
        qp.notes.append("reset by subtraction is not an sPyNNaker reset; mapped as reset to v_reset")
        exact = False
    if pop.refractory_steps:
        qp.params["t_refract"] = np.full(n, pop.refractory_steps * m, np.int64)
        qp.notes.append("sPyNNaker's refractory period freezes the membrane (no decay), the network's lets it decay")
        exact = False
    if pop.bias is not None and m > 1:
        qp.notes.append("a bias current can cross the threshold between network steps (checked every tick)")
        exact = False
    qp.exact = exact
    return qp


def _spinnaker_projection_weights(graph, qpops, sched, dt, rounding, rng):
    """Quantised weights of every projection into each population (one shift per population and type)."""
    out = {}
    m = sched.ticks_per_step
    for name, pop in graph.populations.items():
        if pop.kind == "input":
            continue
        ins = graph.incoming(name)
        if not ins:
            continue
        s = qpops[name].scale
        if pop.kind in ("lif", "li"):
            e = qpops[name].params["exp_tc"] / ONE
            gain = 1.0 / (1.0 - e)  # input per unit jump
            jump = _jump_factor(pop)
        else:
            gain = np.ones(pop.size)
            jump = _jump_factor(pop)
        per = []
        for proj in ins:
            f_row = _rows_param(proj, s * jump * gain * ONE, "the time constant / resistance")  # raw per weight
            raw = _weights_full(proj) * _expand_rows(proj, f_row)
            jump_row = _rows_param(proj, s * jump * ONE, "r / tau")
            clip_row = SPINNAKER_CLIP * ONE * _rows_param(proj, gain, "the decay")
            clip = _expand_rows(proj, clip_row)
            clipped = np.abs(raw) > clip
            raw_c = np.clip(raw, -clip, clip)
            per.append((proj, raw, raw_c, clipped, f_row, jump_row))
        shifts = {}
        for sign in (1, -1):
            mx = max([float((np.maximum(sign * rc, 0)).max()) if rc.size else 0.0 for _, _, rc, _, _, _ in per] + [0.0])
            shifts[sign] = max(0, int(math.ceil(math.log2(mx / 65535.0)))) if mx > 65535 else 0
        qpops[name].params["shift_exc"] = shifts[1]
        qpops[name].params["shift_inh"] = shifts[-1]
        theta = pop.params.get("threshold", np.ones(pop.size))
        for proj, raw, raw_c, clipped, f_row, jump_row in per:
            sh = np.where(raw_c >= 0, 2.0 ** shifts[1], 2.0 ** shifts[-1])
            q = _round(np.abs(raw_c) / sh, rounding, rng)
            q = np.minimum(q, 65535) * np.sign(raw_c)
            # the jump this integer produces, back in network weight units
            unit_row = 1.0 / f_row
            w_eff = q * sh * _expand_rows(proj, unit_row)
            th_row = _rows_param(proj, theta, "the threshold", strict=False)
            st = _stats(proj, _weights_full(proj), w_eff, q, clipped, _expand_rows(proj, th_row))
            lo, hi = sched.delay_ticks[proj.name]
            out[proj.name] = QProjection(proj.name, proj.src, proj.dst, q.astype(np.int64), unit_row, w_eff,
                                         None, (lo, hi), st)
    return out


# ----------------------------------------------------------------------------------------------------
# TrueNorth

def _tn_scale(weights_nonsat: np.ndarray) -> float:
    w = np.abs(weights_nonsat[weights_nonsat != 0])
    if not w.size:
        return 1.0
    for k in range(-8, 9):
        s = 2.0 ** k
        sw = s * w
        if np.all(np.abs(sw - np.rint(sw)) <= 1e-9) and sw.max() <= TN_WEIGHT_MAX:
            return s
    return 2.0 ** math.floor(math.log2(TN_WEIGHT_MAX / w.max()))


def _kmeans_levels(values: np.ndarray, counts: np.ndarray, k: int) -> np.ndarray:
    """k levels (integers) for 1-D weighted values (Lloyd's algorithm from quantiles)."""
    order = np.argsort(values)
    v, c = values[order].astype(np.float64), counts[order].astype(np.float64)
    cum = np.cumsum(c) / c.sum()
    centers = np.array([v[min(np.searchsorted(cum, (i + 0.5) / k), v.size - 1)] for i in range(k)])
    for _ in range(50):
        lab = np.argmin(np.abs(v[:, None] - centers[None, :]), axis=1)
        new = np.array([np.average(v[lab == i], weights=c[lab == i]) if np.any(lab == i) else centers[i]
                        for i in range(k)])
        if np.allclose(new, centers):
            break
        centers = new
    return np.unique(np.rint(centers))


def _type_of_levels(levels: np.ndarray, n_types: int = 4) -> np.ndarray:
    """Axon type of each sorted level: negative levels from type 0 upwards, positive from the top down."""
    types = np.empty(levels.size, np.int64)
    neg = levels < 0
    types[neg] = np.arange(neg.sum())
    pos = np.nonzero(~neg)[0]
    types[pos[::-1]] = n_types - 1 - np.arange(pos.size)
    return types


def _truenorth(graph: HWGraph, sched: Schedule, target, rounding, rng, scales):
    dt = graph.dt
    m = sched.ticks_per_step
    qpops, qprojs = {}, {}
    for name, pop in graph.populations.items():
        if pop.kind == "input":
            qpops[name] = QPopulation(name, "spike_source", 1.0)
            continue
        if pop.kind == "li":
            raise MappingError(f"layer {name!r} is an LI readout: TrueNorth neurons only spike (use a spiking "
                               "output layer and count its spikes)")
        ins = graph.incoming(name)
        theta = pop.params["threshold"]
        ref = np.maximum(np.abs(theta), np.abs(pop.params["v_reset"]))
        jump = _jump_factor(pop)
        # network jumps (per weight entry) of all incoming projections
        jumps = []
        for proj in ins:
            jr = _rows_param(proj, jump, "r / tau")
            rr = _rows_param(proj, ref, "the threshold", strict=False)
            jumps.append((proj, _weights_full(proj) * _expand_rows(proj, jr), _expand_rows(proj, rr)))
        if name in scales:
            s = float(scales[name])
        else:
            nonsat = np.concatenate([jw[np.abs(jw) < TN_SATURATING * rr].ravel() for _, jw, rr in jumps]
                                    or [np.zeros(0)])
            s = _tn_scale(nonsat)
        qp = QPopulation(name, "", s)
        n = pop.size
        exact = True
        c = pop.bias if pop.bias is not None else np.zeros(n)
        alpha = (np.floor(np.minimum(s * theta, TN_MEMBRANE)) + 1).astype(np.int64)
        reset = np.rint(s * pop.params["v_reset"]).astype(np.int64)
        if np.any(np.abs(s * pop.params["v_reset"] - reset) > 1e-9):
            exact = False
        lam = np.zeros(n, np.int64)
        eps = np.zeros(n, np.int64)
        beta = np.full(n, TN_MEMBRANE, np.int64)
        if pop.kind == "if":
            qp.model = "tn_if"
            lam = np.rint(s * pop.params["r"] * c * dt / m).astype(np.int64)
            if np.any(np.abs(s * pop.params["r"] * c * dt / m - lam) > 1e-9):
                exact = False
        else:
            a_step = np.exp(-dt / pop.params["tau"])
            memoryless = (np.all(a_step * s * np.abs(theta) < 0.5) and not np.any(pop.params["v_leak"])
                          and not np.any(pop.params["v_reset"]) and not np.any(c))
            if memoryless:
                qp.model = "tn_memoryless"
                lam = -np.floor(s * theta).astype(np.int64)
                alpha = np.ones(n, np.int64)
                beta = np.zeros(n, np.int64)
                reset = np.zeros(n, np.int64)
            else:
                qp.model = "tn_linear_leak"
                eps = np.ones(n, np.int64)
                a_tick = np.exp(-dt / (m * pop.params["tau"]))
                lam = -np.maximum(1, np.rint((1 - a_tick) * s * np.abs(theta))).astype(np.int64)
                exact = False
                qp.notes.append("exponential decay approximated by a linear leak towards 0")
                if np.any(pop.params["v_leak"]) or np.any(c):
                    qp.notes.append("v_leak and bias currents are not represented")
        if pop.reset == "subtract":
            qp.notes.append("reset by subtraction mapped to TrueNorth's linear reset (V - alpha)")
            exact = False
        if pop.refractory_steps:
            qp.notes.append("refractory periods are not represented")
            exact = False
        # integer weights, levels per weight row
        rows_total = {}
        per = []
        for proj, jw, rr in jumps:
            x = s * jw
            clipped = np.abs(x) > TN_WEIGHT_MAX
            q = np.clip(_round(x, rounding, rng), -TN_WEIGHT_MAX, TN_WEIGHT_MAX)
            per.append((proj, jw, q, clipped))
        # distinct levels per destination neuron (conv: per channel) over all incoming projections
        all_conv = all(p.kind == "conv" for p, _, _, _ in per)
        if not all_conv and any(p.kind == "conv" for p, _, _, _ in per):
            raise MappingError(f"layer {name!r}: TrueNorth weight levels for a layer fed by both a convolution and "
                               "a dense / one-to-one projection are not supported")
        nrow = pop.shape[0] if all_conv and pop.spatial else n
        row_levels = [dict() for _ in range(nrow)]
        for proj, jw, q, clipped in per:
            qq = q.reshape(q.shape[0], -1) if q.ndim > 1 else q.reshape(-1, 1)
            for r in range(qq.shape[0]):
                vals, cnt = np.unique(qq[r][qq[r] != 0], return_counts=True)
                d = row_levels[r]
                for v, k in zip(vals.tolist(), cnt.tolist()):
                    d[v] = d.get(v, 0) + k
        levels_of = []
        lossy_levels = 0
        for d in row_levels:
            if len(d) <= target.axon_types:
                levels_of.append(np.array(sorted(d), np.float64))
            else:
                lv = _kmeans_levels(np.array(list(d), np.float64), np.array(list(d.values())), target.axon_types)
                levels_of.append(lv)
                lossy_levels += 1
        if lossy_levels:
            exact = False
            qp.notes.append(f"{lossy_levels} neuron(s)/channel(s) had more than {target.axon_types} weight values; "
                            f"clustered to {target.axon_types} levels")
        # weight per type for each row (s_j^G), type per weight entry
        sg = np.zeros((nrow, target.axon_types), np.int64)
        for r, lv in enumerate(levels_of):
            if lv.size:
                sg[r, _type_of_levels(lv, target.axon_types)] = lv.astype(np.int64)
        for proj, jw, q, clipped in per:
            qq = q.reshape(q.shape[0], -1) if q.ndim > 1 else q.reshape(-1, 1)
            types = np.full(qq.shape, -1, np.int64)
            qv = np.zeros(qq.shape)
            for r in range(qq.shape[0]):
                lv = levels_of[r]
                if not lv.size:
                    continue
                nzm = qq[r] != 0
                idx = np.argmin(np.abs(qq[r][nzm][:, None] - lv[None, :]), axis=1)
                qv[r][nzm] = lv[idx]
                types[r][nzm] = _type_of_levels(lv, target.axon_types)[idx]
            qv = qv.reshape(q.shape)
            types = types.reshape(q.shape)
            jr = _rows_param(proj, jump, "r / tau")
            w_eff = qv / s / _expand_rows(proj, jr)
            th_row = _rows_param(proj, theta, "the threshold", strict=False)
            st = _stats(proj, _weights_full(proj), w_eff, qv, clipped, _expand_rows(proj, th_row))
            lo, hi = sched.delay_ticks[proj.name]
            qprojs[proj.name] = QProjection(proj.name, proj.src, proj.dst, qv.astype(np.int64), 1.0 / (s * jr),
                                            w_eff, types, (lo, hi), st)
        if nrow != n:  # per channel -> per neuron
            sg = np.repeat(sg, n // nrow, axis=0)
        qp.params.update(weights=sg, leak=lam, epsilon=eps, alpha=alpha, beta=beta, kappa=np.ones(n, np.int64),
                         gamma=np.where(np.asarray(pop.reset == "subtract"), 1, 0) * np.ones(n, np.int64),
                         reset=reset)
        qp.exact = exact
        qpops[name] = qp
    return qpops, qprojs


# ----------------------------------------------------------------------------------------------------
# Loihi / DYNAP-CNN: weights to the target's bits

def _generic(graph, sched, target, rounding, rng, scales):
    qpops, qprojs = {}, {}
    wmax = target.weight_max
    for name, pop in graph.populations.items():
        qpops[name] = QPopulation(name, "spike_source" if pop.kind == "input" else pop.kind, 1.0)
    for proj in graph.projections:
        w = _weights_full(proj)
        pop = graph.populations[proj.dst]
        ref = np.maximum(np.abs(pop.params.get("threshold", np.ones(pop.size))),
                         np.abs(pop.params.get("v_reset", np.zeros(pop.size))))
        rr = _expand_rows(proj, _rows_param(proj, ref, "the threshold", strict=False))
        nonsat = np.abs(w)[np.abs(w) < TN_SATURATING * rr]
        mx = float(nonsat.max()) if nonsat.size else (float(np.abs(w).max()) if w.size else 0.0)
        s = float(scales.get(proj.dst, wmax / mx if mx else 1.0))
        q = np.clip(_round(w * s, rounding, rng), -wmax, wmax)
        w_eff = q / s
        theta = pop.params.get("threshold", np.ones(pop.size))
        th_row = _rows_param(proj, theta, "the threshold", strict=False)
        st = _stats(proj, w, w_eff, q, np.abs(w * s) > wmax, _expand_rows(proj, th_row))
        qprojs[proj.name] = QProjection(proj.name, proj.src, proj.dst, q.astype(np.int64), 1.0 / s, w_eff,
                                        None, sched.delay_ticks[proj.name], st)
        qpops[proj.dst].scale = s
    return qpops, qprojs


# ----------------------------------------------------------------------------------------------------

def quantise(graph: HWGraph, target, sched: Schedule, rounding: str = "nearest", scale=None,
             seed: int = 0) -> QNetwork:
    """Quantise ``graph`` for ``target`` (see the module docstring). ``scale``: None (automatic), a float
    for every layer, or ``{population: float}``."""
    if rounding not in ROUNDINGS:
        raise ValueError(f"rounding must be one of {ROUNDINGS}, got {rounding!r}")
    rng = np.random.default_rng(seed)
    scales = {} if scale is None else (dict(scale) if isinstance(scale, dict) else
                                       {n: float(scale) for n in graph.populations if n != "input"})
    for name in scales:
        if name not in graph.populations:
            raise MappingError(f"scale given for unknown layer {name!r}; layers: {list(graph.populations)}")
    if target.family == "spinnaker":
        qpops = {}
        for name, pop in graph.populations.items():
            if name in scales:
                s = scales[name]
            elif pop.kind == "input":
                s = 1.0
            else:
                th = np.abs(pop.params.get("threshold", np.zeros(1)))
                ref = max(float(th[th > 0].min()) if np.any(th > 0) else 0.0,
                          float(np.max(np.abs(pop.params.get("v_reset", np.zeros(1))))),
                          float(np.max(np.abs(pop.params.get("v_leak", np.zeros(1))))))
                s = 1.0 if not ref or 1 / 1024 <= ref <= 1024 else 2.0 ** round(math.log2(1.0 / ref))
            neg = any(np.any(_weights_full(p) < 0) for p in graph.incoming(name))
            qpops[name] = _spinnaker_pop(pop, sched, graph.dt, s, neg)
        qprojs = _spinnaker_projection_weights(graph, qpops, sched, graph.dt, rounding, rng)
    elif target.family == "truenorth":
        qpops, qprojs = _truenorth(graph, sched, target, rounding, rng, scales)
    else:
        qpops, qprojs = _generic(graph, sched, target, rounding, rng, scales)
    return QNetwork(target, sched, qpops, qprojs, rounding)


def dequantised(graph: HWGraph, qnet: QNetwork, net):
    """A copy of the ``snn.Network`` ``net`` whose weights are those the hardware realises (``w_eff``),
    for the quantised NIR export. Only projections that are a single Linear / Conv2d get their weights
    replaced (folded chains keep the original layers, noted by the caller)."""
    import copy
    out = copy.deepcopy(net)
    replaced = []
    for proj in graph.projections:
        qp = qnet.projs.get(proj.name)
        if qp is None or len(proj.path) != 1 or proj.kind not in ("conv", "dense"):
            continue
        node = out.nodes[proj.path[0]]
        node.weight = qp.w_eff.astype(np.float32)
        replaced.append(proj.path[0])
    return out, replaced
