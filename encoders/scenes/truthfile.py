"""Writing a scene's events with its ground truth beside them: ``OUT`` (any writable event format) plus
``OUT-stem.truth.npz`` (arrays) and ``OUT-stem.truth.json`` (what each array means)."""
from __future__ import annotations

import dataclasses
import json
import os

import numpy as np

from .._atomic import atomic_output
from ..io import write
from ..simulator import get_sensor

COORDINATES = ("pixel-centre coordinates: the centre of pixel column x is at x, y points down; times in "
               "seconds in truth arrays, microseconds in events")


def truth_paths(out) -> tuple[str, str]:
    stem = os.path.splitext(os.fspath(out))[0]
    return stem + ".truth.npz", stem + ".truth.json"


def simulate_to_file(scene, out, seed: int = 0, sensor="ideal", chunk_us: int = 10_000, truth_rate_hz: float = 1000.0,
                     progress: bool = False, format: str | None = None, **sensor_overrides) -> dict:
    """Simulate ``scene``, write its events to ``out`` and its truth beside them; returns a report
    (events written, the truth paths, the simulator's counters)."""
    sens = get_sensor(sensor, **sensor_overrides)
    stream = scene.events(seed=seed, sensor=sens, chunk_us=chunk_us, progress=progress)
    per_event: dict[str, list] = {}

    def chunks():
        for c in stream:
            for k, v in scene.truth.per_event(c).items():
                per_event.setdefault(k, []).append(v)
            yield c

    meta = {"scene": scene.name, "sensor": sens.name, "seed": int(seed)}
    report = write(out, chunks(), format=format, width=scene.width, height=scene.height, meta=meta)
    arrays = {k: np.asarray(v) for k, v in scene.truth.arrays(truth_rate_hz).items()}
    for k, parts in per_event.items():
        arrays[f"event_{k}"] = np.concatenate(parts)
    npz, js = truth_paths(out)
    with atomic_output(npz) as tmp, open(tmp, "wb") as f:   # atomic, like the events file
        np.savez_compressed(f, **arrays)
    fields = scene.truth.describe()
    doc = {
        "scene": scene.name, "params": _jsonable(scene.params), "sensor": _jsonable(dataclasses.asdict(sens)),
        "seed": int(seed), "events_file": os.path.basename(os.fspath(out)), "events": report["events"],
        "width": scene.width, "height": scene.height, "duration_s": scene.duration,
        "truth_rate_hz": truth_rate_hz, "coordinates": COORDINATES,
        "per_event": "arrays named event_* have one row per event of the events file, in file order, "
                     "evaluated at each event's timestamp and pixel centre (noise events included)",
        "simulator": _jsonable(dict(stream.meta.get("simulator", {}))),
        "fields": {k: {"meaning": fields.get(k, ""), "shape": list(a.shape), "dtype": str(a.dtype)}
                   for k, a in arrays.items()},
    }
    with atomic_output(js) as tmp, open(tmp, "w") as f:
        json.dump(doc, f, indent=1)
    return {**report, "truth": npz, "truth_json": js, "simulator": doc["simulator"]}


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x
