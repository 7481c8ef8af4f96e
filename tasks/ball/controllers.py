"""Controllers of ``BallDodge-v0``: perceive the throw from the two cameras' events, decide once whether
it will hit, and dodge.

``Dodger`` is the common part: it reads each step's observation (events per camera, the quadrotor's own
odometry), keeps the time (steps x control period), flies the decision (hover, or a dodge with
``quadrotor.dodge_command``, as an acceleration or as the discrete action) and records the decision:
``decision = {"t": s, "label": "hit" | "miss", "dodge": 0..3, "forced": bool, "revised": bool}`` at the
time of the observation that produced it (sensor time). A "hit" is final and flown at once; a "miss" costs
nothing while the quadrotor hovers, so the controller keeps watching and a later "hit" replaces it
(``revised``; the decision time is then the hit's). Subclasses implement
``perceive(events_left, events_right, odometry) -> (label or None, dodge, forced)``.

``EKFDodger`` is the classical baseline: ``tracker.BallTracker`` per camera, stereo matching and
triangulation to start ``ekf.BallEKF``, sequential per-camera EKF updates (``_fuse``: a filter that started
from a wrong pair is restarted), ``ekf.decide``, and for ``redirect_window`` s after a hit a turn of the
dodge when the estimate shows it failing (``after_decision``; the decision's ``redirected``).
The spiking controller is ``tasks.ball.spiking.SNNDodger``.
"""
from __future__ import annotations

import numpy as np

from ..envs.camera import events_from_obs
from ..envs.controller import Controller
from .ekf import BallEKF, EKFParams, choose_dodge, decide, dodge_misses, predict_impact, stereo_match
from .quadrotor import DODGE_NAMES, QuadState, advance, dodge_command, thrust_command
from .tracker import BallTracker, TrackerParams


#: m: how much more a new direction must clear than the failing one to turn to it (``after_decision``)
REDIRECT_MARGIN = 0.05


def events_of(cam_obs) -> np.ndarray:
    """One camera's observation as an event record (``tasks.envs.events_from_obs``)."""
    return events_from_obs(cam_obs)


def reach_table(quad, t_max: float = 1.0, dt: float = 1e-3, delay: float = 1e-3):
    """(times, displacement per dodge) of the quadrotor flying each dodge from hover after ``delay`` s:
    the distance it has covered along the dodge's direction ``t`` s after the decision."""
    n = int(round(t_max / dt)) + 1
    ts = np.arange(n) * dt
    table = np.zeros((len(DODGE_NAMES), n))
    from .quadrotor import DODGES
    for k in range(1, len(DODGE_NAMES)):
        e = np.asarray(DODGES[k][1])
        s = QuadState.hover(quad.gravity)
        for i in range(n):
            table[k, i] = s.q @ e
            cmd = s.T if ts[i] < delay else thrust_command(quad, dodge_command(quad, s, k))
            s = advance(quad, s, cmd, dt)
    return ts, table


class Dodger(Controller):
    """Base of the BallDodge-v0 controllers (see the module docstring); a ``tasks.envs.Controller``."""

    name = "dodger"
    #: a "miss" stands only until the prediction turns to "hit" (``observe``)
    revise_miss = True

    def __init__(self, env=None):
        self.decision = None
        self._reach = None
        if env is not None:
            self.reset(env)

    # -- the controller contract ------------------------------------------------------------------------
    def reset(self, env, seed=None) -> None:
        """Prepare for an episode of ``env`` (any wrapper of a ``BallDodgeEnv``)."""
        u = env.unwrapped
        self.env = u
        self.dt = u.dt
        self.action_type = u.action_type
        self.quad = u.quad
        self.rig = u.rig
        self.ball_radius = u.throw_params.ball_radius
        if self._reach is None or self._reach[2] != self.quad:
            ts, table = reach_table(self.quad, dt=self.dt)
            self._reach = (ts, table, self.quad)
        self.steps = 0
        self.decision = None
        self._dodge = 0
        self.reset_perception()

    def end_episode(self, info: dict) -> None:
        """After the last step: the decision goes into the episode's final ``info`` (``info["decision"]``,
        None without one), where the task runner's records keep it."""
        info["decision"] = None if self.decision is None else dict(self.decision)

    def describe(self) -> dict:
        return {"name": self.name}

    def act(self, obs, info=None):
        """The action for the next step from this step's observation."""
        t = self.steps * self.dt             # the time of this observation (0 for reset's)
        self.steps += 1
        odo = np.asarray(obs["odometry"], np.float64)
        self.observe(events_of(obs["left"]), events_of(obs["right"]), odo, t)
        if self.env.render_mode is not None:
            self.env.prediction = self.predicted_path()
        if self.action_type == "discrete":
            return int(self._dodge)
        state = QuadState(odo[:3], odo[3:], np.zeros(3))
        a = dodge_command(self.quad, state, self._dodge)
        m = self.quad.max_command
        return np.clip(a, -m, m).astype(np.float32)

    def observe(self, ev_left, ev_right, odometry, t) -> None:
        """One step's perception and the decision it may bring (``act`` without the action; replays of
        recorded hovering episodes call it directly). Until a "hit" is decided the controller keeps
        perceiving: a "miss" costs nothing while the quadrotor hovers, so it stands only until the
        prediction turns to "hit" (then the decision is the hit, at its time, ``revised`` True); a "hit"
        is final and flown at once."""
        if self.decision is None or (self.decision["label"] == "miss" and self.revise_miss):
            label, dodge, forced = self.perceive(ev_left, ev_right, odometry, t)
            if label is not None and (self.decision is None or label == "hit"):
                self.decision = {"t": t, "label": label, "dodge": int(dodge) if label == "hit" else 0,
                                 "forced": bool(forced), "revised": self.decision is not None}
                self._dodge = self.decision["dodge"]
        else:
            self.after_decision(ev_left, ev_right, odometry, t)

    # -- for subclasses ---------------------------------------------------------------------------------
    def reset_perception(self) -> None:
        pass

    def perceive(self, ev_left, ev_right, odometry, t):
        raise NotImplementedError

    def after_decision(self, ev_left, ev_right, odometry, t) -> None:
        """Called on the steps after a final decision (trackers may keep running for the pictures)."""

    def reach(self, dodge: int, T: float) -> float:
        ts, table, _ = self._reach
        return float(np.interp(T, ts, table[dodge]))

    def predicted_path(self):
        """World points (n, 3) of the predicted ball path for the pictures, or None."""
        return None


class EKFDodger(Dodger):
    """The classical baseline: cluster tracking, stereo, EKF, decision (see the module docstring)."""

    name = "ekf"

    def __init__(self, env=None, tracker: TrackerParams | dict | None = None, ekf: EKFParams | dict | None = None):
        self.tracker_params = tracker if isinstance(tracker, TrackerParams) else TrackerParams(**(tracker or {}))
        self.ekf_params = ekf if isinstance(ekf, EKFParams) else EKFParams(**(ekf or {}))
        super().__init__(env)

    def reset_perception(self) -> None:
        w, h = self.rig.width, self.rig.height
        self.trackers = [BallTracker(w, h, self.tracker_params) for _ in range(2)]
        self.ekf = BallEKF(self.rig, self.ball_radius, self.ekf_params, gravity=self.quad.gravity)
        self._used = [-1.0, -1.0]
        self.impact = None
        self.log = []           # (t, c, sigma, T) per step once the EKF runs
        self.restarts = 0       # filters dropped after restart_after gated-out measurements in a row
        self._candidate = 0     # the direction choose_dodge picked on the last step after a hit
        self._normals = np.random.default_rng(12345).standard_normal((int(self.ekf_params.samples), 6))

    def _track(self, ev_left, ev_right, odometry, t):
        for trk, ev in zip(self.trackers, (ev_left, ev_right)):
            trk.process(ev)
        q = odometry[:3]
        ekf = self.ekf
        if not ekf.initialised:
            bl, br = self.trackers[0].ball(), self.trackers[1].ball()
            if bl is not None and br is not None and abs(bl.t - br.t) < 3000 and stereo_match(bl, br):
                ekf.init_from_stereo(0.5 * (bl.t + br.t) * 1e-6, bl, br, q)
                self._used = [bl.t, br.t]
            return
        meas = []
        for cam, trk in enumerate(self.trackers):
            best, best_d = None, np.inf
            h, _ = ekf.measurement(cam, q) if ekf.x[2] - q[2] > 1.5 * self.ball_radius else (None, None)
            if h is None:
                continue
            for tr in trk.clusters_at():
                if tr.valid and tr.t > self._used[cam]:
                    d = np.hypot(tr.u - h[0], tr.v - h[1])
                    if d < best_d:
                        best, best_d = tr, d
            if best is not None:
                meas.append((best.t, cam, best))
        self._fuse(meas, q)

    def _fuse(self, meas, q) -> None:
        """Sequential EKF updates with ``meas`` [(t_us, cam, track)]. A filter that has gated out
        ``restart_after`` measurements in a row, more than it ever accepted, started from a wrong stereo
        pair (a first read-out of a few events): it is dropped and starts again from the next pair (the
        measurements it saw stay used). A filter that had locked on is kept (near the quadrotor the ball
        leaves the view and its measurements are gated out: a restart there would start from the worst
        pair of the flight)."""
        ekf = self.ekf
        for t_us, cam, tr in sorted(meas, key=lambda m: m[0]):
            if ekf.update(max(t_us * 1e-6, ekf.t), cam, tr, q):
                self._used[cam] = tr.t
        n = self.ekf_params.restart_after
        if n and ekf.rejected_run >= n and ekf.rejected_run > ekf.updates:
            self.ekf = BallEKF(self.rig, self.ball_radius, self.ekf_params, gravity=self.quad.gravity)
            self.restarts += 1

    def perceive(self, ev_left, ev_right, odometry, t):
        self._track(ev_left, ev_right, odometry, t)
        ekf = self.ekf
        if not ekf.initialised or ekf.updates < self.ekf_params.min_updates or \
                ekf.t - ekf.t_init < self.ekf_params.min_span:
            return None, 0, False
        ekf.predict(t)
        self.impact = imp = predict_impact(ekf.x, ekf.P, odometry[:3], self.quad.gravity, self._normals,
                                           self.ekf_params.speed_range)
        if imp is not None:
            self.log.append((t, imp.c, imp.sigma, imp.T))
        label, forced = decide(imp, self.ekf_params)
        dodge = choose_dodge(imp.m, imp.T, self.reach) if label == "hit" else 0
        return label, dodge, forced

    def after_decision(self, ev_left, ev_right, odometry, t) -> None:
        """Keep tracking; for ``redirect_window`` s after a hit the dodge's direction may turn: when the
        dodge flown is now predicted to fail (its miss distance, ``dodge_misses``, below ``r_safe``) and
        another clears ``r_safe`` and ``REDIRECT_MARGIN`` more, on two steps in a row, the quadrotor turns
        to it (``decision["redirected"]``). The hit itself is final and keeps its time. Early on the depth
        velocity is barely observed, so the crossing point, and with it the best direction, can move
        while the quadrotor, behind its thrust lag, has hardly moved (0.2 mm and 0.07 m/s 10 ms into a
        sideways dodge)."""
        self._track(ev_left, ev_right, odometry, t)
        d, ekf = self.decision, self.ekf
        if d["label"] != "hit" or not t - d["t"] <= self.ekf_params.redirect_window or not ekf.initialised:
            return
        ekf.predict(t)
        imp = predict_impact(ekf.x, ekf.P, odometry[:3], self.quad.gravity, self._normals,
                             self.ekf_params.speed_range)
        if imp is None:
            return
        self.impact = imp
        miss = dodge_misses(imp.m, imp.T, self.reach)
        k = int(np.argmax(miss[1:])) + 1
        # turn only away from a dodge now predicted to fail, to one predicted to clear by a margin
        # (near the centre the three dodges leave similar misses, and noise would flip between them)
        wins = k != self._dodge and miss[self._dodge] < self.ekf_params.r_safe and \
            miss[k] > max(self.ekf_params.r_safe, miss[self._dodge] + REDIRECT_MARGIN)
        if wins and k == self._candidate:
            self._dodge = d["dodge"] = k
            d["redirected"] = True
        self._candidate = k if wins else 0

    def predicted_path(self):
        ekf = self.ekf
        if not ekf.initialised or ekf.x[5] >= 0:
            return None
        return ekf.path(ekf.t + max(ekf.x[2], 0.0) / -ekf.x[5] + 0.05)


def make_ekf(env=None, **options) -> EKFDodger:
    """The classical controller of ``BallDodge-v0`` (``TaskSpec.controllers["ekf"]``): options
    ``tracker`` and ``ekf`` (dicts of ``TrackerParams`` / ``EKFParams`` fields)."""
    return EKFDodger(env, **options)


__all__ = ["Dodger", "EKFDodger", "make_ekf", "reach_table", "events_of"]
