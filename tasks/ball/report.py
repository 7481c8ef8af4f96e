"""What ``snn task run BallDodge-v0`` writes, and the figures of the ball-dodging evaluation.

- ``rows(records)``: one flat dict per episode, from ``tasks.ball.evaluate.run_episode`` records or from
  the task runner's ``EpisodeRecord`` (its ``final_info``, where ``Dodger.end_episode`` puts the decision);
- ``summary_json(records)``: exactly the five figures of the issue (``episodes``,
  ``hit_prediction_recall_pct``, ``hit_prediction_precision_pct``, ``median_decision_ms``,
  ``dodge_success_pct``), JSON-ready (NaN -> null);
- ``summary(records, env)``: the task runner's summary (``success`` per episode: a would-be hit dodged or
  a miss left alone; the metric ``dodge_success_pct``; the other figures as extras);
- ``plots(records, env, out_dir, label)``: ``decision_time.png`` (histogram of the decision time after the
  ball's first event per controller, median marked, the 15 ms target drawn) and ``accuracy_vs_speed.png``
  (correct predictions per throw-speed bin, with the counts), one controller or several overlaid
  (``plots_compare``), plus ``dodge_summary.json`` (``summary_json``) and ``throws.json`` (``rows``).

``snn task run BallDodge-v0 --controller snn|ekf --episodes N --out DIR`` (``tasks.envs.runner`` and
``mahowald.cli.task``, shared with the other tasks) writes ``episode.mp4`` (the first throw: world views
with the true and predicted paths, both cameras' events), the runner's ``summary.json`` (``dodge_success_pct``
at the top, the other figures under ``summary``) and the files of ``plots``.
"""
from __future__ import annotations

import json
import math
import os

import numpy as np

from .evaluate import clean, summary as _summary

SPEED_BINS = (5.0, 10.0, 15.0, 20.0, 25.0, 30.0)
COLORS = {"snn": (255, 140, 0), "ekf": (150, 0, 200)}       # RGB, as tasks.demo


def _row(rec) -> dict:
    if isinstance(rec, dict):
        return rec
    info = rec.final_info
    th = info.get("throw", {})
    d = info.get("decision") or {}
    first = float(info.get("first_ball_event_t", -1.0))
    t = d.get("t")
    return {"seed": rec.seed, "speed": th.get("speed"), "distance": th.get("distance"),
            "closest": th.get("closest"), "flight_time": th.get("flight_time"),
            "would_hit": bool(info.get("would_hit")), "hit": bool(info.get("hit")), "first_ball_event_t": first,
            "decision_t": t, "label": d.get("label"), "dodge": d.get("dodge", 0), "forced": d.get("forced", False),
            "revised": d.get("revised", False), "redirected": d.get("redirected", False),
            "decision_ms": (t - first) * 1e3 if t is not None and first >= 0 else None,
            "sim_s": rec.sim_s, "cpu_s": rec.controller_cpu_s + rec.env_cpu_s, "env_cpu_s": rec.env_cpu_s}


def rows(records) -> list[dict]:
    return [_row(r) for r in records]


def summary_json(records) -> dict:
    """The issue's five figures, JSON-ready."""
    return clean(_summary(rows(records)))


def summary(records, env=None) -> dict:
    """The task runner's summary (``tasks.envs.runner.evaluate``): ``success`` per episode, the metric
    ``dodge_success_pct`` and the other figures."""
    rs = rows(records)
    out = dict(_summary(rs))
    out.pop("episodes")
    out["success"] = [bool((r["label"] == "hit") == r["would_hit"] and not r["hit"]) for r in rs]
    return clean(out)


# -- pictures ------------------------------------------------------------------------------------------
def _canvas(w, h):
    return np.full((h, w, 3), 255, np.uint8)


def _text(img, s, org, scale=0.45, color=(0, 0, 0)):
    import cv2
    cv2.putText(img, s, org, cv2.FONT_HERSHEY_SIMPLEX, scale, color, 1, cv2.LINE_AA)


def _axes(img, x0, y0, x1, y1, xticks, yticks, xlabel, ylabel, fx, fy):
    import cv2
    cv2.rectangle(img, (x0, y0), (x1, y1), (0, 0, 0), 1)
    for v in xticks:
        x = int(round(fx(v)))
        cv2.line(img, (x, y1), (x, y1 + 4), (0, 0, 0), 1)
        _text(img, f"{v:g}", (x - 8, y1 + 18), 0.4)
    for v in yticks:
        y = int(round(fy(v)))
        cv2.line(img, (x0 - 4, y), (x0, y), (0, 0, 0), 1)
        cv2.line(img, (x0, y), (x1, y), (230, 230, 230), 1)
        _text(img, f"{v:g}", (x0 - 34, y + 4), 0.4)
    _text(img, xlabel, ((x0 + x1) // 2 - 60, y1 + 38), 0.45)
    _text(img, ylabel, (6, y0 - 10), 0.45)


def decision_histogram(series: dict, path: str, bin_ms: float = 2.0, title: str = "") -> str:
    """``series``: {label: rows}. Histogram of ``decision_ms`` per label (bars side by side), the median
    of each as a vertical line; written as PNG."""
    import cv2
    W, H = 760, 420
    img = _canvas(W, H)
    x0, y0, x1, y1 = 60, 50, W - 20, H - 60
    lat = {k: np.array([r["decision_ms"] for r in rs if r["decision_ms"] is not None], float) for k, rs in series.items()}
    allv = np.concatenate([v for v in lat.values() if len(v)] or [np.zeros(1)])
    top = max(20.0, float(np.ceil(np.percentile(allv, 98) / 10) * 10))
    edges = np.arange(0.0, top + bin_ms, bin_ms)
    counts = {k: np.histogram(np.clip(v, 0, top - 1e-9), edges)[0] for k, v in lat.items()}
    cmax = max([c.max() for c in counts.values()] + [1])
    fx = (lambda v: x0 + (x1 - x0) * v / top)
    fy = (lambda c: y1 - (y1 - y0) * c / (cmax * 1.1))
    step = max(1, int(math.ceil(cmax / 6)))
    _axes(img, x0, y0, x1, y1, np.arange(0, top + 1e-9, 10 if top <= 100 else 20), range(0, int(cmax * 1.1) + 1, step),
          "decision time after the ball's first event (ms)", "throws", fx, fy)
    n = len(counts)
    for j, (k, c) in enumerate(counts.items()):
        col = COLORS.get(k, (60, 60, 200))[::-1]
        for i, cnt in enumerate(c):
            if cnt:
                a = fx(edges[i]) + (fx(edges[i + 1]) - fx(edges[i])) * j / n
                b = fx(edges[i]) + (fx(edges[i + 1]) - fx(edges[i])) * (j + 1) / n
                cv2.rectangle(img, (int(a) + 1, int(fy(cnt))), (int(b) - 1, y1), col, -1)
        if len(lat[k]):
            med = float(np.median(lat[k]))
            cv2.line(img, (int(fx(min(med, top))), y0), (int(fx(min(med, top))), y1), col, 2)
            # the legend in the right half, clear of the bars near the target
            _text(img, f"{k}: median {med:.1f} ms (n = {len(lat[k])})", ((x0 + x1) // 2, y0 + 20 + 18 * j), 0.45, col)
    cv2.line(img, (int(fx(15)), y0), (int(fx(15)), y1), (0, 160, 0), 1, cv2.LINE_AA)
    _text(img, "15 ms target (green line)", ((x0 + x1) // 2, y0 + 20 + 18 * n), 0.4, (0, 130, 0))
    _text(img, title or "BallDodge-v0: decision time", (x0, 30), 0.55)
    cv2.imwrite(path, img)
    return path


def accuracy_vs_speed(series: dict, path: str, title: str = "") -> str:
    """Correct hit / miss predictions (%) per throw-speed bin for each label, counts written on the bars."""
    import cv2
    W, H = 760, 420
    img = _canvas(W, H)
    x0, y0, x1, y1 = 60, 62 + 18 * len(series), W - 20, H - 60          # the legend above the bars
    bins = np.asarray(SPEED_BINS)
    fx = (lambda v: x0 + (x1 - x0) * (v - bins[0]) / (bins[-1] - bins[0]))
    fy = (lambda p: y1 - (y1 - y0) * p / 100.0)
    _axes(img, x0, y0, x1, y1, bins, range(0, 101, 20), "throw speed (m/s, horizontal)",
          "correct predictions (%)", fx, fy)
    n = len(series)
    for j, (k, rs) in enumerate(series.items()):
        col = COLORS.get(k, (60, 60, 200))[::-1]
        sp = np.array([r["speed"] for r in rs], float)
        ok = np.array([(r["label"] == "hit") == r["would_hit"] for r in rs], bool)
        for i in range(len(bins) - 1):
            m = (sp >= bins[i]) & (sp < bins[i + 1] + (1e-9 if i == len(bins) - 2 else 0))
            if not m.any():
                continue
            pct = 100.0 * ok[m].mean()
            a = fx(bins[i]) + (fx(bins[i + 1]) - fx(bins[i])) * (0.1 + 0.8 * j / n)
            b = fx(bins[i]) + (fx(bins[i + 1]) - fx(bins[i])) * (0.1 + 0.8 * (j + 1) / n)
            cv2.rectangle(img, (int(a) + 1, int(fy(pct))), (int(b) - 1, y1), col, -1)
            _text(img, f"{ok[m].sum()}/{m.sum()}", (int(a) + 2, int(fy(pct)) - 4), 0.35)
        _text(img, f"{k}: {100.0 * ok.mean():.1f} % of {len(rs)}", ((x0 + x1) // 2, 52 + 18 * j), 0.45, col)
    _text(img, title or "BallDodge-v0: hit / miss prediction accuracy against throw speed", (x0, 30), 0.55)
    cv2.imwrite(path, img)
    return path


def plots(records, env, out_dir: str, label: str = "controller") -> list[str]:
    """What ``snn task run BallDodge-v0`` writes beside its ``summary.json`` and MP4: the decision-time
    histogram and the accuracy against speed (PNG), ``dodge_summary.json`` (exactly the five figures) and
    ``throws.json`` (one row per throw)."""
    rs = rows(records)
    files = plots_compare({label: rs}, out_dir)
    files.append(write_json(os.path.join(out_dir, "dodge_summary.json"), summary_json(rs)))
    files.append(write_json(os.path.join(out_dir, "throws.json"), rs))
    return files


def plots_compare(series: dict, out_dir: str) -> list[str]:
    os.makedirs(out_dir, exist_ok=True)
    series = {k: rows(v) for k, v in series.items()}
    return [decision_histogram(series, os.path.join(out_dir, "decision_time.png")),
            accuracy_vs_speed(series, os.path.join(out_dir, "accuracy_vs_speed.png"))]


# -- files ---------------------------------------------------------------------------------------------
def write_json(path: str, obj) -> str:
    """``obj`` (NaN -> null) as JSON at ``path``, atomically (``encoders._atomic``)."""
    from encoders import _atomic
    with _atomic.atomic_output(path) as tmp, open(tmp, "w") as f:
        json.dump(clean(obj), f, indent=1)
    return path


def make_controller(name: str, env=None, **options):
    """The controller ``name`` of the task (``snn``: ``spiking.SNNDodger``, ``ekf``:
    ``controllers.EKFDodger``), as ``tasks.envs.make_controller`` builds it."""
    from ..envs.registry import get_task, load
    spec = get_task("BallDodge-v0")
    if name not in spec.controllers:
        raise ValueError(f"unknown controller {name!r} for BallDodge-v0 (known: {', '.join(spec.controllers)})")
    return load(spec.controllers[name])(env, **options)


__all__ = ["rows", "summary", "summary_json", "plots", "plots_compare", "decision_histogram", "accuracy_vs_speed",
           "make_controller", "write_json"]
