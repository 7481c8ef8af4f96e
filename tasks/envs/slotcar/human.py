"""The "human" driver of the thesis' human-vs-computer races: a person on a hand throttle who sees the car
(the true state in ``info``), late and noisily, and knows the track and the car from practice.

- Perception: the car's position and speed as they were ``reaction_s`` (0.2 s) ago, blurred by
  ``position_noise_m`` and ``speed_noise`` (relative).
- Anticipation: the driver's feel for the car is a forward model: an estimate of where the car is now,
  moved on every step with the throttle the driver gave (the car's dynamics, ``tasks.envs.slotcar.
  dynamics``), and pulled towards what is seen, compared with where the model had the car when that was
  seen (gain ``correction`` per step). The model's idea of the car's power wanders (Ornstein-Uhlenbeck,
  ``anticipation_sd`` relative, correlation time ``anticipation_tau_s``): the driver thinks the car is
  further or slower than it is, and brakes early or late.
- Plan: the speed the driver dares in each part of the track, ``margin`` of the speed at which the car
  would leave the slot there (the grip limit learned in practice, on the track's curvature averaged over
  the car), and the speed from which a curve ahead can still be reached braking at ``brake_decel``.
- Action: the throttle that holds the lower of the planned speeds where the car is and ``plan_ahead_s``
  ahead of it, plus a proportional
  correction; the brake when the car is more than ``brake_over`` too fast; thumb noise
  ``throttle_noise``.

With the defaults the person drives laps about 15-25 % slower than the tuned computer and leaves the slot
now and then, when a wrong guess meets a tight curve (docs/tasks.md has the figures).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass

import numpy as np

from ..controller import Controller
from .dynamics import advance


@dataclass(frozen=True)
class HumanParams:
    reaction_s: float = 0.20
    position_noise_m: float = 0.01
    speed_noise: float = 0.05
    correction: float = 0.05          # per step, of the gap between what is seen and the model's past
    anticipation_sd: float = 0.04
    anticipation_tau_s: float = 1.0
    margin: float = 0.90
    brake_decel: float = 12.0         # m/s^2 the driver counts on when braking for a curve
    brake_over: float = 0.10          # brake when more than this fraction over the planned speed
    gain: float = 0.5                 # throttle per m/s of speed error
    throttle_noise: float = 0.04
    plan_ahead_s: float = 0.05        # the driver acts for where the car will be this much later


class HumanDriver(Controller):
    """See the module docstring; ``seed`` (given to ``reset``) draws the driver's noise."""

    name = "human"

    def __init__(self, params: HumanParams | None = None):
        self.params = params or HumanParams()
        self._plan_for = None

    def _plan(self, env):
        u = env.unwrapped
        track, car = u.track, u.car
        p = self.params
        k = np.abs(track.smoothed_kappa(car.length / track.m_per_px)) / track.m_per_px       # 1/m
        v_plan = np.minimum(car.top_speed, p.margin * np.sqrt(car.a_grip / np.maximum(k, 1e-9)))
        ds = 0.25 * track.m_per_px
        allow = v_plan.copy()
        n = len(allow)
        for _ in range(2):                     # backwards, twice round the ring: brake in time
            nxt = allow[0]
            for i in range(n - 1, -1, -1):
                nxt = min(allow[i], math.sqrt(nxt * nxt + 2 * p.brake_decel * ds))
                allow[i] = nxt
        self._allow = allow
        self._ds = ds
        self._L = track.length_m
        self._car = car
        self._plan_for = (id(track), car)

    def reset(self, env, seed=None) -> None:
        if self._plan_for != (id(env.unwrapped.track), env.unwrapped.car):
            self._plan(env)
        self._rng = np.random.default_rng(seed)
        self._seen: deque = deque()          # (t, s, v) as they happened (the eyes' delay line)
        self._model: deque = deque()         # (t, s, v) of the driver's estimate
        self._s = self._v = 0.0
        self._cs = self._cv = 0.0            # corrections made so far
        self._eps = 0.0
        self._u, self._b = 0.0, False
        self._dt = env.unwrapped.dt

    def act(self, obs, info):
        p = self.params
        t = info["t"]
        rng = self._rng
        # the forward model moves on with the last action (the car's power as the driver feels it)
        a = math.exp(-self._dt / p.anticipation_tau_s)
        self._eps = a * self._eps + math.sqrt(1 - a * a) * p.anticipation_sd * rng.standard_normal()
        if t > 0:
            car = self._car
            self._s, self._v = advance(car, self._s, self._v, self._u * (1 + self._eps), self._b, self._dt)
        # the model's past, less the corrections made so far (a correction moves the whole remembered path)
        self._model.append((t, self._s - self._cs, self._v - self._cv))
        self._seen.append((t, info["progress"] * self._L, info["speed"]))
        while len(self._seen) > 1 and self._seen[1][0] <= t - p.reaction_s:
            self._seen.popleft()
            self._model.popleft()
        if t >= p.reaction_s:                 # what is seen now happened reaction_s ago: correct the model
            _, s_seen, v_seen = self._seen[0]
            _, s_then, v_then = self._model[0]
            s_seen += rng.normal(0.0, p.position_noise_m)
            v_seen *= 1 + p.speed_noise * rng.standard_normal()
            ds = p.correction * (s_seen - s_then - self._cs)
            dv = p.correction * (v_seen - v_then - self._cv)
            self._s += ds
            self._v = max(0.0, self._v + dv)
            self._cs += ds
            self._cv += dv
        n = len(self._allow)
        s_ahead = self._s + self._v * p.plan_ahead_s
        target = min(float(self._allow[int((self._s % self._L) / self._ds) % n]),
                     float(self._allow[int((s_ahead % self._L) / self._ds) % n]))
        if self._v > target * (1 + p.brake_over):
            self._u, self._b = 0.0, True
        else:
            u = self._car.throttle_for(target) + p.gain * (target - self._v) + p.throttle_noise * rng.standard_normal()
            self._u, self._b = min(1.0, max(0.0, u)), False
        return np.array([self._u, 1.0 if self._b else 0.0], np.float32)

    def describe(self) -> dict:
        return {"name": self.name, **asdict(self.params)}


def make_human(env, **kw) -> HumanDriver:
    return HumanDriver(HumanParams(**kw) if kw else None)


__all__ = ["HumanDriver", "HumanParams", "make_human"]
