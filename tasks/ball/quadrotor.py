"""The quadrotor: a point mass driven by a thrust vector with a magnitude limit and a first-order lag.

State (world frame of ``tasks.ball.rig``, y down): position ``q``, velocity ``w`` and the mass-normalised
thrust vector ``T`` (m/s^2). Gravity is ``g e_y``; hovering needs ``T = -g e_y``.

    dq/dt = w
    dw/dt = T + g e_y
    dT/dt = (T_cmd - T) / tau                 (attitude and rotor response, one time constant)

The command is a net acceleration ``a`` (what the body should do, gravity compensated: ``a = 0`` hovers);
``T_cmd = a - g e_y`` is then limited to what the rotors give: at most ``thrust_to_weight * g`` in
magnitude, at least ``min_thrust * g`` upwards (rotors do not push down), the vertical part kept first and
the horizontal part shrunk to fit (tilting costs lift). So a sideways dodge gets at most
``g sqrt(tw^2 - 1)`` (38 m/s^2 at the default 4.0) and an upward one ``(tw - 1) g`` (29 m/s^2), each reached
with the lag ``tau`` (20 ms). ``advance`` integrates the three equations exactly over a step with a
constant command.

The defaults describe an agile, racing-class quadrotor of 0.2 m radius (props included): thrust-to-weight
4, a 20 ms thrust-vector response. With them a sideways dodge from rest clears the 0.31 m hit radius
(quadrotor + ball) in 0.14 s, so a head-on 30 m/s throw from 5 m (0.17 s) can be dodged if the decision
comes within ~25 ms.

Discrete dodges (``DODGES``): "hover" holds the hover position, "left" / "right" / "up" fly to a point
``dodge_distance`` away along that direction with a saturated PD law (``dodge_command``), i.e. at the
largest acceleration the limits allow, braking on the way.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import math

import numba
import numpy as np

from .throws import GRAVITY

#: discrete dodge actions: index -> (name, unit direction in the world frame; y down)
DODGES = (("hover", (0.0, 0.0, 0.0)), ("left", (-1.0, 0.0, 0.0)), ("right", (1.0, 0.0, 0.0)),
          ("up", (0.0, -1.0, 0.0)))
DODGE_NAMES = tuple(n for n, _ in DODGES)
_EY = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class QuadParams:
    """Point-mass quadrotor (see the module docstring). SI units."""
    radius: float = 0.2
    thrust_to_weight: float = 4.0
    min_thrust: float = 0.1                  # fraction of g, upwards
    tau: float = 0.02                        # s
    gravity: float = GRAVITY
    max_command: float = 60.0                # |a| per axis of the acceleration action (m/s^2)
    dodge_distance: float = 1.0              # m
    dodge_gain: float = 30.0                 # rad/s: natural frequency of the saturated PD (damping 1)

    def __post_init__(self):
        if not (self.thrust_to_weight > 1 and self.tau > 0 and self.radius > 0 and 0 <= self.min_thrust < 1):
            raise ValueError(f"bad quadrotor parameters {self}")

    def as_dict(self) -> dict:
        return asdict(self)

    @property
    def max_lateral(self) -> float:
        """Largest sideways acceleration at constant altitude (m/s^2)."""
        return self.gravity * float(np.sqrt(self.thrust_to_weight ** 2 - 1))

    @property
    def max_up(self) -> float:
        return self.gravity * (self.thrust_to_weight - 1)


@dataclass
class QuadState:
    q: np.ndarray
    w: np.ndarray
    T: np.ndarray

    @classmethod
    def hover(cls, gravity: float = GRAVITY) -> "QuadState":
        return cls(np.zeros(3), np.zeros(3), np.array([0.0, -gravity, 0.0]))

    def copy(self) -> "QuadState":
        return QuadState(self.q.copy(), self.w.copy(), self.T.copy())


def thrust_command(params: QuadParams, accel) -> np.ndarray:
    """The limited thrust vector for a net-acceleration command (see the module docstring)."""
    g = params.gravity
    t = np.asarray(accel, np.float64) - g * _EY
    t_max, t_min = params.thrust_to_weight * g, params.min_thrust * g
    up = min(max(-t[1], t_min), t_max)                  # upward thrust, kept first
    hx, hz = t[0], t[2]
    h = float(np.hypot(hx, hz))
    room = float(np.sqrt(max(t_max * t_max - up * up, 0.0)))
    if h > room:
        hx, hz = hx * room / h, hz * room / h
    return np.array([hx, -up, hz])


def advance(params: QuadParams, s: QuadState, t_cmd, h: float) -> QuadState:
    """The state ``h`` seconds later under the constant thrust command ``t_cmd`` (exact)."""
    tau = params.tau
    e = np.exp(-h / tau)
    dT = s.T - t_cmd
    acc = t_cmd + params.gravity * _EY
    return QuadState(q=s.q + s.w * h + 0.5 * acc * h * h + dT * tau * (h - tau * (1 - e)),
                     w=s.w + acc * h + dT * tau * (1 - e),
                     T=t_cmd + dT * e)


def positions(params: QuadParams, s: QuadState, t_cmd, hs) -> np.ndarray:
    """Positions (len(hs), 3) at the offsets ``hs`` (s) under a constant command (for collision checks)."""
    hs = np.asarray(hs, np.float64)[:, None]
    tau = params.tau
    e = np.exp(-hs / tau)
    dT = s.T - t_cmd
    acc = t_cmd + params.gravity * _EY
    return s.q + s.w * hs + 0.5 * acc * hs * hs + dT * tau * (hs - tau * (1 - e))


@numba.njit(cache=True)
def relative_positions(ts, t_release, p0, v0, gravity, q, w, T, cmd, tau, t_start, out):
    """``out[i]`` = ball centre minus quadrotor centre at time ``ts[i]`` (s): the ballistic ball (at rest at
    ``p0`` before ``t_release``) and the quadrotor from state (q, w, T) at ``t_start`` under the constant
    thrust command ``cmd`` (the closed forms of ``advance``). One call per step instead of a dozen small
    numpy operations (the env's per-step cost; benchmarks/bench_ball.py)."""
    for i in range(ts.shape[0]):
        s = ts[i] - t_release
        if s < 0.0:
            s = 0.0
        h = ts[i] - t_start
        e = math.exp(-h / tau)
        for k in range(3):
            g = gravity if k == 1 else 0.0
            ball = p0[k] + v0[k] * s + 0.5 * g * s * s
            acc = cmd[k] + g
            dT = T[k] - cmd[k]
            quad = q[k] + w[k] * h + 0.5 * acc * h * h + dT * tau * (h - tau * (1.0 - e))
            out[i, k] = ball - quad


@numba.njit(cache=True)
def advance_into(q, w, T, cmd, gravity, tau, h, out_q, out_w, out_T):
    """``advance`` on plain arrays, written into ``out_*`` (which may be the inputs): the same closed forms
    in the same order of operations (so the same floats), one call instead of a dozen small numpy
    operations (the env's per-step cost; ``benchmarks/bench_ball.py``)."""
    e = math.exp(-h / tau)
    for k in range(3):
        g = gravity if k == 1 else 0.0
        dT = T[k] - cmd[k]
        acc = cmd[k] + g
        qk = q[k] + w[k] * h + 0.5 * acc * h * h + dT * tau * (h - tau * (1 - e))
        wk = w[k] + acc * h + dT * tau * (1 - e)
        out_T[k] = cmd[k] + dT * e
        out_q[k] = qk
        out_w[k] = wk


def dodge_command(params: QuadParams, s: QuadState, dodge: int) -> np.ndarray:
    """Net-acceleration command of the discrete action ``dodge`` (index into ``DODGES``): a saturated,
    critically damped PD towards the hover point (0) or ``dodge_distance`` along the dodge's direction."""
    if not 0 <= int(dodge) < len(DODGES):
        raise ValueError(f"dodge must be 0..{len(DODGES) - 1} ({', '.join(DODGE_NAMES)}), got {dodge}")
    target = params.dodge_distance * np.asarray(DODGES[int(dodge)][1])
    k = params.dodge_gain
    return k * k * (target - s.q) - 2 * k * s.w


__all__ = ["QuadParams", "QuadState", "DODGES", "DODGE_NAMES", "thrust_command", "advance", "positions",
           "dodge_command", "relative_positions", "advance_into"]
