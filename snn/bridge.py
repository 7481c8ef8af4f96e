"""The network's two edges: events (or a stream) into the input layer, output spikes back to events.

- ``to_input(source, net, dt=None, t0=None, n_steps=None)`` -> ``Raster``: the network input of the
  ``ClockedEngine`` (``[T, *net.input_shape]`` spike counts per grid step). The ``EventEngine`` takes the
  events themselves; both map an event to the same input neuron (``(p, y, x)`` for an input ``(2, H, W)``,
  ``(y, x)`` for ``(1, H, W)`` / ``(H, W)``, a field ``index`` otherwise) and bin on the same grid, so the
  engines see the same input.
- ``spikes_to_events(spikes, engine, node=None, ...)`` -> an event array (or an ``encoders.Recording``):
  output spikes in the event record, so that a network's output can be written to MCAP, shown by
  ``snn view``, evaluated like any event stream or fed to another network. A population of shape
  ``(C, H, W)`` with C = 1 or 2 maps to ``(x, y, p = c)``; ``(H, W)`` to ``(x, y, p = 1)``; a 1-D one to
  ``(x = index, y = 0, p = 1)``. Raster outputs of the ``ClockedEngine`` (``[T, ...]`` counts) convert too.
- ``spikes_to_raster(spikes, engine, node, n_steps, ...)``: event-engine spikes as dense ``[T, *shape]``
  counts on a grid, to compare with the ``ClockedEngine``.

Time (``docs/time.md``, ``encoders.timeline``): a grid is ``t0 + k dt``, its origin ``t0`` the first
event's time unless given (the ``EventEngine``'s origin follows the same rule), step ``k`` holds
``t0 + k dt <= t < t0 + (k + 1) dt``. Camera events are binned by ``encoders.representations.bin_events``,
the framework's one binning; a ``Raster`` carries its ``t0`` (us) and ``dt`` (s), so outputs map back to
the input's clock. Event records have microsecond times: converting spikes to events keeps ``t`` and drops
the sub-microsecond ``t_ps``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import encoders
from encoders.events import EVENT_DTYPE
from encoders.representations import bin_events, iter_chunks
from encoders.timeline import grid_origin, grid_steps, seconds_to_ps, step_times


@dataclass(frozen=True)
class Raster:
    """Spike counts on a time grid: ``values`` ``[T, *shape]`` float32; step ``k`` is the time
    ``t0 + k dt`` (``t0`` in us on the input's clock, ``dt`` in s). ``np.asarray(raster)`` is ``values``."""

    values: np.ndarray
    t0: int
    dt: float

    @property
    def n_steps(self) -> int:
        return int(self.values.shape[0])

    @property
    def dt_ps(self) -> int:
        return seconds_to_ps(self.dt)

    def times(self):
        """(``t`` us, ``t_ps``) of every step."""
        return step_times(np.arange(self.n_steps), self.t0, self.dt_ps)

    def tensor(self, device=None):
        """torch ``[T, 1, *shape]`` (a batch of one), as ``ClockedEngine.run`` takes it."""
        import torch
        return torch.from_numpy(np.ascontiguousarray(self.values))[:, None].to(device or "cpu")

    def __array__(self, dtype=None, copy=None):
        return self.values if dtype is None else self.values.astype(dtype)


def _dt_of(net, dt):
    dt = getattr(net, "dt", None) if dt is None else dt
    if not dt:
        raise ValueError("to_input needs a time step: give dt (seconds) or set the network's dt")
    return float(dt)


def to_input(source, net, dt: float | None = None, t0: int | None = None, n_steps: int | None = None) -> Raster:
    """Bin ``source`` into the network input of ``net`` on the grid ``t0 + k dt`` (see the module docstring).

    ``source``: an event array, a ``Recording``, an ``EventStream`` or any iterable of chunks (read once),
    or generic input spikes (fields ``t`` in us and ``index``). ``dt`` (s) defaults to ``net.dt``; ``t0``
    (us) to the first event's time; ``n_steps`` to the step of the last event (later events are left out).
    ``net`` may also be an input shape.
    """
    shape = tuple(net) if isinstance(net, (tuple, list)) else tuple(net.input_shape)
    dt = _dt_of(None if isinstance(net, (tuple, list)) else net, dt)
    dt_ps = seconds_to_ps(dt)
    if isinstance(source, encoders.Recording):
        source = source.events
    chunks = iter_chunks(source) if _is_camera(source) else _generic_chunks(source)
    first = next(chunks, None)
    if first is None:
        return Raster(np.zeros((n_steps or 0, *shape), np.float32), grid_origin(0, t0), dt)
    chunks = _prepend(first, chunks)
    names = first.dtype.names or ()
    if "index" not in names:
        if len(shape) == 3 and shape[0] == 2:
            polarity = "split"
        elif len(shape) == 3 and shape[0] == 1 or len(shape) == 2:
            polarity = None
        else:
            raise ValueError(f"events with x/y/p need an input shape (2, H, W), (1, H, W) or (H, W); "
                             f"this network's is {shape} (give a field 'index' instead)")
        counts, origin = bin_events(chunks, shape[-1], shape[-2], dt_ps, t0, n_steps, polarity, dtype=np.float32)
        return Raster(counts.reshape(counts.shape[0], *shape), origin, dt)
    origin = grid_origin(first["t"][0], t0)
    n_in = int(np.prod(shape))
    steps, idx = [], []
    for c in chunks:
        k = grid_steps(c["t"], origin, dt_ps)
        j = c["index"].astype(np.int64)
        if j.size and (j.min() < 0 or j.max() >= n_in):
            raise ValueError(f"input index outside 0..{n_in - 1}")
        keep = (k >= 0) & (k < n_steps) if n_steps is not None else k >= 0
        steps.append(k[keep])
        idx.append(j[keep])
    k, j = np.concatenate(steps), np.concatenate(idx)
    total = int(n_steps) if n_steps is not None else (int(k.max()) + 1 if k.size else 0)
    r = np.zeros((total, n_in), np.float32)
    np.add.at(r, (k, j), 1.0)
    return Raster(r.reshape(total, *shape), origin, dt)


def _is_camera(source) -> bool:
    names = getattr(getattr(source, "dtype", None), "names", None)
    return names is None or "index" not in names  # arrays without an index field, streams, iterables


def _generic_chunks(source):
    yield np.asarray(source)


def _prepend(first, rest):
    yield first
    yield from rest


# --- spikes out ------------------------------------------------------------------------------------

def _population(engine, node):
    names = list(engine.node_names)
    if node is None:
        recorded = [n for k, n in enumerate(names) if k > 0 and engine.program.pop_record[k]]
        if len(recorded) != 1:
            raise ValueError(f"say which population to convert (node=...): recorded are {recorded}")
        node = recorded[0]
    if node not in names[1:]:
        raise ValueError(f"{node!r} is not a population of this network ({names[1:]})")
    k = names.index(node)
    return k, tuple(engine.program.pop_shapes[k])


def _pixels(index, shape):
    """(x, y, p) of flat indices of a population of ``shape`` (see the module docstring)."""
    index = np.asarray(index, np.int64)
    if len(shape) == 3 and shape[0] in (1, 2):
        c, h, w = shape
        p = index // (h * w)
        rem = index - p * h * w
        return rem % w, rem // w, (p if c == 2 else np.ones_like(p))
    if len(shape) == 2:
        h, w = shape
        return index % w, index // w, np.ones_like(index)
    if len(shape) == 1:
        if shape[0] > 65536:
            raise ValueError(f"a 1-D population of {shape[0]} neurons does not fit the event record's x (uint16)")
        return index, np.zeros_like(index), np.ones_like(index)
    raise ValueError(f"a population of shape {shape} has no event-camera layout ((C<=2, H, W), (H, W) or (N,))")


def _size(shape):
    if len(shape) == 1:
        return shape[0], 1
    return shape[-1], shape[-2]


def spikes_to_events(spikes, engine=None, node: str | None = None, *, t0: int | None = None, dt: float | None = None,
                     shape=None, recording: bool = False, meta: dict | None = None):
    """Output spikes as the event record (time-ordered; see the module docstring for the layout).

    ``spikes``: the ``EventEngine``'s spike records (with the ``engine`` that made them and the ``node``
    to convert, by default the one recorded population), or a raster of counts ``[T, *shape]`` /
    ``[T, 1, *shape]`` (numpy or torch, e.g. a ``ClockedEngine`` output) with ``t0`` (us) and ``dt`` (s)
    of the grid it ran on (a ``Raster`` from ``to_input`` carries them: pass it as ``t0=raster``).
    ``recording=True`` returns an ``encoders.Recording`` (width and height from the population's shape).
    """
    if isinstance(t0, Raster):
        t0, dt = t0.t0, (t0.dt if dt is None else dt)
    arr = spikes.detach().cpu().numpy() if hasattr(spikes, "detach") else np.asarray(spikes)
    if arr.dtype.names and "node" in arr.dtype.names:
        if engine is None:
            raise ValueError("spike records need the engine that produced them (node names and shapes)")
        k, shape = _population(engine, node)
        s = arr[arr["node"] == k]
        x, y, p = _pixels(s["index"], shape)
        t = s["t"].astype(np.int64)
        label = node or engine.node_names[k]
    else:
        if t0 is None or dt is None:
            raise ValueError("a raster of spikes needs t0 (us) and dt (s) of its grid")
        if shape is None:
            shape = arr.shape[1:] if arr.ndim < 3 or arr.shape[1] != 1 else arr.shape[2:]
        shape = tuple(shape)
        counts = arr.reshape(arr.shape[0], -1)
        if counts.shape[1] != int(np.prod(shape)):
            raise ValueError(f"raster of shape {arr.shape} does not hold populations of shape {shape} (batch of one)")
        if np.any(counts < 0) or np.any(counts != np.round(counts)):
            raise ValueError("a raster of spikes must hold non-negative whole counts")
        steps, index = np.nonzero(counts)
        reps = counts[steps, index].astype(np.int64)
        steps, index = np.repeat(steps, reps), np.repeat(index, reps)
        t, _ = step_times(steps, grid_origin(None, t0), seconds_to_ps(dt))
        x, y, p = _pixels(index, shape)
        label = node or "spikes"
    ev = np.empty(t.shape[0], EVENT_DTYPE)
    ev["t"], ev["x"], ev["y"], ev["p"] = t, x, y, p
    if not recording:
        return ev
    w, h = _size(shape)
    return encoders.Recording(events=ev, width=int(w), height=int(h), format="spikes",
                              meta={"source": "snn.bridge.spikes_to_events", "node": label, **(meta or {})})


def spikes_to_raster(spikes, engine, node: str, n_steps: int, dt: float | None = None, t0: int | None = None):
    """Dense ``[n_steps, *shape]`` spike counts of population ``node`` on the grid ``t0 + k dt`` (``t0``
    defaults to the engine's origin, ``dt`` to its dt): a spike at ``t`` counts in step
    ``floor((t - t0) / dt)``, as the grid rule says; to compare with the ``ClockedEngine``'s output."""
    dt = engine.dt if dt is None else dt
    t0 = engine.t0 if t0 is None else t0
    k, shape = _population(engine, node)
    s = np.asarray(spikes)
    s = s[s["node"] == k]
    dt_ps = seconds_to_ps(dt)
    rel = (s["t"].astype(np.int64) - np.int64(grid_origin(None, t0 if t0 is not None else 0))) * 1_000_000 \
        + s["t_ps"].astype(np.int64)
    steps = rel // dt_ps
    keep = (steps >= 0) & (steps < n_steps)
    r = np.zeros((n_steps, int(np.prod(shape))), np.float32)
    np.add.at(r, (steps[keep], s["index"][keep]), 1.0)
    return r.reshape(n_steps, *shape)
