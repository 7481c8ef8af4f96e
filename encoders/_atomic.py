"""Atomic writes: every file the project writes is written under ``<name>.partial`` beside its target and
renamed onto the target only when it is complete. An exception or interrupt removes the partial file; a
killed process leaves it under that obviously partial name (``encoders.open`` reads such a file by its
content and warns that it is partial: an MCAP recording cut off this way keeps every complete chunk).

Targets are checked first: a missing parent folder, a target that is a folder, or a folder that cannot be
written are one-line ``EventIOError`` s, raised before any work is done."""
from __future__ import annotations

import contextlib
import os

from .errors import EventIOError

PARTIAL_SUFFIX = ".partial"


def partial_path(path) -> str:
    return os.fspath(path) + PARTIAL_SUFFIX


def check_target(path) -> str:
    """Refuse a target that cannot be written (with the reason, in one line); returns the path."""
    path = os.fspath(path)
    parent = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise EventIOError("is a folder; give a file name to write", path)
    if not os.path.isdir(parent):
        raise EventIOError(f"folder {parent} does not exist (create it first)", path)
    if not os.access(parent, os.W_OK | os.X_OK):
        raise EventIOError(f"folder {parent} is not writable", path)
    return path


def open_partial(path, mode="wb", buffering=-1):
    """Open ``path + ".partial"`` for writing (after ``check_target``)."""
    check_target(path)
    try:
        return open(partial_path(path), mode, buffering)
    except OSError as e:
        raise EventIOError(f"cannot write here ({e.strerror or e})", path) from None


def commit(path):
    """Move the finished ``.partial`` file onto ``path``."""
    os.replace(partial_path(path), os.fspath(path))


def discard(path):
    with contextlib.suppress(FileNotFoundError):
        os.remove(partial_path(path))


@contextlib.contextmanager
def atomic_output(path):
    """``with atomic_output(p) as tmp:`` write to ``tmp``; it becomes ``p`` only if the block succeeds."""
    check_target(path)
    tmp = partial_path(path)
    try:
        yield tmp
    except BaseException:
        discard(path)
        raise
    if os.path.exists(tmp):
        commit(path)
