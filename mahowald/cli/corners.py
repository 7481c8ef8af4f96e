"""``snn corners`` (write the corner-event stream of a file or scene) and ``snn corners-eval`` (compare
the corner detectors: reduction, feature tracks, precision / recall against exact corners, speed)."""
from __future__ import annotations

import json
import math
import os

from tqdm import tqdm

import encoders
from tasks import corners as C

from . import CLIError
from ._args import add_format, add_seed, duration, positive_duration


def register(sub):
    p = sub.add_parser("corners", help="detect corner events in an event file or scene and write them",
                       description="Detect corner events in an event file or a simulated scene with one "
                                   "detector and write them (or just count them).")
    p.add_argument("input", help="an event file, or a scene name (see `snn simulate --list`)")
    p.add_argument("--detector", default="snn", choices=list(C.DETECTORS),
                   help="the detector (default snn: the spiking network)")
    p.add_argument("--out", default=None, help="write the corner events here (format from the extension)")
    _common(p)
    p.set_defaults(func=cmd_corners)

    p = sub.add_parser("corners-eval", help="compare corner detectors on an event file or scene",
                       description="Compare corner detectors on one input: event-rate reduction, feature-track "
                                   "share, precision / recall against exact corners (scenes), speed.")
    p.add_argument("input", help="an event file, or a scene name (with exact corners: precision / recall)")
    p.add_argument("--detector", "--detectors", dest="detectors", default=",".join(C.DETECTORS),
                   metavar="NAMES", help=f"comma-separated detectors (default: all of {', '.join(C.DETECTORS)})")
    p.add_argument("--repeats", type=int, default=3, help="timing repeats per detector (the median is reported)")
    p.add_argument("--json", action="store_true", help="print a JSON list of rows instead of the table")
    _common(p)
    p.set_defaults(func=cmd_eval)


def _common(p):
    add_format(p)
    p.add_argument("--width", type=int, default=None, help="sensor width when the file does not say")
    p.add_argument("--height", type=int, default=None, help="sensor height when the file does not say")
    add_seed(p, "a scene's event noise")
    p.add_argument("--duration", type=positive_duration, default=None, metavar="TIME",
                   help="scene: duration in seconds (suffixes ms, us)")
    p.add_argument("--dt", type=duration, default=None, metavar="TIME",
                   help="snn: the network's time grid in seconds, e.g. 250us (events of one step count as "
                        "equally new)")
    p.add_argument("--slack", type=int, default=None,
                   help="snn: out-of-order (arc, rest) pixel pairs an arc may have (0 = eFAST's rule)")


def _snn_params(args) -> dict:
    params = {}
    if args.dt is not None:
        params["dt"] = args.dt
    if args.slack is not None:
        params["slack"] = args.slack
    return params


def _scene_params(args) -> dict:
    return {} if args.duration is None else {"duration": args.duration}


def _is_scene(name) -> bool:
    from encoders import scenes
    return not os.path.exists(name) and name in scenes.list_scenes()


def cmd_corners(args):
    params = _snn_params(args) if args.detector == "snn" else {}
    if _is_scene(args.input):
        from encoders import scenes
        scene = scenes.get(args.input, **_scene_params(args))
        stream = scene.events(seed=args.seed)
    else:
        if not os.path.exists(args.input):
            raise CLIError(f"{args.input}: no such file or scene")
        stream = encoders.open(args.input, args.format, chunk_events=1 << 18)
    width, height = args.width or stream.width, args.height or stream.height
    if width is None or height is None:  # headerless format: the sensor is at least as big as its events
        rec = stream.read()
        if not len(rec):
            raise CLIError(f"{args.input}: no events and no sensor size; give --width and --height")
        width, height = encoders.sensor_size(rec, width, height)
        stream = encoders.EventStream.from_recording(rec, chunk_events=1 << 18)
    det = C.make_detector(args.detector, width, height, **params)
    bar = tqdm(unit="ev", unit_scale=True, disable=None, desc=f"corners ({args.detector})")

    def corner_chunks():
        for chunk in stream:
            bar.update(len(chunk))
            yield det.corners(chunk)

    try:
        if args.out:
            report = encoders.write(args.out, corner_chunks(), width=width, height=height,
                                    meta={"corner_detector": args.detector, "source": os.path.basename(args.input)})
        else:
            for _ in corner_chunks():
                pass
            report = None
    finally:
        bar.close()
    red = C.reduction_pct(det.events_in, det.corners_out)
    where = f" -> {report['path']} ({report['format']})" if report else ""
    print(f"{args.detector}: {det.events_in:,} events, {det.corners_out:,} corners "
          f"(reduction {red:.1f} %){where}")
    return 0


def cmd_eval(args):
    names = [n.strip() for n in args.detectors.split(",") if n.strip()]
    for n in names:
        if n not in C.DETECTORS:
            raise CLIError(f"unknown detector {n!r}; known: {', '.join(C.DETECTORS)}")
    if not _is_scene(args.input) and not os.path.exists(args.input):
        raise CLIError(f"{args.input}: no such file or scene")
    source = args.input
    if not _is_scene(args.input) and args.format:
        source = encoders.read(args.input, args.format)
    rows = C.evaluate(source, detectors=names, width=args.width, height=args.height, seed=args.seed,
                      repeats=args.repeats, detector_params={"snn": _snn_params(args)}, progress=True,
                      **_scene_params(args))
    if args.json:
        keys = ("detector", "events", "corners", "reduction_pct", "ft_pct", "precision_pct", "recall_pct",
                "us_per_event", "events_per_s")
        print(json.dumps([{k: _json_num(r[k]) for k in keys} for r in rows]))
    else:
        print(C.format_table(rows))
    return 0


def _json_num(v):
    return None if isinstance(v, float) and (math.isnan(v) or math.isinf(v)) else v
