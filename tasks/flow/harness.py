"""The evaluation harness: run flow methods on one input and report one row (a dict) per method.

Inputs: a scene name (``encoders.scenes``; its per-event truth gives every measure), a ``Scene``, a file
path (any format ``encoders`` reads; with IMU samples and ``imu=True`` the gyro gives rotational flow
truth, ``tasks.flow.imu``), a ``Recording``, or an event array with ``width`` / ``height`` (and ``truth``).

Truth and reference. Scenes give the full flow, its normal component and the lifetime per event. Every
method here is local (it sees an edge through a small window), so it can measure only the normal flow:
``reference="normal"`` (default) scores against it, ``aee_full`` and ``angular_error_full_deg`` against
the full flow are in the extras. Events whose truth is undefined (no edge within 1 px, an edge sliding
along itself; ``metrics.truth_mask``) are not scored. With gyro truth the reference is the full gyro flow.
"""
from __future__ import annotations

import os
import time

import numpy as np

import encoders

from .base import has_flow
from .benosman import Benosman
from .lucas_kanade import LucasKanade
from .metrics import flow_errors, flow_scores, truth_mask
from .planefit import PlaneFit
from .spiking import SpikingFlow

#: method name -> (class, fixed parameters): ``planefit`` is the N = 5 window, ``planefit7`` N = 7
METHODS = {
    "snn": (SpikingFlow, {}),
    "planefit": (PlaneFit, {"n": 5}),
    "planefit7": (PlaneFit, {"n": 7}),
    "benosman": (Benosman, {}),
    "lk": (LucasKanade, {}),
}


#: the simulated evaluation suite of docs/flow.md (240 x 180, scene seed 0): label -> (scene, parameters).
#: The textured plane is the dead-leaves plane (sharp edges) at three speeds and directions; the smooth
#: band-limited ``plane`` is there as the case local edge methods are not made for.
SCENE_SUITE = {
    "leaves_60px_0deg": ("leaves", {"motion": "translation", "speed": 60.0, "direction": 0.0, "duration": 0.3}),
    "leaves_150px_30deg": ("leaves", {"motion": "translation", "speed": 150.0, "direction": 30.0, "duration": 0.3}),
    "leaves_400px_135deg": ("leaves", {"motion": "translation", "speed": 400.0, "direction": 135.0, "duration": 0.3}),
    "leaves_rotation": ("leaves", {"motion": "rotation", "omega": 1.5, "duration": 0.3}),
    "leaves_loom": ("leaves", {"motion": "loom", "loom_rate": 1.0, "duration": 0.3}),
    "pinwheel": ("pinwheel", {"omega": 2.0, "duration": 0.5}),
    "disk": ("disk", {"duration": 0.5}),
    "bars": ("bars", {"speed": 150.0, "duration": 0.5}),
    "shapes_translation": ("shapes_translation", {"speed": 150.0, "duration": 0.5}),
    "plane_smooth": ("plane", {"motion": "translation", "speed": 150.0, "direction": 30.0, "duration": 0.3,
                               "width": 240, "height": 180}),
}


def make_estimator(name: str, width: int, height: int, **params):
    """A fresh stateful flow estimator by name (``METHODS``)."""
    try:
        cls, fixed = METHODS[name]
    except KeyError:
        raise ValueError(f"unknown flow method {name!r}; known: {', '.join(METHODS)}") from None
    return cls(width, height, **{**fixed, **params})


def load_input(source, width=None, height=None, seed: int = 0, sensor="ideal", imu: bool = True,
               focal_length: float | None = None, **scene_params):
    """``(events, width, height, truth or None, label, info)``: truth is a dict of per-event arrays
    (``flow``, ``normal_flow``, ``lifetime`` for scenes; ``flow`` from the gyro for recordings with IMU
    samples when ``imu``, with the header's focal length or ``focal_length`` px); ``info`` says where it
    came from (the gyro model and how much of the motion it explains, for real data)."""
    from encoders import scenes

    if isinstance(source, scenes.Scene):
        ev = source.events(seed=seed, sensor=sensor).read().events
        return ev, source.width, source.height, source.truth.flow_per_event(ev), source.name, {
            "truth": "scene", "scene_params": dict(source.params), "sensor": sensor}
    if isinstance(source, np.ndarray):
        if width is None or height is None:
            raise ValueError("an event array needs width and height")
        return encoders.as_events(source), int(width), int(height), None, "array", {}
    if isinstance(source, encoders.Recording):
        rec, label = source, os.path.basename(source.path or "recording")
    else:
        src = os.fspath(source)
        if not os.path.exists(src) and src in scenes.list_scenes():    # width / height: the scene's size
            size = {k: v for k, v in (("width", width), ("height", height)) if v is not None}
            return load_input(scenes.get(src, **size, **scene_params), seed=seed, sensor=sensor)
        rec, label = encoders.read(src), os.path.basename(src)
    ev = rec.events
    w, h = width or rec.width, height or rec.height
    if (w is None or h is None) and len(ev):  # headerless formats: the sensor is at least this big
        w, h = encoders.sensor_size(rec, w, h)
    truth, info = None, {}
    if imu and rec.imu is not None and len(rec.imu) >= 2 and len(ev):
        from .imu import header_focal_length_px
        if focal_length or header_focal_length_px(rec):
            truth, info = gyro_truth(rec, w, h, f=focal_length)
        else:
            info = {"truth": None, "note": f"{label}: IMU samples but no focal length (give focal_length): "
                                           "no gyro truth"}
    return ev, w, h, truth, label, info


def gyro_truth(rec, width: int, height: int, f: float | None = None):
    """Per-event rotational flow from a recording's gyro (``imu.fit_gyro_model``: focal length from the
    header or ``f``, axis signs and bias by contrast maximisation), and a report of how much of the image
    motion the rotation explains."""
    from . import imu as I
    f = f or I.header_focal_length_px(rec)
    if f is None:
        raise ValueError(f"{rec.path}: no focal length in the header; give f (px)")
    model, fit = I.fit_gyro_model(rec.events, rec.imu, width, height, f)
    motion = I.global_motion(rec.events, width, height)
    raw = I.GyroModel(model.f, model.cx, model.cy, model.signs)
    info = {"truth": "gyro", "gyro_model": model.as_dict(), "fit": fit,
            "rotation": I.rotation_report(model, rec.imu, motion),
            "rotation_bias_free": I.rotation_report(raw, rec.imu, motion)}
    if len(motion) > 4:
        w = raw.rates(rec.imu, motion[:, 0])
        inner = slice(1, -1)                 # the first and last windows are partial
        info["pan_rate_fit"] = {
            "corr_vx_pan_rate": float(np.corrcoef(motion[inner, 1], w[inner, 1])[0, 1]),
            "slope_px_per_rad": float(np.polyfit(w[inner, 1], motion[inner, 1], 1)[0]),
            "offset_px_s": float(np.polyfit(w[inner, 1], motion[inner, 1], 1)[1])}
    return {"flow": model.event_flow(rec.events, rec.imu)}, info


def time_estimator(make, events, repeats: int = 3, clock=time.perf_counter):
    """(flow rows, seconds per event): the median of ``repeats`` runs of a fresh estimator over the whole
    stream, after a JIT warm-up on its first 2000 events (one core: the kernels are serial). ``clock``:
    wall time by default, ``time.process_time`` for the CPU time of the process."""
    make().process(events[: min(len(events), 2000)])
    times, out = [], None
    for _ in range(max(1, repeats)):
        est = make()
        t0 = clock()
        out = est.process(events)
        times.append(clock() - t0)
    return out, float(np.median(times)) / max(len(events), 1)


def evaluate(source, methods=tuple(METHODS), width=None, height=None, seed: int = 0, sensor="ideal",
             repeats: int = 3, method_params: dict | None = None, reference: str = "normal", truth=None,
             flows: dict | None = None, info: dict | None = None, imu: bool = True,
             focal_length: float | None = None, **scene_params) -> list[dict]:
    """One row per method: ``method, aee, angular_error_deg, outlier_pct, density_pct,
    lifetime_within_10ms_pct, events_per_s`` and extras (``aee_1px``, medians, ``aee_full``, lifetime within
    1 / 5 ms, ``aee_common`` = AEE over the events every listed method gave a flow for, counts,
    ``us_per_event``). NaN where there is no truth. ``width`` / ``height``: the sensor size of a headerless
    file, or the size of a named scene. ``method_params``: {name: {param: value}}; ``truth``:
    per-event truth for an event array or Recording; ``flows`` / ``info`` dicts receive each method's
    ``FLOW_DTYPE`` rows and the input's description."""
    if reference not in ("normal", "full"):
        raise ValueError("reference must be 'normal' or 'full'")
    events, w, h, src_truth, label, src_info = load_input(source, width, height, seed=seed, sensor=sensor, imu=imu,
                                                          focal_length=focal_length, **scene_params)
    truth = src_truth if truth is None else truth
    if info is not None:
        info.update(src_info, input=label, events=int(len(events)), width=w, height=h)
    method_params = method_params or {}
    ref = valid = full = None
    if truth is not None:
        full = np.asarray(truth["flow"])
        ref = np.asarray(truth["normal_flow"]) if reference == "normal" and "normal_flow" in truth else full
        valid = truth_mask(full, truth.get("normal_flow") if ref is not full else None)
    results = {}
    for name in methods:
        out, s_per_ev = time_estimator(lambda: make_estimator(name, w, h, **method_params.get(name, {})), events,
                                       repeats)
        results[name] = (out, s_per_ev)
        if flows is not None:
            flows[name] = out
    common = None
    if results:
        common = np.logical_and.reduce([has_flow(o) for o, _ in results.values()])
    rows = []
    for name, (out, s_per_ev) in results.items():
        row = {"input": label, "method": name, "events": int(len(events)), "flows": int(has_flow(out).sum()),
               "density_pct": 100.0 * float(has_flow(out).mean()) if len(events) else float("nan"),
               "us_per_event": s_per_ev * 1e6, "events_per_s": (1.0 / s_per_ev) if s_per_ev > 0 else float("inf")}
        nan = float("nan")
        row.update(aee=nan, angular_error_deg=nan, outlier_pct=nan, lifetime_within_10ms_pct=nan)
        if ref is not None:
            sc = flow_scores(out, ref, truth.get("lifetime"), valid=valid)
            sc.pop("events", None)
            row.update(sc)
            if ref is not full:
                scf = flow_scores(out, full, valid=valid)
                row["aee_full"] = scf["aee"]
                row["angular_error_full_deg"] = scf["angular_error_deg"]
            e = flow_errors(out["vx"], out["vy"], ref)["ee"]
            m = common & valid & np.isfinite(e)
            row["aee_common"] = float(e[m].mean()) if m.any() else nan
            row["common_events"] = int(m.sum())
        rows.append(row)
    return rows


_COLUMNS = [("method", "method", "{}"), ("events", "events", "{:d}"), ("density_pct", "density %", "{:.1f}"),
            ("aee", "AEE px/s", "{:.1f}"), ("aee_1px", "AEE px/1px", "{:.3f}"), ("aee_common", "AEE common", "{:.1f}"),
            ("angular_error_deg", "AE deg", "{:.1f}"), ("outlier_pct", "outliers %", "{:.1f}"),
            ("aee_full", "AEE full", "{:.1f}"), ("lifetime_within_1ms_pct", "life<1ms %", "{:.1f}"),
            ("lifetime_within_10ms_pct", "life<10ms %", "{:.1f}"), ("us_per_event", "us/event", "{:.3f}"),
            ("events_per_s", "events/s", "{:.3g}")]


def format_table(rows) -> str:
    """The rows as an aligned text table (what ``snn flow-eval`` prints); "-" where a value is nan."""
    cols = [c for c in _COLUMNS if any(c[0] in r for r in rows)]
    table = [[head for _, head, _ in cols]]
    for r in rows:
        cells = []
        for key, _, f in cols:
            v = r.get(key, float("nan"))
            cells.append("-" if v is None or (isinstance(v, float) and np.isnan(v)) else f.format(v))
        table.append(cells)
    widths = [max(len(row[i]) for row in table) for i in range(len(cols))]
    return "\n".join("  ".join(c.rjust(wd) if i else c.ljust(wd) for i, (c, wd) in enumerate(zip(row, widths)))
                     for row in table)
