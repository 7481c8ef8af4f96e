"""Target descriptions: one frozen ``Target`` per chip, every number with its source.

    from hw.targets import get_target, load_target, TARGETS
    t = get_target("spinnaker1")                      # built-in
    t = get_target("spinnaker1", neurons_per_core=128)  # a changed copy (marked "user setting")
    t = get_target("my_board.toml")                   # a user file (TOML or JSON)

A user file has the fields of ``Target`` (see ``hw/targets/base.py``); ``base = "spinnaker1"`` starts from
a built-in target and changes only what the file sets::

    base = "spinnaker1"
    name = "spinn3"
    machine = [2, 2]            # a 4-chip SpiNN-3 board
    router_entries = 1023
    [sources]
    machine = "SpiNN-3 board: 4 chips"
"""
from __future__ import annotations

import json
from pathlib import Path

from .base import Energy, LayerCore, Target, TargetError, target_from_dict
from .dynapcnn import DYNAPCNN
from .loihi import LOIHI
from .spinnaker import SPINNAKER1, SPINNAKER2
from .truenorth import TRUENORTH

TARGETS: dict[str, Target] = {t.name: t for t in (SPINNAKER1, SPINNAKER2, TRUENORTH, LOIHI, DYNAPCNN)}


def list_targets() -> list[str]:
    return list(TARGETS)


def load_target(path) -> Target:
    """A target from a TOML (``.toml``) or JSON (``.json``) file; errors name the file."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise TargetError(f"{path}: cannot read target file ({e.strerror or e})") from None
    try:
        if path.suffix.lower() == ".toml":
            import tomllib
            data = tomllib.loads(raw.decode("utf-8"))
        else:
            data = json.loads(raw.decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as e:
        raise TargetError(f"{path}: not a valid {'TOML' if path.suffix.lower() == '.toml' else 'JSON'} "
                          f"target file ({e})") from None
    if not isinstance(data, dict):
        raise TargetError(f"{path}: a target file holds one table / object")
    base = None
    if "base" in data:
        if data["base"] not in TARGETS:
            raise TargetError(f"{path}: unknown base target {data['base']!r}; built-in: {list(TARGETS)}")
        base = TARGETS[data["base"]]
    return target_from_dict(data, where=str(path), base=base)


def get_target(spec, **overrides) -> Target:
    """A built-in target by name, a ``Target``, or a user file path; ``overrides`` change fields."""
    if isinstance(spec, Target):
        t = spec
    elif isinstance(spec, (str, Path)) and str(spec) in TARGETS:
        t = TARGETS[str(spec)]
    elif isinstance(spec, (str, Path)) and (Path(spec).suffix.lower() in (".toml", ".json") or Path(spec).exists()):
        t = load_target(spec)
    else:
        raise TargetError(f"unknown target {spec!r}; built-in: {', '.join(TARGETS)} (or a .toml / .json file)")
    overrides = {k: v for k, v in overrides.items() if v is not None}
    return t.with_(**overrides) if overrides else t


__all__ = ["Target", "Energy", "LayerCore", "TargetError", "TARGETS", "get_target", "load_target", "list_targets",
           "SPINNAKER1", "SPINNAKER2", "TRUENORTH", "LOIHI", "DYNAPCNN"]
