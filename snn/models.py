"""Ready-made spiking networks for event classification, built from the framework's layers only, so each
exports to NIR as it is (``net.to_nir(strict=True)``: LIF neurons reset to a value, no refractory period,
an ``LI`` readout) and runs on both engines.

=============  ======================  =================================================================
name           input                   layers
=============  ======================  =================================================================
``nmnist``     ``(2, 34, 34)``         conv 5x5 -> LIF -> sum-pool 2 -> conv 3x3 -> LIF -> sum-pool 2 ->
                                       linear -> LI (N-MNIST-sized saccade crops)
``gesture``    ``(2, 128, 128)``       sum-pool 4 (a DVS128 frame to 32x32) -> 3 x (conv 3x3 -> LIF ->
                                       sum-pool 2) -> linear -> LI (DVS128 Gesture)
``dense``      any ``(C, H, W)`` / (n,)  flatten -> linear -> LIF (x len(hidden)) -> linear -> LI
=============  ======================  =================================================================

``build(name, **options)`` makes one by name; every builder takes ``n_classes``, ``dt`` (s), ``tau`` (s,
the LIF membranes; the readout's is ``2 tau``) and ``seed`` (layer ``k`` is initialised from
``seed + k``: the same seed gives the same network). ``RECIPES`` holds each model's default training
recipe (input grid, augmentation, optimiser), which ``snn train`` uses.
"""
from __future__ import annotations

import numpy as np

from .graph import Network, Sequential
from .layers import Conv2d, Flatten, Linear, SumPool2d
from .neurons import LI, LIF


class _Seeds:
    def __init__(self, seed):
        self.seed, self.k = seed, 0

    def __call__(self):
        self.k += 1
        return None if self.seed is None else int(self.seed) + self.k - 1


def _pooled(n: int, k: int) -> int:
    return (n - k) // k + 1


def nmnist(input_shape=(2, 34, 34), n_classes: int = 10, channels=(16, 32), dt: float = 0.03,
           tau: float = 0.05, seed: int | None = 0) -> Network:
    """Convolutional SNN for N-MNIST-sized input (``(2, 34, 34)``: OFF/ON counts per step)."""
    c, h, w = input_shape
    s = _Seeds(seed)
    c1, c2 = channels
    h2, w2 = _pooled(_pooled(h, 2), 2), _pooled(_pooled(w, 2), 2)
    return Sequential(
        Conv2d(c, c1, 5, padding=2, seed=s()), LIF(tau=tau), SumPool2d(2),
        Conv2d(c1, c2, 3, padding=1, seed=s()), LIF(tau=tau), SumPool2d(2), Flatten(),
        Linear(c2 * h2 * w2, n_classes, seed=s()), LI(tau=2 * tau),
        input_shape=tuple(input_shape), dt=dt)


def gesture(input_shape=(2, 128, 128), n_classes: int = 11, channels=(16, 32, 64), dt: float = 0.025,
            tau: float = 0.1, seed: int | None = 0) -> Network:
    """Convolutional SNN for DVS128 Gesture (``(2, 128, 128)``), pooled to 32x32 at its input."""
    c, h, w = input_shape
    s = _Seeds(seed)
    layers: list = [SumPool2d(4)]
    h, w = _pooled(h, 4), _pooled(w, 4)
    prev = c
    for ch in channels:
        layers += [Conv2d(prev, ch, 3, padding=1, seed=s()), LIF(tau=tau), SumPool2d(2)]
        h, w, prev = _pooled(h, 2), _pooled(w, 2), ch
    layers += [Flatten(), Linear(prev * h * w, n_classes, seed=s()), LI(tau=2 * tau)]
    return Sequential(*layers, input_shape=tuple(input_shape), dt=dt)


def dense(input_shape=(2, 34, 34), n_classes: int = 10, hidden=(256,), dt: float = 0.03, tau: float = 0.05,
          seed: int | None = 0) -> Network:
    """Fully connected SNN on any input (flattened)."""
    s = _Seeds(seed)
    n = int(np.prod(input_shape))
    layers: list = [Flatten()] if len(input_shape) > 1 else []
    for hdim in hidden:
        layers += [Linear(n, int(hdim), seed=s()), LIF(tau=tau)]
        n = int(hdim)
    layers += [Linear(n, n_classes, seed=s()), LI(tau=2 * tau)]
    return Sequential(*layers, input_shape=tuple(input_shape), dt=dt)


MODELS = {"nmnist": nmnist, "gesture": gesture, "dense": dense}

#: Default training recipe per model: the input grid (``dt`` s, ``n_steps`` per sample, from ``t_start = 0``),
#: the augmentation (transform specs, ``encoders.datasets.transforms.from_spec``) and the optimiser.
RECIPES = {
    "nmnist": {"sensor_size": (34, 34), "dt": 0.03, "n_steps": 10, "epochs": 20, "batch_size": 32, "lr": 3e-3,
               "optimizer": "adam", "schedule": "onecycle", "weight_decay": 0.0, "val_fraction": 0.2,
               "augment": [{"name": "RandomShift", "max_shift": 2}]},
    "gesture": {"sensor_size": (128, 128), "dt": 0.025, "n_steps": 60, "epochs": 30, "batch_size": 16,
                "lr": 2e-3, "optimizer": "adam", "schedule": "onecycle", "weight_decay": 0.0, "val_fraction": 0.2,
                "augment": [{"name": "RandomShift", "max_shift": 8}, {"name": "RandomDrop", "p": 0.1}]},
    "dense": {"sensor_size": None, "dt": 0.03, "n_steps": 10, "epochs": 20, "batch_size": 32, "lr": 2e-3,
              "optimizer": "adam", "schedule": "onecycle", "weight_decay": 0.0, "val_fraction": 0.2,
              "augment": []},
}


def build(name: str, **options) -> Network:
    """The model ``name`` (one of ``MODELS``) with ``options`` passed to its builder."""
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r} (one of {', '.join(MODELS)})")
    return MODELS[name](**options)


__all__ = ["nmnist", "gesture", "dense", "MODELS", "RECIPES", "build"]
