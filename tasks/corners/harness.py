"""The evaluation harness: run every detector on one input and report one row (a dict) per detector.

Inputs: a file path (any format ``encoders`` reads), a scene name (``encoders.scenes``; its exact corners
then give precision / recall), a ``Recording``, a ``Scene``, or an event array with ``width``/``height``.
"""
from __future__ import annotations

import os
import time

import numpy as np

import encoders

from .arcstar import ArcStar
from .efast import EFast
from .harris import Harris
from .metrics import feature_track_mask, reduction_pct, truth_scores
from .spiking import SpikingCorners

DETECTORS = {"snn": SpikingCorners, "efast": EFast, "arc": ArcStar, "harris": Harris}
PRIMARY_RADIUS = 3.5  # precision_pct / recall_pct are reported at this radius (px); 2 px is in the extras


def make_detector(name: str, width: int, height: int, **params):
    """A fresh stateful detector by name (``snn``, ``efast``, ``arc``, ``harris``)."""
    try:
        cls = DETECTORS[name]
    except KeyError:
        raise ValueError(f"unknown corner detector {name!r}; known: {', '.join(DETECTORS)}") from None
    return cls(width, height, **params)


def load_input(source, width=None, height=None, seed: int = 0, **scene_params):
    """(events, width, height, truth or None, label) for any supported input."""
    from encoders import scenes

    if isinstance(source, scenes.Scene):
        rec = source.events(seed=seed).read()
        return rec.events, source.width, source.height, source.truth, source.name
    if isinstance(source, encoders.Recording):
        return (source.events, *encoders.sensor_size(source, width, height), None, source.path or "recording")
    if isinstance(source, np.ndarray):
        if width is None or height is None:
            raise ValueError("an event array needs width and height")
        return encoders.as_events(source), int(width), int(height), None, "array"
    src = os.fspath(source)
    if not os.path.exists(src) and src in scenes.list_scenes():
        return load_input(scenes.get(src, **scene_params), seed=seed)
    rec = encoders.read(src)
    w, h = encoders.sensor_size(rec, width, height)  # headerless formats: the sensor holding every event
    return rec.events, w, h, None, os.path.basename(src)


TIMING_BUDGET_S = 2.0   # repeats beyond the first run only while the runs so far took less than this


def time_detector(make, events, repeats: int = 3, tick=None):
    """(mask, seconds per event): the median over up to ``repeats`` runs of a fresh detector, after JIT
    warm-up. A run longer than TIMING_BUDGET_S is its own steady measurement, so further repeats are made
    only while the runs so far took less (a 13 M-event input is run once, a scene three times); ``tick()`` is
    called after each of the ``repeats`` slots (progress)."""
    make().process(events[: min(len(events), 2000)])  # compile / warm the kernel
    times, mask = [], None
    for k in range(max(1, repeats)):
        if k and sum(times) >= TIMING_BUDGET_S:
            if tick is not None:
                tick()
            continue
        det = make()
        t0 = time.perf_counter()
        mask = det.process(events)
        times.append(time.perf_counter() - t0)
        if tick is not None:
            tick()
    return mask, float(np.median(times)) / max(len(events), 1)


def evaluate(source, detectors=tuple(DETECTORS), width=None, height=None, seed: int = 0, repeats: int = 3,
             detector_params: dict | None = None, ft_params: dict | None = None, radii=(2.0, PRIMARY_RADIUS),
             truth=None, masks: dict | None = None, progress: bool = False, **scene_params) -> list[dict]:
    """One row per detector: detector, events, corners, reduction_pct, ft_pct, precision_pct, recall_pct
    (at 3.5 px; nan without ground truth), us_per_event, events_per_s, and extras (precision / recall /
    coverage at each radius, dist_px). ``detector_params``: {name: {param: value}}. ``truth`` gives the
    ground truth of an event array or Recording (a scene brings its own); a ``masks`` dict receives each
    detector's corner mask over the input events. ``progress``: tqdm bars (on a terminal only) for the
    detector runs and the feature-track metric."""
    events, w, h, scene_truth, label = load_input(source, width, height, seed=seed, **scene_params)
    truth = scene_truth if truth is None else truth
    detector_params = detector_params or {}
    dist = ids = None
    if truth is not None and hasattr(truth, "nearest_corner"):
        dist, ids = truth.nearest_corner(events)
    rows = []
    bar = _bar(progress, len(detectors) * (max(1, repeats) + 1), "detectors", "run")
    for name in detectors:
        params = detector_params.get(name, {})
        if bar is not None:
            bar.set_description(f"corners-eval: {name}")
        mask, s_per_ev = time_detector(lambda: make_detector(name, w, h, **params), events, repeats,
                                       None if bar is None else (lambda: bar.update(1)))
        corners = events[mask]
        if masks is not None:
            masks[name] = mask
        ft_bar = _bar(progress, len(corners), f"feature tracks ({name})", "corner")
        ft = 100.0 * float(feature_track_mask(corners, progress=None if ft_bar is None else ft_bar.update,
                                              **(ft_params or {})).mean()) if len(corners) else float("nan")
        if ft_bar is not None:
            ft_bar.close()
        if bar is not None:
            bar.update(1)
        row = {"input": label, "detector": name, "events": int(len(events)), "corners": int(mask.sum()),
               "reduction_pct": reduction_pct(len(events), int(mask.sum())), "ft_pct": ft,
               "precision_pct": float("nan"), "recall_pct": float("nan"),
               "us_per_event": s_per_ev * 1e6, "events_per_s": (1.0 / s_per_ev) if s_per_ev > 0 else float("inf")}
        if dist is not None:
            scores = truth_scores(events, mask, dist, ids, radii=radii)
            key = f"{PRIMARY_RADIUS:g}"
            row["precision_pct"] = scores[f"precision_pct@{key}"]
            row["recall_pct"] = scores[f"recall_pct@{key}"]
            row.update(scores)
        rows.append(row)
    if bar is not None:
        bar.close()
    return rows


def _bar(progress, total, desc, unit):
    if not progress:
        return None
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit=unit, unit_scale=True, leave=False, disable=None)


_COLUMNS = [("detector", "detector", "{}"), ("events", "events", "{:d}"), ("corners", "corners", "{:d}"),
            ("reduction_pct", "reduction %", "{:.1f}"), ("ft_pct", "FT %", "{:.1f}"),
            ("precision_pct", "precision %", "{:.1f}"), ("recall_pct", "recall %", "{:.1f}"),
            ("precision_pct@2", "prec@2 %", "{:.1f}"), ("recall_pct@2", "rec@2 %", "{:.1f}"),
            ("dist_px", "dist px", "{:.2f}"), ("us_per_event", "us/event", "{:.3f}"),
            ("events_per_s", "events/s", "{:.3g}")]


def format_table(rows) -> str:
    """The rows as an aligned text table (what ``snn corners-eval`` prints); "-" where a value is nan."""
    cols = [c for c in _COLUMNS if any(c[0] in r for r in rows)]
    table = [[head for _, head, _ in cols]]
    for r in rows:
        cells = []
        for key, _, f in cols:
            v = r.get(key, float("nan"))
            cells.append("-" if isinstance(v, float) and np.isnan(v) else f.format(v))
        table.append(cells)
    widths = [max(len(row[i]) for row in table) for i in range(len(cols))]
    return "\n".join("  ".join(c.rjust(wd) if i else c.ljust(wd) for i, (c, wd) in enumerate(zip(row, widths)))
                     for row in table)
