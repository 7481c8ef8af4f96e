"""Integrate-and-fire neuron (NIR ``IF``): ``dv/dt = r*I``, spike when ``v > threshold``, then reset.

Clocked step: ``lif.lif_step`` with ``a = 1``, ``b0 = 0``, ``kc = r*dt`` and ``g = r`` (exact for both
methods; a delta of weight ``w`` jumps ``v`` by ``r*w``); rest state ``v = 0``.

Event-driven rules (numba): ``if_advance(v, elapsed, r, c)`` -> ``v + r*c*elapsed``;
``if_receive(v, w, r)`` -> ``v + r*w`` (``lif_receive`` with ``gain = r``); ``if_margin(v, r, c,
threshold)`` (a crossing needs a positive bias current: linear margin); then ``base.apply_reset``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .._jit import inline
from .base import IF as IF_CODE
from .base import MARGIN_LINEAR, MARGIN_NONE, P_GAIN, P_R, Neuron


@dataclass(kw_only=True, eq=False)
class IF(Neuron):
    """IF population: ``threshold``, ``v_reset``, ``r`` scalars or per-neuron arrays; ``refractory``
    (s); ``reset`` ``"value"`` | ``"subtract"``."""

    kind: ClassVar[str] = "if"
    code: ClassVar[int] = IF_CODE
    DEFAULT_R_FROM: ClassVar[str | None] = None
    PARAMS: ClassVar[tuple[str, ...]] = ("threshold", "v_reset", "r")

    threshold: float | np.ndarray = 1.0
    v_reset: float | np.ndarray = 0.0
    r: float | np.ndarray | None = None
    refractory: float = 0.0
    reset: str = "value"

    def initial_state(self):
        return {"v": np.zeros(self.size)}

    def clocked_coefficients(self, dt, method="exact"):
        self._check_method(method)
        r = self.param("r")
        n = self.size
        return {"a": np.ones(n), "b0": np.zeros(n), "kc": r * dt, "g": r.copy(),
                "threshold": self.param("threshold"), "v_reset": self.param("v_reset")}

    def event_parameters(self, c):
        r = self.param("r")
        return {P_R: r, P_GAIN: r.copy(), **self._spiking_parameters(c)}


@inline
def if_advance(v, elapsed, r, c):
    return v + r * c * elapsed


@inline
def if_receive(v, w, r):
    return v + r * w


@inline
def if_margin(v, r, c, threshold):
    """``v(s) - threshold = (v - threshold) + r c s``."""
    rate = r * c
    if rate <= 0.0:
        return MARGIN_NONE, 0.0, 0.0, 0.0, 1.0, 1.0
    return MARGIN_LINEAR, v - threshold, rate, 0.0, 1.0, 1.0
