"""Behaviour cloning of the spiking driver's per-place read-out from a teacher (the tuned classical driver).

The read-out is linear: the driver's throttle is ``v0 / v2`` and its brake ``v1 / v2 > 1/2``, where
``v_j = sum_p W[j, p] r_p`` and ``r_p`` is place ``p``'s spike train filtered by the ``drive`` integrators
(``LI``, ``tau_drive``). So the weights can be learned from what the place code does while another driver
drives:

1. the teacher drives ``episodes`` episodes; the student's network, with an identity read-out, sees the
   same events in ``EventEngine`` and gives the place traces ``r(t_k)`` at the end of every control step,
   beside the teacher's action ``(u_k, b_k)``;
2. the weights minimise ``sum_k (sum_p W_p r_p(t_k) - y_k sum_p r_p(t_k))^2 + ridge * sum_p (W_p -
   W_{p+1})^2`` (``y`` = throttle over the steps the teacher does not brake, = brake over all steps), a
   linear least-squares problem (normal equations, ``P`` unknowns), clipped to [0, 1].

The fit learns the place code's own lag and spread (where each place fires relative to where the teacher
acted), which a plan drawn on the track's geometry can only guess. The thesis' crash rule
(``evolve.harden``) then brakes before any curve where the clone still leaves the slot on fresh seeds.
"""
from __future__ import annotations

import numpy as np

from ..camera import feed_obs
from .classical import ThrottleProfile
from .spiking import SpikingDriver, build_network


def place_traces(env, teacher, student: SpikingDriver, episodes: int = 3, seed: int = 500, log=None):
    """(traces (steps, P), throttle, brake, episode (each (steps,))) while ``teacher`` drives ``episodes``
    episodes of ``env`` (seeds ``seed``, ``seed + 1``, ...) and ``student``'s place code watches."""
    from snn.engines.event import EventEngine
    P = student.n_segments
    zero = ThrottleProfile(np.zeros(P), np.zeros(P))
    net = build_network(student.track, zero, student.params, student.width, student.height,
                        readout=np.eye(P, dtype=np.float32))
    eng = EventEngine(net, t0=0)   # at rest at the env's t = 0, as the driver
    X, U, B, E = [], [], [], []
    for e in range(episodes):
        obs, info = env.reset(seed=seed + e)
        teacher.reset(env, seed + e)
        eng.reset()
        while True:
            t_end = feed_obs(eng, obs, info)
            X.append(np.array(eng.potential("drive", t=t_end), np.float64))
            a = teacher.act(obs, info)
            U.append(float(a[0]))
            B.append(float(a[1]))
            E.append(e)
            obs, _, terminated, truncated, info = env.step(a)
            if terminated or truncated:
                break
        if log is not None:
            log({"teacher_episode": e, "seed": seed + e, "lap_times": [round(x, 4) for x in info["lap_times"]],
                 "crash": bool(info["crash"])})
    return np.array(X), np.array(U), np.array(B), np.array(E)


def _window(y: np.ndarray, episode: np.ndarray, before: int, after: int, how) -> np.ndarray:
    """``how`` (np.min / np.max) of ``y`` over steps ``k - before .. k + after`` within each episode."""
    out = np.empty_like(y)
    for e in np.unique(episode):
        i = np.flatnonzero(episode == e)
        z = np.concatenate([np.full(before, y[i[0]]), y[i], np.full(after, y[i[-1]])])
        out[i] = how(np.lib.stride_tricks.sliding_window_view(z, before + after + 1), axis=1)
    return out


def fit_readout(X: np.ndarray, throttle: np.ndarray, brake: np.ndarray, ridge: float = 1.0,
                min_activity: float = 0.05, brake_lead_steps: int = 0, throttle_margin_steps: int = 0,
                episode=None) -> ThrottleProfile:
    """Per-place weights from place traces and a teacher's actions (see the module docstring); steps with
    total activity under ``min_activity`` (no place active: the driver's start throttle rules) are left
    out. Margins for the place code's spread and jitter (in control steps, within each ``episode``): learn to
    brake from ``brake_lead_steps`` before the teacher did, and the teacher's lowest throttle within
    ``throttle_margin_steps`` either side."""
    X = np.asarray(X, np.float64)
    P = X.shape[1]
    s = X.sum(axis=1)
    active = s > min_activity
    D = np.eye(P) - np.roll(np.eye(P), 1, axis=1)       # differences round the ring
    R = D.T @ D

    def solve(y, rows):
        A = X[rows]
        G = A.T @ A + ridge * R * (rows.sum() / 1000.0)
        return np.clip(np.linalg.solve(G + 1e-9 * np.eye(P), A.T @ (y[rows] * s[rows])), 0.0, 1.0)

    u = np.asarray(throttle, np.float64)
    braking = (np.asarray(brake) > 0.5).astype(np.float64)
    ep = np.zeros(len(u), np.int64) if episode is None else np.asarray(episode)
    if brake_lead_steps:
        braking = _window(braking, ep, 0, int(brake_lead_steps), np.max)
    if throttle_margin_steps:
        j = int(throttle_margin_steps)
        u = _window(np.where(np.asarray(brake) > 0.5, 0.0, u), ep, j, j, np.min)
    return ThrottleProfile(solve(u, active & (braking < 0.5)), solve(braking, active))


def clone(env, teacher, student: SpikingDriver, episodes: int = 3, seed: int = 500, ridge: float = 1.0,
          brake_lead_steps: int = 0, throttle_margin_steps: int = 0,
          log=None) -> ThrottleProfile:
    """Fit ``student``'s read-out to ``teacher`` (``place_traces`` + ``fit_readout``) and install it."""
    X, U, B, E = place_traces(env, teacher, student, episodes, seed, log)
    prof = fit_readout(X, U, B, ridge, brake_lead_steps=brake_lead_steps,
                       throttle_margin_steps=throttle_margin_steps, episode=E)
    student.set_profile(prof)
    return prof


__all__ = ["place_traces", "fit_readout", "clone"]
