"""Current-based LIF (NIR ``CubaLIF``): ``tau_syn dI/dt = -I + w_in*S``,
``tau_mem dv/dt = (v_leak - v) + r*I``, spike when ``v > threshold``, then reset ``v``.

A delta of weight ``w`` jumps the synaptic current: ``I += w_in*w/tau_syn``; ``v`` is continuous, so
an input can make the neuron fire only at a later grid step. A constant input current ``c`` (from
upstream biases) drives ``I`` towards ``i_inf = w_in*c`` and ``v`` towards ``v_leak + r*i_inf``.

Clocked step (state ``(I, v)`` at the previous step; coefficients from ``clocked_coefficients``):

    I- = a_s*I + kc_i*c                        exact: a_s = exp(-dt/tau_syn), kc_i = (1-a_s) w_in
    u  = a_m*v + K*I + b0 + kc_v*c                    a_m = exp(-dt/tau_mem), b0 = (1-a_m) v_leak,
                                                      K = r tau_syn/(tau_syn-tau_mem) (a_s - a_m),
                                                      kc_v = ((1-a_m) r - K) w_in
                                               euler: a_s = 1-dt/tau_syn, kc_i = dt/tau_syn w_in,
                                                      a_m = 1-dt/tau_mem, K = r dt/tau_mem,
                                                      b0 = dt/tau_mem v_leak, kc_v = 0
    I  = I- + g*q        (g = w_in/tau_syn)
    z  = u > threshold ; v = reset(u) where z

``cubalif_step`` is this step on float32 operands (the clocked engines' one rule).

Event-driven rules (numba, float64 scalars):

- ``cubalif_advance(i, v, elapsed, tau_syn, tau_mem, r, v_leak, i_inf)`` -> ``(i, v)``, the
  two-exponential closed form (``tau_syn == tau_mem`` uses the limit ``t/tau e^{-t/tau}``);
- ``cubalif_receive(i, w, gain)`` -> ``i + gain*w`` with ``gain = w_in/tau_syn``;
- ``cubalif_margin(i, v, tau_syn, tau_mem, r, i_inf, v_inf, threshold)``: the free trajectory's distance
  to threshold as a ``base.first_positive`` margin (it has at most one extremum);
- ``cubalif_i_inf(w_in, c)`` = ``w_in*c``; then ``base.apply_reset`` on ``v``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .._jit import inline
from .base import CUBALIF as CUBALIF_CODE
from .base import (MARGIN_EQUAL_TAU, MARGIN_TWO_EXP, P_GAIN, P_IINF, P_R, P_TAU, P_TAU_SYN, P_VINF, P_VLEAK,
                   RESET_SUBTRACT, Neuron)

_DEGENERATE = 1e-9  # relative |tau_syn - tau_mem| below which the equal-tau limit is used


@dataclass(kw_only=True, eq=False)
class CubaLIF(Neuron):
    """CubaLIF population: ``tau_syn``, ``tau_mem`` (s), ``threshold``, ``v_reset``, ``v_leak``, ``r``,
    ``w_in`` scalars or per-neuron arrays; ``refractory`` (s; inputs to ``I`` are discarded and no
    spike is emitted while refractory); ``reset`` ``"value"`` | ``"subtract"``."""

    kind: ClassVar[str] = "cubalif"
    code: ClassVar[int] = CUBALIF_CODE
    DEFAULT_R_FROM: ClassVar[str | None] = "tau_mem"
    PARAMS: ClassVar[tuple[str, ...]] = ("tau_syn", "tau_mem", "threshold", "v_reset", "v_leak", "r", "w_in")
    state_names: ClassVar[tuple[str, ...]] = ("i", "v")

    tau_syn: float | np.ndarray = 5e-3
    tau_mem: float | np.ndarray = 10e-3
    threshold: float | np.ndarray = 1.0
    v_reset: float | np.ndarray = 0.0
    v_leak: float | np.ndarray = 0.0
    r: float | np.ndarray | None = None
    w_in: float | np.ndarray = 1.0
    refractory: float = 0.0
    reset: str = "value"

    def initial_state(self):
        return {"i": np.zeros(self.size), "v": self.param("v_leak").copy()}

    def clocked_coefficients(self, dt, method="exact"):
        self._check_method(method)
        ts, tm = self.param("tau_syn"), self.param("tau_mem")
        r, vl, w_in = self.param("r"), self.param("v_leak"), self.param("w_in")
        if method == "exact":
            a_s, a_m = np.exp(-dt / ts), np.exp(-dt / tm)
            degenerate = np.abs(ts - tm) < _DEGENERATE * tm
            safe = np.where(degenerate, 1.0, ts - tm)
            k = np.where(degenerate, r * dt / tm * a_m, r * ts / safe * (a_s - a_m))
            coef = {"a_s": a_s, "kc_i": (1 - a_s) * w_in, "a_m": a_m, "K": k,
                    "b0": (1 - a_m) * vl, "kc_v": ((1 - a_m) * r - k) * w_in}
        else:
            coef = {"a_s": 1 - dt / ts, "kc_i": dt / ts * w_in, "a_m": 1 - dt / tm, "K": r * dt / tm,
                    "b0": dt / tm * vl, "kc_v": np.zeros(self.size)}
        coef.update(g=w_in / ts, threshold=self.param("threshold"), v_reset=self.param("v_reset"))
        return coef

    def event_parameters(self, c):
        r, w_in, vl = self.param("r"), self.param("w_in"), self.param("v_leak")
        return {P_TAU: self.param("tau_mem"), P_TAU_SYN: self.param("tau_syn"), P_VLEAK: vl, P_R: r,
                P_GAIN: w_in / self.param("tau_syn"), P_IINF: w_in * c, P_VINF: vl + r * w_in * c,
                **self._spiking_parameters(c)}


@inline
def cubalif_i_inf(w_in, c):
    return w_in * c


@inline
def _kernel(t, tau_syn, tau_mem):
    # response of v (per unit r*I0) to a decaying current: tau_s/(tau_s - tau_m) (e^{-t/tau_s} - e^{-t/tau_m})
    if abs(tau_syn - tau_mem) < _DEGENERATE * tau_mem:
        return t / tau_mem * math.exp(-t / tau_mem)
    return tau_syn / (tau_syn - tau_mem) * (math.exp(-t / tau_syn) - math.exp(-t / tau_mem))


@inline
def cubalif_advance(i, v, elapsed, tau_syn, tau_mem, r, v_leak, i_inf):
    v_inf = v_leak + r * i_inf
    di = i - i_inf
    v_new = v_inf + (v - v_inf) * math.exp(-elapsed / tau_mem) + r * di * _kernel(elapsed, tau_syn, tau_mem)
    return i_inf + di * math.exp(-elapsed / tau_syn), v_new


@inline
def cubalif_receive(i, w, gain):
    return i + gain * w


@inline
def cubalif_margin(i, v, tau_syn, tau_mem, r, i_inf, v_inf, threshold):
    """``v(s) - threshold`` of the free trajectory from ``(i, v)``: two exponentials, or ``(A + B s)
    e^{-s/tau}`` when the time constants coincide."""
    c = v_inf - threshold
    di = i - i_inf
    if abs(tau_syn - tau_mem) < _DEGENERATE * tau_mem:
        return MARGIN_EQUAL_TAU, v - v_inf, r * di / tau_mem, c, tau_mem, tau_mem
    b = r * di * tau_syn / (tau_syn - tau_mem)
    return MARGIN_TWO_EXP, v - v_inf - b, b, c, tau_mem, tau_syn


@inline
def cubalif_step(i, v, q, masked, a_s, kc_i, a_m, k, b0, kc_v, g, c, threshold, v_reset, reset_code):
    """One clocked step (float32): returns ``(u, spiked, i_after, v_after)``."""
    u = a_m * v + k * i + b0 + kc_v * c
    i_new = a_s * i + kc_i * c
    i_new = i_new if masked else i_new + g * q
    s = (u > threshold) & (not masked)
    after = u - (threshold - v_reset) if reset_code == RESET_SUBTRACT else v_reset
    return u, s, i_new, after if s else u
