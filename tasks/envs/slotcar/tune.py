"""Tune a slot-car driver's throttle profile and save it.

    python -m tasks.envs.slotcar.tune --controller classical --out tasks/envs/slotcar/data
    python -m tasks.envs.slotcar.tune --controller snn --method clone --out tasks/envs/slotcar/data

``--method evolve`` (the default): the thesis' evolutionary rule (``evolve``: stage 1 on the curvature
plan, stage 2 per segment). ``--method clone`` (spiking driver): its per-place read-out learned from the
tuned classical driver (``clone``), then validated on fresh seeds with the rule's crash rule
(``evolve.harden``). Writes ``classical_profile.json`` (or ``spiking_profile.json``) with the profile, the
tuning's settings and its history. The profiles shipped in ``data/`` were made this way (docs/tasks.md).
"""
from __future__ import annotations

import argparse
import json
import os
import time

import gymnasium

import tasks  # noqa: F401  (registers the environments)

from ..registry import make_controller
from .evolve import EvolutionParams, _apply, evolve, evolve_plan, harden, validate_plan


def tune(controller: str = "classical", trials: int = 40, seed: int = 0, harden_rounds: int = 6, plan_trials: int = 30,
         harden_episodes: int = 10, out_dir: str | None = None, progress: bool = True, start: str | None = None,
         env_kwargs: dict | None = None, log=print) -> dict:
    params = EvolutionParams()
    kw = dict(env_kwargs or {})
    env = gymnasium.make("mahowald/SlotCar-v0", laps=params.laps_per_trial, **kw)
    driver = make_controller("SlotCar-v0", controller, env, profile=start or "curvature")
    plan_trials = 0 if start else plan_trials
    t0 = time.time()
    knobs, hist1, hist_v = None, [], []
    env3 = gymnasium.make("mahowald/SlotCar-v0", laps=3, **kw)
    if plan_trials:          # stage 1: the rule on the curvature plan's two numbers, then a clean validation
        _, knobs, hist1 = evolve_plan(env, driver, trials=plan_trials, seed=seed, log=log)
        _, knobs, hist_v = validate_plan(env3, driver, knobs, rounds=harden_rounds, episodes=harden_episodes, log=log)
    base = driver.profile.copy()
    hist, hh = [], []
    if trials and not hist_v:   # started from a given profile: validate it the same way, for the comparison
        _, hist_v = harden(env3, driver, rounds=1, episodes=harden_episodes, params=params, log=log)
        _apply(driver, base)
    if trials:               # stage 2: the rule on every segment; kept only if it validates and is faster
        best, hist = evolve(env, driver, trials=trials, seed=seed, params=params, progress=progress, log=log)
        refined, hh = harden(env3, driver, rounds=1, episodes=harden_episodes, params=params, log=log)
        faster = hist_v and hh[-1]["mean_lap_s"] and hh[-1]["mean_lap_s"] < hist_v[-1]["mean_lap_s"]
        final = refined if not hh[-1]["crashes"] and faster else base
    else:
        final = base
    result = {"controller": controller, "trials": trials, "seed": seed, "evolution": params.__dict__,
              "plan": knobs, "plan_history": hist1, "validation": hist_v, "tuning_s": round(time.time() - t0, 1),
              "history": hist, "harden": hh, "stage2_kept": final is not base}
    if out_dir is not None:
        os.makedirs(out_dir, exist_ok=True)
        name = "classical" if controller == "classical" else "spiking"
        path = os.path.join(out_dir, f"{name}_profile.json")
        final.save(path, meta={k: v for k, v in result.items() if k not in ("history",)}, history=hist)
        result["path"] = path
    return result


def tune_clone(episodes: int = 3, seed: int = 500, brake_lead_steps: int = 2, throttle_margin_steps: int = 2,
               harden_rounds: int = 3, harden_episodes: int = 10, teacher_plan: tuple | None = (14.5, 0.905),
               out_dir: str | None = None, env_kwargs: dict | None = None, log=print) -> dict:
    """The spiking driver's read-out cloned from the classical driver, then validated (``harden``: brake
    before any crash found on fresh seeds). ``teacher_plan``: the teacher drives the stage-1 plan with these
    (a_lat, brake_frac) (the default: the faster plan the classical profile was first validated at, before
    its revalidation backed off; the clone's margins make it safe); None: its shipped profile."""
    from .clone import clone
    from .evolve import harden
    t0 = time.time()
    env = gymnasium.make("mahowald/SlotCar-v0", laps=3, **dict(env_kwargs or {}))
    teacher = make_controller("SlotCar-v0", "classical", env)
    if teacher_plan is not None:
        teacher.profile = teacher.profile_from_plan(env.unwrapped.car, *teacher_plan)
    student = make_controller("SlotCar-v0", "snn", env, profile="curvature")
    clone(env, teacher, student, episodes=episodes, seed=seed, brake_lead_steps=brake_lead_steps,
          throttle_margin_steps=throttle_margin_steps, log=log)
    final, hh = harden(env, student, rounds=harden_rounds, episodes=harden_episodes, log=log)
    result = {"controller": "snn", "method": "clone", "teacher": "classical",
              "teacher_plan": None if teacher_plan is None else {"a_lat": teacher_plan[0], "brake_frac": teacher_plan[1]},
              "teacher_episodes": episodes,
              "seed": seed, "brake_lead_steps": brake_lead_steps, "throttle_margin_steps": throttle_margin_steps,
              "harden": hh, "tuning_s": round(time.time() - t0, 1)}
    if out_dir is not None:
        os.makedirs(out_dir, exist_ok=True)
        path = os.path.join(out_dir, "spiking_profile.json")
        final.save(path, meta=result)
        result["path"] = path
    return result


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="classical", choices=["classical", "snn"])
    ap.add_argument("--trials", type=int, default=40, help="per-segment trials (stage 2)")
    ap.add_argument("--plan-trials", type=int, default=30, help="trials of the curvature plan's knobs (stage 1)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--start", default=None, help="a profile JSON to start from (default: from curvature)")
    ap.add_argument("--method", default="evolve", choices=["evolve", "clone"],
                    help="clone: the spiking driver's read-out learned from the classical driver")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "data"))
    a = ap.parse_args(argv)
    if a.method == "clone":
        if a.controller != "snn":
            ap.error("--method clone is for --controller snn")
        print(json.dumps(tune_clone(out_dir=a.out), indent=1))
        return
    r = tune(a.controller, a.trials, a.seed, out_dir=a.out, start=a.start, plan_trials=a.plan_trials)
    print(json.dumps({k: v for k, v in r.items() if k != "history"}, indent=1))


if __name__ == "__main__":
    main()
