"""Adaptive LIF (threshold adaptation, Bellec et al. 2018): membrane as LIF,
``tau_adapt da/dt = -a``, effective threshold ``threshold + beta*a``, and ``a += 1`` at each spike.
NIR has no such node: ``to_nir`` refuses ALIF unless asked to approximate (see ``snn.nir_io``);
``snn.save``/``snn.load`` keep it exactly.

Clocked step (``alif_step``; state ``(v, a)``):

    a = rho*a                         exact: rho = exp(-dt/tau_adapt); euler: 1 - dt/tau_adapt
    u = a_m*v + cst + g*q             LIF's coefficients (``a`` there is ``a_m`` here), cst = b0 + kc*c
    z = u > threshold + beta*a ; a += z ; v = reset(u) where z  (subtract removes threshold - v_reset)

Event-driven rules (numba): ``alif_advance(v, a, elapsed, tau_mem, tau_adapt, v_inf)`` -> ``(v, a)``;
``alif_receive = lif_receive`` (gain ``r/tau``); ``alif_margin(v, a, v_inf, tau, tau_adapt, threshold,
beta)``; after a spike ``a += 1`` and ``base.apply_reset`` on ``v``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .._jit import inline
from .base import ALIF as ALIF_CODE
from .base import (MARGIN_TWO_EXP, P_BETA, P_GAIN, P_R, P_TAU, P_TAU_ADP, P_VINF, P_VLEAK, RESET_SUBTRACT,
                   Neuron)
from .lif import lif_receive as alif_receive  # noqa: F401  (ALIF's membrane takes inputs as LIF's)


@dataclass(kw_only=True, eq=False)
class ALIF(Neuron):
    """ALIF population: LIF's parameters (``tau`` is the membrane's) plus ``tau_adapt`` (s) and
    ``beta`` (threshold increase per unit adaptation), scalars or per-neuron arrays."""

    kind: ClassVar[str] = "alif"
    code: ClassVar[int] = ALIF_CODE
    DEFAULT_R_FROM: ClassVar[str | None] = "tau"
    PARAMS: ClassVar[tuple[str, ...]] = ("tau", "tau_adapt", "beta", "threshold", "v_reset", "v_leak", "r")
    state_names: ClassVar[tuple[str, ...]] = ("v", "a")

    tau: float | np.ndarray = 10e-3
    tau_adapt: float | np.ndarray = 100e-3
    beta: float | np.ndarray = 0.2
    threshold: float | np.ndarray = 1.0
    v_reset: float | np.ndarray = 0.0
    v_leak: float | np.ndarray = 0.0
    r: float | np.ndarray | None = None
    refractory: float = 0.0
    reset: str = "value"

    def initial_state(self):
        return {"v": self.param("v_leak").copy(), "a": np.zeros(self.size)}

    def clocked_coefficients(self, dt, method="exact"):
        self._check_method(method)
        tau, r, vl, ta = self.param("tau"), self.param("r"), self.param("v_leak"), self.param("tau_adapt")
        x = dt / tau
        a = np.exp(-x) if method == "exact" else 1.0 - x
        k = 1.0 - a if method == "exact" else x
        rho = np.exp(-dt / ta) if method == "exact" else 1.0 - dt / ta
        return {"a": a, "b0": k * vl, "kc": k * r, "g": r / tau, "rho": rho, "beta": self.param("beta"),
                "threshold": self.param("threshold"), "v_reset": self.param("v_reset")}

    def event_parameters(self, c):
        tau, r, vl = self.param("tau"), self.param("r"), self.param("v_leak")
        return {P_TAU: tau, P_VLEAK: vl, P_R: r, P_GAIN: r / tau, P_VINF: vl + r * c,
                P_TAU_ADP: self.param("tau_adapt"), P_BETA: self.param("beta"), **self._spiking_parameters(c)}


@inline
def alif_advance(v, a, elapsed, tau_mem, tau_adapt, v_inf):
    return v_inf + (v - v_inf) * math.exp(-elapsed / tau_mem), a * math.exp(-elapsed / tau_adapt)


@inline
def alif_margin(v, a, v_inf, tau_mem, tau_adapt, threshold, beta):
    """``v(s) - (threshold + beta a(s)) = (v_inf - threshold) + (v - v_inf) e^{-s/tau_mem}
    - beta a e^{-s/tau_adapt}``."""
    return MARGIN_TWO_EXP, v - v_inf, -beta * a, v_inf - threshold, tau_mem, tau_adapt


@inline
def alif_step(v, ad, q, masked, a, cst, g, threshold, v_reset, rho, beta, reset_code):
    """One clocked step (float32): returns ``(u, adaptation before the spike, spiked, v_after, a_after)``."""
    adk = rho * ad
    theta = threshold + beta * adk
    drive = g * q
    drive = np.float32(0.0) if masked else drive
    u = a * v + cst + drive
    s = (u > theta) & (not masked)
    after = u - (threshold - v_reset) if reset_code == RESET_SUBTRACT else v_reset
    return u, adk, s, after if s else u, adk + (np.float32(1.0) if s else np.float32(0.0))
