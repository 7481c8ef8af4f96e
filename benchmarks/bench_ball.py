"""BallDodge-v0 over seeded throws: the spiking tracker and the classical EKF baseline on the same throws,
and the environment's speed (JSON lines).

For each controller (``snn``: ``tasks.ball.spiking.SNNDodger``; ``ekf``: ``tasks.ball.controllers.EKFDodger``)
every throw of seeds ``--seed`` .. ``--seed + --throws - 1`` is played in closed loop (``run_episode``, the
task runner's episode, as ``snn task run`` plays it):
one JSON line per controller with the issue's five figures (``summary_json``), the details (counts,
accuracy, forced decisions, 90th percentile of the decision time, hits per throw-speed bin) and its CPU
figures; then one line for the environment alone (hovering, no controller): simulated seconds per CPU
second of one core (``time.process_time``, the stereo DVS simulation, USB model and physics included)
and its inverse, CPU seconds per simulated second, with the event rate (``--only env``: that line alone;
``--env-throws 0``: without it). Targets (issue 16): snn recall >= 90 % with precision >= 90 %, median decision
<= 15 ms, dodge success >= 90 % of would-be hits; environment >= 2x real time on one core.
``--out DIR`` also writes the two plots with both controllers overlaid, and ``episodes.json``.
Run: ``python benchmarks/bench_ball.py [--throws 200] [--seed 0] [--only snn,ekf,env] [--env-throws 40]
[--out DIR]``.
"""
from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from tasks.ball.evaluate import clean, details, run_episode  # noqa: E402
from tasks.ball.report import make_controller, plots_compare, summary_json, write_json  # noqa: E402
from tasks.envs.ball_dodge import BallDodgeEnv  # noqa: E402


def by_speed(recs):
    out = {}
    for lo in range(5, 30, 5):
        rs = [r for r in recs if lo <= r["speed"] < lo + 5 or (lo == 25 and r["speed"] == 30)]
        if rs:
            out[f"{lo}-{lo + 5}"] = {"throws": len(rs), "correct": sum((r["label"] == "hit") == r["would_hit"] for r in rs),
                                     "would_hit": sum(r["would_hit"] for r in rs),
                                     "dodged": sum(r["would_hit"] and not r["hit"] for r in rs)}
    return out


def env_speed(seeds, env):
    sim = cpu = events = 0
    for s in seeds:
        env.reset(seed=s)
        c0 = time.process_time()
        while True:
            _, _, term, trunc, info = env.step(np.zeros(3, np.float32))
            events += info["events"]
            if term or trunc:
                break
        cpu += time.process_time() - c0
        sim += env.t
    return {"case": "env", "throws": len(seeds), "sim_s": round(sim, 3), "cpu_s": round(cpu, 3),
            "sim_speed_x_realtime": round(sim / cpu, 3), "cpu_s_per_sim_s": round(cpu / sim, 3),
            "events_per_sim_s": round(events / sim)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--throws", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", default="snn,ekf")
    ap.add_argument("--env-throws", type=int, default=40, help="throws for the environment-speed line")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    seeds = list(range(args.seed, args.seed + args.throws))
    env = BallDodgeEnv()
    series = {}
    for name in [n for n in args.only.split(",") if n and n != "env"]:
        ctl = make_controller(name)
        run_episode(env, ctl, seeds[0])                        # JIT warm-up (numba caches)
        w0, c0 = time.perf_counter(), time.process_time()
        recs = [run_episode(env, ctl, s) for s in seeds]
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        series[name] = recs
        d = details(recs)
        line = {"case": name, **summary_json(recs), **clean({k: d[k] for k in ("would_hit", "predicted_hit",
                "accuracy_pct", "no_decision", "forced", "redirected", "false_alarm_hits", "decision_ms_p90")}),
                "by_speed": by_speed(recs), "sim_s": round(d["sim_s"], 3), "cpu_s": round(cpu, 2),
                "wall_s": round(wall, 2), "controller_cpu_pct_of_one_core": round(100 * (cpu - sum(
                    r["env_cpu_s"] for r in recs)) / d["sim_s"], 1), "loadavg": os.getloadavg()[0]}
        print(json.dumps(line), flush=True)
    if args.env_throws > 0:
        env_speed(seeds[:1], env)                              # JIT warm-up (numba caches)
        print(json.dumps({**env_speed(seeds[:args.env_throws], env), "loadavg": os.getloadavg()[0]}), flush=True)
    if args.out:
        plots_compare(series, args.out)
        write_json(os.path.join(args.out, "episodes.json"), {k: v for k, v in series.items()})


if __name__ == "__main__":
    main()
