"""``snn task list|run|eval``: the closed-loop environments (``tasks.envs``) and their controllers.

    snn task list
    snn task run SlotCar-v0 --controller classical --episodes 2 --seed 0 --out runs/slotcar
    snn task eval SlotCar-v0 --controller snn --episodes 20 --json
    snn task eval SlotCar-v0 --controller classical --against human --json   # + win_pct

``run`` writes ``DIR/episode.mp4`` (the first episode: world and events side by side), PNG plots (the
task's report: speed profile, lap times, lateral error, ...) and ``DIR/summary.json``. ``eval`` prints the
evaluation's figures (``--json``: ``env``, ``controller``, ``episodes``, ``success_pct``, the task's metric
(``mean_lap_s`` or ``mean_abs_lateral_error``), ``control_hz``, ``cpu_pct_of_one_core``,
``sim_speed_x_realtime``; with ``--against C`` also ``win_pct``, the races won against controller ``C``).
"""
from __future__ import annotations

import json
import os
import sys

from . import CLIError
from ._args import duration, key_values


def _positive_fps(text: str) -> float:
    import argparse
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be > 0 frames per second, got {text}")
    return v


def register(sub):
    p = sub.add_parser("task", help="closed-loop tasks: gymnasium environments seen through the DVS simulator",
                       description="List, run and evaluate the closed-loop environments and their controllers.")
    tsub = p.add_subparsers(dest="task_command", metavar="SUBCOMMAND")
    tsub.required = True

    q = tsub.add_parser("list", help="list the environments and their controllers")
    q.add_argument("--json", action="store_true", help="print JSON")
    q.set_defaults(func=cmd_list)

    for name, fn, helptext in (("run", cmd_run, "run episodes; write an MP4, PNG plots and a JSON summary"),
                               ("eval", cmd_eval, "evaluate a controller over seeded episodes")):
        q = tsub.add_parser(name, help=helptext)
        q.add_argument("env", help="environment, e.g. SlotCar-v0 or mahowald/SlotCar-v0 (see snn task list)")
        q.add_argument("--controller", default="classical", help="controller name (see snn task list)")
        q.add_argument("--episodes", type=int, default=1 if name == "run" else 20, help="episodes (seeds S, S+1, ...)")
        q.add_argument("--seed", type=int, default=0, help="seed of the first episode (default 0)")
        q.add_argument("--env-arg", action="append", default=[], metavar="KEY=VALUE",
                       help="environment parameter (JSON value), repeatable, e.g. --env-arg laps=2")
        q.add_argument("--controller-arg", action="append", default=[], metavar="KEY=VALUE",
                       help="controller parameter (JSON value), repeatable")
        q.add_argument("--latency", type=duration, default=None, metavar="DURATION",
                       help="the sensor's latency (seconds, or 3ms / 250us; default: the preset's)")
        q.add_argument("--no-progress", action="store_true", help="no progress bar")
        if name == "run":
            q.add_argument("--out", required=True, help="output folder")
            q.add_argument("--no-video", action="store_true", help="do not write the MP4")
            q.add_argument("--fps", type=_positive_fps, default=50.0, help="video frames per simulated second")
        else:
            q.add_argument("--json", action="store_true", help="print one JSON object")
            q.add_argument("--against", default=None, metavar="CONTROLLER",
                           help="also race CONTROLLER on the same seeds and report win_pct")
        q.set_defaults(func=fn)


def _env_kwargs(args) -> dict:
    kw = key_values(args.env_arg, "--env-arg")
    if args.latency is not None:
        kw["latency"] = args.latency
    return kw


def _spec(args):
    from tasks.envs import get_task
    try:
        spec = get_task(args.env)
    except KeyError as e:
        raise CLIError(e.args[0]) from None
    if args.controller not in spec.controllers:
        raise CLIError(f"{spec.name} has no controller {args.controller!r} (known: {', '.join(spec.controllers)})")
    if args.episodes < 1:
        raise CLIError("--episodes must be at least 1")
    return spec


def cmd_list(args):
    from tasks.envs import tasks
    rows = [{"env": s.name, "id": s.env_id, "controllers": list(s.controllers), "metric": s.metric,
             "description": s.description} for s in tasks().values()]
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    for r in rows:
        print(f"{r['env']:16s} {r['description']}")
        print(f"{'':16s} controllers: {', '.join(r['controllers'])}; gymnasium id {r['id']}")
    return 0


def _evaluate(spec, controller, args, records=None, video=None):
    from tasks.envs.runner import evaluate
    try:
        return evaluate(spec.name, controller, episodes=args.episodes, seed=args.seed,
                        env_kwargs=_env_kwargs(args),
                        controller_options=key_values(args.controller_arg, "--controller-arg"),
                        progress=not args.no_progress and sys.stderr.isatty(), records=records, first_video=video,
                        fps=getattr(args, "fps", 50.0))
    except TypeError as e:
        raise CLIError(f"bad parameter: {e}") from None


def cmd_eval(args):
    spec = _spec(args)
    records = []
    out = _evaluate(spec, args.controller, args, records)
    extra = out.pop("extra")
    if args.against is not None:
        if args.against not in spec.controllers:
            raise CLIError(f"{spec.name} has no controller {args.against!r} to race against")
        from tasks.envs.registry import load
        try:
            races = load(spec.report + ":races")
        except AttributeError:
            raise CLIError(f"{spec.name}'s report has no races") from None
        other = []
        opp = _evaluate(spec, args.against, _no_ctl_args(args), other)
        r = races(records, other)
        out["win_pct"] = r["win_pct"]
        extra["against"] = {"controller": args.against, **r, spec.metric: opp[spec.metric],
                            "success_pct": opp["success_pct"]}
    if args.json:
        print(json.dumps(out))
        return 0
    for k, v in out.items():
        print(f"{k:22s} {v}")
    for k, v in extra.items():
        if not isinstance(v, list):
            print(f"{k:22s} {v}")
    return 0


def _no_ctl_args(args):
    import copy
    a = copy.copy(args)
    a.controller_arg = []
    return a


def cmd_run(args):
    spec = _spec(args)
    os.makedirs(args.out, exist_ok=True)
    records = []
    video = None if args.no_video else os.path.join(args.out, "episode.mp4")
    out = _evaluate(spec, args.controller, args, records, video)
    from tasks.envs.registry import load
    import gymnasium
    env = gymnasium.make(spec.env_id, **_env_kwargs(args))
    if records:
        env.reset(seed=records[0].seed)        # the plots draw the first episode's world
    pngs = load(spec.report + ":plots")(records, env, args.out, label=args.controller)
    env.close()
    episodes = [{"seed": r.seed, "steps": r.n_steps, "sim_s": round(r.sim_s, 4), "terminated": r.terminated,
                 "truncated": r.truncated, "return": round(float(r.rewards.sum()), 5),
                 "final_info": {k: v for k, v in r.final_info.items()
                                if isinstance(v, (bool, int, float, str, list))}} for r in records]
    files = ([video] if video else []) + pngs
    summary = {**{k: v for k, v in out.items() if k != "extra"}, "summary": out["extra"], "episodes": episodes,
               "files": [os.path.basename(f) for f in files]}
    path = os.path.join(args.out, "summary.json")
    from encoders import _atomic
    with _atomic.atomic_output(path) as tmp, open(tmp, "w") as f:
        json.dump(summary, f, indent=1, default=float)
    metric = out.get(spec.metric)
    print(f"{spec.name} {args.controller}: {args.episodes} episode(s), success {out['success_pct']} %, "
          f"{spec.metric} {metric}, controller {out['cpu_pct_of_one_core']} % of a core at {out['control_hz']} Hz, "
          f"env {out['sim_speed_x_realtime']}x real time")
    print(f"wrote {', '.join(files + [path])}")
    return 0
