"""Why BallDodge-v0 dodges fail: each would-be hit that a controller does not dodge, with its cause (JSON lines).

The throws of ``--seed`` .. ``--seed + --throws - 1`` are recorded once with the quadrotor hovering
(``sweep_ball_ekf.record``; the controllers hover until they decide a hit, so their decisions are those of
the closed loop) and replayed through each controller (``Dodger.observe``) up to the hit and through its
``redirect_window``. The dodge is then flown from the decision in the physics alone (``tasks.ball.quadrotor``,
as ``Dodger.act`` commands it, 8 collision checks per 1 ms step as the env), which gives the miss distance
(``benchmarks/bench_ball.py`` measures the closed loop itself; the two agree on seeds 0-199). For every
would-be hit the line also gives the *latest* decision time (ms after the ball's first event) from which
the best of the three dodges still clears the hit radius, found by bisection: a decision after it is late;
a throw whose latest time is about 0 cannot be dodged by this quadrotor from hover.

Each failed throw's line: ``seed``, ``speed`` (m/s), ``distance`` (m), ``flight_ms`` (from the first ball
event to the quadrotor's plane), ``latest_ms``, the decision (``label``, ``decision_ms``, ``forced``,
``dodge``, ``turned_to``), ``miss_m`` (of the dodge flown) and ``miss_by_dodge_m`` (left, right, up from
the decision), and ``cause``: ``quadrotor too slow`` (latest < 3 ms), ``no hit predicted``, ``late decision``
or ``wrong direction`` (another dodge from the same time would have cleared). Last, one summary line per
controller. Run: ``python benchmarks/ball_failures.py [--throws 200] [--seed 0] [--only snn,ekf]
[--cache DIR]``.
"""
from __future__ import annotations

import argparse
import json
import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from sweep_ball_ekf import recorded  # noqa: E402
from tasks.ball.quadrotor import QuadState, advance, dodge_command, positions, thrust_command  # noqa: E402
from tasks.ball.report import make_controller  # noqa: E402
from tasks.envs.ball_dodge import BallDodgeEnv  # noqa: E402

HIT_CHECKS = 8


def fly(env, throw, schedule, t_end: float) -> float:
    """Closest approach (m) of the ball to the quadrotor flying ``schedule`` [(t_from, dodge)] from hover."""
    quad, dt = env.quad, env.dt
    s = QuadState.hover(quad.gravity)
    hs = np.linspace(0.0, dt, HIT_CHECKS + 1)
    closest = np.inf
    for i in range(int(round(t_end / dt)) + 1):
        t = i * dt
        k = 0
        for t_from, dodge in schedule:
            if t >= t_from - 1e-9:
                k = dodge
        a = np.clip(dodge_command(quad, s, k), -quad.max_command, quad.max_command) if k else np.zeros(3)
        cmd = thrust_command(quad, a)
        closest = min(closest, float(np.sqrt(((throw.position(t + hs) - positions(quad, s, cmd, hs)) ** 2)
                                             .sum(1)).min()))
        s = advance(quad, s, cmd, dt)
    return closest


def latest_decision(env, throw) -> float | None:
    """The latest decision time (s) from which one of the dodges clears the hit radius (None: none does)."""
    t_end = throw.t_plane + 0.05
    ok = (lambda i: max(fly(env, throw, [(i * env.dt, k)], t_end) for k in (1, 2, 3)) >= throw.r_hit)
    lo, hi = 0, int(throw.t_plane / env.dt)
    if not ok(lo):
        return None
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo * env.dt


def replay(env, ctl, rec):
    """The decision of ``ctl`` on a recorded throw and the dodges flown [(t_from, dodge)]."""
    ctl.reset(env)
    window = getattr(getattr(ctl, "ekf_params", None), "redirect_window", 0.0)
    schedule = []
    for k, (evl, evr, odo) in enumerate(rec["steps"], start=1):
        t = k * env.dt
        ctl.observe(evl, evr, np.asarray(odo, np.float64), t)
        d = ctl.decision
        if d is not None and d["label"] == "hit":
            if not schedule or schedule[-1][1] != d["dodge"]:
                schedule.append((d["t"] if not schedule else t, d["dodge"]))
            if t > d["t"] + window + 1.5 * env.dt:
                break
    return ctl.decision, schedule


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--throws", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", default="snn,ekf")
    ap.add_argument("--cache", default=None, help="folder to keep the recorded throws in")
    args = ap.parse_args(argv)
    env = BallDodgeEnv()
    seeds = list(range(args.seed, args.seed + args.throws))
    recs = recorded(env, seeds, args.cache)
    throws, latest = {}, {}
    for r in recs:
        env.reset(seed=r["seed"])
        throws[r["seed"]] = env.throw
    for name in args.only.split(","):
        ctl = make_controller(name)
        causes, dodged, would = {}, 0, 0
        for r in recs:
            th = throws[r["seed"]]
            if not th.would_hit:
                continue
            would += 1
            d, schedule = replay(env, ctl, r)
            t_end = th.t_plane + 0.05
            miss = fly(env, th, schedule, t_end) if schedule else th.closest
            if miss >= th.r_hit:
                dodged += 1
                continue
            if r["seed"] not in latest:
                latest[r["seed"]] = latest_decision(env, th)
            t_late = latest[r["seed"]]
            late_ms = None if t_late is None else round((t_late - r["first"]) * 1e3, 1)
            line = {"case": name, "seed": r["seed"], "speed": round(th.speed, 1), "distance": round(th.distance, 2),
                    "flight_ms": round((th.t_plane - r["first"]) * 1e3, 1), "latest_ms": late_ms,
                    "label": d and d["label"], "decision_ms": d and round((d["t"] - r["first"]) * 1e3, 1),
                    "forced": d and d["forced"], "dodge": schedule[0][1] if schedule else 0,
                    "turned_to": schedule[-1][1] if len(schedule) > 1 else None, "miss_m": round(miss, 3)}
            if schedule:
                line["miss_by_dodge_m"] = [round(fly(env, th, [(schedule[0][0], k)], t_end), 3) for k in (1, 2, 3)]
            if late_ms is None or late_ms < 3.0:
                cause = "quadrotor too slow"
            elif not schedule:
                cause = "no hit predicted"
            elif schedule[0][0] > t_late + 1e-9:
                cause = "late decision"
            else:
                cause = "wrong direction"
            line["cause"] = cause
            causes[cause] = causes.get(cause, 0) + 1
            print(json.dumps(line), flush=True)
        print(json.dumps({"case": name, "summary": True, "would_hit": would, "dodged": dodged,
                          "dodge_success_pct": round(100.0 * dodged / max(would, 1), 1), "failures": causes}),
              flush=True)


if __name__ == "__main__":
    main()
