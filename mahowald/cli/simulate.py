"""``snn simulate``: synthetic scenes -> events (+ ground truth beside them)."""
from __future__ import annotations


from . import CLIError
from ._args import add_seed, key_values, positive_duration, seconds_to_us


def register(subparsers):
    p = subparsers.add_parser("simulate", help="simulate a synthetic scene with a DVS model, writing events and truth",
                              description="Simulate SCENE and write its events to OUT (any writable event "
                                          "format) and the ground truth to OUT-stem.truth.npz / .truth.json.")
    p.add_argument("scene", nargs="?", help="scene name (see --list)")
    p.add_argument("out", nargs="?", help="output event file, e.g. shapes.npy")
    p.add_argument("--list", action="store_true", help="list the scenes and exit")
    p.add_argument("--duration", type=positive_duration, metavar="TIME",
                   help="time to simulate, in seconds (suffixes ms, us; default: the scene's)")
    add_seed(p, "the sensor's mismatch and noise")
    p.add_argument("--scene-seed", type=int, default=0, help="seed of the scene's layout / texture (default 0)")
    p.add_argument("--sensor", default="ideal", help="sensor preset: ideal, dvs128, davis240, davis346 "
                                                    "(a preset's resolution sets the scene's)")
    p.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                   help="scene parameter (JSON value), repeatable, e.g. --param speed=120")
    p.add_argument("--chunk", type=positive_duration, default=0.01, metavar="TIME",
                   help="simulation chunk length in seconds (default 10ms)")
    p.add_argument("--truth-rate", type=float, default=1000.0, help="truth sampling rate (Hz)")
    p.add_argument("--format", metavar="NAME", help="force the output writer by name (default: from OUT's extension)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _params(items):
    return key_values(items, "--param")


def run(args):
    from encoders import scenes
    from encoders.scenes.truthfile import simulate_to_file
    from encoders.simulator import get_sensor
    if args.list:
        for name, desc in scenes.list_scenes().items():
            print(f"{name:20s} {desc}")
        return 0
    if not args.scene or not args.out:
        raise CLIError("give SCENE and OUT (or --list)")
    try:
        sensor = get_sensor(args.sensor)
    except ValueError as e:
        raise CLIError(str(e)) from None
    params = _params(args.param)
    if sensor.width is not None:
        params.setdefault("width", sensor.width)
        params.setdefault("height", sensor.height)
    if args.duration is not None:
        params["duration"] = args.duration
    params.setdefault("seed", args.scene_seed)
    try:
        scene = scenes.get(args.scene, **params)
    except KeyError as e:
        raise CLIError(e.args[0]) from None
    except TypeError as e:
        raise CLIError(f"bad parameter for scene {args.scene}: {e}") from None
    rep = simulate_to_file(scene, args.out, seed=args.seed, sensor=sensor, chunk_us=seconds_to_us(args.chunk),
                           truth_rate_hz=args.truth_rate, progress=not args.no_progress, format=args.format)
    sim = rep["simulator"]
    print(f"{rep['events']} events ({sim.get('signal', 0)} signal, {sim.get('shot_noise', 0)} shot noise, "
          f"{sim.get('hot_pixel', 0)} hot pixel, {sim.get('bus_dropped', 0)} dropped by the bus) "
          f"from {sim.get('samples', 0)} samples -> {rep['path']}; truth -> {rep['truth']}")
    return 0
