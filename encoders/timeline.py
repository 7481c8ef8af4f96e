"""The framework's one time convention, and the few helpers that apply it (see ``docs/time.md``).

- **Times are int64 microseconds on the input's own clock.** Events, spikes and every time a function
  returns keep the clock of the data they came from: a DVXplorer file's epoch microseconds stay epoch
  microseconds, a simulated scene starts at 0. Nothing is rebased on the way out (engines rebase
  internally, and only there).
- **Finer than a microsecond: a picosecond remainder beside it.** An event-driven spike time is exact to
  the picosecond; it is ``t`` (int64 us, rounded down) plus ``t_ps`` (int32, ``0 <= t_ps < 1_000_000``
  picoseconds past ``t``). Nothing is lost and ``t`` alone is the event record's time.
- **Durations and parameters are float seconds**: ``tau``, ``dt``, delays, refractory periods, window
  lengths (the command line takes them in seconds too, with ``10ms`` / ``250us`` suffixes).
- **A time grid is ``t0 + k dt``.** Its origin ``t0`` is the first event's time unless one is given
  (:func:`grid_origin`); step ``k`` holds the times ``t0 + k dt <= t < t0 + (k + 1) dt``
  (:func:`grid_steps`), and a spike at step ``k`` happened at ``t0 + k dt`` (:func:`step_times`). Count
  windows, the network input of the clocked engine and the event engine's clocked mode all use this rule.

Integer arithmetic throughout: ``dt`` is held as a whole number of picoseconds, so a grid over epoch
times is exact (a float64 has 53 bits; epoch microseconds times 10^6 need 61).
"""
from __future__ import annotations

import numpy as np

PS_PER_US = 1_000_000
PS_PER_S = 1_000_000_000_000
US_PER_S = 1_000_000


def seconds_to_ps(seconds: float, what: str = "dt") -> int:
    """A duration in seconds as a whole number of picoseconds (ValueError if it is not one, or not > 0)."""
    ps = int(round(float(seconds) * PS_PER_S))
    if ps <= 0 or abs(ps - float(seconds) * PS_PER_S) > 1e-6 * max(abs(float(seconds)) * PS_PER_S, 1.0):
        raise ValueError(f"{what}={seconds!r} s must be a positive whole number of picoseconds")
    return ps


def grid_origin(t_first, t0=None) -> int:
    """The origin of a time grid (int us): ``t0`` when given, else the first event's time (rounded down)."""
    if t0 is not None:
        return int(np.floor(t0)) if isinstance(t0, float) else int(t0)
    if t_first is None:
        raise ValueError("a time grid needs an origin: give t0 (microseconds) or at least one event")
    return int(np.floor(t_first)) if isinstance(t_first, (float, np.floating)) else int(t_first)


def grid_steps(t_us, t0: int, dt_ps: int) -> np.ndarray:
    """Grid step of each time: ``floor((t - t0) / dt)`` (int64), in integer picoseconds. Float times
    (fractional microseconds) are rounded to the picosecond first."""
    t = np.asarray(t_us)
    if t.dtype.kind in "iu":
        rel = (t.astype(np.int64) - np.int64(t0)) * np.int64(PS_PER_US)
    else:
        rel = np.rint((t.astype(np.float64) - float(t0)) * PS_PER_US).astype(np.int64)
    return rel // np.int64(dt_ps)


def split_ps(rel_ps, origin: int):
    """Picoseconds after ``origin`` (us) -> (``t`` int64 us on the origin's clock, ``t_ps`` int32 remainder)."""
    rel = np.asarray(rel_ps, np.int64)
    return np.int64(origin) + rel // PS_PER_US, (rel % PS_PER_US).astype(np.int32)


def step_times(k, t0: int, dt_ps: int):
    """The time of grid step ``k``, ``t0 + k dt``, as (``t`` int64 us, ``t_ps`` int32 remainder)."""
    return split_ps(np.asarray(k, np.int64) * np.int64(dt_ps), t0)


def seconds(t_us, t_ps=0, since: int = 0) -> np.ndarray:
    """float64 seconds from ``since`` (us) to ``t_us`` (+ ``t_ps`` picoseconds): for plotting and fits.
    Exact for spans below about 100 days at microsecond resolution; the integer fields stay the record."""
    t = np.asarray(t_us)
    rel = (t.astype(np.int64) - np.int64(since)) if t.dtype.kind in "iu" else (t.astype(np.float64) - since)
    return rel.astype(np.float64) * 1e-6 + np.asarray(t_ps, np.float64) * 1e-12
