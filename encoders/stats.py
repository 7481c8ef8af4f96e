"""Summary figures of a recording or stream (what ``snn info`` prints), computed in one streaming pass.

Implausible values are counted and warned about (one line): events outside the sensor's width x height,
negative times, and time jumps: steps between consecutive events of more than ``JUMP_US`` (a minute without
a single event is not what a camera does: it is a glitch that the stream could not refuse, e.g. the last
event of a file, or a wrong clock) and backward steps (clock resets the stream kept)."""
from __future__ import annotations

import warnings

import numpy as np

JUMP_US = 60_000_000


def summarize(source, warn: bool = True) -> dict:
    """Format, geometry, counts and times of a Recording or EventStream (streams are read in bounded memory)."""
    from .recording import Recording
    chunks = [source.events] if isinstance(source, Recording) else source
    n = on = 0
    t_first = t_last = None
    xmax = ymax = -1
    w, h = source.width, source.height
    odd = {"outside_sensor": 0, "negative_time": 0, "time_jumps": 0, "time_resets": 0}
    biggest_jump = 0
    prev = None
    for c in chunks:
        if not len(c):
            continue
        n += len(c)
        t = c["t"]
        on += int(np.count_nonzero(c["p"]))
        if t_first is None:
            t_first = int(t[0])
        cx, cy = int(c["x"].max()), int(c["y"].max())
        xmax, ymax = max(xmax, cx), max(ymax, cy)
        if (w and cx >= w) or (h and cy >= h):
            odd["outside_sensor"] += int(np.count_nonzero((c["x"] >= (w or 65536)) | (c["y"] >= (h or 65536))))
        if t[0] < 0:
            odd["negative_time"] += int(np.count_nonzero(t < 0))
        steps = np.diff(t, prepend=t[0] if prev is None else prev)
        big = steps > JUMP_US
        if big.any():
            odd["time_jumps"] += int(big.sum())
            biggest_jump = max(biggest_jump, int(steps.max()))
        odd["time_resets"] += int(np.count_nonzero(steps < 0))
        prev = int(t[-1])
        t_last = prev
    dur = (t_last - t_first) if n else 0
    implausible = {k: v for k, v in odd.items() if v}
    out = {
        "format": source.format,
        "encoding": getattr(source, "encoding", None) or source.meta.get("encoding"),
        "path": None if getattr(source, "path", None) is None else str(source.path),
        "width": w,
        "height": h,
        "events": n,
        "on": on,
        "off": n - on,
        "t_first": t_first,
        "t_last": t_last,
        "duration_s": dur / 1e6,
        "rate_ev_per_s": (n / (dur / 1e6)) if dur > 0 else None,
        "x_max": xmax if n else None,
        "y_max": ymax if n else None,
        "imu_samples": int(len(source.imu)),
        "frames": int(len(source.frames)),
        "triggers": int(len(source.triggers)),
        "camera": source.camera,
        "serial": source.serial,
        "skipped": {k: int(v) for k, v in source.skipped.items() if v},
        "implausible": implausible,
    }
    if implausible and warn:
        warnings.warn(f"{out['path'] or source.format}: implausible values: "
                      + describe_implausible(implausible, w, h, biggest_jump), stacklevel=2)
    return out


def describe_implausible(odd: dict, width=None, height=None, biggest_jump_us: int = 0) -> str:
    parts = []
    if odd.get("outside_sensor"):
        parts.append(f"{odd['outside_sensor']:,} events outside the {width}x{height} sensor")
    if odd.get("negative_time"):
        parts.append(f"{odd['negative_time']:,} negative times")
    if odd.get("time_jumps"):
        big = f" (the largest {biggest_jump_us / 1e6:,.1f} s)" if biggest_jump_us else ""
        parts.append(f"{odd['time_jumps']:,} time jumps of more than {JUMP_US // 1_000_000} s{big}")
    if odd.get("time_resets"):
        parts.append(f"{odd['time_resets']:,} backward time steps (clock resets)")
    return ", ".join(parts)
