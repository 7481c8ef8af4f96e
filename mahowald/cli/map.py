"""``snn map``: map a network onto a neuromorphic target, simulate it core by core, write the artifacts.

    snn map corners --target spinnaker1 --out out/ [--input shapes] [--duration 10ms] [--json]
    snn map net.h5 --target truenorth --out out/
    snn map net.nir --dt 1ms --target my_board.toml --out out/

A thin layer over ``hw.mapping.map_network``, ``hw.sim.compare``, ``hw.sim.estimates`` and
``hw.mapping.artifacts``.
"""
from __future__ import annotations

import json
import os
import sys

import numpy as np

from . import CLIError
from ._args import add_seed, duration, positive_duration

MODELS = ("corners",)


def register(sub):
    from hw.mapping.partition import METHODS
    from hw.targets import TARGETS
    p = sub.add_parser("map", help="map a network onto a neuromorphic chip: fit, place, route, simulate, report")
    p.add_argument("model", help="a network file (.h5 from snn.save, .nir) or a built-in model: " + ", ".join(MODELS))
    p.add_argument("--target", required=True, help="one of " + ", ".join(TARGETS) + ", or a .toml / .json target file")
    p.add_argument("--out", required=True, help="output folder for mapping.json, quantised.nir, report.md, PNGs")
    p.add_argument("--input", default=None, help="an event file or scene name to measure rates and simulate "
                                                "(default: the 'shapes' scene; rendered at the input's size "
                                                "unless --origin crops it from 240 x 180)")
    p.add_argument("--duration", type=positive_duration, default=None,
                   help="input time to simulate (s; 10ms, 250us)")
    p.add_argument("--start", type=duration, default=None, help="input time to start from (s, from the source's "
                                                              "first event; default: the window's first event)")
    p.add_argument("--dt", type=positive_duration, default=None,
                   help="time step of a .nir file or of the built-in corners model (s; 1ms, 100us; corners: 100us)")
    p.add_argument("--origin", default=None, help="x,y of the input window's top-left pixel in the event source "
                                                   "(default: centred)")
    p.add_argument("--width", type=int, default=12, help="built-in corners model: sensor width (px)")
    p.add_argument("--height", type=int, default=12, help="built-in corners model: sensor height (px)")
    p.add_argument("--neurons-per-core", type=int, default=None, help="neurons per core (default: the target's)")
    p.add_argument("--partition", default="auto", choices=METHODS)
    p.add_argument("--placement", default="hilbert", choices=("hilbert", "sequential", "random"))
    p.add_argument("--rounding", default="nearest", choices=("nearest", "floor", "stochastic"))
    p.add_argument("--no-sim", action="store_true", help="skip the core-level simulation")
    add_seed(p, "the input scene's event noise and stochastic rounding")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=cmd_map)


def load_model(spec: str, dt=None, width=12, height=12):
    import snn
    if spec == "corners":
        from tasks.corners.spiking import SpikingParams, build_network
        if width < 9 or height < 9:
            raise CLIError("the corner detector needs at least 9 x 9 pixels (its circles reach 4 px)")
        return build_network(width, height, SpikingParams(dt=dt or 1e-4))
    if not os.path.exists(spec):
        raise CLIError(f"{spec}: no such file or built-in model ({', '.join(MODELS)})")
    if spec.endswith(".nir"):
        import nir
        try:
            graph = nir.read(spec)
        except Exception as e:  # noqa: BLE001 - the NIR reader raises many kinds
            raise CLIError(f"{spec}: not a readable NIR file ({e})") from None
        if dt is None:
            raise CLIError(f"{spec}: a NIR file has no time step; give --dt")
        return snn.from_nir(graph, dt=dt)
    try:
        net = snn.load(spec)
    except (OSError, KeyError, ValueError) as e:
        raise CLIError(f"{spec}: not a network saved with snn.save ({e})") from None
    if dt is not None:
        net.dt = dt
    if net.dt is None:
        raise CLIError(f"{spec}: the network has no time step; give --dt")
    return net


def input_raster(net, spec, duration_s, seed=0, origin=None, start=None):
    """A raster [T, *input_shape] for the network: events of a file / scene cropped to the input, or
    Poisson counts for non-image inputs."""
    shape = tuple(net.input_shape)
    dt = net.dt
    n_steps = max(1, int(round((duration_s or 100 * dt) / dt)))
    if len(shape) == 3 and shape[0] in (1, 2):
        import encoders
        from encoders import scenes
        from snn.bridge import to_input
        name = spec or "shapes"
        if os.path.exists(name):
            rec = encoders.read(name)
        elif name in scenes.list_scenes():
            size = {} if origin else {"width": max(shape[2], 16), "height": max(shape[1], 16)}  # small: fast
            rec = scenes.get(name, duration=max(0.2, n_steps * dt + (start or 0) + 0.05), **size).events(seed=seed).read()
        else:
            raise CLIError(f"{name}: no such event file or scene")
        ev = rec.events
        if not len(ev):
            raise CLIError(f"{name}: no events")
        W, H = encoders.sensor_size(rec)
        h, w = shape[1], shape[2]
        if origin:
            try:
                x0, y0 = (int(v) for v in str(origin).split(","))
            except ValueError:
                raise CLIError(f"--origin must be X,Y in pixels, got {origin!r}") from None
        else:
            x0, y0 = max(0, (W - w) // 2), max(0, (H - h) // 2)
        sel = (ev["x"] >= x0) & (ev["x"] < x0 + w) & (ev["y"] >= y0) & (ev["y"] < y0 + h)
        e = ev[sel].copy()
        if not len(e):
            raise CLIError(f"{name}: no events in the {w}x{h} window at ({x0}, {y0})")
        e["x"] -= x0
        e["y"] -= y0
        # start where the window becomes busy, or at --start after the source's first event
        t0 = int(e["t"][0]) if start is None else int(ev["t"][0]) + int(round(start * 1e6))
        r = to_input(e, shape, dt=dt, t0=t0, n_steps=n_steps).values
        if shape[0] == 1:
            r = r.reshape(n_steps, *shape)
        return r, f"{name}: {int(sel.sum())} events in a {w}x{h} window at ({x0}, {y0}), {n_steps} steps of {dt:g} s"
    rng = np.random.default_rng(seed)
    return (rng.random((n_steps,) + shape) < 0.05).astype(np.float32), f"Poisson input, p = 0.05 per step, {n_steps} steps"


def cmd_map(args):
    from hw.mapping import map_network
    from hw.mapping.artifacts import summary_json, write_artifacts
    from hw.sim.estimates import counts_from_rates, estimate
    from hw.targets import get_target

    target = get_target(args.target)
    net = load_model(args.model, args.dt, args.width, args.height)
    raster, what = input_raster(net, args.input, args.duration, args.seed, args.origin, args.start)
    verbose = sys.stderr.isatty() and not args.json
    if verbose:
        print(f"mapping {args.model} onto {target.name} ({what})", file=sys.stderr)
    mapping = map_network(net, target, input=raster, neurons_per_core=args.neurons_per_core,
                          partition_method=args.partition, placement=args.placement, rounding=args.rounding,
                          seed=args.seed)
    comparison = None
    if not args.no_sim and target.family in ("spinnaker", "truenorth"):
        from hw.sim.compare import compare
        if verbose:
            print(f"simulating {mapping.n_cores} cores for {raster.shape[0]} steps", file=sys.stderr)
        comparison = compare(mapping, raster)
        counts = comparison["hw"].counts
    else:
        counts = counts_from_rates(mapping, raster.shape[0])
    est = estimate(mapping, counts, raster.shape[0])
    write_artifacts(mapping, args.out, comparison, est)
    summary = summary_json(mapping, comparison, est)
    if args.json:
        print(json.dumps(summary))
    else:
        for k, v in summary.items():
            print(f"{k:22s} {v}")
        print(f"{'report':22s} {os.path.join(args.out, 'report.md')}")
    return 0
