"""BallDodge-v0: the world (throws, quadrotor, stereo rig, USB timing) against analytic or independent
truth, and the environment's gymnasium contract (check_env, seeding, vector envs)."""
import warnings

import cv2
import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scipy.integrate import solve_ivp
from scipy.optimize import minimize_scalar

from tasks.ball.quadrotor import (DODGES, QuadParams, QuadState, advance, advance_into, dodge_command,
                                  thrust_command)
from tasks.ball.rig import StereoRig
from tasks.ball.throws import ThrowParams, closest_approach, sample_throws
from tasks.ball.usb import UsbLink, UsbParams
from tasks.envs.ball_dodge import ENV_ID, BallDodgeEnv, events_from_obs

from encoders.events import make_events


# -- throws -----------------------------------------------------------------------------------------
def test_closest_approach_matches_a_numerical_minimum():
    rng = np.random.default_rng(1)
    for _ in range(20):
        p0 = rng.uniform([-1, -1, 3], [1, 1, 6])
        v0 = rng.uniform([-2, -6, -30], [2, 2, -5])
        d, s = closest_approach(p0, v0)
        f = (lambda s: np.linalg.norm(p0 + v0 * s + 0.5 * np.array([0, 9.81, 0]) * s * s))
        ref = minimize_scalar(f, bounds=(0, 3), method="bounded", options={"xatol": 1e-10})
        assert d == pytest.approx(ref.fun, abs=1e-7)
        assert s == pytest.approx(ref.x, abs=1e-4)


def test_throw_distribution_known_hit_fraction_and_ranges():
    p = ThrowParams()
    throws = sample_throws(p, 0, 600)
    hits = np.array([t.would_hit for t in throws])
    # binomial(600, 0.5): 5 sigma = 0.10
    assert abs(hits.mean() - p.expected_hit_fraction()) < 0.10
    c = np.array([t.closest for t in throws])
    assert np.all((c < p.r_hit * (1 - p.aim_margin) + 1e-9) | (c > p.r_hit * (1 + p.aim_margin) - 1e-9))
    for t in throws[:50]:
        # the drawn closest approach is the path's exact one; the flight takes distance / speed
        assert closest_approach(t.p0, t.v0)[0] == pytest.approx(t.closest, abs=1e-6)
        z_plane = t.position(t.t_plane)[2]
        assert abs(z_plane) < 1e-9
        horiz = np.hypot(t.aim[0] - t.p0[0], t.aim[2] - t.p0[2])
        assert t.flight_time == pytest.approx(horiz / t.speed, rel=1e-9)
        assert p.distance[0] <= t.distance <= p.distance[1] and p.speed[0] <= t.speed <= p.speed[1]
        assert np.allclose(t.position(t.t_release - 0.005), t.p0)           # at rest before the release


def test_gaussian_aim_matches_the_rayleigh_fraction():
    p = ThrowParams(aim="gaussian", aim_sigma=0.4)
    hits = np.mean([t.would_hit for t in sample_throws(p, 100, 800)])
    # the closest approach of an inclined path is at most its crossing of z = 0: a little above Rayleigh
    assert p.expected_hit_fraction() - 0.06 < hits < p.expected_hit_fraction() + 0.12


def test_bad_throw_parameters_are_one_line_errors():
    with pytest.raises(ValueError, match="aim"):
        ThrowParams(aim="sideways")
    with pytest.raises(ValueError, match="miss_radius"):
        ThrowParams(miss_radius=0.2)


# -- quadrotor --------------------------------------------------------------------------------------
def test_quadrotor_closed_form_matches_ode_integration():
    p = QuadParams()
    s = QuadState(np.array([0.1, -0.2, 0.0]), np.array([1.0, 0.5, -0.3]), np.array([5.0, -12.0, 1.0]))
    cmd = thrust_command(p, [20.0, -5.0, 0.0])

    def f(t, y):
        T = y[6:]
        return np.concatenate([y[3:6], T + np.array([0, p.gravity, 0]), (cmd - T) / p.tau])
    sol = solve_ivp(f, (0, 0.05), np.concatenate([s.q, s.w, s.T]), rtol=1e-11, atol=1e-12)
    got = advance(p, s, cmd, 0.05)
    assert np.allclose(np.concatenate([got.q, got.w, got.T]), sol.y[:, -1], atol=1e-8)
    # the env's one-call twin gives the same floats (so its episodes are those of the closed forms)
    out = [np.empty(3) for _ in range(3)]
    advance_into(s.q, s.w, s.T, cmd, p.gravity, p.tau, 0.05, *out)
    assert all(np.array_equal(a, b) for a, b in zip(out, (got.q, got.w, got.T)))


def test_thrust_limits_and_hover():
    p = QuadParams(thrust_to_weight=3.0)
    for a in ([100, 0, 0], [0, -100, 0], [0, 100, 0], [50, -50, 50]):
        T = thrust_command(p, a)
        assert np.linalg.norm(T) <= 3.0 * p.gravity + 1e-9
        assert -T[1] >= p.min_thrust * p.gravity - 1e-9
    side = thrust_command(p, [100, 0, 0])
    assert side[0] == pytest.approx(p.gravity * np.sqrt(8)) and side[1] == pytest.approx(-p.gravity)
    s = QuadState.hover()
    for _ in range(100):
        s = advance(p, s, thrust_command(p, np.zeros(3)), 1e-3)
    assert np.allclose(s.q, 0, atol=1e-12)


def test_dodges_move_the_quadrotor_the_right_way():
    p = QuadParams()
    for k, (name, direction) in enumerate(DODGES[1:], start=1):
        s = QuadState.hover()
        for _ in range(170):
            s = advance(p, s, thrust_command(p, dodge_command(p, s, k)), 1e-3)
        moved = s.q @ np.asarray(direction)
        assert moved > p.radius + 0.11, name               # clears the hit radius within 170 ms
    with pytest.raises(ValueError):
        dodge_command(p, QuadState.hover(), 7)


# -- rig ---------------------------------------------------------------------------------------------
def test_rig_projection_matches_opencv_and_triangulation_inverts_it():
    rig = StereoRig()
    K = np.array([[rig.focal_px, 0, rig.cx], [0, rig.focal_px, rig.cy], [0, 0, 1.0]])
    rng = np.random.default_rng(2)
    pts = rng.uniform([-1, -1, 1], [1, 1, 6], size=(50, 3))
    uv = []
    for cam in range(2):
        t = -rig.offset(cam)
        ref, _ = cv2.projectPoints(pts, np.zeros(3), t, K, None)
        u, v, _ = rig.project(pts, cam)
        assert np.allclose(np.column_stack([u, v]), ref[:, 0], atol=1e-9)
        uv.append((u, v))
    back = rig.triangulate(uv[0][0], uv[0][1], uv[1][0], uv[1][1])
    assert np.allclose(back, pts, atol=1e-9)
    P = [K @ np.hstack([np.eye(3), -rig.offset(c)[:, None]]) for c in range(2)]
    X = cv2.triangulatePoints(P[0], P[1], np.vstack(uv[0]), np.vstack(uv[1]))
    assert np.allclose((X[:3] / X[3]).T, pts, atol=1e-6)
    imgs = rig.ball_images(pts, 0.11)
    for cam in range(2):
        assert np.allclose(imgs[cam], np.column_stack(rig.ball_image(pts, 0.11, cam)), equal_nan=True)


# -- USB ---------------------------------------------------------------------------------------------
def test_usb_packets_commit_when_full_or_by_the_timer():
    link = UsbLink(UsbParams(events_per_packet=4, timeout=1e-3, transfer=0.2e-3))
    t = np.array([0, 10, 20, 30, 40, 2000, 2100])     # us: one full packet, then sparse events
    link.push(make_events(t, np.zeros(7), np.zeros(7), np.ones(7)))
    ev, _ = link.deliver(229)
    assert len(ev) == 0                                 # full at 30 us, on the host at 230 us
    ev, _ = link.deliver(230)
    assert ev["t"].tolist() == [0, 10, 20, 30]
    ev, _ = link.deliver(1239)                           # event 40 opened a packet; its timer fires at 1040
    assert len(ev) == 0
    ev, _ = link.deliver(1240)
    assert ev["t"].tolist() == [40]
    ev, _ = link.deliver(3199)
    assert len(ev) == 0
    ev, _ = link.deliver(3200)                           # 2000 and 2100 share a packet, timer at 3000
    assert ev["t"].tolist() == [2000, 2100]
    assert link.packets == 3 and link.queued == 0


# -- the environment ---------------------------------------------------------------------------------
def _run(env, seed, steps, action=None):
    obs, info = env.reset(seed=seed)
    out = []
    for _ in range(steps):
        a = np.zeros(3, np.float32) if action is None else action
        obs, r, term, trunc, info = env.step(a)
        out.append((events_from_obs(obs["left"]), events_from_obs(obs["right"]), r, term, info["t"]))
        if term or trunc:
            break
    return out, info


@pytest.mark.parametrize("kw", [{}, {"action_type": "discrete"}, {"obs_type": "frames"}])
def test_check_env_passes(kw):
    env = BallDodgeEnv(render_mode="rgb_array", max_seconds=0.05, **kw)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*symmetric and normalized.*")
        warnings.filterwarnings("ignore", message=".*alternative render modes.*")
        check_env(env, skip_render_check=False)


def test_same_seed_same_episode_and_different_seed_differs():
    env = BallDodgeEnv()
    a, ia = _run(env, 7, 60)
    b, ib = _run(env, 7, 60)
    c, _ = _run(env, 8, 60)
    assert len(a) == len(b) and sum(len(x[0]) + len(x[1]) for x in a) > 100
    for x, y in zip(a, b):
        assert np.array_equal(x[0], y[0]) and np.array_equal(x[1], y[1]) and x[2:] == y[2:]
    assert ia["throw"] == ib["throw"] if "throw" in ia else True
    assert any(not np.array_equal(x[0], y[0]) for x, y in zip(a, c))
    # the throws the env plays are those sample_throws lists
    env.reset(seed=11)
    assert env.throw.as_dict() == sample_throws(env.throw_params, 11, 1)[0].as_dict()


def test_hovering_quadrotor_is_hit_exactly_when_the_throw_would_hit():
    env = BallDodgeEnv(noise=False)
    seen = set()
    for seed in range(8):
        _, info = _run(env, seed, 2000)
        assert info["hit"] == info["would_hit"]
        assert info["min_distance"] == pytest.approx(env.throw.closest, abs=0.02) or info["hit"]
        seen.add(info["would_hit"])
    assert seen == {True, False}


def test_events_come_from_the_ball_where_the_rig_projects_it():
    """Noise-free: every event lies on the ball's image at its time (by the rig's projection, recomputed
    here); the events' extent is centred on the projection and the two cameras' disparity gives its depth;
    nothing happens before the release."""
    env = BallDodgeEnv(noise=False)
    obs, info = env.reset(seed=3)
    th, rig = env.throw, env.rig
    got = {0: [], 1: []}
    while env.t < th.t_release + 0.06:
        obs, r, term, trunc, info = env.step(np.zeros(3, np.float32))
        for cam, name in enumerate(("left", "right")):
            got[cam].append(events_from_obs(obs[name]))
    ev = [np.concatenate(got[c]) for c in range(2)]
    assert info["ball_events"] == len(ev[0]) + len(ev[1]) > 100
    assert ev[0]["t"].min() > th.t_release * 1e6 and info["first_ball_event_t"] >= th.t_release
    assert round(info["first_ball_event_t"] * 1e6) == min(ev[0]["t"].min(), ev[1]["t"].min())
    centre = []
    for cam in range(2):
        t_occ = (ev[cam]["t"] - 15) * 1e-6                       # minus the DVS128's 15 us latency
        u, v, rad = rig.ball_image(th.position(t_occ), th.ball_radius, cam)
        d = np.hypot(ev[cam]["x"] - u, ev[cam]["y"] - v)
        assert np.all(d <= rad + 1.0)
        t_mid = th.t_release + 0.04
        s = ev[cam][np.abs(ev[cam]["t"] * 1e-6 - t_mid) < 0.5e-3]
        uc, vc, _ = rig.project(th.position(t_mid), cam)
        bx = (s["x"].min() + s["x"].max()) / 2
        by = (s["y"].min() + s["y"].max()) / 2
        assert abs(bx - uc) < 1.0 and abs(by - vc) < 1.0
        centre.append((bx, by))
    z = rig.triangulate(centre[0][0], centre[0][1], centre[1][0], centre[1][1])[2]
    assert z == pytest.approx(th.position(t_mid)[2], rel=0.15)


def test_noise_events_are_not_labelled_as_the_ball():
    env = BallDodgeEnv(sensor_overrides={"shot_noise_hz": 20.0})
    obs, info = env.reset(seed=5)
    n_ev = 0
    while env.t < env.throw.t_release - 1e-3:
        obs, r, term, trunc, info = env.step(np.zeros(3, np.float32))
        n_ev += info["events"]
    assert n_ev > 50 and info["ball_events"] == 0 and info["first_ball_event_t"] == -1.0


def test_dodging_left_avoids_a_slow_head_on_hit():
    env = BallDodgeEnv(action_type="discrete", noise=False,
                       throws={"speed": (8.0, 8.0), "hit_fraction": 1.0})
    _, info = _run(env, 0, 3000, action=0)
    assert info["would_hit"] and info["hit"]
    _, info = _run(env, 0, 3000, action=1)
    assert info["would_hit"] and not info["hit"] and info["quad_position"][0] < -0.3


def test_vector_envs_sync_and_async():
    for mode in ("sync", "async"):
        v = gymnasium.make_vec(ENV_ID, num_envs=2, vectorization_mode=mode, max_seconds=0.05)
        try:
            obs, info = v.reset(seed=[1, 2])
            assert obs["left"]["events"].shape == (2, 4096, 4) and info["trajectory"].shape == (2, 256, 4)
            for _ in range(3):
                obs, r, term, trunc, info = v.step(np.zeros((2, 3), np.float32))
            assert np.allclose(info["t"], 0.003)
        finally:
            v.close()


def test_bad_arguments_are_one_line_errors():
    with pytest.raises(ValueError, match="obs_type"):
        BallDodgeEnv(obs_type="pixels")
    with pytest.raises(ValueError, match="throws"):
        BallDodgeEnv(throws={"speeed": 3})
    env = BallDodgeEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(2))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0, 0]))
    with pytest.raises(ValueError, match="finite"):
        env.step([0.0, np.inf, 0.0])
    # out-of-range commands are clipped to the action space, as gymnasium's Box envs do
    assert np.array_equal(env._accel([100.0, -70.0, 3.0]), [60.0, -60.0, 3.0])
    assert np.array_equal(env._accel(np.full((1, 3), 1.5)), [1.5, 1.5, 1.5])
    denv = BallDodgeEnv(action_type="discrete")
    denv.reset(seed=0)
    with pytest.raises(ValueError, match="not in"):
        denv.step(9)
