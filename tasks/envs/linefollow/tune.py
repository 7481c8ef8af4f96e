"""Tune the line followers' PD gains on seeded training lines (seeds 1000 + k, not the evaluation's 0-19).

    python -m tasks.envs.linefollow.tune --controller classical --episodes 5

A grid over ``kp`` x ``kd``; the score is the mean absolute lateral error, an episode that leaves the lane
counting as the lane's half width for the rest of the course. Prints one JSON line per setting and the best.
"""
from __future__ import annotations

import argparse
import itertools
import json

import gymnasium
import numpy as np

import tasks  # noqa: F401

from ..registry import make_controller
from ..runner import run_episode


def score(controller: str, kp: float, kd: float, episodes: int = 5, length_m: float = 8.0) -> dict:
    env = gymnasium.make("mahowald/LineFollow-v0", line={"length_m": length_m})
    ctl = make_controller("LineFollow-v0", controller, env, kp=kp, kd=kd)
    errs, done = [], 0
    for k in range(episodes):
        rec = run_episode(env, ctl, seed=1000 + k)
        e = np.abs(rec.steps["lateral_error"])
        if not rec.final_info["finished"]:
            missing = int((1 - rec.final_info["progress"]) * env.unwrapped.course_m / env.unwrapped.speed
                          / env.unwrapped.dt)
            e = np.concatenate([e, np.full(missing, env.unwrapped.lane)])
        done += int(rec.final_info["finished"])
        errs.append(e)
    return {"controller": controller, "kp": kp, "kd": kd, "finished": done, "episodes": episodes,
            "score_m": round(float(np.concatenate(errs).mean()), 5)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="classical", choices=["classical", "snn"])
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--kp", default="1.5,2.5,4,6")
    ap.add_argument("--kd", default="0.05,0.1,0.2")
    a = ap.parse_args(argv)
    rows = []
    for kp, kd in itertools.product([float(x) for x in a.kp.split(",")], [float(x) for x in a.kd.split(",")]):
        rows.append(score(a.controller, kp, kd, a.episodes))
        print(json.dumps(rows[-1]), flush=True)
    best = min(rows, key=lambda r: (-r["finished"], r["score_m"]))
    print(json.dumps({"best": best}))


if __name__ == "__main__":
    main()
