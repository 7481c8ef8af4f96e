"""One writable cache directory for every numba kernel in the project.

numba's ``cache=True`` writes next to the source file by default, which fails on read-only installs
and scatters caches. Importing this module (done first by ``encoders/__init__``) points numba at
``$NUMBA_CACHE_DIR`` when set, else ``<base>/<source hash>`` with ``<base>`` = ``$MAHOWALD_NUMBA_CACHE``
or ``~/.cache/mahowald/numba`` (the test suite sets ``MAHOWALD_NUMBA_CACHE`` to one directory per session).
It must run before numba is imported.

Why the hash: numba's cache checks only the file of the cached function, not the functions it calls in
other modules, so an edited callee would keep running its stale compiled copy. Keying the directory by
the project's sources makes every change start a fresh cache. This module names no layer above it: in a
source checkout (a ``pyproject.toml`` beside the packages, as with an editable install) the sources are
those of every import package beside ``encoders`` (a folder with an ``__init__.py``); in an installed
copy, whose files change only by reinstalling, the installed distribution's file record stands for them.
"""
import hashlib
import os
from pathlib import Path


def _sources(root: Path) -> list:
    """The files whose contents key the cache (see the module docstring)."""
    if (root / "pyproject.toml").is_file():
        pkgs = sorted(p for p in root.iterdir() if p.is_dir() and (p / "__init__.py").is_file())
        return [f for pkg in pkgs for f in sorted(pkg.rglob("*.py"))]
    here = Path(__file__).resolve()
    records = sorted(root.glob("mahowald-*.dist-info/RECORD"))
    return records + sorted(here.parent.rglob("*.py"))


def source_hash() -> str:
    """A short digest of the project's sources (contents, not times)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha1()
    for p in _sources(root):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


if not os.environ.get("NUMBA_CACHE_DIR"):
    _base = os.environ.get("MAHOWALD_NUMBA_CACHE") or \
        Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "mahowald" / "numba"
    _dir = Path(_base) / source_hash()
    try:
        _dir.mkdir(parents=True, exist_ok=True)
        os.environ["NUMBA_CACHE_DIR"] = str(_dir)
    except OSError:  # read-only home: let numba fall back to its own default
        pass
