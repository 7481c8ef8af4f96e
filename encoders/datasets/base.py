"""``EventDataset``: labelled event samples on disk, decoded once, transformed per access.

A dataset is a list of ``SampleRef`` (a file, its class index, optionally a time segment of the file) plus
the class names. ``ds[i]`` decodes sample ``i`` (through the decode-once cache when one is set), applies the
transform and returns a ``Sample``: the pair ``(data, label)`` (``data`` is the event array, or whatever the
transform made of it) that also carries ``.recording``, the sample's ``encoders.Recording`` (geometry, format,
camera, what the reader skipped, the source path; its ``events`` are the decoded events before the
transform) and ``.index``.

A sample that cannot be decoded or transformed (a corrupt file, events outside the dataset's sensor or
outside the frame a ``ToFrame`` makes, no events at all) is not an exception: ``ds[i]`` returns a ``Skipped(path, reason, index)`` record instead, the
dataset counts it (``ds.skipped``), logs one warning (logger ``encoders.datasets``), and ``pad_collate``
drops it from the batch and lists it in ``Batch.skipped``, so an epoch goes on with every other sample.
(A transform signals bad data with ``SampleError``; any other error of a transform, such as a missing sensor
size, is a mistake in the pipeline and is raised.)

Random transforms get a ``numpy.random.Generator`` made from ``(seed, epoch, sample id)``
(``np.random.default_rng([seed, epoch, id])``): the same sample gets the same augmentation in every run,
whatever the number of DataLoader workers and whether the run was resumed; ``set_epoch`` moves to the next
epoch's draws. No torch is imported here: ``torch.utils.data.DataLoader`` takes the dataset as it is (it
has ``__len__`` and ``__getitem__`` and pickles for worker processes).
"""
from __future__ import annotations

import logging
import os
import warnings
from collections import Counter
from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from ..errors import EventIOError
from ..events import EVENT_DTYPE
from ..formats import reader_for
from ..recording import Recording
from ..slicing import time_window
from .cache import DecodeCache

log = logging.getLogger("encoders.datasets")


class DatasetError(ValueError):
    """A dataset folder or list file is missing or does not have the expected layout."""


class SampleError(ValueError):
    """One sample cannot be used (it is skipped and counted, the others go on)."""


@dataclass(frozen=True)
class SampleRef:
    """Where one sample lives: ``path``, class index ``label``; ``segment`` ``(t0, t1)`` (us, the file's own
    clock) when the sample is the part ``t0 <= t < t1`` of a longer recording (its times are then re-based
    so that ``t0`` becomes 0); ``name`` a readable id."""
    path: str
    label: int
    segment: tuple[int, int] | None = None
    name: str | None = None


@dataclass(frozen=True)
class Skipped:
    """What ``ds[i]`` returns for a sample that could not be used."""
    path: str
    reason: str
    index: int


class Sample(tuple):
    """``(data, label)`` with ``.recording`` (``encoders.Recording`` of the decoded sample) and ``.index``."""

    def __new__(cls, data, label, recording: Recording | None = None, index: int | None = None):
        self = super().__new__(cls, (data, label))
        self.recording = recording
        self.index = index
        return self

    def __getnewargs__(self):
        return (self[0], self[1])

    @property
    def data(self):
        return self[0]

    @property
    def label(self) -> int:
        return self[1]


def stratified_split(labels, fraction: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Split sample positions into ``(rest, held_out)``, stratified by label: from each class, a seeded random
    ``round(fraction * n_class)`` of its samples are held out. Both index arrays are sorted; the same labels,
    fraction and seed give the same split on any machine (numpy's PCG64)."""
    labels = np.asarray(labels)
    if not 0.0 <= fraction < 1.0:
        raise ValueError(f"the held-out fraction must lie in [0, 1), got {fraction}")
    rng = np.random.default_rng(seed)
    held = []
    for c in np.unique(labels):
        idx = np.flatnonzero(labels == c)
        k = int(round(fraction * len(idx)))
        held.append(rng.permutation(idx)[:k])
    held = np.sort(np.concatenate(held)) if held else np.empty(0, np.int64)
    rest = np.setdiff1d(np.arange(len(labels)), held)
    return rest.astype(np.int64), held.astype(np.int64)


def _as_transform(t):
    if t is None or callable(t) and not isinstance(t, (list, tuple)):
        return t
    from .transforms import Compose
    return Compose(list(t))


class EventDataset:
    """Labelled event samples (see the module docstring).

    Parameters
    ----------
    samples: ``SampleRef`` list. classes: class names (``label`` indexes them).
    transform: a transform (``encoders.datasets.transforms``), a list of them (composed in order) or any
        callable ``f(events) -> x``.
    sensor_size: ``(width, height)`` of every sample, or None for each file's own geometry.
    strict_geometry: a sample with events outside ``sensor_size`` is skipped (for datasets whose geometry is
        exact, e.g. N-MNIST's 34x34).
    cache: None (decode on every access), True (the default cache folder), a folder, or a ``DecodeCache``.
    format, reader_options: passed to ``encoders.read`` (reader name, e.g. ``width=34``).
    seed: seeds the random transforms (with the epoch and the sample's id).
    """

    def __init__(self, samples: Sequence[SampleRef], classes: Sequence[str], transform=None, *,
                 sensor_size=None, strict_geometry: bool = False, cache=None, format: str | None = None,
                 reader_options: dict | None = None, seed: int = 0, name: str = "events", root=None):
        self.samples = list(samples)
        self.classes = [str(c) for c in classes]
        self.transform = _as_transform(transform)
        self.sensor_size = None if sensor_size is None else (int(sensor_size[0]), int(sensor_size[1]))
        self.strict_geometry = bool(strict_geometry)
        if cache is True:
            cache = DecodeCache()
        elif cache is not None and not isinstance(cache, DecodeCache):
            cache = DecodeCache(cache)
        self.cache: DecodeCache | None = cache
        self.format = format
        self.reader_options = dict(reader_options or {})
        self.seed = int(seed)
        self.epoch = 0
        self.name = name
        self.root = None if root is None else os.fspath(root)
        self.ids = np.arange(len(self.samples), dtype=np.int64)   # stable ids (survive subsetting)
        self.skipped: dict[str, str] = {}                        # path -> reason, in this process
        self._last = None                                        # (path, options) -> Recording of a whole file
        for s in self.samples:
            if not 0 <= s.label < len(self.classes):
                raise DatasetError(f"{s.path}: label {s.label} outside the {len(self.classes)} classes")

    # --- the Dataset protocol ------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i):
        i = int(i)
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(f"sample {i} of {len(self)}")
        ref = self.samples[i]
        try:
            rec = self.recording(i)
            data = self._apply(rec, i)      # a transform raises SampleError for bad data; other errors are bugs
        except (SampleError, EventIOError, OSError) as e:
            return self._skip(ref, i, e)
        return Sample(data, ref.label, rec, i)

    def __iter__(self):
        for i in range(len(self)):
            yield self[i]

    def __repr__(self):
        size = "per-file" if self.sensor_size is None else f"{self.sensor_size[0]}x{self.sensor_size[1]}"
        return f"<EventDataset {self.name}: {len(self)} samples, {len(self.classes)} classes, sensor {size}>"

    # --- what a sample is ----------------------------------------------------------------------------
    @property
    def labels(self) -> np.ndarray:
        """Class index of every sample (no decoding)."""
        return np.array([s.label for s in self.samples], dtype=np.int64)

    @property
    def num_classes(self) -> int:
        return len(self.classes)

    def class_counts(self) -> dict[str, int]:
        c = Counter(self.labels.tolist())
        return {self.classes[k]: int(c.get(k, 0)) for k in range(len(self.classes))}

    def rng(self, i: int) -> np.random.Generator:
        """The generator of sample ``i``'s random transforms in the current epoch."""
        return np.random.default_rng([self.seed, self.epoch, int(self.ids[i])])

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def recording(self, i: int) -> Recording:
        """Sample ``i`` decoded (no transform): events (memory-mapped when cached) and metadata. Raises
        ``SampleError`` / ``EventIOError`` / ``OSError`` for a sample that cannot be used."""
        ref = self.samples[i]
        cls = reader_for(ref.path, self.format)
        key = self.cache.key(ref.path, cls, ref.segment, self.reader_options) if self.cache else None
        rec = self.cache.load(key) if key else None
        if rec is None:
            try:
                rec = self._decode(ref, cls)
            except ValueError as e:                  # what a reader refuses that is not an EventIOError
                raise SampleError(str(e)) from e
            if key:
                self.cache.store(key, rec)
        self._check(rec)
        return rec

    def _decode(self, ref: SampleRef, cls) -> Recording:
        tag = (ref.path, cls)
        if ref.segment is not None and self._last is not None and self._last[0] == tag:
            whole = self._last[1]                       # consecutive segments of one recording: read it once
        else:
            from .. import io
            with warnings.catch_warnings():       # what the stream drops is counted in whole.skipped
                warnings.simplefilter("ignore", UserWarning)
                whole = io.read(ref.path, cls.name, **self.reader_options)
            if ref.segment is not None:
                self._last = (tag, whole)
        ev, meta = whole.events, dict(whole.meta)
        if ref.segment is not None:
            t0, t1 = int(ref.segment[0]), int(ref.segment[1])
            ev = np.array(time_window(ev, t0, t1), copy=True)
            ev["t"] -= t0
            meta.update(segment_us=[t0, t1], t_offset_us=t0)
        meta.pop("header", None)
        return Recording(events=np.ascontiguousarray(ev, EVENT_DTYPE), width=whole.width, height=whole.height,
                         format=whole.format, camera=whole.camera, serial=whole.serial, meta=meta,
                         skipped=Counter(whole.skipped), path=ref.path)

    def _check(self, rec: Recording) -> None:
        ev = rec.events
        if not len(ev):
            raise SampleError("no events")
        if self.strict_geometry and self.sensor_size is not None:
            w, h = self.sensor_size
            n_out = int(np.count_nonzero((ev["x"] >= w) | (ev["y"] >= h)))
            if n_out:
                raise SampleError(f"{n_out} of {len(ev)} events outside the {w}x{h} sensor")

    def size_of(self, rec: Recording) -> tuple[int, int] | None:
        """The sensor size transforms see for a sample: ``sensor_size``, else the file's geometry."""
        if self.sensor_size is not None:
            return self.sensor_size
        return None if rec.width is None else (int(rec.width), int(rec.height))

    def _apply(self, rec: Recording, i: int):
        t = self.transform
        if t is None:
            return rec.events
        from .transforms import Transform
        if isinstance(t, Transform):
            return t(rec.events, size=self.size_of(rec), rng=self.rng(i))
        return t(rec.events)

    def _skip(self, ref: SampleRef, i: int, err: Exception) -> Skipped:
        reason = f"{type(err).__name__}: {err}"
        if ref.path not in self.skipped:
            log.warning("warning: skipping sample %s (%s)", ref.name or ref.path, reason)
        self.skipped[ref.path] = reason
        return Skipped(ref.path, reason, i)

    # --- whole-dataset operations --------------------------------------------------------------------
    def prepare(self, progress: bool = False) -> dict:
        """Decode every sample once (filling the cache); returns ``{"samples", "skipped": [{path, reason}],
        "sensor_size": (largest width, largest height) of the usable samples}``.
        ``progress``: a tqdm bar (when tqdm is installed and the output is a terminal, or ``True``)."""
        it = range(len(self))
        if progress:
            try:
                from tqdm.auto import tqdm
                it = tqdm(it, desc=f"decoding {self.name}", unit="sample", leave=False,
                          disable=None if progress == "auto" else False)
            except ImportError:
                pass
        bad, w, h = [], 0, 0
        for i in it:
            try:
                rec = self.recording(i)
            except (SampleError, EventIOError, OSError) as e:
                s = self._skip(self.samples[i], i, e)
                bad.append({"path": s.path, "reason": s.reason, "index": i})
                continue
            size = self.size_of(rec)
            if size is not None:
                w, h = max(w, size[0]), max(h, size[1])
        return {"samples": len(self), "skipped": bad, "sensor_size": (w, h) if w else None}

    def subset(self, indices) -> "EventDataset":
        """A dataset of the samples at ``indices`` (same classes, transform, cache, seed; ids kept)."""
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        out = self._copy()
        out.samples = [self.samples[k] for k in idx]
        out.ids = self.ids[idx].copy()
        return out

    def split(self, fraction: float = 0.2, seed: int = 0) -> tuple["EventDataset", "EventDataset"]:
        """``(rest, held_out)``: a stratified, seeded split (``stratified_split``)."""
        rest, held = stratified_split(self.labels, fraction, seed)
        return self.subset(rest), self.subset(held)

    def without(self, paths) -> "EventDataset":
        """The dataset without the samples whose path is in ``paths`` (e.g. those ``prepare`` skipped)."""
        drop = set(paths)
        return self.subset([k for k, s in enumerate(self.samples) if s.path not in drop])

    def with_transform(self, transform) -> "EventDataset":
        out = self._copy()
        out.transform = _as_transform(transform)
        return out

    def _copy(self) -> "EventDataset":
        out = object.__new__(EventDataset)
        out.__dict__.update(self.__dict__)
        out.samples, out.ids, out.skipped, out._last = list(self.samples), self.ids.copy(), {}, None
        return out

    def __getstate__(self):
        d = dict(self.__dict__)
        d["_last"] = None          # never ship a decoded recording to DataLoader workers
        return d


def relabel(ds: EventDataset, classes: Sequence[str]) -> EventDataset:
    """``ds`` with its labels mapped by class name onto ``classes`` (e.g. a trained model's), so that index
    ``k`` means ``classes[k]``. A class of ``ds`` missing from ``classes`` is a ``DatasetError``."""
    classes = [str(c) for c in classes]
    pos = {c: k for k, c in enumerate(classes)}
    missing = sorted(set(ds.classes) - set(pos))
    used = {ds.classes[s.label] for s in ds.samples}
    if missing and used & set(missing):
        raise DatasetError(f"classes {sorted(used & set(missing))} of the data are not among the model's "
                           f"{len(classes)} classes")
    out = ds._copy()
    out.samples = [replace(s, label=pos[ds.classes[s.label]]) for s in ds.samples]
    out.classes = classes
    return out
