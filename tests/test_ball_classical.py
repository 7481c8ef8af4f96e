"""The classical ball baseline: cluster tracker (circle fit), EKF and the collision decision, against
analytic truth, numpy least squares and the simulator's ground truth."""
import numpy as np
import pytest

from encoders.events import make_events
from tasks.ball.controllers import EKFDodger
from tasks.ball.ekf import BallEKF, EKFParams, decide, impacts, predict_impact, stereo_match, Impact
from tasks.ball.evaluate import run_episode, summary
from tasks.ball.rig import StereoRig
from tasks.ball.throws import closest_approach
from tasks.ball.tracker import BallTracker, Track, TrackerParams
from tasks.envs.ball_dodge import BallDodgeEnv


def _ring(cx, cy, r, n, t0=0, rng=None):
    rng = rng or np.random.default_rng(0)
    a = rng.uniform(0, 2 * np.pi, n)
    x = np.rint(cx + r * np.cos(a)).astype(int)
    y = np.rint(cy + r * np.sin(a)).astype(int)
    return make_events(t0 + np.arange(n) * 20, x, y, np.zeros(n))


def test_tracker_circle_fit_equals_weighted_least_squares():
    """The tracker's O(1) running fit is the (decayed) Kasa least-squares fit, computed here with lstsq."""
    p = TrackerParams(noise_filter_us=0, activity_tau=1e-3, window=1e9, tracker_radius=16.0)
    trk = BallTracker(128, 128, p)
    ev = _ring(60.3, 40.7, 6.2, 200)
    b = trk.process(ev)
    t = ev["t"].astype(float)
    w = np.exp(-(t[-1] - t) / 1e3)
    x, y = ev["x"].astype(float), ev["y"].astype(float)
    A = np.column_stack([x, y, np.ones_like(x)]) * np.sqrt(w)[:, None]
    rhs = -(x * x + y * y) * np.sqrt(w)
    D, E, F = np.linalg.lstsq(A, rhs, rcond=None)[0]
    cx, cy = -D / 2, -E / 2
    assert b is not None and b.valid and b.directions == p.n_directions
    assert b.u == pytest.approx(cx, abs=1e-6) and b.v == pytest.approx(cy, abs=1e-6)
    assert b.radius == pytest.approx(np.sqrt(cx * cx + cy * cy - F), abs=1e-6)
    assert b.t == pytest.approx(np.sum(w * t) / np.sum(w), abs=1e-3)


def test_tracker_rejects_a_hot_pixel_and_an_edge():
    trk = BallTracker(128, 128, TrackerParams(noise_filter_us=0))
    n = 100
    hot = make_events(np.arange(n) * 50, np.full(n, 10), np.full(n, 10), np.ones(n))
    edge = make_events(np.arange(n) * 50 + 1, np.full(n, 90), np.arange(n) % 8 + 60, np.ones(n))
    ev = np.sort(np.concatenate([hot, edge]), order="t")
    assert trk.process(ev) is None                 # activity but too few directions
    assert trk.process(_ring(40, 80, 4, 150, t0=6000)) is not None


def test_tracker_follows_the_simulated_ball_to_a_tenth_of_a_pixel():
    env = BallDodgeEnv()
    obs, info = env.reset(seed=4)
    th = env.throw
    trk = [BallTracker(128, 128) for _ in range(2)]
    err = []
    while env.t < th.t_release + 0.04:
        obs, *_ = env.step(np.zeros(3, np.float32))
        for cam, name in enumerate(("left", "right")):
            from tasks.envs.ball_dodge import events_from_obs
            b = trk[cam].process(events_from_obs(obs[name]))
            if b is not None:
                u, v, r = env.rig.ball_image(th.position(b.t * 1e-6 - 15e-6), th.ball_radius, cam)
                err.append((b.u - u, b.v - v, b.radius - r))
    e = np.abs(np.array(err))
    assert len(e) > 40
    assert np.median(e[:, 0]) < 0.1 and np.median(e[:, 1]) < 0.1 and np.median(e[:, 2]) < 0.2


def test_ekf_predict_is_the_ballistic_path():
    ekf = BallEKF(StereoRig(), 0.11)
    ekf.x = np.array([0.1, -0.2, 5.0, 0.5, -3.0, -12.0])
    ekf.P = np.eye(6) * 0.01
    ekf.t = 0.0
    ekf.predict(0.2)
    assert np.allclose(ekf.x[:3], [0.1 + 0.1, -0.2 - 0.6 + 0.5 * 9.81 * 0.04, 5.0 - 2.4])
    assert np.allclose(ekf.x[3:], [0.5, -3.0 + 9.81 * 0.2, -12.0])
    assert np.all(np.linalg.eigvalsh(ekf.P) > 0)


def test_impacts_match_the_exact_closest_approach():
    rng = np.random.default_rng(3)
    x = np.column_stack([rng.uniform(-1, 1, 50), rng.uniform(-1, 1, 50), rng.uniform(3, 6, 50),
                         rng.uniform(-2, 2, 50), rng.uniform(-6, 2, 50), rng.uniform(-30, -8, 50)])
    T, m, c = impacts(x, np.zeros(3))
    for k in range(50):
        exact, s = closest_approach(x[k, :3], x[k, 3:])
        # the tangent line at the crossing: within a centimetre of the curved path's exact approach near
        # the quadrotor (where decisions are made), a few centimetres far from it
        assert c[k] == pytest.approx(exact, abs=0.01 if exact < 0.6 else 0.04)
        assert T[k] == pytest.approx(-x[k, 2] / x[k, 5])


def test_decision_rule():
    p = EKFParams(r_safe=0.3, k_sigma=2.0, t_force=0.1)
    assert decide(Impact(0.5, np.zeros(2), 0.1, 0.05), p) == ("hit", False)
    assert decide(Impact(0.5, np.zeros(2), 0.6, 0.1), p) == ("miss", False)
    assert decide(Impact(0.5, np.zeros(2), 0.35, 0.1), p) == (None, False)
    assert decide(Impact(0.05, np.zeros(2), 0.25, 0.1), p) == ("hit", True)
    assert decide(None, p) == (None, False)
    # a miss needs k_miss spreads (a missed hit costs the quadrotor): 0.6 - 3.5 * 0.1 < 0.3 waits
    assert decide(Impact(0.5, np.zeros(2), 0.6, 0.1), EKFParams(r_safe=0.3, k_sigma=2.0, k_miss=3.5)) == (None, False)
    assert stereo_match(Track(0, 0, 60, 50, 3, 10, 8, True), Track(0, 0, 55, 50.5, 3.1, 10, 8, True))
    assert not stereo_match(Track(0, 0, 60, 50, 3, 10, 8, True), Track(0, 0, 62, 50, 3, 10, 8, True))


def test_ekf_converges_on_a_simulated_throw_and_decides_right():
    env = BallDodgeEnv()
    ctl = EKFDodger()
    for seed, expect in ((1019, "hit"), (1010, "miss")):
        rec = run_episode(env, ctl, seed)
        th = env.throw
        assert rec["would_hit"] == (expect == "hit")
        assert rec["label"] == expect and rec["decision_ms"] < 60
        ekf = ctl.ekf
        truth = np.concatenate([th.position(ekf.t), th.velocity(ekf.t)])
        # the filter's last state, when the ball has reached the quadrotor's plane (a miss keeps being
        # tracked: a later hit would revise it) and its image is largest
        assert np.all(np.abs(ekf.x[:3] - truth[:3]) < 0.2)
        if expect == "hit":
            assert not rec["hit"]              # it dodged
    s = summary([rec])
    assert set(s) == {"episodes", "hit_prediction_recall_pct", "hit_prediction_precision_pct",
                      "median_decision_ms", "dodge_success_pct"}


def test_a_miss_stands_until_a_hit_and_a_hit_is_final():
    """Dodger.observe: "miss" is revised by a later "hit" (decision time the hit's, dodge flown), a "hit"
    is never revised, and the decision lands in the episode's final info."""
    from tasks.ball.controllers import Dodger

    class Scripted(Dodger):
        def __init__(self, env, script):
            self.script = list(script)
            super().__init__(env)

        def perceive(self, ev_left, ev_right, odometry, t):
            return self.script.pop(0) if self.script else (None, 0, False)

    env = BallDodgeEnv(noise=False)
    env.reset(seed=0)
    none = np.empty(0, env.observation_space["left"]["events"].dtype)
    ctl = Scripted(env, [(None, 0, False), ("miss", 0, False), ("miss", 0, True), ("hit", 2, False),
                         ("miss", 0, False)])
    for k in range(5):
        ctl.observe(none, none, np.zeros(6), k * 1e-3)
        if k == 1:
            assert ctl.decision["label"] == "miss" and ctl._dodge == 0
    assert ctl.decision == {"t": 3e-3, "label": "hit", "dodge": 2, "forced": False, "revised": True}
    info = {}
    ctl.end_episode(info)
    assert info["decision"]["label"] == "hit"
    fixed = Scripted(env, [("miss", 0, False), ("hit", 1, False)])
    fixed.revise_miss = False
    for k in range(2):
        fixed.observe(none, none, np.zeros(6), k * 1e-3)
    assert fixed.decision["label"] == "miss" and not fixed.decision["revised"]


def _track_at(rig, p, cam, t_us, radius=0.11):
    u, v, r = rig.ball_image(np.asarray(p, float), radius, cam)
    return Track(float(t_us), float(t_us), float(u), float(v), float(r), 30.0, 8, True)


def test_a_filter_started_from_a_wrong_pair_restarts_and_a_locked_one_is_kept():
    """Dodger._fuse: restart_after measurements gated out in a row, more than the filter ever accepted,
    drop it (it starts again from the next stereo pair); a filter that had locked on is kept."""
    env = BallDodgeEnv(noise=False)
    env.reset(seed=0)
    rig = env.rig
    ball = np.array([0.3, -0.2, 4.0])
    for locked, expect in ((0, 1), (12, 0)):
        ctl = EKFDodger(env, ekf={"restart_after": 5})
        ekf = ctl.ekf
        start = ball if locked else ball + [0.0, 0.0, -1.5]          # a wrong pair: 1.5 m too near
        ekf.init_from_stereo(0.0, _track_at(rig, start, 0, 0), _track_at(rig, start, 1, 0), np.zeros(3))
        ekf.x[3:] = 0.0
        t = 0
        for _ in range(locked):                 # the ball at rest where the filter thinks it is: accepted
            t += 500
            ctl._fuse([(t, 0, _track_at(rig, ball, 0, t)), (t, 1, _track_at(rig, ball, 1, t))], np.zeros(3))
        assert ekf.updates == 2 * locked and ekf.rejected_run == 0
        far = ball + [0.8, 0.5, 0.0]             # then measurements the filter gates out
        for _ in range(3):
            t += 500
            ctl._fuse([(t, 0, _track_at(rig, far, 0, t)), (t, 1, _track_at(rig, far, 1, t))], np.zeros(3))
        assert ctl.restarts == expect
        assert (ctl.ekf is not ekf) == bool(expect) and ctl.ekf.initialised != bool(expect)


def test_the_dodge_turns_to_the_better_side_within_the_redirect_window():
    env = BallDodgeEnv(noise=False)
    env.reset(seed=0)
    none = np.empty(0, env.observation_space["left"]["events"].dtype)
    ctl = EKFDodger(env, ekf={"redirect_window": 0.01})
    ekf = ctl.ekf
    rig = env.rig
    ekf.init_from_stereo(0.0, _track_at(rig, [-0.05, 0.0, 3.0], 0, 0), _track_at(rig, [-0.05, 0.0, 3.0], 1, 0),
                         np.zeros(3))
    ekf.x[:] = [-0.05, -0.1, 3.0, 0.0, 0.0, -20.0]          # passes 5 cm to the left, 0.1 m higher
    ekf.P = np.eye(6) * 1e-6
    ctl.decision = {"t": 0.0, "label": "hit", "dodge": 1, "forced": False, "revised": False}   # left: towards it
    ctl._dodge = 1
    ctl.observe(none, none, np.zeros(6), 1e-3)
    assert ctl._dodge == 1                                   # one step is not enough
    ctl.observe(none, none, np.zeros(6), 2e-3)
    assert ctl._dodge == ctl.decision["dodge"] == 2 and ctl.decision["redirected"]
    assert ctl.decision["t"] == 0.0 and ctl.decision["label"] == "hit"
    late = EKFDodger(env, ekf={"redirect_window": 0.01})
    late.ekf, late._dodge = ekf, 1
    late.decision = {"t": 0.0, "label": "hit", "dodge": 1, "forced": False, "revised": False}
    for t in (0.02, 0.021):
        late.observe(none, none, np.zeros(6), t)
    assert late._dodge == 1 and "redirected" not in late.decision
