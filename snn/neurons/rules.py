"""The neuron models' rules as the engines call them: one numba-inlinable function per rule, dispatching
on the model code to the model's own scalar function (``lif.lif_advance``, ``cubalif.cubalif_step``, ...).

Every engine path goes through these (or, in a fused fast path, through the model function they call):

=====================  ===========================================================================
rule                   what it does
=====================  ===========================================================================
``advance``            exact free evolution of ``(v, i, a)`` over ``s`` seconds (no input)
``receive``            the jump of an input of total weight ``w`` (CubaLIF: on ``i``, others on ``v``)
``threshold``          the firing threshold now (ALIF: ``threshold + beta a``)
``reset``              the state after a spike (ALIF: ``a += 1``)
``predict_crossing``   the first time the free trajectory exceeds the threshold (each model's margin,
                       ``base.first_positive``)
``clocked_step``       one float32 step of the time grid (``lif_step``, ``alif_step``, ``cubalif_step``)
=====================  ===========================================================================

Parameters come as one row of a table: float64 ``par[row, P_*]`` for the event-driven rules (filled by
``Neuron.event_parameters``), float32 ``cp[row, C_*]`` for the clocked step (``clocked_coefficients``).
A new neuron model is its file (dataclass + scalar rules) plus a code in ``base`` and a branch in each
function here.

Compiled with ``snn._jit`` (no reference counting, ``error_model="numpy"``): the small rules are inlined
into the engines' loops, the larger ones (``advance``, ``margin``, ``predict_crossing``, ``clocked_step``)
are functions, called on the paths that need them.
"""
from __future__ import annotations

import math

import numpy as np

from .alif import alif_advance, alif_margin, alif_step
from .._jit import inline, kernel
from .base import (ALIF, CUBALIF, IF, INPUT, LI, LIF, MARGIN_NONE, P_BETA, P_C, P_GAIN, P_IINF, P_R,
                   P_REFRAC_PS, P_RESET, P_TAU, P_TAU_ADP, P_TAU_SYN, P_VINF, P_VLEAK, P_VRESET, P_VTH, PS,
                   C_A, C_AM, C_AS, C_BETA, C_C, C_CONST, C_G, C_K, C_KCI, C_KCV, C_RESET, C_RHO, C_TH,
                   C_VRESET, C_B0, apply_reset, first_positive)
from .cubalif import cubalif_advance, cubalif_margin, cubalif_receive, cubalif_step
from .integrate_fire import if_advance, if_margin
from .lif import lif_advance, lif_margin, lif_receive, lif_step

MODEL_CODES = {"if": IF, "lif": LIF, "cubalif": CUBALIF, "alif": ALIF, "li": LI}
MODEL_NAMES = {INPUT: "input", IF: "IF", LIF: "LIF", CUBALIF: "CubaLIF", ALIF: "ALIF", LI: "LI"}
NEVER = -(2 ** 62)  # "no spike yet" time (ps)


@kernel
def advance(model, par, r, v, i, a, s):
    """Free evolution over ``s`` > 0 seconds of the state (v, i, a) of a neuron with parameter row
    ``par[r]``; returns the new (v, i, a)."""
    if model == LIF or model == LI:
        v = lif_advance(v, s, par[r, P_TAU], par[r, P_VINF])
    elif model == CUBALIF:
        i, v = cubalif_advance(i, v, s, par[r, P_TAU_SYN], par[r, P_TAU], par[r, P_R], par[r, P_VLEAK],
                               par[r, P_IINF])
    elif model == ALIF:
        v, a = alif_advance(v, a, s, par[r, P_TAU], par[r, P_TAU_ADP], par[r, P_VINF])
    elif model == IF:
        v = if_advance(v, s, par[r, P_R], par[r, P_C])
    return v, i, a


@inline
def receive(model, gain, x, w):
    """An input of total weight ``w`` on the state it jumps, ``x``: the current ``i`` of a CubaLIF
    (``receives_current``), the membrane ``v`` of every other model. Returns the new ``x``."""
    if model == CUBALIF:
        return cubalif_receive(x, w, gain)
    return lif_receive(x, w, gain)


@inline
def receives_current(model):
    return model == CUBALIF


@inline
def threshold(model, par, r, a):
    th = par[r, P_VTH]
    if model == ALIF:
        th += par[r, P_BETA] * a
    return th


@inline
def reset(model, par, r, v, a):
    """State after a spike (ALIF: a += 1; subtract removes threshold - v_reset); returns (v, a)."""
    if model == ALIF:
        a += 1.0
    v = apply_reset(v, par[r, P_VTH], par[r, P_VRESET], int(par[r, P_RESET]))
    return v, a


@kernel
def margin(model, par, r, v, i, a):
    """The free trajectory's ``v(s) - threshold(s)`` from (v, i, a), as ``(kind, A, B, C, tau1, tau2)``
    for ``base.first_positive`` (kind ``MARGIN_NONE``: it never crosses)."""
    if model == CUBALIF:
        out = cubalif_margin(i, v, par[r, P_TAU_SYN], par[r, P_TAU], par[r, P_R], par[r, P_IINF], par[r, P_VINF],
                             par[r, P_VTH])
    elif model == ALIF:
        out = alif_margin(v, a, par[r, P_VINF], par[r, P_TAU], par[r, P_TAU_ADP], par[r, P_VTH], par[r, P_BETA])
    elif model == LIF:
        out = lif_margin(v, par[r, P_VINF], par[r, P_TAU], par[r, P_VTH])
    elif model == IF:
        out = if_margin(v, par[r, P_R], par[r, P_C], par[r, P_VTH])
    else:
        out = (MARGIN_NONE, 0.0, 0.0, 0.0, 1.0, 1.0)
    return out


@kernel
def predict_crossing(model, par, r, v, i, a, t0, t_spike, horizon_ps):
    """First time (ps, > t0) at which a neuron in state (v, i, a) at ``t0`` fires with no further
    input; -1 when never (within ``horizon_ps``). ``r`` is its parameter row.

    The state is taken after this time's inputs, threshold test and reset. Spikes are not allowed
    while refractory; if the free trajectory is above threshold when refractoriness ends, the neuron
    fires 1 ps later. The crossing time is rounded up to the picosecond, so that the margin is positive
    at the scheduled time.
    """
    t_free = t0
    if t_spike != NEVER:
        t_end = t_spike + np.int64(par[r, P_REFRAC_PS])
        if t_end > t_free:
            t_free = t_end
    vv, ii, aa = v, i, a
    if t_free > t0:
        vv, ii, aa = advance(model, par, r, vv, ii, aa, (t_free - t0) * PS)
    if vv > threshold(model, par, r, aa):
        return t_free + 1 if t_free > t0 else t0 + 1
    horizon = (horizon_ps - t_free) * PS
    if horizon <= 0.0:
        return -1
    kind, A, B, C, tau1, tau2 = margin(model, par, r, vv, ii, aa)
    if kind == MARGIN_NONE:
        return -1
    s = first_positive(kind, A, B, C, tau1, tau2, horizon)
    if not (s < np.inf):
        return -1
    return t_free + max(np.int64(1), np.int64(math.ceil(s / PS)))


@kernel
def clocked_step(model, cp, r, v, i, a, q, masked):
    """One clocked step of a neuron with coefficient row ``cp[r]`` (float32): the model's own step rule.
    Returns ``(u, spiked, v, i, a)``: ``u`` is the membrane before the reset (an LI's output)."""
    if model == CUBALIF:
        u, s, i, v = cubalif_step(i, v, q, masked, cp[r, C_AS], cp[r, C_KCI], cp[r, C_AM], cp[r, C_K], cp[r, C_B0],
                                  cp[r, C_KCV], cp[r, C_G], cp[r, C_C], cp[r, C_TH], cp[r, C_VRESET],
                                  np.int64(cp[r, C_RESET]))
    elif model == ALIF:
        u, _adk, s, v, a = alif_step(v, a, q, masked, cp[r, C_A], cp[r, C_CONST], cp[r, C_G], cp[r, C_TH],
                                     cp[r, C_VRESET], cp[r, C_RHO], cp[r, C_BETA], np.int64(cp[r, C_RESET]))
    else:
        u, s, v = lif_step(v, q, masked, cp[r, C_A], cp[r, C_CONST], cp[r, C_G], cp[r, C_TH], cp[r, C_VRESET],
                           np.int64(cp[r, C_RESET]))
        s = s & (model != LI)
    return u, s, v, i, a


# re-exported for the engines' parameter packing
__all__ = ["advance", "receive", "receives_current", "threshold", "reset", "margin", "predict_crossing", "clocked_step",
           "MODEL_CODES", "MODEL_NAMES", "NEVER", "P_GAIN", "P_REFRAC_PS", "P_VTH", "C_CONST"]
