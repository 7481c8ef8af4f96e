"""Surrogate gradients: the spike is a Heaviside step forward, a smooth pseudo-derivative backward.

Each surrogate ``s`` defines, for ``x = v - threshold``:

- ``s.derivative(x)``: the pseudo-derivative used in backprop (peak value 1 at ``x = 0`` for
  fast-sigmoid and arctan scaled as below, ``1/width`` area-normalised for the triangle);
- ``s.primitive(x)``: a smooth function whose derivative is exactly ``s.derivative`` (a "soft
  Heaviside"). A model with the Heaviside replaced by ``primitive`` is an ordinary smooth function,
  which is what the gradient tests differentiate numerically;
- ``s.code`` / ``s.param``: the integer code and float parameter the clocked engine's numba kernels
  take (``SURROGATE_CODES``).

Parameters: ``FastSigmoid(scale)``: 1 / (1 + scale*|x|)^2 (SuperSpike, Zenke & Ganguli 2018);
``ArcTan(scale)``: 1 / (1 + (pi*scale*x/2)^2) (Fang et al. 2021, peak 1);
``Triangle(width)``: max(0, 1 - |x|/width) / width (Bellec et al. 2018 use width = threshold).
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np


def _is_tensor(x) -> bool:
    """A torch tensor? (without importing torch: a tensor exists only once torch is imported)"""
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(x, torch.Tensor)

SURROGATE_CODES = {"fast_sigmoid": 0, "arctan": 1, "triangle": 2}


@dataclass(frozen=True)
class Surrogate:
    name = "base"

    @property
    def code(self) -> int:
        return SURROGATE_CODES[self.name]

    @property
    def param(self) -> float:
        raise NotImplementedError

    def derivative(self, x):
        raise NotImplementedError

    def primitive(self, x):
        raise NotImplementedError

    def to_dict(self) -> dict:
        return {"name": self.name, "param": float(self.param)}


@dataclass(frozen=True)
class FastSigmoid(Surrogate):
    scale: float = 10.0
    name = "fast_sigmoid"

    @property
    def param(self) -> float:
        return self.scale

    def derivative(self, x):
        return 1.0 / (1.0 + self.scale * abs(x)) ** 2

    def primitive(self, x):
        return _fs_primitive(x, self.scale)


def _fs_primitive(x, k):
    # d/dx [x / (1 + k|x|)] = 1 / (1 + k|x|)^2, so the primitive is 0.5 + x / (1 + k|x|) (limits 0.5 +- 1/k)
    return 0.5 + x / (1.0 + k * abs(x))


@dataclass(frozen=True)
class ArcTan(Surrogate):
    scale: float = 2.0
    name = "arctan"

    @property
    def param(self) -> float:
        return self.scale

    def derivative(self, x):
        return 1.0 / (1.0 + (math.pi * self.scale * x / 2.0) ** 2)

    def primitive(self, x):
        a = math.pi * self.scale / 2.0
        at = sys.modules["torch"].atan if _is_tensor(x) else np.arctan
        return 0.5 + at(a * x) / a


@dataclass(frozen=True)
class Triangle(Surrogate):
    width: float = 1.0
    name = "triangle"

    @property
    def param(self) -> float:
        return self.width

    def derivative(self, x):
        w = self.width
        d = 1.0 - abs(x) / w
        return (d.clamp(min=0.0) if _is_tensor(x) else np.maximum(d, 0.0)) / w

    def primitive(self, x):
        # integral of the triangle: piecewise quadratic from 0 (x <= -w) to 1 (x >= w); C1-smooth
        w = self.width
        if _is_tensor(x):
            y = x.clamp(-w, w) / w
            return sys.modules["torch"].where(y < 0, 0.5 * (1 + y) ** 2, 1 - 0.5 * (1 - y) ** 2)
        y = np.clip(x, -w, w) / w
        return np.where(y < 0, 0.5 * (1 + y) ** 2, 1 - 0.5 * (1 - y) ** 2)


def from_dict(d: dict) -> Surrogate:
    """Inverse of ``Surrogate.to_dict`` (used by save/load)."""
    name, p = d["name"], float(d["param"])
    if name == "fast_sigmoid":
        return FastSigmoid(p)
    if name == "arctan":
        return ArcTan(p)
    if name == "triangle":
        return Triangle(p)
    raise ValueError(f"unknown surrogate {name!r}; known: {sorted(SURROGATE_CODES)}")


def default() -> Surrogate:
    return FastSigmoid(10.0)
