"""The base of stateless graph nodes (synapses and shape operations), their trainable arrays and their
initialisation."""
from __future__ import annotations

import math
from typing import ClassVar

import numpy as np


class TrainableArray:
    """A layer's trainable array (``weight``, ``bias``): one copy, shared with the engine that trains it.

    The layer owns a numpy float32 array. A ``ClockedEngine`` on the CPU makes its torch Parameter a view of
    that very array (``torch.from_numpy``), so an optimiser step changes the layer's array in place. Where
    the Parameter cannot share it (another device, or code that replaced the Parameter's data), reading the
    attribute copies the Parameter's current values into the layer's array first. Either way what you read
    (and what ``snn.save``, ``to_nir`` and a new ``EventEngine`` read) is what the engine trains: the
    network cannot hold stale weights. Assigning a new array updates the bound Parameter too.
    """

    def __set_name__(self, owner, name):
        self.name = name

    def __get__(self, layer, owner=None):
        if layer is None:
            return self
        arr = layer.__dict__.get(self.name)
        param = layer.__dict__.get("_bound", {}).get(self.name)
        if param is not None and arr is not None:
            _pull(arr, param)
        return arr

    def __set__(self, layer, value):
        layer.__dict__[self.name] = value
        bound = layer.__dict__.get("_bound", {})
        param = bound.get(self.name)
        if param is None:
            return
        if value is None or tuple(value.shape) != tuple(param.shape):
            del bound[self.name]  # no longer the engine's array: the engine keeps its own
            return
        _push(value, param)


def _shares(arr: np.ndarray, param) -> bool:
    return param.device.type == "cpu" and param.data_ptr() == arr.ctypes.data and arr.flags.c_contiguous


def _pull(arr: np.ndarray, param):
    if not _shares(arr, param):
        arr[...] = param.detach().cpu().numpy()


def _push(arr: np.ndarray, param):
    import torch
    with torch.no_grad():
        if param.device.type == "cpu" and arr.flags.c_contiguous and arr.dtype == np.float32:
            param.data = torch.from_numpy(arr)
        else:
            param.copy_(torch.from_numpy(np.ascontiguousarray(arr)))


class Layer:
    """A stateless node: ``y(t) = f(x(t))`` applied independently at each time step.

    Shapes exclude batch and time. ``output_shape(input_shape)`` checks and infers shapes;
    ``has_bias`` says whether the layer adds a constant (a bias current into the next neuron).
    Parameters are numpy float32 arrays (the one copy: see ``TrainableArray``).
    """

    kind: ClassVar[str] = "layer"
    has_bias: bool = False

    def output_shape(self, input_shape: tuple) -> tuple:
        raise NotImplementedError

    def arrays(self) -> dict[str, np.ndarray]:
        """The layer's parameter arrays by name (weights, biases, delays), for engines and I/O."""
        return {}

    def bind(self, name: str, param):
        """Make torch Parameter ``param`` the trained copy of array ``name`` (see ``TrainableArray``)."""
        self.__dict__.setdefault("_bound", {})[name] = param

    def __getstate__(self):  # pickling / deepcopy: the current values, without the engine's Parameters
        state = dict(self.__dict__)
        for name in state.pop("_bound", {}):
            state[name] = getattr(self, name).copy()
        return state

    def __repr__(self):
        fields = ", ".join(f"{k}={v!r}" for k, v in self._repr_fields().items())
        return f"{type(self).__name__}({fields})"

    def _repr_fields(self) -> dict:
        return {}


def init_uniform(weight_shape, fan_in: int, seed, bias: bool):
    """Initial ``(weight, bias or None)`` as ``torch.nn.Linear`` / ``Conv2d`` draw them: weights from
    Kaiming-uniform with ``a = sqrt(5)`` (bound ``1/sqrt(fan_in)``), biases uniform in ``+-1/sqrt(fan_in)``.

    ``seed`` (an int or a ``numpy.random.Generator``): drawn from ``numpy.random.default_rng(seed)``, the
    same values wherever it runs. ``seed=None``: drawn from torch's global generator, exactly the values
    ``torch.nn.Linear`` / ``Conv2d`` would get, so ``torch.manual_seed`` makes a network reproducible;
    without torch installed, from numpy's global generator (``numpy.random.seed``).
    """
    bound = 1.0 / math.sqrt(fan_in) if fan_in > 0 else 0.0
    if seed is not None:
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        w = rng.uniform(-bound, bound, size=weight_shape)
        return w, (rng.uniform(-bound, bound, size=weight_shape[0]) if bias else None)
    try:
        import torch
    except ImportError:
        w = np.random.uniform(-bound, bound, size=weight_shape)
        return w, (np.random.uniform(-bound, bound, size=weight_shape[0]) if bias else None)
    w = torch.empty(tuple(weight_shape))
    torch.nn.init.kaiming_uniform_(w, a=math.sqrt(5))
    b = torch.empty(weight_shape[0]).uniform_(-bound, bound) if bias else None
    return w.numpy(), (None if b is None else b.numpy())


def as_float32(a, name: str, ndim: int | None = None) -> np.ndarray:
    arr = np.ascontiguousarray(np.asarray(a, dtype=np.float32))
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimensions, got shape {arr.shape}")
    return arr


def pair(v, name: str) -> tuple[int, int]:
    t = tuple(int(x) for x in np.atleast_1d(v))
    if len(t) == 1:
        t = t * 2
    if len(t) != 2 or min(t) < 0:
        raise ValueError(f"{name} must be an int or a pair of non-negative ints, got {v!r}")
    return t
