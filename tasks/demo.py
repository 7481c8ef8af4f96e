"""``snn demo``: the project's main job, end to end, on built-in data or a recording.

What it shows (and writes into the report folder):

1. **Input.** A seeded polygon scene rendered by the DVS simulator (exact corner positions come with
   it), or a recording in any format ``encoders`` reads (no ground truth then).
2. **Corners, four ways.** The spiking corner network (``tasks.corners.spiking``: Conv2d + IF/LIF order
   latches, evaluated event by event), eFAST, Arc* and the event Harris detector run on the same events; the
   table (``corners.json``, printed) gives each one's corners, event-rate reduction, feature-track share,
   precision / recall against the exact corners and speed. The spiking network re-expresses eFAST's test,
   so the two agree corner for corner except where events share a microsecond (a time step of the network).
3. **The framework's own engine.** The same network, built from the framework's layers, run by the generic
   ``snn.EventEngine`` on a crop of the busiest region: its output spikes go back to events with
   ``snn.bridge.spikes_to_events`` and must be the detector kernel's corners there.
4. **Pictures**, each with legends, units and time stamps: event frames with every detector in its own
   panel side by side (``frame_<k>.png``), a space-time plot with one row per detector
   (``space_time.png``) and the event rate over time with the frame windows marked (``event_rate.png``).
   The frame window follows the event rate (a slow DVS128 walk gets longer windows than a fast scene).
5. **An MCAP** (``events_and_corners.mcap``): the input on ``/event_camera/events`` and every detector's
   corners on ``/corners/<detector>``, readable with ``encoders.read(path, topic=...)`` or ROS 2 tools.

Later tasks (flow, steering, hardware mapping) add their stages here.
"""
from __future__ import annotations

import json
import math
import os

import numpy as np

import encoders
from encoders.representations import render_events

from .corners import DETECTORS, evaluate, format_table

COLORS = {"snn": "#ff8c00", "efast": "#9400d3", "arc": "#1f9e89", "harris": "#c0392b",
          "snn-engine": "#222222"}               # marker colour per detector
TRUTH_COLOR = "#00a000"
AGREEMENT = ("snn and efast agree because the spiking network re-expresses eFAST's test (is an arc of the "
             "circles newest?) as integrate-and-fire order latches; they can differ only where events share "
             "a 1 us time step")
TARGET_FRAME_EVENTS = 0.04   # a frame window holds about this many events per pixel of the sensor


def frame_window_s(events, width, height, frames, t_span_us) -> float:
    """The frame window (s) from the event rate: long enough to hold ``TARGET_FRAME_EVENTS`` events per
    pixel (a readable picture), 1 ms .. 0.5 s, and at most a ``frames``-th of the recording."""
    rate = len(events) / max(t_span_us * 1e-6, 1e-6)
    want = TARGET_FRAME_EVENTS * width * height / max(rate, 1.0)
    return float(np.clip(want, 1e-3, min(0.5, max(t_span_us * 1e-6 / max(frames, 1), 1e-3))))


def run_demo(out_dir: str = "demo_out", source: str | None = None, scene: str = "shapes", duration: float = 1.0,
             seed: int = 0, detectors=tuple(DETECTORS), frames: int = 4, window: float | None = None,
             engine_crop: int = 24, engine_events: int = 1500, progress: bool = True, log=print) -> dict:
    """Run the demo; returns ``{"rows", "files", "window_s", "agreement", "engine"}``. ``source``: an event
    file instead of the built-in scene (no ground truth: no precision / recall). ``window`` (s): the frame
    window (default: from the event rate). ``engine_crop``: side of the crop the generic engine runs on
    (0 skips that stage), ``engine_events`` the most events it takes."""
    from encoders import scenes
    os.makedirs(out_dir, exist_ok=True)
    if source is None:
        sc = scenes.get(scene, duration=duration)
        log(f"simulating scene {scene!r} ({sc.width}x{sc.height}, {duration:g} s, seed {seed}) ...")
        rec = sc.events(seed=seed, progress=progress).read()
        ev, w, h, truth, label = rec.events, sc.width, sc.height, sc.truth, scene
    else:
        rec = encoders.read(source)
        ev, truth, label = rec.events, None, os.path.basename(source)
        w, h = encoders.sensor_size(rec)
    if not len(ev):
        raise ValueError(f"{label}: no events to detect corners in")
    log(f"{len(ev):,} events; detecting corners with {', '.join(detectors)} ...")
    masks: dict = {}
    rows = evaluate(ev, detectors=detectors, width=w, height=h, truth=truth, masks=masks, repeats=1)
    for r in rows:
        r["input"] = label
    agreement = _agreement(masks)
    log(format_table(rows))
    if agreement:
        log(agreement["line"])
    engine = _engine_stage(ev, w, h, engine_crop, engine_events, log) if engine_crop else None

    files = [_mcap(out_dir, ev, masks, w, h, label, engine)]
    t_span = int(ev["t"][-1] - ev["t"][0])
    win = float(window) if window else frame_window_s(ev, w, h, frames, t_span)
    starts = _frame_starts(ev, frames, win)
    files += _event_frames(ev, masks, truth, w, h, out_dir, starts, win, label)
    files.append(_space_time(ev, masks, w, out_dir, label))
    files.append(_event_rate(ev, out_dir, starts, win, label))
    rows_path = os.path.join(out_dir, "corners.json")
    with open(rows_path, "w") as f:
        json.dump([{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()}
                   for r in rows], f, indent=1)
    files.append(rows_path)
    files.append(_report(out_dir, label, rows, files, agreement, engine, win))
    log(f"report written to {out_dir}/ ({len(files)} files)")
    return {"rows": rows, "files": files, "window_s": win, "agreement": agreement, "engine": engine}


def _agreement(masks) -> dict | None:
    if "snn" not in masks or "efast" not in masks:
        return None
    a, b = masks["snn"], masks["efast"]
    both, either = int((a & b).sum()), int((a | b).sum())
    pct = 100.0 * both / either if either else 100.0
    return {"both": both, "snn_only": int((a & ~b).sum()), "efast_only": int((b & ~a).sum()), "pct": pct,
            "line": f"snn vs efast: {both:,} corners in common, {pct:.1f} % of all theirs. {AGREEMENT}."}


def _engine_stage(ev, w, h, side, n_max, log) -> dict | None:
    """The generic EventEngine on the network of the spiking detector, on the busiest ``side`` x ``side``
    crop; its spikes back to events (``spikes_to_events``) against the detector kernel's corners."""
    from snn.bridge import spikes_to_events
    from snn.engines import EventEngine
    from .corners import SpikingCorners
    import time
    cw, ch = min(side, w), min(side, h)
    if cw < 9 or ch < 9:
        return None
    counts = np.zeros((h, w), np.int64)
    np.add.at(counts, (ev["y"].astype(np.int64), ev["x"].astype(np.int64)), 1)
    box = np.cumsum(np.cumsum(np.pad(counts, ((1, 0), (1, 0))), 0), 1)
    sums = box[ch:, cw:] - box[:-ch, cw:] - box[ch:, :-cw] + box[:-ch, :-cw]
    y0, x0 = np.unravel_index(int(np.argmax(sums)), sums.shape)
    sel = (ev["x"] >= x0) & (ev["x"] < x0 + cw) & (ev["y"] >= y0) & (ev["y"] < y0 + ch)
    crop = ev[sel][:n_max].copy()
    crop["x"] -= np.uint16(x0)  # x >= x0 inside the crop
    crop["y"] -= np.uint16(y0)
    det = SpikingCorners(cw, ch)
    want = crop[det.process(crop)]
    log(f"the generic EventEngine runs the spiking network on a {cw}x{ch} crop at ({x0}, {y0}) "
        f"({len(crop):,} events) ...")
    eng = EventEngine(det.network())
    t0 = time.perf_counter()
    got = spikes_to_events(eng.run(crop), eng, "corner")
    dt = time.perf_counter() - t0
    same = bool(len(got) == len(want) and np.array_equal(np.sort(got, order=["t", "x", "y", "p"]),
                                                         np.sort(want, order=["t", "x", "y", "p"])))
    syn = eng.counts["synaptic_events"]
    log(f"  {len(got)} corner spikes, {'the same as' if same else 'NOT the same as'} the detector kernel's "
        f"{len(want)}; {syn:,} synaptic events in {dt:.2f} s ({syn / max(dt, 1e-9) / 1e6:.1f} M/s)")
    got["x"] += np.uint16(x0)
    got["y"] += np.uint16(y0)
    return {"crop": [int(x0), int(y0), int(cw), int(ch)], "events": int(len(crop)), "corners": int(len(got)),
            "kernel_corners": int(len(want)), "same": same, "seconds": dt, "synaptic_events": int(syn),
            "corner_events": got}


def _mcap(out_dir, ev, masks, w, h, label, engine):
    from encoders.formats.mcap_events import McapWriter
    path = os.path.join(out_dir, "events_and_corners.mcap")
    with McapWriter(path, w, h, meta={"source": label, "job": "snn demo"}) as wr:
        wr.write_events(ev)
        for name, m in masks.items():
            wr.write_events(ev[m], topic=f"/corners/{name}")
        if engine is not None:
            wr.write_events(engine["corner_events"], topic="/corners/snn_engine")
    return path


def _frame_starts(ev, frames, win):
    """Start times (us) of ``frames`` windows spread over the recording (centred in equal parts)."""
    t0, t1 = int(ev["t"][0]), int(ev["t"][-1])
    win_us = int(round(win * 1e6))
    span = max(t1 - t0 - win_us, 0)
    return [int(t0 + span * (k + 0.5) / frames) for k in range(frames)]


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _legend_handles(plt, names, truth):
    from matplotlib.lines import Line2D
    from encoders.representations import OFF_COLOR, ON_COLOR
    h = [Line2D([], [], marker="s", ls="", color=np.array(ON_COLOR) / 255, label="ON events"),
         Line2D([], [], marker="s", ls="", color=np.array(OFF_COLOR) / 255, label="OFF events")]
    h += [Line2D([], [], marker="o", ls="", mfc="none", color=COLORS.get(n, "k"), label=f"{n} corners")
          for n in names]
    if truth:
        h.append(Line2D([], [], marker="+", ls="", color=TRUTH_COLOR, label="true corners"))
    return h


def _event_frames(ev, masks, truth, w, h, out_dir, starts, win, label):
    plt = _plt()
    names = list(masks)
    win_us = int(round(win * 1e6))
    t_first = int(ev["t"][0])
    has_truth = truth is not None and hasattr(truth, "corners")
    paths = []
    for k, a in enumerate(starts):
        sl = slice(int(np.searchsorted(ev["t"], a)), int(np.searchsorted(ev["t"], a + win_us)))
        img = render_events(ev[sl], w, h)
        fig, axes = plt.subplots(1, len(names), figsize=(3.6 * len(names), 3.6 * h / w + 1.2), squeeze=False)
        for ax, name in zip(axes[0], names):
            ax.imshow(img, extent=(-0.5, w - 0.5, h - 0.5, -0.5), interpolation="nearest")
            c = ev[sl][masks[name][sl]]
            ax.scatter(c["x"], c["y"], s=28, facecolors="none", edgecolors=COLORS.get(name, "k"), linewidths=1.2)
            if has_truth:
                tc = (a + win_us / 2 - t_first) / 1e6
                pts = np.asarray(truth.corners(tc))
                vis = np.asarray(truth.visible(tc)) if hasattr(truth, "visible") else np.ones(len(pts), bool)
                ax.scatter(pts[vis, 0], pts[vis, 1], marker="+", s=60, color=TRUTH_COLOR, linewidths=1.2)
            ax.set_title(f"{name}: {len(c)} corners", fontsize=10)
            ax.set_xlabel("x (px)")
            ax.set_xlim(-0.5, w - 0.5)
            ax.set_ylim(h - 0.5, -0.5)
        axes[0][0].set_ylabel("y (px)")
        t_a = (a - t_first) / 1e6
        fig.suptitle(f"{label}: events of t = {t_a:.3f} .. {t_a + win:.3f} s ({win * 1e3:.3g} ms window; "
                     f"t = 0 at {t_first} us)", fontsize=10)
        fig.legend(handles=_legend_handles(plt, names, has_truth), loc="lower center", ncol=len(names) + 3,
                   fontsize=8, frameon=False)
        fig.tight_layout(rect=(0, 0.07, 1, 0.95))
        p = os.path.join(out_dir, f"frame_{k}.png")
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def _space_time(ev, masks, w, out_dir, label, max_points=200_000):
    """x over time, one row per detector (so identical outputs stay visible): grey events, coloured corners."""
    plt = _plt()
    names = list(masks)
    t_first = int(ev["t"][0])
    t = (ev["t"] - t_first) * 1e-6
    step = max(1, len(ev) // max_points)
    fig, axes = plt.subplots(len(names), 1, figsize=(10, 1.6 + 1.5 * len(names)), sharex=True, squeeze=False)
    for ax, name in zip(axes[:, 0], names):
        ax.scatter(t[::step], ev["x"][::step], s=0.3, color="0.8", rasterized=True, label="events")
        m = masks[name]
        ax.scatter(t[m], ev["x"][m], s=3, color=COLORS.get(name, "k"), label=f"{name} corners ({int(m.sum()):,})")
        ax.set_ylabel("x (px)")
        ax.set_ylim(-0.5, w - 0.5)
        ax.legend(loc="upper right", fontsize=8, markerscale=4)
    axes[-1, 0].set_xlabel(f"time (s; 0 = {t_first} us)")
    fig.suptitle(f"{label}: space-time plot (edges sweep as bands, corners trace lines)", fontsize=10)
    fig.tight_layout()
    p = os.path.join(out_dir, "space_time.png")
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def _event_rate(ev, out_dir, starts, win, label):
    plt = _plt()
    t_first = int(ev["t"][0])
    span = max(int(ev["t"][-1]) - t_first, 1)
    n_bins = int(np.clip(span / 1e4, 20, 400))
    counts, edges = np.histogram((ev["t"] - t_first) * 1e-6, bins=n_bins)
    width = edges[1] - edges[0]
    fig, ax = plt.subplots(figsize=(10, 2.8))
    ax.plot(edges[:-1] + width / 2, counts / width, color="0.2", lw=1, label="input events")
    for k, a in enumerate(starts):
        x = (a - t_first) * 1e-6
        ax.axvspan(x, x + win, color="#ff8c00", alpha=0.3, label="frame windows" if k == 0 else None)
    ax.set_xlabel(f"time (s; 0 = {t_first} us)")
    ax.set_ylabel("events / s")
    ax.set_title(f"{label}: event rate; frame window {win * 1e3:.3g} ms (chosen from the rate)", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    p = os.path.join(out_dir, "event_rate.png")
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def _report(out_dir, label, rows, files, agreement, engine, win):
    p = os.path.join(out_dir, "report.md")
    with open(p, "w") as f:
        f.write(f"# snn demo: corners on {label}\n\n```\n{format_table(rows)}\n```\n\n")
        if agreement:
            f.write(agreement["line"] + "\n\n")
        if engine is not None:
            x0, y0, cw, ch = engine["crop"]
            f.write(f"The framework's generic `snn.EventEngine` ran the same network on the {cw}x{ch} crop at "
                    f"({x0}, {y0}) ({engine['events']:,} events): {engine['corners']} corner spikes, "
                    f"{'the same as' if engine['same'] else 'not the same as'} the detector kernel's "
                    f"{engine['kernel_corners']} (converted with `snn.bridge.spikes_to_events`; MCAP topic "
                    f"`/corners/snn_engine`).\n\n")
        f.write(f"Frames: {win * 1e3:.3g} ms windows (chosen from the event rate), events coloured by polarity "
                "(ON blue, OFF red), each detector in its own panel, true corners as green crosses.\n\n")
        for q in files:
            if q.endswith(".png"):
                f.write(f"![{os.path.basename(q)}]({os.path.basename(q)})\n")
        f.write(f"\nMCAP: `{os.path.basename(files[0])}` (topics /event_camera/events and /corners/<detector>; "
                "read with `encoders.read(path, topic=...)` or ROS 2 tools).\n")
    return p
