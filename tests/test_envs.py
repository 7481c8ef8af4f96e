"""The environment contract of tasks.envs, for every registered environment: registration on import,
gymnasium's checker, seeded determinism, vector envs, observations that are the camera's events, latency,
pictures and video."""
import os
import subprocess
import sys

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import tasks  # noqa: F401
from encoders.representations import count_frame
from tasks.envs import events_from_obs, tasks as all_tasks

ENVS = {"SlotCar-v0": {}, "LineFollow-v0": {"line": {"length_m": 4.0}}}
ACTIONS = {"SlotCar-v0": np.array([0.6, 0.0], np.float32), "LineFollow-v0": np.array([0.1], np.float32)}


def make(name, **kw):
    return gymnasium.make(f"mahowald/{name}", **{**ENVS[name], **kw})


def test_both_envs_are_registered_by_importing_mahowald():
    code = ("import gymnasium, mahowald; "
            "print(sorted(k for k in gymnasium.registry if k.startswith('mahowald/')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=os.environ, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "mahowald/SlotCar-v0" in out.stdout and "mahowald/LineFollow-v0" in out.stdout
    assert {"SlotCar-v0", "LineFollow-v0"} <= set(all_tasks())


@pytest.mark.parametrize("name", list(ENVS))
@pytest.mark.parametrize("obs_type", ["events", "frames"])
def test_gymnasium_env_checker_passes(name, obs_type):
    env = make(name, obs_type=obs_type)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def _run(env, seed, steps, action):
    obs, info = env.reset(seed=seed)
    out = [events_from_obs(obs)]
    infos = [info]
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(action)
        out.append(events_from_obs(obs))
        infos.append(info)
        if term or trunc:
            break
    return np.concatenate(out), infos


@pytest.mark.parametrize("name", list(ENVS))
def test_same_seed_same_events_and_episode(name):
    env = make(name)
    a, ia = _run(env, 7, 60, ACTIONS[name])
    b, ib = _run(env, 7, 60, ACTIONS[name])
    c, _ = _run(env, 8, 60, ACTIONS[name])
    assert len(a) > 100
    assert np.array_equal(a, b)
    assert [sorted(i.items()) for i in ia] == [sorted(i.items()) for i in ib]
    assert not (len(a) == len(c) and np.array_equal(a, c))      # the noise (and the line) follow the seed
    assert np.all(np.diff(a["t"]) >= 0)                          # time-ordered across steps


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_envs(mode):
    env = gymnasium.make_vec("mahowald/SlotCar-v0", num_envs=2, vectorization_mode=mode)
    obs, info = env.reset(seed=[3, 4])
    for _ in range(4):
        obs, r, term, trunc, info = env.step(np.tile(ACTIONS["SlotCar-v0"], (2, 1)))
    assert obs["events"].shape == (2, 1024, 4) and obs["count"].shape == (2,)
    assert np.all(info["speed"] > 0) and r.shape == (2,)
    env.close()
    env = gymnasium.make_vec("mahowald/LineFollow-v0", num_envs=2, vectorization_mode=mode, line={"length_m": 4.0})
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(np.zeros((2, 1), np.float32))
    assert obs["events"].shape == (2, 8192, 4) and np.all(obs["count"] > 0)
    env.close()


@pytest.mark.parametrize("name", list(ENVS))
def test_frames_are_the_count_frames_of_the_events(name):
    ev_env, fr_env = make(name, obs_type="events"), make(name, obs_type="frames")
    ev_env.reset(seed=2)
    fr_env.reset(seed=2)
    w, h = ev_env.unwrapped.width, ev_env.unwrapped.height
    for _ in range(30):
        o1, *_ = ev_env.step(ACTIONS[name])
        o2, *_ = fr_env.step(ACTIONS[name])
        ev = events_from_obs(o1)
        assert o2.shape == (2, h, w) and o2.dtype == np.uint8
        assert np.array_equal(o2, np.minimum(count_frame(ev, w, h, polarity="split"), 255))


def test_latency_delays_every_event_and_its_delivery():
    """With latency L every event is the same event L later, delivered at the first step end not before it."""
    n = 120
    a, _ = _run(make("SlotCar-v0", noise=False, latency=0.0), 1, n, ACTIONS["SlotCar-v0"])
    env = make("SlotCar-v0", noise=False, latency=0.003)
    obs, info = env.reset(seed=1)
    got, late = [], 0
    for _ in range(n):
        obs, *_, info = env.step(ACTIONS["SlotCar-v0"])
        ev = events_from_obs(obs)
        t_end = info["t"] * 1e6
        assert np.all(ev["t"] <= t_end)
        late += int(np.sum(ev["t"] <= t_end - env.unwrapped.period_us))   # stamped before this step began
        got.append(ev)
    b = np.concatenate(got)
    end = n * env.unwrapped.period_us
    ref = a[a["t"] + 3000 <= end]
    shifted = b.copy()
    shifted["t"] -= 3000
    assert len(ref) > 200 and np.array_equal(shifted, ref)
    assert late == 0        # 3 ms latency: stamped 3 ms late, never older than the step that delivers them


def test_noise_and_latency_come_from_the_sensor_preset():
    env = make("SlotCar-v0")
    cam = env.unwrapped.camera
    assert cam.sensor.name == "davis240" and cam.sensor.shot_noise_hz > 0 and cam.latency == pytest.approx(3e-6)
    env.reset(seed=0)
    for _ in range(200):
        env.step(np.zeros(2, np.float32))                      # the car stands still: only noise
    st = cam.stats
    expected = 240 * 180 * 0.3                                  # pixel-seconds
    assert abs(st["shot_noise"] - 0.1 * expected) < 5 * np.sqrt(0.1 * expected)
    assert abs(st["signal"] - 0.05 * expected) < 0.3 * 0.05 * expected   # standing still: the leak only
    assert st["hot_pixel"] > 0
    quiet = make("SlotCar-v0", noise=False)
    assert quiet.unwrapped.camera.sensor.shot_noise_hz == 0 and quiet.unwrapped.camera.sensor.sigma_c == 0


@pytest.mark.parametrize("name", list(ENVS))
def test_render_is_world_and_events_side_by_side(name, tmp_path):
    env = make(name, render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(10):
        env.step(ACTIONS[name])
    img = env.render()
    u = env.unwrapped
    s = u.render_scale
    assert img.dtype == np.uint8 and img.shape == (u.height * s, 2 * u.width * s + 4, 3)
    right = img[:, u.width * s + 4:]
    assert (right != 255).any(axis=2).sum() > 0                 # events drawn on the white half


def test_episode_video_is_an_mp4_with_the_frames(tmp_path):
    import cv2
    from tasks.envs.registry import make_controller
    from tasks.envs.video import record_episode
    env = make("SlotCar-v0", render_mode="rgb_array", max_seconds=0.5)
    ctl = make_controller("SlotCar-v0", "classical", env)
    path = str(tmp_path / "ep.mp4")
    rec = record_episode(env, ctl, path, seed=0, fps=40)
    cap = cv2.VideoCapture(path)
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, frame = cap.read()
    assert ok and frame.shape[:2] == (540, 1444)
    assert rec.truncated and abs(n - (1 + 0.5 * 40)) <= 1
    assert not os.path.exists(path + ".partial.mp4") and not os.path.exists(path + ".partial")


def test_control_rate_is_a_parameter():
    env = make("SlotCar-v0")
    assert env.unwrapped.period_us == 1500 and env.unwrapped.control_hz == pytest.approx(666.667, abs=1e-3)
    env = make("SlotCar-v0", control_hz=200)
    obs, info = env.reset(seed=0)
    obs, *_, info = env.step(ACTIONS["SlotCar-v0"])
    assert env.unwrapped.period_us == 5000 and info["t"] == pytest.approx(0.005)
    with pytest.raises(ValueError):
        make("SlotCar-v0", control_hz=0)
    with pytest.raises(ValueError):
        make("SlotCar-v0", obs_type="voxels")


def test_bad_actions_are_one_line_errors_and_out_of_range_is_clipped():
    env = make("SlotCar-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="SlotCar-v0"):
        env.unwrapped.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="SlotCar-v0"):
        env.unwrapped.step(np.zeros(3))
    *_, info = env.unwrapped.step(np.array([1.7, -1.0]))
    assert info["throttle"] == 1.0 and not info["brake"]
