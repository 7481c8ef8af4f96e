"""Sweep of the classical baseline's unstated parameters on BallDodge-v0 (JSON lines).

The thesis does not state its activity decay, number of directional activities, tracker radius or r_safe.
This script plays ``--throws`` seeded throws once with the quadrotor hovering (the controllers hover until
they decide, and the environment is deterministic, so a replay of these observations gives exactly the
decisions a closed-loop run makes), then replays them through ``EKFDodger`` with one parameter changed at a
time around the defaults (``tasks.ball.tracker.TrackerParams``, ``tasks.ball.ekf.EKFParams``):

- ``activity_tau`` (activity decay of the clusters, s), ``n_directions`` (directional activities; a ball
  needs 5/8 of them, scaled), ``tracker_radius`` (px);
- ``r_safe`` (decision radius, m; the hit radius is 0.31 m), ``k_sigma`` (how many spreads of the
  predicted crossing must lie inside r_safe for a hit), ``k_miss`` (outside it, for a miss);
- the spiking tracker's controller (``snn``) on the same throws, for reference.

Each line: the changed parameter and value, ``hit_prediction_recall_pct``, ``hit_prediction_precision_pct``,
``median_decision_ms``, ``accuracy_pct`` and the 90th percentile of the decision time. (Dodge success needs
the closed loop: ``benchmarks/bench_ball.py``.) Run: ``python benchmarks/sweep_ball_ekf.py [--throws 100]
[--seed 1000] [--cache DIR]`` (``--cache`` keeps the recorded throws between runs).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import pickle

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from tasks.ball.controllers import EKFDodger  # noqa: E402
from tasks.ball.evaluate import clean  # noqa: E402
from tasks.envs.ball_dodge import BallDodgeEnv, events_from_obs  # noqa: E402

SWEEP = {
    "tracker": {"activity_tau": [2e-3, 5e-3, 10e-3, 20e-3], "n_directions": [4, 8, 16],
                "tracker_radius": [4.0, 6.0, 10.0]},
    "ekf": {"r_safe": [0.26, 0.31, 0.36], "k_sigma": [0.5, 1.0, 1.5], "k_miss": [0.5, 1.0, 2.0]},
}


def record(env, seeds):
    """Hovering episodes: per step both cameras' events and the odometry, with the throw's truth."""
    out = []
    for s in seeds:
        obs, info = env.reset(seed=s)
        steps = []
        while True:
            obs, _, term, trunc, info = env.step(np.zeros(3, np.float32))
            steps.append((events_from_obs(obs["left"]), events_from_obs(obs["right"]), obs["odometry"].copy()))
            if term or trunc:
                break
        out.append({"seed": s, "would_hit": env.throw.would_hit, "first": info["first_ball_event_t"],
                    "speed": env.throw.speed, "steps": steps})
    return out


def recorded(env, seeds, cache=None):
    """``record(env, seeds)``, kept in (and read back from) ``cache/throws_<first>_<n>.pkl`` when a cache
    folder is given."""
    path = os.path.join(cache, f"throws_{seeds[0]}_{len(seeds)}.pkl") if cache and seeds else None
    if path and os.path.exists(path):
        with open(path, "rb") as f:
            return pickle.load(f)
    recs = record(env, seeds)
    if path:
        os.makedirs(cache, exist_ok=True)
        with open(path + ".partial", "wb") as f:
            pickle.dump(recs, f)
        os.replace(path + ".partial", path)
    return recs


def replay(env, ctl, recs):
    """The decisions of ``ctl`` on recorded throws: [(would_hit, label, decision_ms)], as ``Dodger.observe``
    makes them in the loop (a miss stands until a hit; the replay stops at a hit, which is final)."""
    out = []
    for r in recs:
        ctl.reset(env)
        for k, (evl, evr, odo) in enumerate(r["steps"], start=1):
            ctl.observe(evl, evr, np.asarray(odo, np.float64), k * env.dt)
            if ctl.decision is not None and ctl.decision["label"] == "hit":
                break
        d = ctl.decision
        ms = (d["t"] - r["first"]) * 1e3 if d is not None and r["first"] >= 0 else None
        out.append((r["would_hit"], d and d["label"], ms))
    return out


def score(dec) -> dict:
    would = np.array([w for w, _, _ in dec])
    pred = np.array([lab == "hit" for _, lab, _ in dec])
    lat = np.array([m for _, _, m in dec if m is not None], float)
    tp = int((would & pred).sum())
    return clean({"hit_prediction_recall_pct": 100.0 * tp / max(would.sum(), 1),
                  "hit_prediction_precision_pct": 100.0 * tp / pred.sum() if pred.sum() else math.nan,
                  "median_decision_ms": float(np.median(lat)) if len(lat) else math.nan,
                  "decision_ms_p90": float(np.percentile(lat, 90)) if len(lat) else math.nan,
                  "accuracy_pct": 100.0 * float(np.mean(would == pred)), "throws": len(dec)})


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--throws", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--cache", default=None, help="folder to keep the recorded throws in")
    ap.add_argument("--no-snn", action="store_true")
    args = ap.parse_args(argv)
    env = BallDodgeEnv()
    seeds = list(range(args.seed, args.seed + args.throws))
    recs = recorded(env, seeds, args.cache)
    print(json.dumps({"case": "ekf", "param": "defaults", **score(replay(env, EKFDodger(env), recs))}), flush=True)
    for group, params in SWEEP.items():
        for name, values in params.items():
            for v in values:
                kw = {name: v}
                if name == "n_directions":
                    kw["min_directions"] = int(math.ceil(v * 5 / 8))
                ctl = EKFDodger(env, tracker=kw) if group == "tracker" else EKFDodger(env, ekf=kw)
                print(json.dumps({"case": "ekf", "param": name, "value": v, **score(replay(env, ctl, recs))}),
                      flush=True)
    if not args.no_snn:
        from tasks.ball.spiking import SNNDodger
        print(json.dumps({"case": "snn", "param": "defaults", **score(replay(env, SNNDodger(env), recs))}), flush=True)


if __name__ == "__main__":
    main()
