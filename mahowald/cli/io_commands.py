"""``snn info``, ``snn convert``, ``snn view``: look at, convert and picture event files."""
from __future__ import annotations

import json
import os

import numpy as np

import encoders
from . import CLIError
from ._args import add_format, duration, positive_duration, seconds_to_us

VIDEO_EXTENSIONS = (".mp4", ".avi", ".gif")


def register(sub):
    p = sub.add_parser("info", help="summarise an event file (format, geometry, counts, times, side streams)",
                       description="Summarise an event file: format, geometry, event counts, times, side "
                                   "streams, what was skipped and anything implausible.")
    p.add_argument("path", help="an event file (or a dataset / ROS 2 bag folder)")
    add_format(p)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("convert", help="convert an event file to another format (picked from OUT's extension)",
                       description="Convert INPUT to OUTPUT, whose format comes from its extension. Times are "
                                   "seconds (suffixes ms, us: --start 250ms).")
    p.add_argument("input", help="the event file to read")
    p.add_argument("output", help="the file to write (.raw, .dat, .aedat4, .mcap, .npy, .es, .bin, .txt)")
    p.add_argument("--start", type=duration, default=None, metavar="TIME",
                   help="keep events from this time on, counted from the first event (or absolute, --absolute)")
    p.add_argument("--end", type=duration, default=None, metavar="TIME",
                   help="keep events before this time, counted like --start")
    p.add_argument("--absolute", action="store_true", help="--start / --end are absolute sensor times")
    add_format(p)
    p.set_defaults(func=cmd_convert)

    p = sub.add_parser("view", help="render event frames coloured by polarity to PNGs, an MP4 / AVI or a GIF",
                       description="Render the events in windows of --window, coloured by polarity, into a "
                                   "folder of PNG frames or a video (.mp4, .avi) or an animated .gif.")
    p.add_argument("path", help="the event file to render")
    p.add_argument("--out", required=True, help="a folder (PNG frames) or a file ending in .mp4, .avi or .gif")
    p.add_argument("--window", type=positive_duration, default=0.033, metavar="TIME",
                   help="frame window in seconds (default 33ms)")
    p.add_argument("--max-frames", type=int, default=None, help="stop after this many frames")
    add_format(p)
    p.set_defaults(func=cmd_view)


def _fmt_time(us):
    return "-" if us is None else f"{us} us ({us / 1e6:.6f} s)"


def cmd_info(args):
    from encoders.stats import describe_implausible
    with encoders.open(args.path, args.format) as s:
        info = encoders.summarize(s, warn=False)
    if args.json:
        print(json.dumps(info))
        return 0
    rate = info["rate_ev_per_s"]
    fmt = info["format"] + (f" ({info['encoding']})" if info.get("encoding") else "")
    lines = [
        f"file       {info['path']}",
        f"format     {fmt}",
        f"geometry   {info['width']} x {info['height']}",
        f"events     {info['events']:,} ({info['on']:,} ON, {info['off']:,} OFF)",
        f"first      {_fmt_time(info['t_first'])}",
        f"last       {_fmt_time(info['t_last'])}",
        f"duration   {info['duration_s']:.6f} s",
        f"rate       {'-' if rate is None else f'{rate / 1e6:.3f} M events/s'}",
        f"imu        {info['imu_samples']:,} samples",
        f"frames     {info['frames']:,}",
        f"triggers   {info['triggers']:,}",
    ]
    if info["camera"] or info["serial"]:
        lines.append(f"camera     {info['camera'] or '-'} (serial {info['serial'] or '-'})")
    if info["skipped"]:
        lines.append("skipped    " + ", ".join(f"{k}: {v:,}" for k, v in info["skipped"].items()))
    if info["implausible"]:
        lines.append("implausible " + describe_implausible(info["implausible"], info["width"], info["height"]))
    print("\n".join(lines))
    return 0


def _first_time(path, fmt):
    with encoders.open(path, fmt, chunk_events=1) as s:
        first = next(iter(s), None)
    return None if first is None else int(first["t"][0])


def _time_range(path, fmt, start, end, absolute):
    if start is None and end is None:
        return None, None, None
    t0 = 0 if absolute else _first_time(path, fmt)
    if t0 is None:
        return None, None, None
    a = None if start is None else t0 + seconds_to_us(start)
    b = None if end is None else t0 + seconds_to_us(end)
    if a is not None and b is not None and b <= a:
        raise CLIError(f"--end ({end:g} s) must be after --start ({start:g} s)")
    return a, b, t0


def cmd_convert(args):
    if os.path.abspath(args.input) == os.path.abspath(args.output):
        raise CLIError("input and output are the same file")
    from tqdm import tqdm
    encoders.formats.writer_for(args.output)  # fail early on an unwritable extension
    a, b, t0 = _time_range(args.input, args.format, args.start, args.end, args.absolute)
    with encoders.open(args.input, args.format, start_us=a, end_us=b) as s, \
            tqdm(unit="ev", unit_scale=True, desc="convert", leave=False, disable=None) as bar:
        rep = encoders.write(args.output, s, progress=bar.update)
    if rep["events"] == 0 and a is not None:
        os.remove(rep["path"])
        with encoders.open(args.input, args.format) as s:
            last = encoders.summarize(s, warn=False)["t_last"]
        where = "absolute" if args.absolute else "from the first event"
        span = f"{(last - (t0 or 0)) / 1e6:.6f} s" if last is not None else "no events"
        raise CLIError(f"--start {args.start:g} s is beyond the end of {args.input} (its last event is at {span} "
                       f"{where}); nothing written")
    msg = f"wrote {rep['events']:,} events to {rep['path']} ({rep['format']})"
    if rep["unwritten"]:
        msg += "; not representable in this format: " + ", ".join(f"{v} {k}" for k, v in rep["unwritten"].items())
    print(msg)
    return 0


def cmd_view(args):
    from tqdm import tqdm
    import cv2
    from encoders import _atomic
    from encoders.representations import render_events
    out = args.out
    ext = os.path.splitext(out)[1].lower()
    video = ext in VIDEO_EXTENSIONS
    if ext and not video:
        raise CLIError(f"--out {out}: give a folder (PNG frames) or a file ending in {', '.join(VIDEO_EXTENSIONS)}")
    with encoders.open(args.path, args.format, chunk_us=seconds_to_us(args.window)) as s:
        w, h = s.width, s.height
        if not w or not h:
            raise CLIError(f"{args.path}: the file gives no sensor geometry")
        if video:
            _atomic.check_target(out)
        elif os.path.exists(out) and not os.path.isdir(out):
            raise CLIError(f"--out {out} exists and is not a folder")
        elif not os.path.isdir(os.path.dirname(os.path.abspath(out))):
            raise CLIError(f"--out {out}: folder {os.path.dirname(os.path.abspath(out))} does not exist")
        frames, n = [], 0
        writer = None
        tmp = _atomic.partial_path(out)
        try:
            if ext in (".mp4", ".avi"):
                fourcc = cv2.VideoWriter_fourcc(*("mp4v" if ext == ".mp4" else "MJPG"))
                writer = cv2.VideoWriter(tmp + ext, fourcc, max(1.0, 1.0 / args.window), (w, h))
                if not writer.isOpened():
                    raise CLIError(f"{out}: OpenCV cannot write {ext} files here")
            elif not video:
                os.makedirs(out, exist_ok=True)
            for chunk in tqdm(s, unit="frame", desc="view", disable=None):
                bgr = np.ascontiguousarray(render_events(chunk, w, h)[..., ::-1])
                if writer is not None:
                    writer.write(bgr)
                elif ext == ".gif":
                    frames.append(bgr)
                else:
                    cv2.imwrite(os.path.join(out, f"frame_{n:06d}.png"), bgr)
                n += 1
                if args.max_frames and n >= args.max_frames:
                    break
            if writer is not None:
                writer.release()
                os.replace(tmp + ext, out)
            elif ext == ".gif":
                _write_gif(out, frames, args.window)
        except BaseException:
            for junk in (tmp + ext, tmp):
                if os.path.exists(junk):
                    os.remove(junk)
            raise
    print(f"wrote {n} frames to {out}")
    return 0


def _write_gif(out, frames, window_s):
    """An animated GIF through OpenCV's animation writer (OpenCV >= 4.11), else Pillow; refused without both."""
    import cv2
    from encoders import _atomic
    if not frames:
        raise CLIError("no events to render: no GIF written")
    with _atomic.atomic_output(out) as tmp:
        ms = max(10, int(round(window_s * 1000)))
        if hasattr(cv2, "imwriteanimation"):
            anim = cv2.Animation()
            anim.frames, anim.durations = frames, [ms] * len(frames)
            ok = cv2.imwriteanimation(tmp + ".gif", anim)
            if ok:
                os.replace(tmp + ".gif", tmp)
                return
        try:
            from PIL import Image
        except ImportError:
            raise CLIError("writing a GIF needs OpenCV >= 4.11 or Pillow; give a folder or .mp4 instead") from None
        imgs = [Image.fromarray(np.ascontiguousarray(f[..., ::-1])) for f in frames]
        imgs[0].save(tmp, format="GIF", save_all=True, append_images=imgs[1:], duration=ms, loop=0)
