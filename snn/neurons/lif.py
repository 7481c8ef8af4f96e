"""Leaky integrate-and-fire neuron (NIR ``LIF``): ``tau dv/dt = (v_leak - v) + r*I``, spike when
``v > threshold``, then reset.

Clocked step (``lif_step``; coefficients from ``LIF.clocked_coefficients``; ``c`` = constant current from
upstream biases, ``q`` = delta charge arriving at the step's time):

    u = a*v + cst + g*q                exact: a = exp(-dt/tau), b0 = (1-a) v_leak, kc = (1-a) r
    cst = b0 + kc*c (float32)          euler: a = 1 - dt/tau,   b0 = dt/tau v_leak, kc = dt/tau r
                                       both:  g = r/tau  (the Dirac delta is integrated as a jump)
    z = u > threshold ; v = reset(u) where z      (a refractory neuron takes no q and cannot fire)

Event-driven rules (numba, float64 scalars), for the event engine:

- ``lif_advance(v, elapsed, tau, v_inf)``: free evolution over ``elapsed`` seconds towards
  ``v_inf = v_leak + r*c`` (``lif_v_inf``), written as ``lif_relax(v, lif_decay(elapsed, tau), v_inf)``
  so that an engine may memoise the decay factor and still apply this very rule;
- ``lif_receive(v, w, gain)``: input spike(s) of total weight ``w`` -> ``v + gain*w``, ``gain = r/tau``;
- ``lif_margin(v, v_inf, tau, threshold)``: the free trajectory's distance to threshold as a
  ``base.first_positive`` margin (a crossing is possible only when ``v_inf > threshold``);
- then ``base.apply_reset(v, threshold, v_reset, reset_code)``.

The same functions serve LI (no spikes) and IF's receive; ALIF's membrane is LIF's.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .._jit import inline
from .base import (LIF as LIF_CODE, MARGIN_NONE, MARGIN_TWO_EXP, P_GAIN, P_R, P_TAU, P_VINF, P_VLEAK,
                   RESET_SUBTRACT, Neuron)


@dataclass(kw_only=True, eq=False)
class LIF(Neuron):
    """LIF population. ``tau`` (s), ``threshold``, ``v_reset``, ``v_leak``, ``r`` scalars or per-neuron
    arrays; ``refractory`` (s, scalar); ``reset`` = ``"value"`` (NIR: v <- v_reset) or ``"subtract"``
    (v <- v - (threshold - v_reset))."""

    kind: ClassVar[str] = "lif"
    code: ClassVar[int] = LIF_CODE
    DEFAULT_R_FROM: ClassVar[str | None] = "tau"
    PARAMS: ClassVar[tuple[str, ...]] = ("tau", "threshold", "v_reset", "v_leak", "r")

    tau: float | np.ndarray = 10e-3
    threshold: float | np.ndarray = 1.0
    v_reset: float | np.ndarray = 0.0
    v_leak: float | np.ndarray = 0.0
    r: float | np.ndarray | None = None
    refractory: float = 0.0
    reset: str = "value"

    def initial_state(self):
        return {"v": self.param("v_leak").copy()}

    def clocked_coefficients(self, dt, method="exact"):
        self._check_method(method)
        tau, r, vl = self.param("tau"), self.param("r"), self.param("v_leak")
        x = dt / tau
        a = np.exp(-x) if method == "exact" else 1.0 - x
        k = 1.0 - a if method == "exact" else x
        return {"a": a, "b0": k * vl, "kc": k * r, "g": r / tau,
                "threshold": self.param("threshold"), "v_reset": self.param("v_reset")}

    def event_parameters(self, c):
        tau, r, vl = self.param("tau"), self.param("r"), self.param("v_leak")
        return {P_TAU: tau, P_VLEAK: vl, P_R: r, P_GAIN: r / tau, P_VINF: vl + r * c,
                **self._spiking_parameters(c)}


@inline
def lif_v_inf(v_leak, r, c):
    return v_leak + r * c


@inline
def lif_decay(elapsed, tau):
    """The factor by which ``v - v_inf`` shrinks over ``elapsed`` seconds."""
    return math.exp(-elapsed / tau)


@inline
def lif_relax(v, decay, v_inf):
    return v_inf + (v - v_inf) * decay


@inline
def lif_advance(v, elapsed, tau, v_inf):
    return lif_relax(v, lif_decay(elapsed, tau), v_inf)


@inline
def lif_receive(v, w, gain):
    return v + gain * w


@inline
def lif_margin(v, v_inf, tau, threshold):
    """``v(s) - threshold = (v_inf - threshold) + (v - v_inf) e^{-s/tau}``."""
    if v_inf <= threshold:
        return MARGIN_NONE, 0.0, 0.0, 0.0, 1.0, 1.0
    return MARGIN_TWO_EXP, v - v_inf, 0.0, v_inf - threshold, tau, tau


@inline
def lif_step(v, q, masked, a, cst, g, threshold, v_reset, reset_code):
    """One clocked step (float32 operands, branch-free so that population loops vectorise):
    returns ``(u, spiked, v_after)``; a ``masked`` (refractory) neuron takes no input and cannot fire."""
    drive = g * q
    drive = np.float32(0.0) if masked else drive
    u = a * v + cst + drive
    s = (u > threshold) & (not masked)
    after = u - (threshold - v_reset) if reset_code == RESET_SUBTRACT else v_reset
    return u, s, after if s else u
