"""2-D convolution synapses (NIR ``Conv2d``), input ``(C, H, W)``."""
from __future__ import annotations

import numpy as np

from .base import Layer, TrainableArray, as_float32, init_uniform, pair


class Conv2d(Layer):
    """``Conv2d(in_channels, out_channels, kernel_size, stride=1, padding=0, dilation=1, groups=1,
    bias=True, seed=None)`` or ``Conv2d(weight=W, bias=b, stride=..., ...)``.

    ``weight``: float32 ``[out, in/groups, kh, kw]`` (cross-correlation, as torch and NIR);
    ``bias``: float32 ``[out]`` or ``None``; ``stride``, ``padding`` (zeros), ``dilation``: int pairs.
    Initialisation as ``torch.nn.Conv2d`` (see ``Linear``; ``seed`` as there).
    """

    kind = "conv2d"
    weight = TrainableArray()
    bias = TrainableArray()

    def __init__(self, in_channels=None, out_channels=None, kernel_size=None, stride=1, padding=0,
                 dilation=1, groups=1, bias=True, *, weight=None, seed=None):
        self.groups = int(groups)
        if weight is None:
            if in_channels is None or out_channels is None or kernel_size is None:
                raise ValueError("Conv2d needs in_channels, out_channels, kernel_size, or weight=")
            if in_channels % self.groups or out_channels % self.groups:
                raise ValueError("in_channels and out_channels must be divisible by groups")
            kh, kw = pair(kernel_size, "kernel_size")
            weight, drawn = init_uniform((out_channels, in_channels // self.groups, kh, kw),
                                         in_channels // self.groups * kh * kw, seed, bias is True)
            if bias is True:
                bias = drawn
        self.weight = as_float32(weight, "Conv2d weight", 4)
        if self.weight.shape[0] % self.groups:
            raise ValueError("out_channels must be divisible by groups")
        if bias is True:
            bias = np.zeros(self.weight.shape[0], np.float32)
        self.bias = None if bias is None or bias is False else as_float32(bias, "Conv2d bias", 1)
        if self.bias is not None and self.bias.shape != (self.weight.shape[0],):
            raise ValueError(f"Conv2d bias shape {self.bias.shape} != ({self.weight.shape[0]},)")
        self.stride = pair(stride, "stride")
        self.padding = pair(padding, "padding")
        self.dilation = pair(dilation, "dilation")
        if min(self.stride) < 1 or min(self.dilation) < 1:
            raise ValueError("stride and dilation must be >= 1")

    @property
    def in_channels(self) -> int:
        return self.weight.shape[1] * self.groups

    @property
    def out_channels(self) -> int:
        return self.weight.shape[0]

    @property
    def kernel_size(self) -> tuple[int, int]:
        return tuple(self.weight.shape[2:])

    @property
    def has_bias(self) -> bool:
        return self.bias is not None

    def output_shape(self, input_shape):
        if len(input_shape) != 3 or input_shape[0] != self.in_channels:
            raise ValueError(f"Conv2d expects input shape ({self.in_channels}, H, W), got {tuple(input_shape)}")
        out = [self.out_channels]
        for i in range(2):
            n = (input_shape[1 + i] + 2 * self.padding[i] - self.dilation[i] * (self.kernel_size[i] - 1) - 1)
            n = n // self.stride[i] + 1
            if n < 1:
                raise ValueError(f"Conv2d output would be empty for input shape {tuple(input_shape)}")
            out.append(n)
        return tuple(out)

    def arrays(self):
        return {"weight": self.weight} | ({"bias": self.bias} if self.bias is not None else {})

    def _repr_fields(self):
        return {"in_channels": self.in_channels, "out_channels": self.out_channels,
                "kernel_size": self.kernel_size, "stride": self.stride, "padding": self.padding,
                "dilation": self.dilation, "groups": self.groups, "bias": self.has_bias}
