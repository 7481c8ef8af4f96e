"""Fully connected synapses (NIR ``Linear`` / ``Affine``): ``y = W x + b`` on a 1-D input."""
from __future__ import annotations

import numpy as np

from .base import Layer, TrainableArray, as_float32, init_uniform


class Linear(Layer):
    """``Linear(in_features, out_features, bias=True, seed=None)`` or ``Linear(weight=W, bias=b)``.

    ``weight``: float32 ``[out, in]``; ``bias``: float32 ``[out]`` or ``None`` (a constant current into
    the next neuron population). ``delay``: optional per-connection axonal/synaptic delays in seconds,
    float64 ``[out, in]`` (``None`` = no delay); the clocked engine needs them to be whole multiples of
    its ``dt`` (``delay_steps(dt)``), the event engine uses them as they are. Initialisation matches
    ``torch.nn.Linear`` (``layers.base.init_uniform``): ``seed`` an int or a numpy ``Generator`` draws
    from numpy, the same values anywhere; ``seed=None`` draws from torch's global generator, so
    ``torch.manual_seed`` makes it reproducible.
    """

    kind = "linear"
    weight = TrainableArray()
    bias = TrainableArray()

    def __init__(self, in_features: int | None = None, out_features: int | None = None, bias=True, *,
                 weight=None, delay=None, seed=None):
        if weight is None:
            if in_features is None or out_features is None:
                raise ValueError("Linear needs in_features and out_features, or weight=")
            weight, drawn = init_uniform((out_features, in_features), in_features, seed, bias is True)
            if bias is True:
                bias = drawn
        self.weight = as_float32(weight, "Linear weight", 2)
        if bias is True:
            bias = np.zeros(self.weight.shape[0], np.float32)
        self.bias = None if bias is None or bias is False else as_float32(bias, "Linear bias", 1)
        if self.bias is not None and self.bias.shape != (self.weight.shape[0],):
            raise ValueError(f"Linear bias shape {self.bias.shape} != ({self.weight.shape[0]},)")
        if delay is not None:
            delay = np.ascontiguousarray(np.broadcast_to(np.asarray(delay, np.float64), self.weight.shape))
            if (delay < 0).any():
                raise ValueError("Linear delays must be >= 0 seconds")
        self.delay = delay

    @property
    def in_features(self) -> int:
        return self.weight.shape[1]

    @property
    def out_features(self) -> int:
        return self.weight.shape[0]

    @property
    def has_bias(self) -> bool:
        return self.bias is not None

    def output_shape(self, input_shape):
        if tuple(input_shape) != (self.in_features,):
            raise ValueError(f"Linear expects input shape ({self.in_features},), got {tuple(input_shape)}"
                             " (put a Flatten before it)")
        return (self.out_features,)

    def delay_steps(self, dt: float) -> np.ndarray | None:
        """Per-connection delays as int64 steps of ``dt``; ValueError unless whole multiples."""
        if self.delay is None:
            return None
        return seconds_to_steps(self.delay, dt, "Linear delay")

    def arrays(self):
        out = {"weight": self.weight}
        if self.bias is not None:
            out["bias"] = self.bias
        if self.delay is not None:
            out["delay"] = self.delay
        return out

    def _repr_fields(self):
        return {"in_features": self.in_features, "out_features": self.out_features, "bias": self.has_bias,
                "delay": self.delay is not None}


def seconds_to_steps(seconds, dt: float, what: str) -> np.ndarray:
    steps = np.asarray(seconds, np.float64) / dt
    rounded = np.rint(steps)
    if np.any(np.abs(steps - rounded) > 1e-6 * np.maximum(1.0, np.abs(steps))):
        raise ValueError(f"{what}s must be whole multiples of dt={dt} s")
    return rounded.astype(np.int64)
