"""Seeded ball throws at the hovering quadrotor: a distribution of which a known fraction would hit.

A throw (world frame of ``tasks.ball.rig``: x right, y down, z forward, origin at the quadrotor's hover
position) is a ball at rest at the release point ``p0`` until ``t_release``, then a ballistic flight
``p(t) = p0 + v0 s + g s^2 / 2 * (0, 1, 0)`` (``s = t - t_release``; no drag, no spin).

``ThrowParams`` draws, with one ``numpy.random.Generator``:

- the horizontal distance ``d`` from the release point to the quadrotor, uniform in ``distance`` (3-6 m);
  the release point is ``lateral`` m to either side and ``height`` m above or below the quadrotor;
- the throw speed ``v``, uniform in ``speed`` (5-30 m/s): the ball's *horizontal* speed, so that the flight
  takes ``d / v`` (30 m/s from 5 m leaves 0.17 s, the motivating case); slow throws are lobs;
- whether it would hit, with probability ``hit_fraction``, and its closest approach ``c`` to the
  quadrotor's centre: a hit passes within ``(1 - aim_margin) r_hit``, a miss between ``(1 + aim_margin)
  r_hit`` and ``miss_radius``, both uniform over the area of the disk or annulus (``aim="margin"``); or
  ``aim="gaussian"``: an aiming error N(0, ``aim_sigma``^2) per axis of the plane z = 0, hit when
  ``c < r_hit`` (then ``P(hit) = 1 - exp(-r_hit^2 / (2 aim_sigma^2))``, computed by ``expected_hit_fraction``);
- the direction of the miss in the quadrotor's plane, uniform.

``r_hit`` is the quadrotor's radius plus the ball's: the ball touches the quadrotor's bounding sphere when
its centre comes closer. The trajectory is solved so that its *exact* closest approach (a cubic's root,
``closest_approach``) is the drawn ``c``: ``would_hit`` is ``c < r_hit`` by construction, with no band of
uncertain cases unless ``aim_margin = 0``.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

GRAVITY = 9.81


@dataclass(frozen=True)
class Throw:
    """One throw (world frame, SI units). ``would_hit``: the closest approach of the ball's centre to the
    hovering quadrotor's centre is below ``r_hit``."""
    p0: np.ndarray                 # release point (m)
    v0: np.ndarray                 # velocity at release (m/s)
    t_release: float               # s after the episode's start
    gravity: float
    ball_radius: float             # m
    r_hit: float                   # m: quadrotor radius + ball radius
    distance: float                # horizontal distance at release (m)
    speed: float                   # horizontal speed (m/s)
    closest: float                 # closest approach of the centres if the quadrotor stays (m)
    t_closest: float               # s after the episode's start
    aim: np.ndarray = field(default_factory=lambda: np.zeros(3))   # where it crosses z = 0 (m)

    @property
    def would_hit(self) -> bool:
        return bool(self.closest < self.r_hit)

    @property
    def flight_time(self) -> float:
        """Seconds from release to the quadrotor's plane z = 0 (the forward speed is constant)."""
        return float(-self.p0[2] / self.v0[2])

    @property
    def t_plane(self) -> float:
        """When the ball crosses the quadrotor's plane z = 0 (s since the episode's start)."""
        return self.t_release + self.flight_time

    def position(self, t):
        """Ball centre (..., 3) at times ``t`` (s since the episode's start)."""
        if isinstance(t, (float, int)):          # one time (the env's per-step info): the same floats, plainly
            s = max(float(t) - self.t_release, 0.0)
            p, v = self.p0, self.v0
            return np.array([p[0] + v[0] * s + 0.0, p[1] + v[1] * s + 0.5 * self.gravity * s * s,
                             p[2] + v[2] * s + 0.0])
        s = np.maximum(np.asarray(t, np.float64) - self.t_release, 0.0)[..., None]
        return self.p0 + self.v0 * s + 0.5 * np.array([0.0, self.gravity, 0.0]) * s * s

    def velocity(self, t):
        s = np.asarray(t, np.float64) - self.t_release
        moving = (s >= 0)[..., None]
        v = self.v0 + np.array([0.0, self.gravity, 0.0]) * np.maximum(s, 0.0)[..., None]
        return np.where(moving, v, 0.0)

    def as_dict(self) -> dict:
        d = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in asdict(self).items()}
        d["would_hit"] = self.would_hit
        d["flight_time"] = self.flight_time
        return d


def closest_approach(p0, v0, gravity: float = GRAVITY, point=(0.0, 0.0, 0.0)):
    """(distance, s) of the closest approach of the ballistic path ``p0 + v0 s + g s^2/2 e_y`` (s >= 0) to
    ``point``: the real roots of the cubic d/ds |p(s) - point|^2 = 0, and s = 0."""
    r0 = np.asarray(p0, np.float64) - np.asarray(point, np.float64)
    v0 = np.asarray(v0, np.float64)
    a = np.array([0.0, gravity, 0.0])
    # |r0 + v0 s + a s^2/2|^2 derivative: (a.a/2) s^3 + (3/2 v0.a) s^2 + (v0.v0 + r0.a) s + r0.v0
    coeffs = [0.5 * a @ a, 1.5 * v0 @ a, v0 @ v0 + r0 @ a, r0 @ v0]
    if coeffs[0] == 0 and coeffs[1] == 0:
        cand = [-coeffs[3] / coeffs[2]] if coeffs[2] else []
    else:
        cand = [r.real for r in np.roots(coeffs) if abs(r.imag) < 1e-9]
    cand = [s for s in cand if s >= 0] + [0.0]
    dist = [float(np.linalg.norm(r0 + v0 * s + 0.5 * a * s * s)) for s in cand]
    k = int(np.argmin(dist))
    return dist[k], float(cand[k])


@dataclass(frozen=True)
class ThrowParams:
    """The throw distribution (see the module docstring). Lengths in m, speeds in m/s, times in s."""
    distance: tuple = (3.0, 6.0)
    speed: tuple = (5.0, 30.0)
    lateral: float = 0.5
    height: tuple = (-0.5, 0.5)
    hit_fraction: float = 0.5
    aim: str = "margin"
    aim_margin: float = 0.2
    aim_sigma: float = 0.5
    miss_radius: float = 1.5
    quad_radius: float = 0.2
    ball_radius: float = 0.11
    release: tuple = (0.01, 0.03)
    gravity: float = GRAVITY

    def __post_init__(self):
        if self.aim not in ("margin", "gaussian"):
            raise ValueError(f"aim must be 'margin' or 'gaussian', not {self.aim!r}")
        if not (0 < self.distance[0] <= self.distance[1] and 0 < self.speed[0] <= self.speed[1]):
            raise ValueError("distance and speed ranges must be positive and ordered")
        if not (0 <= self.hit_fraction <= 1 and 0 <= self.aim_margin < 1):
            raise ValueError("hit_fraction must be in [0, 1] and aim_margin in [0, 1)")
        if not self.miss_radius > self.r_hit * (1 + self.aim_margin):
            raise ValueError("miss_radius must exceed (1 + aim_margin) r_hit")

    @property
    def r_hit(self) -> float:
        return self.quad_radius + self.ball_radius

    def as_dict(self) -> dict:
        return asdict(self)

    def expected_hit_fraction(self) -> float:
        """The fraction of throws that would hit: ``hit_fraction`` by construction (``aim="margin"``), or the
        Rayleigh probability ``1 - exp(-r_hit^2 / (2 sigma^2))`` of the aiming error (``aim="gaussian"``; the
        closest approach of an inclined path is slightly below its crossing of z = 0, so the true fraction
        is a little higher)."""
        if self.aim == "margin":
            return float(self.hit_fraction)
        return float(1.0 - np.exp(-self.r_hit ** 2 / (2 * self.aim_sigma ** 2)))

    def sample(self, rng: np.random.Generator) -> Throw:
        """One throw from ``rng`` (a fixed number of draws per throw, so throw k of a seed never depends on
        the parameters of the others)."""
        u = rng.random(8)
        d = self.distance[0] + (self.distance[1] - self.distance[0]) * u[0]
        v = self.speed[0] + (self.speed[1] - self.speed[0]) * u[1]
        x0 = self.lateral * (2 * u[2] - 1)
        h = self.height[0] + (self.height[1] - self.height[0]) * u[3]
        p0 = np.array([x0, -h, np.sqrt(max(d * d - x0 * x0, 1e-6))])
        phi = 2 * np.pi * u[5]
        if self.aim == "margin":
            r_in, r_out = self.r_hit * (1 - self.aim_margin), self.r_hit * (1 + self.aim_margin)
            if u[4] < self.hit_fraction:
                c = r_in * np.sqrt(u[6])
            else:
                c = np.sqrt(r_out ** 2 + u[6] * (self.miss_radius ** 2 - r_out ** 2))
            direction = np.array([np.cos(phi), np.sin(phi), 0.0])
            aim = self._solve_aim(p0, v, c, direction)
        else:
            g = rng.standard_normal(2) * self.aim_sigma
            aim = np.array([g[0], g[1], 0.0])
        t_rel = self.release[0] + (self.release[1] - self.release[0]) * u[7]
        v0, T = self._launch(p0, aim, v)
        c, s = closest_approach(p0, v0, self.gravity)
        return Throw(p0=p0, v0=v0, t_release=float(t_rel), gravity=self.gravity, ball_radius=self.ball_radius,
                     r_hit=self.r_hit, distance=float(d), speed=float(v), closest=float(c),
                     t_closest=float(t_rel + s), aim=aim)

    def _launch(self, p0, aim, v):
        """Velocity at release to reach ``aim`` (in the plane z = 0) at horizontal speed ``v``, and the time."""
        T = float(np.hypot(aim[0] - p0[0], aim[2] - p0[2]) / v)
        v0 = (aim - p0 - 0.5 * np.array([0.0, self.gravity, 0.0]) * T * T) / T
        return v0, T

    def _solve_aim(self, p0, v, c, direction):
        """The crossing point of z = 0, along ``direction`` from the quadrotor, whose path's closest
        approach is ``c`` (a few fixed-point steps: the map is nearly linear)."""
        if c <= 0:
            return np.zeros(3)
        k = c
        for _ in range(8):
            aim = direction * k
            got, _ = closest_approach(p0, self._launch(p0, aim, v)[0], self.gravity)
            if abs(got - c) < 1e-9:
                break
            k *= c / max(got, 1e-12)
        return direction * k


def sample_throws(params: ThrowParams, seed: int, n: int) -> list[Throw]:
    """The throws of episodes reset with seeds ``seed``, ``seed + 1``, ... ``seed + n - 1``: what
    ``BallDodge-v0`` plays (its throw is the first draw of gymnasium's ``np_random`` after ``reset(seed=...)``)."""
    from gymnasium.utils import seeding
    return [params.sample(seeding.np_random(int(seed) + k)[0]) for k in range(n)]


__all__ = ["Throw", "ThrowParams", "closest_approach", "sample_throws", "GRAVITY"]
