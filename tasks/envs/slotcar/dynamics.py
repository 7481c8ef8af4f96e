"""The slot car's longitudinal dynamics: a DC motor driven by PWM, with motor braking, and the grip limit.

Speed ``v`` (m/s) along the slot, throttle (PWM duty) ``u`` in [0, 1], brake flag ``b``:

    driving  (b = 0, u v_max > v):  dv/dt = (u v_max - v) / tau_motor - v / tau_drag - a_roll
    coasting (b = 0, u v_max <= v): dv/dt = - v / tau_drag - a_roll
    braking  (b = 1):               dv/dt = - v / tau_motor - v / tau_drag - a_roll
    at rest with no drive:          v = 0 (rolling friction does not push back)

The PWM-averaged motor is a voltage ``u V`` behind the winding's resistance against the back-EMF, so its
force is proportional to ``u v_max - v`` (``v_max``: the speed at which the back-EMF equals the full
supply), with the time constant ``tau_motor`` of the motor and the car's mass. The driver's freewheel
diode keeps the current from reversing: when the car is faster than the duty cycle would drive it, the
motor does nothing (coasting). Motor braking shorts the winding: the back-EMF drives a current against
the motion, the same time constant as driving with ``u v_max = 0`` and no diode. ``tau_drag`` and
``a_roll`` are the speed-proportional and the constant (magnet drag on the rails, gears) losses.

The defaults are chosen for the thesis' car: full speed (95 % of ``top_speed`` = 3.0 m/s) about 300 ms
after a standing start at full throttle, and a coast-down from full speed to rest in about the same
(300 ms), while braking stops it in 180 ms. Each regime is linear, ``dv/dt = A - B v``, and is integrated
exactly (exponentials) with the switch between regimes found exactly, so the step size does not change
the trajectory.

The grip limit: the car leaves the slot when its lateral acceleration ``v^2 kappa`` exceeds ``a_grip``
(m/s^2), ``kappa`` being the track's curvature averaged over the car's length (what the guide blade and
the rear axle feel). The default, 15 m/s^2 (1.5 g), is of the order of a magnet car's cornering limit;
the tightest default curve (10.5 cm radius) then allows 1.25 m/s, a 30 cm curve 2.1 m/s.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class CarParams:
    """Car and motor parameters (SI units; see the module docstring)."""
    v_max: float = 5.375          # m/s: no-load speed at full duty (the back-EMF equals the supply)
    tau_motor: float = 0.15       # s: motor + car time constant
    tau_drag: float = 0.30        # s: speed-proportional losses
    a_roll: float = 5.825         # m/s^2: constant losses while rolling
    a_grip: float = 15.0          # m/s^2: lateral acceleration at which the car leaves the slot
    length: float = 0.07          # m: car length (1:64 scale)
    width: float = 0.03           # m

    def __post_init__(self):
        for k in ("v_max", "tau_motor", "tau_drag", "a_grip", "length", "width"):
            if not getattr(self, k) > 0:
                raise ValueError(f"car parameter {k} must be positive, got {getattr(self, k)}")
        if self.a_roll < 0:
            raise ValueError("a_roll must be >= 0")

    # -- derived figures -------------------------------------------------------------------------------
    @property
    def k_drive(self) -> float:
        return 1.0 / self.tau_motor + 1.0 / self.tau_drag

    def speed_for(self, u: float) -> float:
        """Terminal speed at throttle ``u`` (0 if the motor cannot overcome rolling friction)."""
        return max(0.0, (u * self.v_max / self.tau_motor - self.a_roll) / self.k_drive)

    @property
    def top_speed(self) -> float:
        return self.speed_for(1.0)

    def throttle_for(self, v: float) -> float:
        """The throttle whose terminal speed is ``v`` (clipped to [0, 1])."""
        return float(np.clip((v * self.k_drive + self.a_roll) * self.tau_motor / self.v_max, 0.0, 1.0))

    @property
    def rise_time(self) -> float:
        """Seconds from rest to 95 % of the top speed at full throttle."""
        return math.log(20.0) / self.k_drive

    @property
    def coast_time(self) -> float:
        """Seconds from the top speed to rest with the throttle released (no brake)."""
        return self.tau_drag * math.log(1.0 + self.top_speed / (self.a_roll * self.tau_drag)) if self.a_roll \
            else math.inf

    @property
    def brake_time(self) -> float:
        """Seconds from the top speed to rest under motor braking."""
        return math.log(1.0 + self.top_speed * self.k_drive / self.a_roll) / self.k_drive if self.a_roll \
            else math.inf

    def corner_speed(self, radius_m: float) -> float:
        """The fastest speed (m/s) through a curve of ``radius_m`` before the car leaves the slot."""
        return math.sqrt(self.a_grip * radius_m)

    def describe(self) -> dict:
        return {**asdict(self), "top_speed": round(self.top_speed, 3), "rise_time_95": round(self.rise_time, 3),
                "coast_time": round(self.coast_time, 3), "brake_time": round(self.brake_time, 3)}


def _regime(p: CarParams, v: float, u: float, brake: bool):
    """(A, B, the speed at which the regime ends or None) of ``dv/dt = A - B v`` at speed ``v``."""
    if brake:
        return -p.a_roll, p.k_drive, 0.0
    drive = u * p.v_max
    if drive >= v:
        a = drive / p.tau_motor - p.a_roll
        return a, p.k_drive, (None if a >= 0 else 0.0)
    return -p.a_roll, 1.0 / p.tau_drag, drive


def advance(p: CarParams, s: float, v: float, u: float, brake: bool, dt: float) -> tuple[float, float]:
    """Exact (position m, speed m/s) after ``dt`` seconds at throttle ``u`` / brake, from (``s``, ``v``)."""
    left = float(dt)
    for _ in range(4):                      # at most: coasting -> driving, or -> rest
        if left <= 0.0:
            break
        if v <= 0.0:
            v = 0.0
            if brake or u * p.v_max / p.tau_motor <= p.a_roll:
                return s, 0.0               # at rest, nothing overcomes rolling friction
        a, b, v_end = _regime(p, v, u, brake)
        v_inf = a / b
        t_end = math.inf                    # when the speed reaches the regime's end (it lies ahead)
        if v_end is not None and (v - v_end) * (v_end - v_inf) > 0:
            t_end = math.log((v - v_inf) / (v_end - v_inf)) / b
        t = min(t_end, left)
        e = math.exp(-b * t)
        s += v_inf * t + (v - v_inf) * (1.0 - e) / b
        v = v_end if t_end <= left else v_inf + (v - v_inf) * e
        left -= t
    return s, v


__all__ = ["CarParams", "advance"]
