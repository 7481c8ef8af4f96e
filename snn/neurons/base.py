"""What every neuron model shares: the parameter dataclass base, reset codes, the engines' parameter
columns, and the numba helpers of the rules (reset, the clocked refractory counter, the root finder that
predicts threshold crossings between input spikes).

See ``snn/neurons/__init__.py`` for the semantics (spike = Dirac delta, step order, refractoriness) and
``snn/neurons/rules.py`` for how the engines call each model's rules.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from .. import surrogate as _surrogate
from .._jit import inline, kernel

RESET_SUBTRACT = 0  # v <- v - (threshold - v_reset)
RESET_VALUE = 1  # v <- v_reset (NIR's semantics)
RESET_CODES = {"subtract": RESET_SUBTRACT, "value": RESET_VALUE}
METHODS = ("exact", "euler")

# Model codes (one per model; ``rules`` dispatches on them). 0 is the network input.
INPUT, IF, LIF, CUBALIF, ALIF, LI = 0, 1, 2, 3, 4, 5

# Event-driven (exact) parameters: one float64 row per neuron (or per uniform population), these columns.
(P_TAU,         # membrane time constant (s); CubaLIF: tau_mem
 P_TAU_SYN,     # CubaLIF synaptic time constant (s)
 P_TAU_ADP,     # ALIF adaptation time constant (s)
 P_VLEAK, P_VTH, P_VRESET, P_R,
 P_GAIN,        # jump per unit input weight: r/tau (LIF, LI, ALIF), r (IF), w_in/tau_syn (CubaLIF, on I)
 P_BETA,        # ALIF threshold increase per unit adaptation
 P_C,           # constant input current from upstream biases
 P_IINF,        # CubaLIF current at rest under c: w_in c
 P_VINF,        # membrane at rest under c: v_leak + r c (CubaLIF: v_leak + r w_in c)
 P_RESET,       # RESET_SUBTRACT / RESET_VALUE
 P_REFRAC_PS,   # refractory period in picoseconds
 ) = range(14)
N_EVENT_PARAMS = 14

# Clocked coefficients (``Neuron.clocked_coefficients``): one float32 row per neuron, these columns.
(C_A, C_B0, C_KC, C_G, C_TH, C_VRESET, C_RHO, C_BETA, C_AS, C_KCI, C_AM, C_K, C_KCV,
 C_C,           # constant input current
 C_RESET,       # reset code
 C_REFSTEPS,    # refractory period in steps
 C_CONST,       # LIF/IF/LI/ALIF: b0 + kc c, in float32, as the ClockedEngine forms it
 ) = range(17)
N_CLOCKED_COEFS = 17
CLOCKED_COLUMNS = {"a": C_A, "b0": C_B0, "kc": C_KC, "g": C_G, "threshold": C_TH, "v_reset": C_VRESET,
                   "rho": C_RHO, "beta": C_BETA, "a_s": C_AS, "kc_i": C_KCI, "a_m": C_AM, "K": C_K, "kc_v": C_KCV}

# Kinds of crossing margin (``first_positive``): C + A e^{-s/tau1} + B e^{-s/tau2}; C + (A + B s) e^{-s/tau1};
# C + A + B s; or no crossing possible.
MARGIN_TWO_EXP, MARGIN_EQUAL_TAU, MARGIN_LINEAR, MARGIN_NONE = 0, 1, 2, -1

PS = 1e-12  # seconds per picosecond (the event engine's time unit)


@dataclass(kw_only=True, eq=False)
class Neuron:
    """Base of the neuron parameter dataclasses (a graph node holding a population).

    Array-valued parameters (listed in ``PARAMS``) may be Python scalars or arrays broadcastable to
    ``shape`` (per-neuron values). ``shape`` is the population's shape without batch and time (e.g.
    ``(C, H, W)`` after a conv); ``None`` until the network infers it from the upstream node.
    Times are in seconds. Parameters are fixed during training (weights and biases are trained).
    ``r=None`` (the default) means ``r = tau`` (``tau_mem`` for CubaLIF, 1 for IF): an input spike of
    weight ``w`` then raises ``v`` by exactly ``w``; NIR export writes the resolved value.
    """

    kind: ClassVar[str] = "neuron"
    code: ClassVar[int] = -1  # the model code the engines dispatch on (``rules``)
    spiking: ClassVar[bool] = True
    PARAMS: ClassVar[tuple[str, ...]] = ()
    state_names: ClassVar[tuple[str, ...]] = ("v",)
    DEFAULT_R_FROM: ClassVar[str | None] = "tau"  # r=None means r = this time constant (IF: r = 1)

    shape: tuple | None = None
    surrogate: _surrogate.Surrogate = field(default_factory=_surrogate.default)

    def __post_init__(self):
        if self.shape is not None:
            self.shape = tuple(int(s) for s in np.atleast_1d(self.shape))
            for name in self.PARAMS:  # validate broadcasting now, with a clear message
                self.param(name)
        reset = getattr(self, "reset", None)
        if reset is not None and reset not in RESET_CODES:
            raise ValueError(f"reset must be one of {sorted(RESET_CODES)}, got {reset!r}")
        ref = getattr(self, "refractory", 0.0)
        if np.ndim(ref) != 0 or float(ref) < 0:
            raise ValueError(f"refractory must be a non-negative scalar (seconds), got {ref!r}")

    # --- shapes and parameters -------------------------------------------------------------------
    @property
    def size(self) -> int:
        if self.shape is None:
            raise ValueError(f"{type(self).__name__}: shape not known yet (add it to a network first)")
        return int(np.prod(self.shape))

    def with_shape(self, shape) -> "Neuron":
        """A copy with ``shape`` set (parameters unchanged)."""
        return dataclasses.replace(self, shape=tuple(int(s) for s in shape))

    def param(self, name: str) -> np.ndarray:
        """Parameter ``name`` broadcast to the population, float64, flat (C order), length ``size``."""
        value = getattr(self, name)
        if value is None and name == "r":  # default resistance: a weight-w spike raises v by w
            value = getattr(self, self.DEFAULT_R_FROM) if self.DEFAULT_R_FROM else 1.0
        value = np.asarray(value, dtype=np.float64)
        try:
            return np.ascontiguousarray(np.broadcast_to(value, self.shape).reshape(-1))
        except ValueError:
            raise ValueError(
                f"{type(self).__name__}.{name} has shape {value.shape}, not broadcastable to {self.shape}"
            ) from None

    @property
    def reset_code(self) -> int:
        return RESET_CODES[getattr(self, "reset", "value")]

    def refractory_steps(self, dt: float) -> int:
        """Refractory period in whole steps of ``dt`` (round to nearest)."""
        return int(round(float(getattr(self, "refractory", 0.0)) / dt))

    def initial_state(self) -> dict[str, np.ndarray]:
        """Rest state, float64 flat arrays: ``v = v_leak`` (0 for IF), currents and adaptation 0."""
        raise NotImplementedError

    def clocked_coefficients(self, dt: float, method: str = "exact") -> dict[str, np.ndarray]:
        """Per-neuron coefficients of the clocked step (see the model's docstring)."""
        raise NotImplementedError

    def event_parameters(self, c: np.ndarray) -> dict[int, np.ndarray]:
        """The event-driven rules' parameters, ``{P_* column: per-neuron float64 values}``, for a constant
        input current ``c`` (per neuron, from upstream biases). Columns not given are 0."""
        raise NotImplementedError

    def _spiking_parameters(self, c) -> dict[int, np.ndarray]:
        """The columns every spiking model fills the same way (threshold, reset, refractory, c)."""
        return {P_VTH: self.param("threshold"), P_VRESET: self.param("v_reset"),
                P_RESET: np.full(self.size, float(self.reset_code)), P_C: np.asarray(c, np.float64),
                P_REFRAC_PS: np.full(self.size, float(round(float(getattr(self, "refractory", 0.0)) * 1e12)))}

    def _check_method(self, method):
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")


# --- numba helpers shared by the rules ------------------------------------------------------------

@inline
def apply_reset(v, threshold, v_reset, reset_code):
    """Membrane after a spike: subtract ``threshold - v_reset`` (code 0) or set ``v_reset`` (code 1)."""
    if reset_code == RESET_SUBTRACT:
        return v - (threshold - v_reset)
    return v_reset


@inline
def refractory_tick(ref, n_ref):
    """Clocked refractory counter at the start of a step: ``(masked, ref)``; a masked neuron drops this
    step's input and cannot fire; the counter counts down while it is masked."""
    masked = (n_ref > 0) & (ref > 0)
    return masked, (ref - np.int32(1)) if masked else ref


@inline
def refractory_after(ref, spiked, n_ref):
    """The counter after the step: ``n_ref`` when the neuron fired (and has a refractory period)."""
    return np.int32(n_ref) if (spiked & (n_ref > 0)) else ref


@inline
def in_refractory(t, t_spike, refractory_ps):
    """Event-driven: True when an input at ``t`` (ps) falls in ``(t_spike, t_spike + refractory]``."""
    e = t - t_spike
    return (e > 0) & (e <= refractory_ps)


@kernel
def _margin(kind, A, B, C, tau1, tau2, s):
    if kind == MARGIN_TWO_EXP:
        return C + A * math.exp(-s / tau1) + B * math.exp(-s / tau2)
    if kind == MARGIN_EQUAL_TAU:
        return C + (A + B * s) * math.exp(-s / tau1)
    return C + A + B * s  # MARGIN_LINEAR


@kernel
def first_positive(kind, A, B, C, tau1, tau2, horizon):
    """Smallest s in (0, horizon] (seconds) with margin(s) > 0, to ~1 ps; inf when there is none.

    The margin of a neuron's free trajectory, ``v(s) - threshold(s)``, in one of the forms of
    ``MARGIN_*`` (each model's ``*_margin`` gives it). Assumes margin(0) <= 0. The margin has at most one
    extremum ``se``; on [0, se] and [se, inf) it is monotone, so the first piece whose far end is positive
    holds the first crossing, which is bisected to half a picosecond.
    """
    if kind == MARGIN_NONE:
        return np.inf
    se = -1.0
    if kind == MARGIN_TWO_EXP:
        if A != 0.0 and B != 0.0 and (A > 0.0) != (B > 0.0) and tau1 != tau2:
            r = -(B * tau1) / (A * tau2)
            if r > 0.0:
                se = math.log(r) / (1.0 / tau2 - 1.0 / tau1)
    elif kind == MARGIN_EQUAL_TAU and B != 0.0:
        se = tau1 - A / B
    lo = 0.0
    hi = -1.0
    if se > 0.0 and se < horizon:
        if _margin(kind, A, B, C, tau1, tau2, se) > 0.0:
            hi = se
        else:
            lo = se
    if hi < 0.0:
        if _margin(kind, A, B, C, tau1, tau2, horizon) <= 0.0:
            return np.inf
        # monotone increasing from lo; tighten the bracket geometrically before bisecting
        hi = horizon
        step = max(tau1, tau2) if kind != MARGIN_LINEAR else horizon
        while lo + step < hi and _margin(kind, A, B, C, tau1, tau2, lo + step) <= 0.0:
            lo += step
            step *= 2.0
        if lo + step < hi:
            hi = lo + step
    for _ in range(200):
        if hi - lo <= 0.5 * PS:
            break
        mid = 0.5 * (lo + hi)
        if _margin(kind, A, B, C, tau1, tau2, mid) > 0.0:
            hi = mid
        else:
            lo = mid
    return hi
