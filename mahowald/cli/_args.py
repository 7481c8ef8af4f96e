"""Argument types and flags shared by every ``snn`` command: one unit and one name for each thing.

Every time flag is in seconds and accepts a unit suffix: ``--window 10ms``, ``--dt 250us``, ``--start 1.5``
(= 1.5 s), ``--duration 2min``. ``duration`` is the argparse type; it returns seconds (float). Use it for
every new time flag, and ``add_format`` / ``add_seed`` for the flags that several commands share."""
from __future__ import annotations

import argparse
import re

_UNITS = {"": 1.0, "s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9, "min": 60.0, "m": 60.0,
          "h": 3600.0}
_DURATION = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([a-zµ]*)\s*$")


def parse_duration(text: str) -> float:
    """``"10ms"`` -> 0.01, ``"250us"`` -> 0.00025, ``"1.5"`` -> 1.5 (seconds)."""
    m = _DURATION.match(str(text))
    if not m or m.group(2) not in _UNITS:
        raise ValueError(f"{text!r} is not a duration (seconds, or a number with s, ms, us, ns, min or h)")
    return float(m.group(1)) * _UNITS[m.group(2)]


def duration(text: str) -> float:
    """argparse type: a duration in seconds (suffixes s, ms, us, ns, min, h)."""
    try:
        return parse_duration(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def positive_duration(text: str) -> float:
    v = duration(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be positive")
    return v


def seconds_to_us(s: float | None) -> int | None:
    return None if s is None else int(round(s * 1e6))


def key_values(items, flag: str) -> dict:
    """``KEY=VALUE`` arguments of a repeated flag (``--param``, ``--env-arg``, ...) as a dict; each VALUE is
    read as JSON when it parses (``3``, ``0.5``, ``true``, ``[1, 2]``), else kept as a string."""
    import json
    from . import CLIError
    out = {}
    for it in items or ():
        if "=" not in it:
            raise CLIError(f"{flag} expects KEY=VALUE, got {it!r}")
        k, v = it.split("=", 1)
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            out[k] = v
    return out


def _format_names() -> str:
    from encoders.formats import READERS, _load_all
    _load_all()
    return ", ".join(sorted(c.name for c in READERS))


def add_format(p, what: str = "the reader"):
    p.add_argument("--format", default=None, metavar="NAME",
                   help=f"force {what} by name, as `snn info` prints it ({_format_names()})")


def add_seed(p, what: str = "the scene's event noise"):
    p.add_argument("--seed", type=int, default=0, help=f"seed of {what} (default 0)")
