"""mahowald ``snn``: the spike simulator (neurons, layers, the network graph, two engines, NIR).

The event-driven engine and everything it needs import numpy and numba only; ``ClockedEngine`` and
``train`` (torch) are imported on first use, so a torch-free host can run ``snn.EventEngine``.
"""
import encoders  # noqa: F401  (sets up the shared numba cache before any kernel compiles)

from . import surrogate
from .engines.event import EventEngine
from .graph import Edge, GraphError, Input, Network, Output, Sequential
from .io import load, save
from .layers import Conv2d, Delay, Flatten, Layer, Linear, Recurrent, SumPool2d
from .neurons import ALIF, IF, LI, LIF, CubaLIF, Neuron
from .nir_io import from_nir, to_nir
from .surrogate import ArcTan, FastSigmoid, Triangle


def __getattr__(name):  # the torch parts, on first use
    import importlib
    if name == "ClockedEngine":
        return importlib.import_module(".engines.clocked", __name__).ClockedEngine
    if name in ("train", "bridge"):
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'snn' has no attribute {name!r}")


__all__ = [
    "Network", "Sequential", "Input", "Output", "Edge", "GraphError",
    "Layer", "Linear", "Conv2d", "SumPool2d", "Flatten", "Delay", "Recurrent",
    "Neuron", "LIF", "CubaLIF", "IF", "ALIF", "LI",
    "surrogate", "train", "FastSigmoid", "ArcTan", "Triangle",
    "ClockedEngine", "EventEngine", "to_nir", "from_nir", "save", "load", "bridge",
]
