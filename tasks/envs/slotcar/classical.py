"""The thesis' computer driver: an event-driven car tracker on the track model and a per-vertex throttle
profile (``ThrottleProfile``), tuned by the evolutionary rule of ``tasks.envs.slotcar.evolve``.

Tracker (``CarTracker``, one numba pass over each step's events). The track model is a list of
vertices every pixel along the centre line and a look-up table from each pixel within ``radius_px`` of
the line to its nearest vertex (``Track.vertex_lut``). The car's state is its position ``q`` along the
track (vertex units, a ring of ``V`` vertices), its speed ``v`` (vertices per us) and a "mass":

    for each event (time t) on the track, vertex i = LUT[y, x]:
        mass  = mass * exp(-(t - t_mass) / tau_mass)             # loss of track: the mass decays
        q_p   = q + v (t - t_q)                                  # predict
        d     = i - q_p, wrapped to (-V/2, V/2]
        if |d| <= gate: q = q_p + alpha d, mass += 1               # gate, correct (alpha ~ 0.02)
        elif lost:      q = q_p + alpha_acquire d                  # lost: drift to events, no mass
        else:           ignore the event

and once per control step the speed is a low-pass of the position's change. While the mass is below
``mass_lost`` (no car seen for ~ tau_mass, e.g. at the start, when the car stands still) the tracker is
"lost": the estimate drifts towards every event (mixing ``alpha_acquire``) and gains mass only from
events inside the gate, so a cluster of events (the car) is acquired and scattered noise is not; the
driver then applies ``start_throttle``. The car starts on the start line, where the tracker starts.

Driver (``ClassicalDriver``): at each step, throttle and brake are the profile's values at the vertex the
car will reach by the time the action takes effect, ``q + v * (lookahead_s)``. The profile starts from
the track's curvature (``ThrottleProfile.from_curvature``: lower throttle ahead of tight curves) and is
tuned offline by the thesis' evolutionary rule; the tuned profile of the default track ships in
``data/classical_profile.json``.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass

import numba
import numpy as np

from ..controller import Controller
from .track import Track

DATA = os.path.join(os.path.dirname(__file__), "data")

# tracker state vector
Q, V, MASS, T_Q, T_MASS, ACCEPTED, GATED = range(7)


@dataclass(frozen=True)
class TrackerParams:
    """Parameters of ``CarTracker`` (see the module docstring)."""
    alpha: float = 0.02           # mixing factor of the correction
    alpha_acquire: float = 0.25   # mixing while lost
    gate_px: float = 14.0         # events further than this along the track from the prediction are ignored
    tau_mass: float = 0.02        # s: decay time of the mass
    mass_lost: float = 3.0        # below this the car is not tracked
    radius_px: float = 7.0        # pixels within this distance of the centre line belong to the track
    speed_gain: float = 0.25      # low-pass gain of the per-step speed estimate


@numba.njit(cache=True)
def _track_events(ev, n, lut, st, alpha, alpha_acq, gate, inv_tau_mass, mass_lost, nv):
    """One step's events (``ev`` int64 (N, 4) rows t, x, y, p; first ``n``) through the tracker state."""
    half = 0.5 * nv
    q, v, mass, tq, tm = st[0], st[1], st[2], st[3], st[4]
    acc = 0
    gated = 0
    for i in range(n):
        x = ev[i, 1]
        y = ev[i, 2]
        vi = lut[y, x]
        if vi < 0:
            continue
        t = float(ev[i, 0])
        if t > tm:
            mass *= math.exp(-(t - tm) * inv_tau_mass)
            tm = t
        qp = q + v * (t - tq)
        d = vi - qp
        d -= nv * math.floor((d + half) / nv)
        lost = mass < mass_lost
        if abs(d) <= gate:                  # inside the gate: correct, and the car gains mass
            q = qp + (alpha_acq if lost else alpha) * d
            mass += 1.0
            acc += 1
        elif lost:                          # lost: drift towards any event; mass only from a cluster
            q = qp + alpha_acq * d
        else:
            gated += 1
            continue
        q -= nv * math.floor(q / nv)
        tq = t
    st[0], st[1], st[2], st[3], st[4] = q, v, mass, tq, tm
    st[5] += acc
    st[6] += gated
    return acc


class CarTracker:
    """The event-driven car tracker (see the module docstring) on ``track`` as seen by a
    ``width`` x ``height`` sensor."""

    def __init__(self, track: Track, width: int = 240, height: int = 180, params: TrackerParams | None = None):
        self.params = params or TrackerParams()
        self.track = track
        self.lut, self.vertices = track.vertex_lut(width, height, 1.0, self.params.radius_px)
        self.n_vertices = len(self.vertices)
        self.px_per_vertex = track.length_px / self.n_vertices
        self.state = np.zeros(7)
        self.reset()

    def reset(self, q0: float = 0.0, mass: float = 0.0) -> None:
        """Start at vertex ``q0`` with ``mass`` (``mass >= mass_lost``: the car is known to stand there)."""
        self.state[:] = 0.0
        self.state[Q] = q0
        self.state[MASS] = mass
        self._q_prev = q0
        self._t_prev = 0.0

    def update(self, ev: np.ndarray, n: int, t_now_us: float) -> None:
        """Feed one step's events (``obs["events"]``, ``obs["count"]``) and end the step at ``t_now_us``."""
        p = self.params
        st = self.state
        if n:
            _track_events(ev, int(n), self.lut, st, p.alpha, p.alpha_acquire, p.gate_px / self.px_per_vertex,
                          1e-6 / p.tau_mass, p.mass_lost, float(self.n_vertices))
        q = self.position(t_now_us)
        dt = t_now_us - self._t_prev
        if dt > 0:
            dq = q - self._q_prev
            dq -= self.n_vertices * math.floor((dq + 0.5 * self.n_vertices) / self.n_vertices)
            if self.tracking(t_now_us):
                st[V] += p.speed_gain * (dq / dt - st[V])       # unclipped: the noise averages out
            else:
                st[V] = 0.0
        self._q_prev, self._t_prev = q, t_now_us

    def position(self, t_us: float) -> float:
        """Predicted position (vertex units, in [0, V)) at ``t_us``."""
        st = self.state
        q = st[Q] + st[V] * max(0.0, t_us - st[T_Q])
        return q - self.n_vertices * math.floor(q / self.n_vertices)

    def mass(self, t_us: float) -> float:
        st = self.state
        return st[MASS] * math.exp(-max(0.0, t_us - st[T_MASS]) * 1e-6 / self.params.tau_mass)

    def tracking(self, t_us: float) -> bool:
        return self.mass(t_us) >= self.params.mass_lost

    def speed_m_s(self) -> float:
        return self.state[V] * 1e6 * self.px_per_vertex * self.track.m_per_px


class ThrottleProfile:
    """Throttle (0..1) and brake per segment of the track (a vertex, or a spiking place cell). ``brake`` is
    the fraction of the segment to brake over (0 or 1 for the rule's flags; a fraction where a segment
    holds the start or end of a braking zone); a driver brakes in a segment where it is above 1/2."""

    def __init__(self, throttle, brake=None):
        self.throttle = np.clip(np.asarray(throttle, np.float64), 0.0, 1.0).copy()
        self.brake = np.zeros(len(self.throttle)) if brake is None else \
            np.clip(np.asarray(brake, np.float64), 0.0, 1.0).copy()
        if self.brake.shape != self.throttle.shape:
            raise ValueError("throttle and brake profiles differ in length")

    def __len__(self):
        return len(self.throttle)

    def copy(self) -> "ThrottleProfile":
        return ThrottleProfile(self.throttle, self.brake)

    def at(self, i: int) -> tuple[float, bool]:
        i = int(i) % len(self.throttle)
        return float(self.throttle[i]), bool(self.brake[i] > 0.5)

    @classmethod
    def from_curvature(cls, track: Track, n: int, low: float = 0.45, high: float = 0.75,
                       ahead_px: float = 45.0) -> "ThrottleProfile":
        """``n`` segments; the throttle grows with the square root of the tightest radius within
        ``ahead_px`` ahead of the segment (the speed a curve allows grows so), from ``low`` before the
        tightest curve to at most ``high``; no braking. The thesis' profile "guessed from the track
        model", which the evolutionary rule then tunes."""
        k = np.abs(track.smoothed_kappa(4.0))
        w = max(1, int(round(ahead_px / 0.25)))
        kk = np.concatenate([k, k[:w]])
        ahead = np.lib.stride_tricks.sliding_window_view(kk, w + 1).max(axis=1)[: len(k)]
        seg = np.floor(np.arange(len(k)) * n / len(k)).astype(np.int64)
        per = np.zeros(n)
        np.maximum.at(per, seg, ahead)
        r_ratio = per.max() / np.maximum(per, 1e-12)          # radius / tightest radius (>= 1)
        return cls(np.clip(low * np.sqrt(r_ratio), low, high))

    @classmethod
    def from_plan(cls, track: Track, n: int, car, a_lat: float, brake_frac: float, lead_m: float = 0.0,
                  guard_m: float = 0.008, pool: str = "min") -> "ThrottleProfile":
        """``n`` segments from a speed plan on the track's curvature: the speed each curve allows at a
        lateral acceleration ``a_lat`` (m/s^2, on the curvature averaged over the car), reached by
        braking at ``brake_frac`` of the motor brake's deceleration before it and by full throttle
        after it (``car``'s full-throttle acceleration and braking, as measured on a straight); the
        throttle holds the planned speed (``car.throttle_for``, the throttle-to-speed map), 1 where the
        plan accelerates, and the brake is on where the plan brakes; ``guard_m``: the throttle rises
        that much later than the plan says (the position the profile is read at may lead by a few
        millimetres). ``lead_m`` shifts the profile earlier along the track. ``pool``: how the plan's
        samples make a segment's value: ``"min"`` (the lowest throttle, brake if any sample brakes) or
        ``"mean"`` (averages: the fraction of the segment that brakes)."""
        k = np.abs(track.smoothed_kappa(car.length / track.m_per_px)) / track.m_per_px
        ds = 0.25 * track.m_per_px
        v = np.minimum(car.top_speed, np.sqrt(a_lat / np.maximum(k, 1e-9)))
        m = len(v)
        phase = np.zeros(m, np.int8)             # 1 accelerating, -1 braking
        for _ in range(2):                       # twice round the ring, forwards then backwards
            for i in range(1, 2 * m):
                a, b = (i - 1) % m, i % m
                acc = (car.v_max - v[a]) / car.tau_motor - v[a] / car.tau_drag - car.a_roll
                vb = math.sqrt(v[a] ** 2 + 2 * max(acc, 0.0) * ds)
                if vb < v[b]:
                    v[b], phase[b] = vb, 1
            for i in range(2 * m - 1, 0, -1):
                a, b = i % m, (i - 1) % m
                dec = brake_frac * (car.k_drive * v[a] + car.a_roll)
                vb = math.sqrt(v[a] ** 2 + 2 * dec * ds)
                if vb < v[b]:
                    v[b], phase[b] = vb, -1
        thr = np.array([car.throttle_for(x) for x in v])
        thr[phase == 1] = 1.0
        brake = phase == -1          # (the throttle there is the one holding the planned speed)
        g = max(0, int(round(guard_m / ds)))
        if g:        # accelerate only once the car is guard_m past the point the plan allows it (the
            # driver's estimate of where the car is may lead by that much)
            thr = np.lib.stride_tricks.sliding_window_view(np.concatenate([thr[-g:], thr]), g + 1).min(axis=1)
        shift = int(round(lead_m / ds))
        thr, brake = np.roll(thr, -shift), np.roll(brake, -shift)
        seg = np.floor(np.arange(m) * n / m).astype(np.int64)
        count = np.bincount(seg, minlength=n)
        if pool == "min":              # the most careful value of each segment
            out_t = np.full(n, 1.0)
            np.minimum.at(out_t, seg, thr)
            out_b = np.zeros(n)
            np.maximum.at(out_b, seg, brake.astype(np.float64))
        else:                          # "mean": the average (a population read-out interpolates)
            out_t = np.bincount(seg, weights=thr, minlength=n) / count
            out_b = np.bincount(seg, weights=brake.astype(np.float64), minlength=n) / count
        return cls(out_t, out_b)

    def to_dict(self) -> dict:
        return {"throttle": [round(float(v), 5) for v in self.throttle], "brake": [round(float(b), 4) for b in self.brake]}

    @classmethod
    def from_dict(cls, d) -> "ThrottleProfile":
        return cls(d["throttle"], d["brake"])

    def save(self, path, **meta) -> None:
        """JSON (with ``meta`` beside the arrays), written atomically."""
        from encoders import _atomic
        with _atomic.atomic_output(path) as tmp, open(tmp, "w") as f:
            json.dump({**meta, **self.to_dict()}, f)

    @classmethod
    def load(cls, path) -> "ThrottleProfile":
        with open(path) as f:
            return cls.from_dict(json.load(f))


@dataclass(frozen=True)
class DriverParams:
    start_throttle: float = 0.45   # while the tracker is lost (standing start, after losing the car)
    lookahead_s: float = 0.003     # the action acts from the end of the step on (plus latency)


class ClassicalDriver(Controller):
    """Tracker + throttle profile (see the module docstring). ``profile``: a ``ThrottleProfile`` with one
    segment per track vertex (default: the tuned profile for the default track, else from curvature)."""

    name = "classical"
    plan_pool = "min"              # a vertex's value: the most careful sample of the plan on it ...
    plan_guard_m = 0.008           # ... accelerating 8 mm later than the plan (the tracker's error)

    def __init__(self, track: Track, profile: ThrottleProfile | None = None, tracker: TrackerParams | None = None,
                 driver: DriverParams | None = None, width: int = 240, height: int = 180):
        self.track = track
        self.track_length_m = track.length_m
        self.tracker = CarTracker(track, width, height, tracker)
        self.params = driver or DriverParams()
        self.profile = profile or ThrottleProfile.from_curvature(track, self.tracker.n_vertices)
        if len(self.profile) != self.tracker.n_vertices:
            raise ValueError(f"the profile has {len(self.profile)} segments, the track model "
                             f"{self.tracker.n_vertices} vertices")
        self._action = np.zeros(2, np.float32)

    @property
    def n_segments(self) -> int:
        return self.tracker.n_vertices

    def segment_of(self, track_position_m: float) -> int:
        """The profile segment at a position along the track (for the evolutionary rule)."""
        return int(track_position_m / self.track.m_per_px / self.tracker.px_per_vertex) % self.n_segments

    def profile_from_plan(self, car, a_lat: float, brake_frac: float) -> ThrottleProfile:
        """The curvature plan (``ThrottleProfile.from_plan``) on the track model's vertices: the most careful
        sample on each, accelerating ``plan_guard_m`` later."""
        return ThrottleProfile.from_plan(self.track, self.n_segments, car, a_lat, brake_frac,
                                         guard_m=self.plan_guard_m, pool=self.plan_pool)

    def reset(self, env, seed=None) -> None:
        self.tracker.reset(0.0, mass=4 * self.tracker.params.mass_lost)   # the car stands on the start line
        self._dt_us = env.unwrapped.period_us
        self._t = 0.0

    def act(self, obs, info):
        t_now = info["t"] * 1e6
        tr = self.tracker
        tr.update(obs["events"], int(obs["count"]), t_now)
        a = self._action
        if not tr.tracking(t_now):
            a[0], a[1] = self.params.start_throttle, 0.0
            return a.copy()
        q = tr.position(t_now + self._dt_us + self.params.lookahead_s * 1e6)
        thr, brk = self.profile.at(int(q))
        a[0], a[1] = thr, 1.0 if brk else 0.0
        return a.copy()

    def describe(self) -> dict:
        return {"name": self.name, "tracker": asdict(self.tracker.params), "driver": asdict(self.params),
                "segments": self.n_segments}


def default_profile_path(kind: str) -> str:
    return os.path.join(DATA, f"{kind}_profile.json")


def make_classical(env, profile: str | ThrottleProfile | None = None, **kw) -> ClassicalDriver:
    """The classical driver for ``env`` (``profile``: a ``ThrottleProfile``, a JSON path, ``"curvature"``
    for the untuned guess, or None: the tuned profile when the track is the default one)."""
    u = env.unwrapped
    track = u.track
    if isinstance(profile, str) and profile != "curvature":
        profile = ThrottleProfile.load(profile)
    elif profile is None and track.name == "default" and os.path.exists(default_profile_path("classical")):
        profile = ThrottleProfile.load(default_profile_path("classical"))
    elif isinstance(profile, str):
        profile = None
    return ClassicalDriver(track, profile, width=u.width, height=u.height, **kw)


__all__ = ["CarTracker", "TrackerParams", "ThrottleProfile", "ClassicalDriver", "DriverParams", "make_classical"]
