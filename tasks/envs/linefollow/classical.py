"""The classical line follower: the line's position from the centroid of the events, a PD controller on it.

Every step, the events in the region of interest (rows from ``roi_top`` of the image height down: the
floor closest to the vehicle, where the line is) give a column centroid; it is smoothed over time with
the events as weights (an exponential memory of time constant ``tau_s``: a step with many events moves it
more). The error is the centroid's offset from the image's centre, as a fraction of half the width
(positive: the line is to the right); the steering command is ``-(kp e + kd de/dt)`` (``de/dt`` low-passed
over ``tau_d_s``), clipped to [-1, 1]. The floor's texture adds events everywhere, which pull the
centroid towards the centre (a gain below one) and add noise; the dashes' ends and the paint's edges give
the most events. ``kp`` and ``kd`` were tuned on seeded tracks (docs/tasks.md).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numba
import numpy as np

from ..controller import Controller


@dataclass(frozen=True)
class CentroidParams:
    roi_top: float = 0.35         # fraction of the image height above which events are ignored
    tau_s: float = 0.03
    kp: float = 2.5
    kd: float = 0.10
    tau_d_s: float = 0.03


@numba.njit(cache=True)
def roi_moments(ev, n, row0):
    """(count, sum of x) of the events at rows >= row0 (``ev``: int64 (N, 4) rows t, x, y, p)."""
    c = 0
    sx = 0.0
    for i in range(n):
        if ev[i, 2] >= row0:
            c += 1
            sx += ev[i, 1]
    return c, sx


class CentroidPD(Controller):
    """See the module docstring."""

    name = "classical"

    def __init__(self, params: CentroidParams | None = None, width: int = 128, height: int = 128):
        self.params = params or CentroidParams()
        self.width, self.height = width, height

    def reset(self, env, seed=None) -> None:
        u = env.unwrapped
        self.width, self.height = u.width, u.height
        self._dt = u.dt
        self._w = 0.0
        self._cx = (self.width - 1) / 2
        self._e = 0.0
        self._de = 0.0

    def line_offset(self, obs) -> float:
        """Update the centroid with one step's events; the offset as a fraction of half the width."""
        p = self.params
        n, sx = roi_moments(obs["events"], int(obs["count"]), int(p.roi_top * self.height))
        a = math.exp(-self._dt / p.tau_s)
        w = a * self._w + n
        if w > 0:
            self._cx = (a * self._w * self._cx + sx) / w
        self._w = w
        return (self._cx - (self.width - 1) / 2) / (self.width / 2)

    def act(self, obs, info):
        p = self.params
        e = self.line_offset(obs)
        b = math.exp(-self._dt / p.tau_d_s)
        self._de = b * self._de + (1 - b) * (e - self._e) / self._dt
        self._e = e
        u = -(p.kp * e + p.kd * self._de)
        return np.array([min(1.0, max(-1.0, u))], np.float32)

    def describe(self) -> dict:
        return {"name": self.name, **asdict(self.params)}


def make_classical(env, **kw) -> CentroidPD:
    return CentroidPD(CentroidParams(**kw) if kw else None, env.unwrapped.width, env.unwrapped.height)


__all__ = ["CentroidPD", "CentroidParams", "make_classical", "roi_moments"]
