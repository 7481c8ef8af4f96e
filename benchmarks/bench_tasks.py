"""The closed-loop tasks' targets, measured through the public calls a user makes (``tasks.envs.runner.evaluate``,
the same as ``snn task eval``). Prints one JSON object per line.

    python benchmarks/bench_tasks.py                 # 20 seeded episodes per controller (several minutes)
    python benchmarks/bench_tasks.py --episodes 4    # quicker
    python benchmarks/bench_tasks.py --only slot     # SlotCar-v0 only

Lines:

- ``eval``: one per (task, controller): ``snn task eval``'s keys (success_pct, mean_lap_s or
  mean_abs_lateral_error, control_hz, cpu_pct_of_one_core, sim_speed_x_realtime) plus the report's
  extras (crashes, flying laps, ...); CPU figures are thread CPU time (other processes on the machine do
  not count), ``process_cpu_x_realtime`` the simulated time over the process's CPU time for the whole
  evaluation (controller, env and runner), ``wall_x_realtime`` the same run by the wall clock;
- ``races``: the spiking and the classical driver each raced against the "human" on the same seeds
  (win_pct), and the spiking driver's mean lap time over the classical's (``lap_ratio``);
- ``line_ratio``: the spiking follower's mean absolute lateral error over the classical's;
- ``env_step``: the slot-car environment alone with a constant throttle: how its CPU time splits into the
  DVS simulation (camera sub-samples and flush) and the rest, and the peer figure: the offline simulator
  (``encoders.simulator.simulate``, adaptive, a quarter threshold per sample) on the same trajectory.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

import tasks  # noqa: E402,F401
from tasks.envs.runner import evaluate  # noqa: E402


def _eval(task, controller, episodes, seed, records):
    w0, p0 = time.perf_counter(), time.process_time()
    out = evaluate(task, controller, episodes=episodes, seed=seed, records=records)
    wall, proc = time.perf_counter() - w0, time.process_time() - p0
    sim = sum(r.sim_s for r in records)
    extra = out.pop("extra")
    row = {"name": "eval", **out, "wall_x_realtime": round(sim / wall, 2),
           "process_cpu_x_realtime": round(sim / proc, 2), "load": os.getloadavg()[0]}
    row.update({k: v for k, v in extra.items() if not isinstance(v, list)})
    print(json.dumps(row), flush=True)
    return out


def env_step(seconds: float):
    """The slot-car env at throttle 0.8 (no controller): CPU time per simulated second, the DVS's share,
    and the offline simulator on the same trajectory."""
    import gymnasium
    from encoders.simulator import simulate
    from tasks.envs.slotcar.dynamics import advance
    env = gymnasium.make("mahowald/SlotCar-v0", car={"a_grip": 1000.0}, laps=100)
    u = env.unwrapped
    cam = u.camera
    env.reset(seed=0)
    for _ in range(300):                                   # warm-up (JIT)
        env.step(np.array([0.8, 0.0], np.float32))
    env.reset(seed=0)
    n = int(seconds / u.dt)
    dvs = 0.0
    adv = cam.advance

    def timed(*a, **k):
        nonlocal dvs
        c = time.thread_time()
        r = adv(*a, **k)
        dvs += time.thread_time() - c
        return r
    cam.advance = timed
    c0, p0 = time.thread_time(), time.process_time()
    for _ in range(n):
        env.step(np.array([0.8, 0.0], np.float32))
    total, proc = time.thread_time() - c0, time.process_time() - p0
    cam.advance = adv
    sim = n * u.dt
    replay = gymnasium.make("mahowald/SlotCar-v0").unwrapped
    replay.reset(seed=0)
    p = replay.car

    def render(t):
        return replay._draw_car(advance(p, 0.0, 0.0, 0.8, False, t)[0])

    def speed(t):
        return 1.3 * advance(p, 0.0, 0.0, 0.8, False, t)[1] / replay.track.m_per_px + 1.0
    c1 = time.thread_time()
    ev = simulate(render, 240, 180, int(sim * 1e6), sensor="davis240", seed=0, max_speed=speed).read().events
    offline = time.thread_time() - c1
    print(json.dumps({"name": "env_step", "env": "SlotCar-v0", "simulated_s": round(sim, 3),
                      "cpu_s_per_sim_s": round(total / sim, 4), "sim_speed_x_realtime": round(sim / total, 2),
                      "process_cpu_x_realtime": round(sim / proc, 2),
                      "dvs_share_pct": round(100 * dvs / total, 1), "camera_samples_per_step": cam.samples / n,
                      "peer_offline_simulate_x_realtime": round(sim / offline, 2), "peer_events": len(ev),
                      "load": os.getloadavg()[0]}), flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", default=None, help="'slot' or 'line'")
    ap.add_argument("--env-seconds", type=float, default=5.0)
    a = ap.parse_args(argv)
    if a.only in (None, "slot"):
        env_step(a.env_seconds)
        from tasks.envs.slotcar.report import races
        recs = {}
        out = {}
        for ctl in ("classical", "snn", "human"):
            recs[ctl] = []
            out[ctl] = _eval("SlotCar-v0", ctl, a.episodes, a.seed, recs[ctl])
        for ctl in ("snn", "classical"):
            r = races(recs[ctl], recs["human"])
            ratio = None
            if out[ctl]["mean_lap_s"] and out["classical"]["mean_lap_s"]:
                ratio = round(out[ctl]["mean_lap_s"] / out["classical"]["mean_lap_s"], 4)
            print(json.dumps({"name": "races", "env": "SlotCar-v0", "controller": ctl, "against": "human", **r,
                              "lap_ratio_to_classical": ratio}), flush=True)
    if a.only in (None, "line"):
        res = {ctl: _eval("LineFollow-v0", ctl, a.episodes, a.seed, []) for ctl in ("classical", "snn")}
        c, s = res["classical"]["mean_abs_lateral_error"], res["snn"]["mean_abs_lateral_error"]
        print(json.dumps({"name": "line_ratio", "env": "LineFollow-v0", "snn_over_classical": round(s / c, 4)
                          if c and s else None}), flush=True)


if __name__ == "__main__":
    main()
