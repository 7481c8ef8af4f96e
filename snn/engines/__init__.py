"""The two engines that run a ``snn.Network``: ``ClockedEngine`` (torch, fixed dt, differentiable) and
``EventEngine`` (numba, event-driven; ``snn/engines/event.py``). On the same time grid they give the
same spikes (semantics in ``snn.neurons``). The event engine needs numpy and numba only: importing it
does not import torch.
"""


def __getattr__(name):  # each engine is imported on first use (torch for one, numba kernels for the other)
    if name == "EventEngine":
        from .event import EventEngine
        return EventEngine
    if name == "ClockedEngine":
        from .clocked import ClockedEngine
        return ClockedEngine
    raise AttributeError(f"module 'snn.engines' has no attribute {name!r}")


__all__ = ["ClockedEngine", "EventEngine"]
