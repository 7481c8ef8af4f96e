"""File-format registry. Each module in this package registers its readers and writers on import.

Modules are discovered automatically, so adding a format means adding one module that calls
``register_reader`` / ``register_writer``.
"""
from __future__ import annotations

import importlib
import os
import pkgutil
import stat
import warnings

from .._atomic import PARTIAL_SUFFIX
from ..errors import FormatError, UnknownFormatError

READERS: list = []
WRITERS: list = []
_EXT: dict = {}       # extension -> reader classes (rebuilt when a reader registers)
_CLAIMS = None        # signature table of identify()
_loaded = False


def register_reader(cls):
    READERS.append(cls)
    _EXT.clear()
    global _CLAIMS
    _CLAIMS = None
    return cls


def register_writer(cls):
    WRITERS.append(cls)
    return cls


def _load_all():
    global _loaded
    if _loaded:
        return
    _loaded = True
    for info in pkgutil.iter_modules(__path__):
        if info.name != "base" and not info.name.startswith("_"):
            importlib.import_module(f"{__name__}.{info.name}")


def _ext(path: str) -> str:
    name = os.path.basename(os.fspath(path)).lower()
    if name.endswith(PARTIAL_SUFFIX):   # a file left by an interrupted writer: named by its real extension
        name = name[:-len(PARTIAL_SUFFIX)]
    return os.path.splitext(name)[1]


def readable_formats() -> str:
    """``"aedat2 (.aedat, .aedat2), ..."``: what the unrecognised-file error lists."""
    _load_all()
    out = []
    for c in sorted(READERS, key=lambda c: c.name):
        exts = ", ".join(e if e != "/" else "folder" for e in c.extensions)
        out.append(f"{c.name} ({exts})" if exts else c.name)
    return ", ".join(out)


def reader_named(format: str):
    _load_all()
    for cls in READERS:
        if cls.name == format or format in getattr(cls, "aliases", ()):
            return cls
    raise UnknownFormatError(f"no reader named {format!r} (known: {', '.join(sorted(c.name for c in READERS))})")


def _by_extension(ext):
    if ext not in _EXT:
        _EXT[ext] = [c for c in READERS if ext in c.extensions]
    return _EXT[ext]


def identify(head: bytes):
    """The reader whose signature the first bytes carry (magic numbers, fixed header lines), or None."""
    _load_all()
    global _CLAIMS
    if _CLAIMS is None:   # (magic prefixes, class) for plain magics; the classes with their own claims()
        from .base import Reader
        _CLAIMS = ([(c.magic, c) for c in READERS if c.magic and c.claims.__func__ is Reader.claims.__func__],
                   [c for c in READERS if c.claims.__func__ is not Reader.claims.__func__])
    for magic, cls in _CLAIMS[0]:
        if head.startswith(magic):
            return cls
    for cls in _CLAIMS[1]:
        if cls.claims(head):
            return cls
    return None


def _head(path) -> bytes:
    fd = os.open(path, os.O_RDONLY)
    try:
        head = os.read(fd, 4096)
    finally:
        os.close(fd)
    if not head:
        raise FormatError("empty file (0 bytes)", path, 0)
    return head


def _head_or_folder(path):
    """The first 4 KiB of file ``path`` (one open and read), or None for a folder."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such file") from None
    except OSError:   # a folder where the OS does not open folders
        if stat.S_ISDIR(os.stat(path).st_mode):
            return None
        raise
    try:
        head = os.read(fd, 4096)
    except IsADirectoryError:   # reading a folder's descriptor
        return None
    finally:
        os.close(fd)
    if not head:
        raise FormatError("empty file (0 bytes)", path, 0)
    return head


def _contradiction(path, owner, expected: str):
    return FormatError(f"the content is {owner.description} ({owner.name}), not {expected}; rename the file "
                       f"or pass format={owner.name!r}", path, 0)


def reader_for(path, format: str | None = None):
    """The reader class for ``path``: by ``format`` name, else by extension and the file's first bytes.

    Refused: an empty file; a file whose first bytes carry another format's signature than its extension or
    ``format`` says (the error names the format the content looks like); a file nothing recognises (the error
    lists the formats that are read)."""
    _load_all()
    path = os.fspath(path)
    if format is not None:
        cls = reader_named(format)
        if os.path.isfile(path):
            owner = identify(_head(path))
            if owner is not None and owner is not cls:
                raise _contradiction(path, owner, f"{cls.description} as format={format!r} asks")
        return cls
    head = _head_or_folder(path)
    if path.endswith(PARTIAL_SUFFIX):
        warnings.warn(f"{path}: a partial file (its writer was interrupted); reading what it holds",
                      stacklevel=3)
    if head is None:
        candidates = [c for c in READERS if "/" in c.extensions]
        for cls in candidates:
            if cls.sniff(b"", path):
                return cls
        raise UnknownFormatError(f"a folder that no reader recognises (formats read: {readable_formats()})", path)
    ext = _ext(path)
    candidates = _by_extension(ext)
    owner = identify(head)
    if owner is not None:
        if candidates and owner not in candidates:
            exp = " or ".join(sorted({c.description for c in candidates}))
            raise _contradiction(path, owner, f"{exp} as its extension {ext!r} says")
        return owner
    for cls in candidates:
        if cls.sniff(head, path):
            return cls
    if len(candidates) == 1 and not candidates[0].needs_signature:
        return candidates[0]
    for cls in READERS:   # an unknown extension: anything whose loose sniff matches
        if cls not in candidates and not candidates and cls.sniff(head, path):
            return cls
    what = f"extension {ext!r}" if ext else "no extension"
    raise UnknownFormatError(f"unrecognised event file ({what}, and the content matches no format; formats read: "
                             f"{readable_formats()})", path)


def writer_for(path, format: str | None = None):
    _load_all()
    path = os.fspath(path)
    if format is not None:
        for cls in WRITERS:
            if cls.name == format:
                return cls
        raise UnknownFormatError(f"no writer named {format!r} (known: {sorted({c.name for c in WRITERS})})", path)
    ext = _ext(path)
    for cls in WRITERS:
        if ext in cls.extensions:
            return cls
    raise UnknownFormatError(
        f"cannot write {ext!r} files (writable: {sorted({e for c in WRITERS for e in c.extensions})})", path)
