"""``open`` / ``read`` / ``write``: the front door to every file format."""
from __future__ import annotations

import os

import numpy as np

from .events import EVENT_DTYPE, as_events
from .formats import reader_for, writer_for
from .recording import Recording
from .stream import EventStream

_STREAM_KEYS = ("chunk_events", "chunk_us", "start_us", "end_us", "on_disorder")
_STREAM_KEYS_IN_META = frozenset({"time_resets", "time_reset_count", "source_format", "source_path"})


def _container_keys(format_name) -> frozenset:
    from .formats import READERS
    for cls in READERS:
        if cls.name == format_name:
            return cls.container_keys
    return frozenset()


def open(path, format: str | None = None, **options) -> EventStream:  # noqa: A001 - mirrors builtins.open
    """Open an event file as a stream. ``format`` forces a reader by name; stream options
    (``chunk_events``, ``chunk_us``, ``start_us``, ``end_us``, ``on_disorder``) go to ``EventStream``,
    the rest to the reader."""
    stream_kw = {k: options.pop(k) for k in _STREAM_KEYS if k in options} if options else {}
    cls = reader_for(path, format)
    return EventStream(cls(path, **options), **stream_kw)


def read(path, format: str | None = None, **options) -> Recording:
    """Read a whole file into a Recording."""
    with open(path, format, **options) as s:
        return s.read(_detach=True)   # closed next: the reader's meta and counts pass on uncopied


def write(path, source, format: str | None = None, width: int | None = None, height: int | None = None,
          meta: dict | None = None, progress=None, **options) -> dict:
    """Write a Recording, an EventStream, an event array or an iterable of event chunks to ``path``; the
    writer is picked from the extension (or ``format``). Streams are written chunk by chunk.

    Returns a small report: events written, and side streams the format could not hold."""
    cls = writer_for(path, format)
    if isinstance(source, np.ndarray):
        source = Recording(events=as_events(source), width=width, height=height)
    if isinstance(source, Recording):
        chunks, extras = [source.events], source
        w, h = width or source.width, height or source.height
        m = {**_provenance(source), **(meta or {})}
    elif isinstance(source, EventStream):
        chunks, extras = source, source
        w, h = width or source.width, height or source.height
        m = {**_provenance(source), **(meta or {})}
    else:
        chunks, extras, w, h, m = source, None, width, height, dict(meta or {})
    n = 0
    with cls(path, w, h, m, **options) as wr:   # atomic: <path>.partial until the last byte is written
        for c in chunks:
            c = as_events(c) if c.dtype != EVENT_DTYPE else c
            if len(c):
                wr.write_events(c)
                n += len(c)
                if progress is not None:
                    progress(len(c))
        if extras is not None:
            wr.write_imu(extras.imu)
            wr.write_frames(extras.frames)
            wr.write_triggers(extras.triggers)
    return {"path": os.fspath(path), "format": cls.name, "events": n, "unwritten": dict(wr.unwritten)}


def _provenance(src) -> dict:
    """What a converted file records about its source: scalar facts about the recording (camera, serial,
    sensor settings in a RAW header), never the source container's layout (its compression, data table
    position, header lines: each reader's ``container_keys``)."""
    skip = _container_keys(src.format) | _STREAM_KEYS_IN_META
    m = {k: v for k, v in dict(src.meta).items() if isinstance(v, (str, int, float, bool)) and k not in skip}
    m["source_format"] = src.format
    if getattr(src, "path", None):
        m["source_path"] = os.path.basename(str(src.path))
    if src.camera:
        m["camera"] = src.camera
    if src.serial:
        m["serial"] = src.serial
    return m
