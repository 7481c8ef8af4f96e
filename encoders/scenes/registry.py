"""Scene names -> factories."""
from __future__ import annotations

_SCENES: dict = {}


def register(name: str, description: str):
    """Decorator: make ``factory(**params) -> Scene`` available as ``get(name, **params)``."""
    def deco(factory):
        _SCENES[name] = (factory, description)
        return factory
    return deco


def _load():
    from . import ball, disk, edge, leaves, plane, polygons  # noqa: F401  (they register themselves)


def list_scenes() -> dict:
    """{name: one-line description} of every scene."""
    _load()
    return {k: v[1] for k, v in sorted(_SCENES.items())}


def get(name: str, **params):
    """Build the scene ``name`` with ``params`` (see each scene's docstring)."""
    _load()
    try:
        factory = _SCENES[name][0]
    except KeyError:
        raise KeyError(f"unknown scene {name!r} (known: {', '.join(sorted(_SCENES))})") from None
    return factory(**params)
