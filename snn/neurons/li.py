"""Leaky integrator (NIR ``LI``): ``tau dv/dt = (v_leak - v) + r*I``, no spikes; its output is ``v``.

Clocked step: ``lif.lif_step`` with LIF's coefficients (exact or euler) and an infinite threshold; the
output at a step is ``u`` (the membrane just after that step's input), and ``v = u``.

Event-driven rules: LIF's (``lif_advance``, ``lif_receive``; re-exported here as ``li_advance`` and
``li_receive``). An LI is a readout: it may feed only output nodes (its output is an analog value, not
spikes).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .base import LI as LI_CODE
from .base import P_C, P_GAIN, P_R, P_RESET, P_TAU, P_VINF, P_VLEAK, P_VTH, RESET_VALUE, Neuron
from .lif import lif_advance as li_advance  # noqa: F401  (LI's membrane rule is LIF's)
from .lif import lif_receive as li_receive  # noqa: F401


@dataclass(kw_only=True, eq=False)
class LI(Neuron):
    """Leaky-integrator population: ``tau`` (s), ``v_leak``, ``r`` scalars or per-neuron arrays."""

    kind: ClassVar[str] = "li"
    code: ClassVar[int] = LI_CODE
    spiking: ClassVar[bool] = False
    DEFAULT_R_FROM: ClassVar[str | None] = "tau"
    PARAMS: ClassVar[tuple[str, ...]] = ("tau", "v_leak", "r")

    tau: float | np.ndarray = 10e-3
    v_leak: float | np.ndarray = 0.0
    r: float | np.ndarray | None = None

    def initial_state(self):
        return {"v": self.param("v_leak").copy()}

    def clocked_coefficients(self, dt, method="exact"):
        self._check_method(method)
        tau, r, vl = self.param("tau"), self.param("r"), self.param("v_leak")
        x = dt / tau
        a = np.exp(-x) if method == "exact" else 1.0 - x
        k = 1.0 - a if method == "exact" else x
        n = self.size
        return {"a": a, "b0": k * vl, "kc": k * r, "g": r / tau,
                "threshold": np.full(n, np.inf), "v_reset": np.zeros(n)}

    def event_parameters(self, c):
        tau, r, vl = self.param("tau"), self.param("r"), self.param("v_leak")
        n = self.size
        return {P_TAU: tau, P_VLEAK: vl, P_R: r, P_GAIN: r / tau, P_VINF: vl + r * c, P_C: np.asarray(c, np.float64),
                P_VTH: np.full(n, np.inf), P_RESET: np.full(n, float(RESET_VALUE))}
