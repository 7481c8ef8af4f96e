"""Transforms of event samples, in tonic's style: small frozen dataclasses, composed as a list, each calling
one function of ``encoders.slicing`` / ``encoders.filters`` / ``encoders.representations`` (no second
binning or denoising implementation lives here).

Every transform is called as ``t(events, size=None, rng=None)``; bad data (events outside the frame a
``ToFrame`` makes) raises ``encoders.datasets.SampleError``, which makes the dataset skip the sample:

- ``size`` is the ``(width, height)`` of the sensor the events come from (the dataset passes its own, or
  the file's); a transform that needs it takes its ``sensor_size`` field first, then ``size``;
  ``t.output_size(size)`` is the sensor after it (crops and downsampling change it), so ``Compose`` hands
  each transform the right one;
- random transforms (``random = True``) draw from ``rng``, an explicit ``numpy.random.Generator``; calling
  one without it is an error, so every run is reproducible (``EventDataset`` makes one per sample and
  epoch).

Event -> event: ``TimeCrop``, ``SpatialCrop``, ``Downsample``, ``Denoise``, ``Refractory``, ``FlipLR``,
``RandomFlip``, ``RandomShift``, ``RandomDrop``, ``RandomTimeStretch``. Event -> array (numpy, float32):
``ToFrame`` (spike counts ``[T, 2, H, W]`` per ``dt_us`` or in ``n_bins``), ``ToVoxelGrid``
(``[T, 2 or 1, H, W]``). ``pad_collate`` (``encoders.datasets.collate``) batches the arrays for torch.

    from encoders.datasets import transforms as T
    tf = [T.RandomShift(2), T.RandomDrop(0.1), T.ToFrame(dt_us=30_000, n_steps=10)]
    x = T.Compose(tf)(events, size=(34, 34), rng=np.random.default_rng(0))     # [10, 2, 34, 34]
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .. import filters, slicing
from ..representations import voxel_grid, windows
from .base import SampleError


def _need_size(t, size):
    s = getattr(t, "sensor_size", None) or size
    if s is None:
        raise ValueError(f"{type(t).__name__} needs the sensor size (give sensor_size=(width, height))")
    return int(s[0]), int(s[1])


def _inside(t, events, w, h):
    """``SampleError`` (the sample is skipped) when events lie outside the ``w`` x ``h`` frame."""
    if len(events) and (int(events["x"].max()) >= w or int(events["y"].max()) >= h):
        n = int(np.count_nonzero((events["x"] >= w) | (events["y"] >= h)))
        raise SampleError(f"{type(t).__name__}: {n} of {len(events)} events outside the {w}x{h} frame")


def _need_rng(t, rng):
    if rng is None:
        raise ValueError(f"{type(t).__name__} is random: pass rng=numpy.random.Generator (runs stay reproducible)")
    return rng


class Transform:
    """Base class of the transforms (see the module docstring)."""
    random: ClassVar[bool] = False

    def __call__(self, events, size=None, rng=None):
        raise NotImplementedError

    def output_size(self, size):
        return size


@dataclass(frozen=True)
class Compose(Transform):
    """Apply ``transforms`` in order, passing each the sensor size after the previous ones."""
    transforms: tuple = ()

    def __init__(self, transforms):
        object.__setattr__(self, "transforms", tuple(transforms))

    @property
    def random(self):  # type: ignore[override]
        return any(getattr(t, "random", False) for t in self.transforms)

    def __call__(self, events, size=None, rng=None):
        x = events
        for t in self.transforms:
            if isinstance(t, Transform):
                x = t(x, size=size, rng=rng)
                size = t.output_size(size)
            else:
                x = t(x)
        return x

    def output_size(self, size):
        for t in self.transforms:
            if isinstance(t, Transform):
                size = t.output_size(size)
        return size


# --- event -> event ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class TimeCrop(Transform):
    """Events with ``start_us <= t < end_us`` (``encoders.time_window``; None = open end)."""
    start_us: int | None = None
    end_us: int | None = None

    def __call__(self, events, size=None, rng=None):
        return slicing.time_window(events, self.start_us, self.end_us)


@dataclass(frozen=True)
class SpatialCrop(Transform):
    """The rectangle ``[x0, x0 + width) x [y0, y0 + height)``, which becomes the new sensor
    (``encoders.crop``)."""
    x0: int
    y0: int
    width: int
    height: int

    def __call__(self, events, size=None, rng=None):
        return slicing.crop(events, self.x0, self.y0, self.width, self.height)

    def output_size(self, size):
        return (self.width, self.height)


@dataclass(frozen=True)
class Downsample(Transform):
    """Coarser pixels by integer factors (``encoders.slicing.downsample``)."""
    factor: int = 2
    factor_y: int | None = None

    def __call__(self, events, size=None, rng=None):
        return slicing.downsample(events, self.factor, self.factor_y)

    def output_size(self, size):
        return None if size is None else slicing.downsampled_size(size[0], size[1], self.factor, self.factor_y)


@dataclass(frozen=True)
class Denoise(Transform):
    """Delbruck's background-activity filter (``encoders.filters.BackgroundActivityFilter``): keep an event
    when a neighbouring pixel fired within ``dt_us``."""
    dt_us: int = 2000
    radius: int = 1

    def __call__(self, events, size=None, rng=None):
        w, h = size if size is not None else (None, None)
        return filters.BackgroundActivityFilter(self.dt_us, self.radius, width=w, height=h).apply(events)


@dataclass(frozen=True)
class Refractory(Transform):
    """Drop events closer than ``period_us`` to the pixel's last kept one (``encoders.filters.RefractoryFilter``)."""
    period_us: int = 1000

    def __call__(self, events, size=None, rng=None):
        w, h = size if size is not None else (None, None)
        return filters.RefractoryFilter(self.period_us, width=w, height=h).apply(events)


@dataclass(frozen=True)
class FlipLR(Transform):
    """Mirror left-right (``encoders.slicing.flip_lr``)."""
    sensor_size: tuple | None = None

    def __call__(self, events, size=None, rng=None):
        return slicing.flip_lr(events, _need_size(self, size)[0])


@dataclass(frozen=True)
class RandomFlip(Transform):
    """Mirror left-right (``axis="x"``) or top-bottom (``"y"``) with probability ``p``."""
    p: float = 0.5
    axis: str = "x"
    sensor_size: tuple | None = None
    random: ClassVar[bool] = True

    def __post_init__(self):
        if self.axis not in ("x", "y"):
            raise ValueError("axis must be 'x' or 'y'")

    def __call__(self, events, size=None, rng=None):
        if _need_rng(self, rng).random() >= self.p:
            return events
        w, h = _need_size(self, size)
        return slicing.flip_lr(events, w) if self.axis == "x" else slicing.flip_ud(events, h)


@dataclass(frozen=True)
class RandomShift(Transform):
    """Translate by a uniform integer ``(dx, dy)`` in ``[-max_shift, max_shift]``; events that leave the
    sensor are dropped (``encoders.slicing.shift``)."""
    max_shift: int = 2
    sensor_size: tuple | None = None
    random: ClassVar[bool] = True

    def __call__(self, events, size=None, rng=None):
        dx, dy = _need_rng(self, rng).integers(-self.max_shift, self.max_shift + 1, 2)
        w, h = _need_size(self, size)
        return slicing.shift(events, int(dx), int(dy), w, h)


@dataclass(frozen=True)
class RandomDrop(Transform):
    """Drop each event independently with probability ``p`` (``encoders.filters.compress``)."""
    p: float = 0.1
    random: ClassVar[bool] = True

    def __call__(self, events, size=None, rng=None):
        keep = _need_rng(self, rng).random(len(events)) >= self.p
        return filters.compress(events, keep)


@dataclass(frozen=True)
class RandomTimeStretch(Transform):
    """Scale time about the first event by a factor uniform in ``[low, high]``
    (``encoders.slicing.stretch_time``)."""
    low: float = 0.9
    high: float = 1.1
    random: ClassVar[bool] = True

    def __call__(self, events, size=None, rng=None):
        f = float(_need_rng(self, rng).uniform(self.low, self.high))
        return slicing.stretch_time(events, f)


# --- event -> array ----------------------------------------------------------------------------------
def _fit_steps(x: np.ndarray, n_steps: int | None) -> np.ndarray:
    if n_steps is None or x.shape[0] == n_steps:
        return x
    if x.shape[0] > n_steps:
        return x[:n_steps]
    out = np.zeros((n_steps,) + x.shape[1:], x.dtype)
    out[:x.shape[0]] = x
    return out


@dataclass(frozen=True)
class ToFrame(Transform):
    """Spike counts ``[T, 2, H, W]`` float32 (channel = polarity, 0 OFF / 1 ON), by
    ``encoders.representations.windows(kind="count", polarity="split")``.

    ``dt_us``: one frame per ``dt_us`` from ``t_start`` (default: the first event), as many as the events
    need; ``n_bins``: ``n_bins`` frames of equal whole-microsecond length ``ceil(span / n_bins)`` covering
    the first..last event (or ``t_start``..). ``n_steps`` pads (zeros at the end) or cuts to exactly that
    many frames. Step ``k`` holds ``t_start + k dt <= t < t_start + (k + 1) dt``: the clocked engine's grid.
    """
    dt_us: int | None = None
    n_bins: int | None = None
    sensor_size: tuple | None = None
    t_start: int | None = None
    n_steps: int | None = None

    def __post_init__(self):
        if (self.dt_us is None) == (self.n_bins is None):
            raise ValueError("ToFrame needs exactly one of dt_us or n_bins")
        if self.dt_us is not None and self.dt_us <= 0 or self.n_bins is not None and self.n_bins < 1:
            raise ValueError("ToFrame needs dt_us > 0 or n_bins >= 1")

    def duration_of(self, events) -> int:
        """The frame length (us) used for ``events``."""
        if self.dt_us is not None:
            return int(self.dt_us)
        if not len(events):
            return 1
        t0 = int(events["t"][0]) if self.t_start is None else int(self.t_start)
        return max(1, -(-(int(events["t"][-1]) - t0 + 1) // int(self.n_bins)))

    def __call__(self, events, size=None, rng=None):
        w, h = _need_size(self, size)
        _inside(self, events, w, h)
        n = self.n_steps if self.n_steps is not None else self.n_bins
        if not len(events):
            return np.zeros((n or 1, 2, h, w), np.float32)
        x = windows(events, w, h, "count", polarity="split", duration_us=self.duration_of(events),
                    t_start=self.t_start)
        return _fit_steps(x.astype(np.float32), n)


@dataclass(frozen=True)
class ToVoxelGrid(Transform):
    """A voxel grid (``encoders.representations.voxel_grid``: bilinear in time, Zhu et al. 2019) of ``n_bins``
    time bins over the first..last event (or ``t_start``..``t_end``), as a sequence ``[n_bins, C, H, W]``
    float32: ``polarity="split"`` -> C = 2 (OFF, ON), ``"signed"`` -> C = 1 (ON - OFF)."""
    n_bins: int
    sensor_size: tuple | None = None
    polarity: str = "split"
    t_start: int | None = None
    t_end: int | None = None

    def __call__(self, events, size=None, rng=None):
        w, h = _need_size(self, size)
        _inside(self, events, w, h)
        g = voxel_grid(events, w, h, self.n_bins, self.polarity, self.t_start, self.t_end)
        if self.polarity == "split":
            return np.ascontiguousarray(g.reshape(2, self.n_bins, h, w).transpose(1, 0, 2, 3))
        return g[:, None]


# --- specs: transforms as JSON-able dicts (for run folders) -----------------------------------------------
def to_spec(t) -> dict | list:
    """``{"name": class name, field: value, ...}`` of a transform (a list for a ``Compose`` or a list)."""
    if isinstance(t, (list, tuple)):
        return [to_spec(x) for x in t]
    if isinstance(t, Compose):
        return [to_spec(x) for x in t.transforms]
    if not isinstance(t, Transform) or not dataclasses.is_dataclass(t):
        raise TypeError(f"{type(t).__name__} is not a transform of encoders.datasets.transforms")
    d = {"name": type(t).__name__}
    for f in dataclasses.fields(t):
        v = getattr(t, f.name)
        d[f.name] = list(v) if isinstance(v, tuple) else v
    return d


def from_spec(spec):
    """The transform (or, for a list, the list of transforms) that ``to_spec`` described."""
    if isinstance(spec, (list, tuple)):
        return [from_spec(s) for s in spec]
    spec = dict(spec)
    name = spec.pop("name", None)
    cls = globals().get(name)
    if not (isinstance(cls, type) and issubclass(cls, Transform)) or cls in (Transform, Compose):
        raise ValueError(f"unknown transform {name!r} (one of {', '.join(n for n in __all__[2:-2])})")
    for k, v in spec.items():
        if isinstance(v, list):
            spec[k] = tuple(v)
    try:
        return cls(**spec)
    except TypeError as e:
        raise ValueError(f"bad settings for {name}: {e}") from None


__all__ = ["Transform", "Compose", "TimeCrop", "SpatialCrop", "Downsample", "Denoise", "Refractory", "FlipLR",
           "RandomFlip", "RandomShift", "RandomDrop", "RandomTimeStretch", "ToFrame", "ToVoxelGrid", "to_spec",
           "from_spec"]
