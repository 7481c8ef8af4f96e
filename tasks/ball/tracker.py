"""Per-camera ball tracking from events: decaying event clusters with directional activities and a
circle fit (the classical baseline's front end).

Each camera keeps up to ``max_clusters`` clusters. An event joins the nearest cluster whose centre lies
within the tracker radius (``tracker_radius`` px, grown to ``2 r + 3`` for a ball of apparent radius
``r``), or starts a new one in the slot of the least active cluster. A cluster holds exponentially
decaying sums of its events (time constant ``activity_tau``, and by ``1 - 1/n`` per event it takes,
``n`` = ``window`` or 8 events per pixel of the ball's circumference if more, so that a fast, close ball
is described by its latest events only): the *activity* (their decayed count), the
moments of their positions, and ``n_directions`` *directional activities*: the decayed counts of events in
``n_directions`` equal angular sectors around the cluster's centre. A ball's outline sends events from all
around it (it expands as it approaches, and moves), a hot pixel or a noise burst from one spot and an edge
from two opposite sectors; so a cluster is a *ball* when its activity is at least ``min_activity`` and at
least ``min_directions`` of its sectors hold a decayed count of ``sector_level`` or more.

The ball's centre and radius come from an algebraic (Kasa) circle fit to the decayed moments, i.e.
weighted least squares of ``x^2 + y^2 + D x + E y + F`` over the cluster's events, solved from nine
running sums in O(1) per event. The events' plain mean is biased towards the direction of motion (the
leading edge gets OFF events from both the motion and the expansion, the trailing edge's ON events are
partly cancelled: ~1.5 px on a 4 px ball); the circle fit is not. Where the fit is ill-conditioned (too
few directions) the mean is used.

Before the clusters, ``encoders.filters.BackgroundActivityFilter`` (``noise_filter_us``) drops events with
no neighbour event in the preceding 3 ms: the sensor's shot noise, which would otherwise pull the fit of a
ball only a few pixels wide.

The thesis leaves the activity decay, the number of directional activities and the tracker radius
unstated; the defaults here (5 ms, 8, 6 px) are this project's choice, swept in
``benchmarks/sweep_ball_ekf.py`` (docs/tasks.md).

``BallTracker(width, height, params).process(events)`` runs one numba pass over a chunk and returns the
best ball cluster (``Track``) at the chunk's last event; state carries over between chunks.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numba
import numpy as np

from encoders.filters import BackgroundActivityFilter

# cluster state columns (float64 matrix, one row per cluster)
T_LAST, OX, OY, S, SX, SY, SXX, SYY, SXY, SZ, SXZ, SYZ, ST, CX, CY, RAD, USED = range(17)
SECTOR0 = 17                          # followed by up to 32 directional activities
N_COLS = SECTOR0 + 32
MAX_DIRECTIONS = 32


@dataclass(frozen=True)
class TrackerParams:
    """Parameters of the event-cluster ball tracker (see the module docstring)."""
    activity_tau: float = 5e-3           # s
    n_directions: int = 8
    tracker_radius: float = 6.0          # px
    window: float = 64.0                 # events: the sums also decay by 1 - 1/window per event
    min_activity: float = 8.0
    min_directions: int = 5
    sector_level: float = 0.5
    max_clusters: int = 4
    noise_filter_us: int = 3000          # background-activity filter window (0: off)

    def __post_init__(self):
        if not (self.activity_tau > 0 and 1 <= int(self.n_directions) <= MAX_DIRECTIONS
                and self.tracker_radius > 0 and 1 <= int(self.max_clusters) <= 64
                and 0 <= int(self.min_directions) <= int(self.n_directions)):
            raise ValueError(f"bad tracker parameters {self}")

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Track:
    """The ball as one camera's tracker sees it: at ``t`` (us), the weighted mean time of the cluster's
    events (what the fit describes); ``t_last``: its latest event."""
    t: float
    t_last: float
    u: float
    v: float
    radius: float
    activity: float
    directions: int
    valid: bool


@numba.njit(cache=True)
def _decay(c, k, t, inv_tau, nd, keep):
    """Decay cluster k's sums to time t, times ``keep`` (the per-event factor of the event window)."""
    dt = t - c[k, T_LAST]
    f = keep
    if dt > 0.0:
        f *= math.exp(-dt * inv_tau)
    if f != 1.0:
        for j in range(S, ST + 1):
            c[k, j] *= f
        for j in range(nd):
            c[k, SECTOR0 + j] *= f
    if dt > 0.0:            # ST holds sum w (t_i - T_LAST): shift it to the new T_LAST
        c[k, ST] -= c[k, S] * dt
        c[k, T_LAST] = t


@numba.njit(cache=True)
def _fit(c, k):
    """Circle fit (Kasa) of cluster k from its moments (relative to its origin); falls back to the mean."""
    s = c[k, S]
    if s <= 0.0:
        return
    mx, my = c[k, SX] / s, c[k, SY] / s
    a11, a12, a13 = c[k, SXX], c[k, SXY], c[k, SX]
    a22, a23, a33 = c[k, SYY], c[k, SY], s
    b1, b2, b3 = -c[k, SXZ], -c[k, SYZ], -c[k, SZ]
    det = a11 * (a22 * a33 - a23 * a23) - a12 * (a12 * a33 - a23 * a13) + a13 * (a12 * a23 - a22 * a13)
    cx, cy, r = mx, my, -1.0
    scale = (a11 + a22) / s
    if abs(det) > 1e-9 * s * s * s * max(scale, 1e-12) ** 2:
        d1 = b1 * (a22 * a33 - a23 * a23) - a12 * (b2 * a33 - a23 * b3) + a13 * (b2 * a23 - a22 * b3)
        d2 = a11 * (b2 * a33 - a23 * b3) - b1 * (a12 * a33 - a23 * a13) + a13 * (a12 * b3 - b2 * a13)
        d3 = a11 * (a22 * b3 - b2 * a23) - a12 * (a12 * b3 - b2 * a13) + b1 * (a12 * a23 - a22 * a13)
        D, E, F = d1 / det, d2 / det, d3 / det
        fx, fy = -D / 2, -E / 2
        rr = fx * fx + fy * fy - F
        if rr > 0.0:
            rf = math.sqrt(rr)
            if math.hypot(fx - mx, fy - my) < 0.75 * rf + 1.0:
                cx, cy, r = fx, fy, rf
    if r < 0.0:      # mean and spread
        var = (c[k, SXX] + c[k, SYY]) / s - mx * mx - my * my
        r = math.sqrt(max(var, 0.0))
    c[k, CX] = cx + c[k, OX]
    c[k, CY] = cy + c[k, OY]
    c[k, RAD] = r


@numba.njit(cache=True)
def track_events(t, x, y, c, nd, inv_tau, radius0, window):
    """Feed events (t us, x, y) to the clusters ``c`` (rows: see the column constants)."""
    nk = c.shape[0]
    for i in range(t.shape[0]):
        ti = float(t[i])
        ex = float(x[i])
        ey = float(y[i])
        best = -1
        best_d = 1e300
        for k in range(nk):
            if c[k, USED] == 0.0:
                continue
            dx = ex - c[k, CX]
            dy = ey - c[k, CY]
            d = math.hypot(dx, dy)
            gate = max(radius0, 2.0 * c[k, RAD] + 3.0)
            if d <= gate and d < best_d:
                best, best_d = k, d
        if best < 0:            # a new cluster in the least active slot
            weakest, wa = 0, 1e300
            for k in range(nk):
                if c[k, USED] == 0.0:
                    weakest, wa = k, -1.0
                    break
                _decay(c, k, ti, inv_tau, nd, 1.0)
                if c[k, S] < wa:
                    weakest, wa = k, c[k, S]
            best = weakest
            for j in range(N_COLS):
                c[best, j] = 0.0
            c[best, USED] = 1.0
            c[best, OX], c[best, OY] = ex, ey
            c[best, CX], c[best, CY] = ex, ey
            c[best, T_LAST] = ti
        add_event(c, best, ti, ex, ey, inv_tau, nd, window)


@numba.njit(cache=True)
def add_event(c, k, ti, ex, ey, inv_tau, nd, window):
    """Event (ti us, ex, ey) into cluster ``k``: decay, moments, directional activity, refit."""
    # the event window grows with the outline: ~8 events per pixel of circumference
    _decay(c, k, ti, inv_tau, nd, 1.0 - 1.0 / max(window, 16.0 * math.pi * c[k, RAD]))
    px = ex - c[k, OX]
    py = ey - c[k, OY]
    z = px * px + py * py
    c[k, S] += 1.0
    c[k, SX] += px
    c[k, SY] += py
    c[k, SXX] += px * px
    c[k, SYY] += py * py
    c[k, SXY] += px * py
    c[k, SZ] += z
    c[k, SXZ] += px * z
    c[k, SYZ] += py * z
    a = math.atan2(ey - c[k, CY], ex - c[k, CX])
    sec = int((a + math.pi) / (2.0 * math.pi) * nd)
    if sec >= nd:
        sec = nd - 1
    c[k, SECTOR0 + sec] += 1.0
    _fit(c, k)


class BallTracker:
    """One camera's cluster tracker (see the module docstring)."""

    def __init__(self, width: int, height: int, params: TrackerParams | None = None):
        self.width, self.height = int(width), int(height)
        self.params = params or TrackerParams()
        self.clusters = np.zeros((int(self.params.max_clusters), N_COLS))
        self._inv_tau = 1.0 / (self.params.activity_tau * 1e6)
        self.noise_filter = None
        if self.params.noise_filter_us > 0:
            self.noise_filter = BackgroundActivityFilter(dt_us=int(self.params.noise_filter_us), width=self.width,
                                                         height=self.height)

    def reset(self) -> None:
        self.clusters[:] = 0.0
        if self.noise_filter is not None:
            self.noise_filter.reset()

    def process(self, events) -> Track | None:
        """Feed a time-ordered chunk; returns the ball (the most active valid cluster) or None."""
        if len(events) and self.noise_filter is not None:
            events = self.noise_filter.process(events)
        if len(events):
            track_events(events["t"], events["x"], events["y"], self.clusters, int(self.params.n_directions),
                         self._inv_tau, float(self.params.tracker_radius), float(self.params.window))
        return self.ball()

    def clusters_at(self, t_us: float | None = None) -> list[Track]:
        """Every cluster decayed to ``t_us`` (default: its own last event)."""
        p, c, out = self.params, self.clusters, []
        nd = int(p.n_directions)
        for k in range(c.shape[0]):
            if c[k, USED] == 0.0:
                continue
            f = 1.0 if t_us is None else math.exp(-max(0.0, t_us - c[k, T_LAST]) * self._inv_tau)
            act = c[k, S] * f
            dirs = int(np.count_nonzero(c[k, SECTOR0:SECTOR0 + nd] * f >= p.sector_level))
            t_mean = c[k, T_LAST] + (c[k, ST] / c[k, S] if c[k, S] > 0 else 0.0)
            out.append(Track(t=float(t_mean), t_last=float(c[k, T_LAST]), u=float(c[k, CX]), v=float(c[k, CY]), radius=float(c[k, RAD]),
                             activity=float(act), directions=dirs,
                             valid=bool(act >= p.min_activity and dirs >= p.min_directions)))
        return out

    def ball(self, t_us: float | None = None) -> Track | None:
        """The most active valid cluster at ``t_us`` (default: each cluster's last event), or None."""
        best = None
        for tr in self.clusters_at(t_us):
            if tr.valid and (best is None or tr.activity > best.activity):
                best = tr
        return best


__all__ = ["TrackerParams", "Track", "BallTracker", "track_events", "add_event"]
