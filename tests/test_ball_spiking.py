"""The spiking ball tracker: plain layers, NIR round trip, both engines agree, the populations do what
their docstring says on simulated throws, and the controller and report work end to end."""
import json
import os

import nir
import numpy as np
import pytest
import torch

import snn
from encoders.events import make_events
from snn.engines.event import EventEngine, spikes_to_raster
from tasks.ball.evaluate import run_episode
from tasks.ball.report import plots_compare, summary, summary_json
from tasks.ball.spiking import DIRECTIONS, SNNDodger, SpikingParams, build_network, stereo_input
from tasks.envs.ball_dodge import BallDodgeEnv, events_from_obs

PLAIN = {"input", "output", "conv2d", "sumpool2d", "delay", "if", "lif"}


def test_network_is_plain_layers_and_round_trips_through_nir(tmp_path):
    net = build_network()
    assert {n.kind for n in net.nodes.values()} <= PLAIN
    g = net.to_nir(strict=True)                 # nothing NIR cannot express
    p = tmp_path / "ball.nir"
    nir.write(p, g)
    # nir 1.0.8 infers a grouped Conv2d's input type from weight.shape[1] alone, so its type check rejects
    # any grouped conv (tests/test_corners_spiking.py); the graph itself is right
    back = snn.from_nir(nir.read(p, type_check=False), dt=net.dt)
    for name, node in net.nodes.items():
        if hasattr(node, "weight"):
            assert np.array_equal(back.nodes[name].weight, node.weight), name
    assert {(e.src, e.dst) for e in back.edges} == {(e.src, e.dst) for e in net.edges}
    assert [e for e in back.edges if e.recurrent] == [e for e in net.edges if e.recurrent]
    # the read-back network runs: the same spikes as the original on a 32 x 32 pair (a drifting blob)
    p = SpikingParams(max_disparity=3, motion_delay=1e-3)
    small = build_network(32, 32, p)
    small_back = snn.from_nir(small.to_nir(strict=True), dt=small.dt)
    x = stereo_input(*_blobs(600), 32, 32)
    a = EventEngine(small, record=["place", "disparity", "motion"]).run(x)
    b = EventEngine(small_back, record=["place", "disparity", "motion"]).run(x)
    assert len(a) > 10 and np.array_equal(a, b)


def _blobs(n_ev, seed=0):
    """Events of a blob drifting right across a 32 x 32 pair, 4 px further left in the right camera."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, 6000, n_ev))
    cx = 8 + t / 6000 * 12
    x = np.clip(np.rint(cx + rng.normal(0, 1.2, n_ev)), 0, 31).astype(int)
    y = np.clip(np.rint(16 + rng.normal(0, 1.2, n_ev)), 0, 31).astype(int)
    cam = rng.integers(0, 2, n_ev)
    x = np.clip(x - 4 * cam, 0, 31)
    p = rng.integers(0, 2, n_ev)
    return [make_events(t[cam == c], x[cam == c], y[cam == c], p[cam == c]) for c in range(2)]


def test_network_maps_onto_spinnaker():
    """``hw.mapping.map_network``: the whole stereo tracker on SpiNNaker 1, every neuron placed (the count is
    the layers' sizes: one act neuron per pixel and camera, place and onset cells per camera, one disparity
    unit per left cell and disparity, 8 motion directions per camera and cell)."""
    from hw.mapping import map_network
    p = SpikingParams()
    net = build_network(params=p)
    m = map_network(net, "spinnaker1")
    s = m.summary()
    cells = 32 * 32
    expected = 2 * 128 * 128 + 2 * cells + 2 * cells + (p.max_disparity + 1) * cells + 2 * len(DIRECTIONS) * cells
    assert s["fits"] and s["neurons"] == expected
    assert s["cores"] >= expected / 256 and s["chips"] >= 1


def _episode_events(seed, steps, noise=True, **kw):
    env = BallDodgeEnv(noise=noise, **kw)
    env.reset(seed=seed)
    evs = []
    for _ in range(steps):
        obs, *_ = env.step(np.zeros(3, np.float32))
        evs.append((events_from_obs(obs["left"]), events_from_obs(obs["right"])))
    left = np.concatenate([e[0] for e in evs])
    right = np.concatenate([e[1] for e in evs])
    return env, np.sort(left, order="t", kind="stable"), np.sort(right, order="t", kind="stable")


@pytest.mark.slow          # 170 s wall on the shared 2-core machine at load 15 (measured in the default run)
def test_event_engine_and_clocked_engine_give_the_same_spikes():
    """On the clocked engine's grid both engines give identical spike trains (a 32 x 32 pair, so that the
    clocked engine's step-by-step run of the recurrent inhibition stays short): two blobs drifting right,
    a little apart in the two cameras."""
    dt = 1e-4
    p = SpikingParams(max_disparity=3, motion_delay=1e-3)
    net = build_network(32, 32, p)
    rng = np.random.default_rng(0)
    n_ev = 600
    t = np.sort(rng.integers(0, 6000, n_ev))
    cx = 8 + t / 6000 * 12
    x = np.clip(np.rint(cx + rng.normal(0, 1.2, n_ev)), 0, 31).astype(int)
    y = np.clip(np.rint(16 + rng.normal(0, 1.2, n_ev)), 0, 31).astype(int)
    cam = rng.integers(0, 2, n_ev)
    x = np.clip(x - 4 * cam, 0, 31)
    ev = [make_events(t[cam == c], x[cam == c], y[cam == c], rng.integers(0, 2, n_ev)[cam == c]) for c in range(2)]
    inp = stereo_input(ev[0], ev[1], 32, 32)
    n = int(6000e-6 / dt) + 20
    eng = EventEngine(net, mode="clocked", dt=dt, record=["act", "place", "disparity", "motion"])
    sp = eng.run(inp, until_t=(n - 1) * dt * 1e6)
    raster = np.zeros((n, 4 * 32 * 32), np.float32)
    np.add.at(raster, ((inp["t"] * 1e-6 / dt).astype(np.int64), inp["index"]), 1.0)
    ce = snn.ClockedEngine(net, dt=dt)
    with torch.no_grad():
        _, rec = ce.run(torch.from_numpy(raster.reshape(n, 1, 4, 32, 32)), record=["place", "disparity", "motion"])
    for name in ("place", "disparity", "motion"):
        ev_r = spikes_to_raster(sp, eng, name, n_steps=n, dt=dt)
        ck = rec[name]["output"][:, 0].numpy()
        assert ev_r.sum() > 5, name
        assert np.array_equal(ev_r, ck), name


def test_place_winner_disparity_and_readout_find_the_ball():
    """Noise on: the winning place cell of each camera holds the ball's projection (within one cell), the
    disparity units pair the winners, and the read-out circle is within 0.2 px of the truth."""
    env = BallDodgeEnv()
    ctl = SNNDodger(env, ekf={"min_updates": 10 ** 9})       # track only, never decide
    obs, info = env.reset(seed=3)
    ctl.reset(env)
    th = env.throw
    errs, paired = [], 0
    while env.t < th.t_release + 0.05:
        obs, *_ = env.step(ctl.act(obs, info))
        if ctl.winners[0] is None or ctl.winners[1] is None:
            continue
        horizon = env.t * 1e6 - ctl._lag_us
        for cam in range(2):
            u, v, rad = env.rig.ball_image(th.position(horizon * 1e-6 - 15e-6), th.ball_radius, cam)
            gx, gy = ctl.winners[cam]        # a cell the ball's disk overlaps
            assert abs(gx + 0.5 - (u + 0.5) / 4) <= rad / 4 + 0.5 and abs(gy + 0.5 - (v + 0.5) / 4) <= rad / 4 + 0.5
            tr = ctl._readout_track(cam, horizon)
            if tr is not None:
                uu, vv, rr = env.rig.ball_image(th.position(tr.t * 1e-6 - 15e-6), th.ball_radius, cam)
                errs.append((tr.u - uu, tr.v - vv))
        paired += ctl._paired()
    e = np.abs(np.array(errs))
    assert len(e) > 40 and np.median(e[:, 0]) < 0.2 and np.median(e[:, 1]) < 0.2
    assert paired > 10 and ctl.ekf.initialised


def test_motion_cells_see_a_blob_moving_right():
    """A 4x4 blob of events in the left camera stepping one place cell to the right every motion_delay:
    the rightward motion cells fire, the leftward ones do not."""
    p = SpikingParams()
    net = build_network(params=p)
    eng = EventEngine(net, record=["motion"])
    t, x, y = [], [], []
    step_us = int(p.motion_delay * 1e6)
    for k in range(5):
        for j in range(12):
            t.append(k * step_us + j * 100)
            x.append(40 + 4 * k + j % 4)
            y.append(60 + j // 4)
    ev = make_events(np.array(t), np.array(x), np.array(y), np.zeros(len(t)))
    sp = eng.run(stereo_input(ev, ev[:0]), until_t=6 * step_us)
    k_of = (sp["index"] // (32 * 32)) % len(DIRECTIONS)
    right, left = DIRECTIONS.index((1, 0)), DIRECTIONS.index((-1, 0))
    assert np.sum(k_of == right) >= 3 and np.sum(k_of == left) == 0


def test_snn_controller_decides_and_dodges_and_the_report_counts_it(tmp_path):
    env = BallDodgeEnv(action_type="discrete")
    ctl = SNNDodger()
    recs = [run_episode(env, ctl, s) for s in (1019, 1010)]
    assert [r["label"] for r in recs] == ["hit", "miss"]
    assert recs[0]["would_hit"] and not recs[0]["hit"] and not recs[1]["would_hit"]
    assert all(0 < r["decision_ms"] < 60 for r in recs)
    s = summary_json(recs)
    assert s == {"episodes": 2, "hit_prediction_recall_pct": 100.0, "hit_prediction_precision_pct": 100.0,
                 "median_decision_ms": pytest.approx(np.median([r["decision_ms"] for r in recs])),
                 "dodge_success_pct": 100.0}
    assert summary(recs)["success"] == [True, True]
    files = plots_compare({"snn": recs}, str(tmp_path))
    assert all(os.path.getsize(f) > 5000 for f in files)


def test_snn_task_run_writes_the_video_plots_and_summary(tmp_path, capsys):
    """``snn task run BallDodge-v0`` (the shared task CLI and runner): MP4 of world and both event views,
    the two PNG plots, the runner's summary.json and dodge_summary.json with exactly the five figures."""
    import cv2
    from mahowald.cli import main
    d = tmp_path / "run"
    assert main(["task", "run", "BallDodge-v0", "--controller", "ekf", "--episodes", "2", "--seed", "1019",
                 "--fps", "500", "--no-progress", "--env-arg", 'throws={"distance": [3.0, 3.5], "speed": [25.0, 30.0]}',
                 "--out", str(d)]) == 0
    assert "BallDodge-v0 ekf: 2 episode(s)" in capsys.readouterr().out
    s = json.loads((d / "summary.json").read_text())
    assert s["env"] == "BallDodge-v0" and len(s["episodes"]) == 2 and "dodge_success_pct" in s
    assert {"episode.mp4", "decision_time.png", "accuracy_vs_speed.png", "dodge_summary.json",
            "throws.json"} <= set(s["files"])
    five = json.loads((d / "dodge_summary.json").read_text())
    assert set(five) == {"episodes", "hit_prediction_recall_pct", "hit_prediction_precision_pct",
                         "median_decision_ms", "dodge_success_pct"}
    assert five["episodes"] == 2 and five["dodge_success_pct"] == s["dodge_success_pct"]
    throws = json.loads((d / "throws.json").read_text())
    assert [t["seed"] for t in throws] == [1019, 1020] and all(t["label"] in ("hit", "miss") for t in throws)
    cap = cv2.VideoCapture(str(d / "episode.mp4"))
    assert cap.get(cv2.CAP_PROP_FRAME_COUNT) >= 5      # the runner draws a frame every 20 ms of the ~0.14 s
    ok, frame = cap.read()
    assert ok and frame.shape[1] > 3 * 128 * 3
