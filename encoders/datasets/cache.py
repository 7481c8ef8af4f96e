"""The decode-once cache: each sample's events as a ``.npy`` file (memory-mapped when read back) plus a small
JSON file with its ``Recording`` metadata, in a cache folder.

An entry's name is a digest of what its content depends on: the source file's absolute path, size and
modification time (ns), the sample's time segment, the reader options, and the reader's version (a digest of
the source code of the reader's module and of the shared codecs, so any change to the decoding re-decodes).
A changed source file therefore gets a new entry; stale entries are never read (``DecodeCache.clear`` removes
them all). Entries are written atomically (temporary file + rename, JSON last), so a crash or two
DataLoader workers writing the same entry never leave a half-written one that is read. (Unlike the project's
other files, ``encoders._atomic``, the temporary names are unique: several workers may write one entry at
once.)
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..events import EVENT_DTYPE
from ..recording import Recording

#: Bump when the cache's own layout or the dataset's cutting rules change.
CACHE_FORMAT = 1


def default_cache_dir() -> Path:
    """``$MAHOWALD_DATASET_CACHE``, else ``$XDG_CACHE_HOME/mahowald/datasets`` (``~/.cache/...``)."""
    env = os.environ.get("MAHOWALD_DATASET_CACHE")
    if env:
        return Path(env)
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "mahowald" / "datasets"


@lru_cache(maxsize=None)
def reader_version(cls) -> str:
    """``name:digest`` of a reader class: a digest of its module's source and of ``encoders/codecs``,
    ``encoders/events.py`` and ``encoders/stream.py`` (what a decoded sample depends on)."""
    h = hashlib.sha1()
    mod = sys.modules.get(cls.__module__)
    files = [Path(mod.__file__)] if mod is not None and getattr(mod, "__file__", None) else []
    root = Path(__file__).resolve().parents[1]
    files += sorted((root / "codecs").glob("*.py")) + [root / "events.py", root / "stream.py",
                                                       root / "formats" / "base.py"]
    for f in files:
        try:
            h.update(f.read_bytes())
        except OSError:
            h.update(str(f).encode())
    return f"{cls.name}:{h.hexdigest()[:12]}"


def _jsonable(v):
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, np.generic):
        return v.item()
    return None


class DecodeCache:
    """A cache folder of decoded samples (see the module docstring)."""

    def __init__(self, folder=None):
        self.folder = Path(folder) if folder is not None else default_cache_dir()

    def key(self, path, reader_cls, segment=None, options=None) -> str:
        """The entry name for a sample; raises ``OSError`` when the file cannot be stat'ed."""
        st = os.stat(path)
        parts = [CACHE_FORMAT, os.path.abspath(os.fspath(path)), st.st_size, st.st_mtime_ns,
                 reader_version(reader_cls), None if segment is None else [int(segment[0]), int(segment[1])],
                 sorted((str(k), repr(v)) for k, v in (options or {}).items())]
        return hashlib.sha1(json.dumps(parts).encode()).hexdigest()

    def _paths(self, key: str) -> tuple[Path, Path]:
        d = self.folder / key[:2]
        return d / f"{key}.npy", d / f"{key}.json"

    def load(self, key: str) -> Recording | None:
        """The cached sample (events memory-mapped, read-only), or None."""
        npy, meta = self._paths(key)
        try:
            info = json.loads(meta.read_text())
            n = int(info["events"])
            if n == 0:
                ev = np.empty(0, EVENT_DTYPE)
            else:
                ev = np.asarray(np.load(npy, mmap_mode="r", allow_pickle=False))
                if ev.dtype != EVENT_DTYPE or ev.shape != (n,):
                    return None
        except (OSError, ValueError, KeyError, TypeError):
            return None
        return Recording(events=ev, width=info.get("width"), height=info.get("height"),
                         format=info.get("format", "unknown"), camera=info.get("camera"), serial=info.get("serial"),
                         meta=dict(info.get("meta") or {}), skipped=_counter(info.get("skipped")),
                         path=info.get("path"))

    def store(self, key: str, rec: Recording) -> None:
        """Write an entry atomically (best effort: a read-only cache folder only costs the speed-up)."""
        npy, meta = self._paths(key)
        try:
            npy.parent.mkdir(parents=True, exist_ok=True)
            info = {"events": int(len(rec.events)), "width": rec.width, "height": rec.height, "format": rec.format,
                    "camera": rec.camera, "serial": rec.serial, "path": rec.path,
                    "skipped": {str(k): int(v) for k, v in rec.skipped.items()},
                    "meta": {k: v for k, v in ((k, _jsonable(v)) for k, v in rec.meta.items()) if v is not None}}
            if len(rec.events):
                fd, tmp = tempfile.mkstemp(dir=npy.parent, suffix=".npy.part")
                with os.fdopen(fd, "wb") as f:
                    np.lib.format.write_array(f, np.ascontiguousarray(rec.events, EVENT_DTYPE), allow_pickle=False)
                os.replace(tmp, npy)
            fd, tmp = tempfile.mkstemp(dir=npy.parent, suffix=".json.part")
            with os.fdopen(fd, "w") as f:
                json.dump(info, f)
            os.replace(tmp, meta)
        except OSError:
            pass

    def clear(self) -> None:
        """Remove every entry."""
        shutil.rmtree(self.folder, ignore_errors=True)

    def __repr__(self):
        return f"DecodeCache({str(self.folder)!r})"


def _counter(d):
    from collections import Counter
    return Counter({str(k): int(v) for k, v in (d or {}).items()})
