"""``snn flow`` (per-event optical flow and lifetime of a file or scene: an MCAP with a flow topic beside the
events, flow-arrow pictures and lifetime images) and ``snn flow-eval`` (compare the flow methods: AEE,
angular error, outliers, density, lifetime, speed)."""
from __future__ import annotations

import json
import math
import os

import numpy as np
from tqdm import tqdm

import encoders

from . import CLIError
from ._args import add_format, add_seed, positive_duration

JSON_KEYS = ("method", "aee", "angular_error_deg", "outlier_pct", "density_pct", "lifetime_within_10ms_pct",
             "events_per_s")


def register(sub):
    from tasks.flow import METHODS
    p = sub.add_parser("flow", help="per-event optical flow and lifetime of an event file or scene",
                       description="Estimate per-event flow; --out DIR gets flow.mcap (events and /flow/METHOD), "
                                   "flow-arrow PNGs and lifetime images beside 1 ms / 30 ms frames.")
    p.add_argument("input", help="an event file, or a scene name (see snn simulate --list)")
    p.add_argument("--method", default="snn", choices=list(METHODS))
    p.add_argument("--out", default=None, help="output folder")
    p.add_argument("--frames", type=int, default=4, help="pictures to draw (default 4)")
    p.add_argument("--window", type=positive_duration, default=0.01,
                   help="events per arrow picture: the last WINDOW (seconds, or 10ms / 250us; default 10ms)")
    _common(p)
    p.set_defaults(func=cmd_flow)

    p = sub.add_parser("flow-eval", help="compare optical-flow methods on an event file or scene")
    p.add_argument("input", help="an event file (gyro truth from its IMU, if any) or a scene name (exact truth)")
    p.add_argument("--methods", default=",".join(METHODS), help="comma-separated (default: all)")
    p.add_argument("--repeats", type=int, default=3, help="timing repeats (median)")
    p.add_argument("--reference", default="normal", choices=("normal", "full"),
                   help="score against the normal flow (default; what local methods measure) or the full flow")
    p.add_argument("--no-imu", action="store_true", help="ignore IMU samples (no gyro truth)")
    p.add_argument("--focal-length", type=float, default=None,
                   help="focal length in pixels for the gyro truth (default: the file header's, jAER)")
    p.add_argument("--json", action="store_true", help="print a JSON list of rows")
    _common(p)
    p.set_defaults(func=cmd_eval)


def _common(p):
    add_format(p)
    p.add_argument("--width", type=int, default=None, help="sensor width when the file does not say")
    p.add_argument("--height", type=int, default=None, help="sensor height when the file does not say")
    add_seed(p, "a scene's sensor mismatch and noise")
    p.add_argument("--sensor", default="ideal", help="scene: sensor preset (ideal, davis240, ...)")
    p.add_argument("--duration", type=positive_duration, default=None, help="scene: duration (seconds, or 300ms)")
    p.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                   help="scene parameter (JSON value), repeatable, e.g. --param motion='\"rotation\"'")


def _scene_params(args) -> dict:
    from .simulate import _params
    params = _params(args.param)
    if args.duration is not None:
        params["duration"] = args.duration
    return params


def _is_scene(name) -> bool:
    from encoders import scenes
    return not os.path.exists(name) and name in scenes.list_scenes()


def _open(args):
    """(stream, width, height, label) of the input."""
    if _is_scene(args.input):
        from encoders import scenes
        try:
            scene = scenes.get(args.input, **_scene_params(args))
        except TypeError as e:
            raise CLIError(f"bad parameter for scene {args.input}: {e}") from None
        return scene.events(seed=args.seed, sensor=args.sensor), scene.width, scene.height, args.input
    if not os.path.exists(args.input):
        raise CLIError(f"{args.input}: no such file or scene")
    stream = encoders.open(args.input, args.format, chunk_events=1 << 18)
    w, h = args.width or stream.width, args.height or stream.height
    if w is None or h is None:
        rec = stream.read()
        if not len(rec):
            raise CLIError(f"{args.input}: no events and no sensor size; give --width and --height")
        w, h = encoders.sensor_size(rec, w, h)
        stream = encoders.EventStream.from_recording(rec, chunk_events=1 << 18)
    return stream, w, h, os.path.basename(args.input)


def cmd_flow(args):
    from tasks.flow import apply_thinning, has_flow, lifetime_figure, make_estimator
    from tasks.flow.mcap_flow import FlowMcapWriter
    from tasks.flow.pictures import flow_arrows, write_png
    if args.frames < 0:
        raise CLIError("--frames must be >= 0")
    stream, w, h, label = _open(args)
    est = make_estimator(args.method, w, h)
    bar = tqdm(unit="ev", unit_scale=True, disable=None, desc=f"flow ({args.method})")
    writer = None
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        path = os.path.join(args.out, "flow.mcap")     # written as flow.mcap.partial, renamed on close
        writer = FlowMcapWriter(path, w, h, meta={"flow_method": args.method, "source": label})
    keep_ev, keep_fl = [], []
    try:
        for chunk in stream:
            fl = est.process(chunk)
            bar.update(len(chunk))
            if writer is not None:
                writer.write(chunk, {args.method: fl})
                if args.frames:           # the pictures need the whole stream's events (memory: ~36 B each)
                    keep_ev.append(chunk)
                    keep_fl.append(fl)
    except BaseException:
        if writer is not None:
            writer.abort()            # nothing half-written is left under flow.mcap
        raise
    finally:
        bar.close()
    if writer is not None:
        writer.close()
    n, nf = est.events_in, est.flows_out
    print(f"{args.method}: {n:,} events, {nf:,} with a flow ({100.0 * nf / max(n, 1):.1f} %)", end="")
    if writer is None:
        print()
        return 0
    files = [path]
    if keep_ev:
        ev = np.concatenate(keep_ev)
        fl = np.concatenate(keep_fl)
        tau = apply_thinning(fl, ev["t"])
        t0, t1 = int(ev["t"][0]), int(ev["t"][-1])
        win = max(1, int(round(args.window * 1e6)))
        for k in range(args.frames):
            t = int(t0 + win + (t1 - t0 - win) * (k + 1) / (args.frames + 1)) if t1 - t0 > win else t1
            files.append(write_png(os.path.join(args.out, f"flow_{k}.png"),
                                   flow_arrows(ev, fl, t, w, h, window_us=win, title=f"{label} {args.method}")))
            files.append(write_png(os.path.join(args.out, f"lifetime_{k}.png"),
                                   lifetime_figure(ev, tau, t, w, h, title=label)))
        sp = np.hypot(fl["vx"], fl["vy"])[has_flow(fl)]
        if sp.size:
            print(f"; median speed {np.median(sp):.1f} px/s", end="")
    print(f" -> {args.out}/ ({len(files)} files)")
    return 0


def cmd_eval(args):
    from tasks.flow import METHODS, evaluate, format_table
    names = [n.strip() for n in args.methods.split(",") if n.strip()]
    for n in names:
        if n not in METHODS:
            raise CLIError(f"unknown method {n!r}; known: {', '.join(METHODS)}")
    if args.repeats < 1:
        raise CLIError("--repeats must be >= 1")
    scene = _is_scene(args.input)
    if not scene and not os.path.exists(args.input):
        raise CLIError(f"{args.input}: no such file or scene")
    source = args.input
    if not scene and args.format:
        source = encoders.read(args.input, args.format)
    info: dict = {}
    try:
        params = _scene_params(args) if scene else {}
        width, height = params.pop("width", args.width), params.pop("height", args.height)
        rows = evaluate(source, methods=names, width=width, height=height, seed=args.seed,
                        sensor=args.sensor, repeats=args.repeats, reference=args.reference, info=info,
                        imu=not args.no_imu, focal_length=args.focal_length, **params)
    except TypeError as e:
        raise CLIError(f"bad parameter for scene {args.input}: {e}") from None
    if args.json:
        print(json.dumps([{k: _json_num(r.get(k, float("nan"))) for k in JSON_KEYS} for r in rows]))
    else:
        truth = info.get("truth")
        if truth == "gyro":
            rot, pan, gm = info.get("rotation", {}), info.get("pan_rate_fit", {}), info["gyro_model"]
            print(f"truth: gyro flow (f = {gm['f']:.1f} px; IMU signs {tuple(gm['signs'])}, bias "
                  f"{', '.join(f'{b:.2f}' for b in gm['bias_dps'])} deg/s by contrast maximisation); image motion "
                  f"{rot.get('measured_speed_px_s', float('nan')):.1f} px/s, rotation "
                  f"{rot.get('rotation_speed_px_s', float('nan')):.1f} px/s")
            if pan:
                print(f"  the image speed follows the pan rate (r = {pan['corr_vx_pan_rate']:.2f}, "
                      f"{abs(pan['slope_px_per_rad']):.0f} px/rad) up to {abs(pan['offset_px_s']):.1f} px/s "
                      "that translation (or gyro bias) must explain: compare the angular errors")
        elif truth is None:
            print(info.get("note", "no ground truth") + ": speed and density only")
        print(format_table(rows))
    return 0


def _json_num(v):
    if isinstance(v, (np.floating, np.integer)):
        v = v.item()
    return None if isinstance(v, float) and (math.isnan(v) or math.isinf(v)) else v
