"""Training runs as folders: what ``snn train`` / ``snn evaluate`` / ``snn export`` do, as functions.

``train_run(data, out, dataset="list", model="nmnist")`` opens the dataset (``encoders.datasets``), holds out a
seeded stratified validation split, decodes every sample once into the cache (corrupt files are listed and
left out), bins samples on the model's grid (``ToFrame``: ``n_steps`` steps of ``dt`` from ``t = 0``) with the
recipe's augmentation on the training part, builds the model (``snn.models``) and trains it
(``snn.trainer.Trainer``). The run folder holds ``config.json`` (everything needed to rebuild the data
pipeline and the model), ``model.h5`` (``snn.save``), ``checkpoint.pt``, the logs and the pictures.

``evaluate_run(run, data)`` reads another folder of samples the same way (no augmentation; labels matched to
the run's classes by name) and classifies them with the clocked engine, or with the event engine fed the
raw events (``engine="event"``). ``export_run(run, path)`` writes the trained network as a NIR file.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

from encoders import datasets
from encoders.datasets import transforms as T

from . import models
from .trainer import TrainConfig, Trainer, distributed_context

CONFIG = "config.json"
MODEL = "model.h5"
_TRAIN_KEYS = {f for f in TrainConfig.__dataclass_fields__}


def _read_config(run) -> dict:
    path = Path(run) / CONFIG
    if not path.is_file():
        raise FileNotFoundError(f"{run}: not a training run folder (no {CONFIG}; make one with snn train)")
    return json.loads(path.read_text())


def _cache(cache):
    if cache is None or cache is False:
        return None
    return True if cache is True else cache


def grid_transform(cfg: dict) -> T.ToFrame:
    """The run's binning: ``n_steps`` frames of ``dt`` from ``t_start`` on its sensor."""
    w, h = cfg["sensor_size"]
    return T.ToFrame(dt_us=int(round(cfg["dt"] * 1e6)), t_start=int(cfg.get("t_start", 0)),
                     n_steps=int(cfg["n_steps"]), sensor_size=(int(w), int(h)))


def train_run(data, out, dataset: str = "list", model: str = "nmnist", split: str | None = None,
              resume: bool = False, cache=True, progress=None, augment: bool = True, model_options=None,
              val_fraction: float | None = None, dt: float | None = None, n_steps: int | None = None,
              **train_settings) -> dict:
    """Train ``model`` on the samples in ``data`` into the run folder ``out`` (see the module docstring).
    ``train_settings`` are ``TrainConfig`` fields (epochs, lr, batch_size, ...); unset ones come from the
    model's recipe (``snn.models.RECIPES``), or from the run's own ``config.json`` when resuming. Returns
    ``{"run", "epochs", "history", "final", "skipped", "wall_seconds"}``."""
    out = Path(out)
    rank, _ = distributed_context()
    if not resume and (out / "checkpoint.pt").exists():
        raise ValueError(f"{out} already holds a training run (checkpoint.pt): continue it with resume "
                         "(snn train --resume) or choose another folder")
    saved = _read_config(out) if resume else None
    if saved is not None:
        dataset, model, split = saved["dataset"], saved["model"], saved.get("split")
    if model not in models.RECIPES:
        raise ValueError(f"unknown model {model!r} (one of {', '.join(models.MODELS)})")
    recipe = dict(models.RECIPES[model])
    base = saved["train"] if saved is not None else {k: recipe[k] for k in recipe if k in _TRAIN_KEYS}
    settings = {**base, **{k: v for k, v in train_settings.items() if v is not None}}
    unknown = set(settings) - _TRAIN_KEYS
    if unknown:
        raise ValueError(f"unknown training settings {sorted(unknown)}")
    cfg = TrainConfig.from_dict(settings)
    grid = saved or {"dt": dt or recipe["dt"], "n_steps": n_steps or recipe["n_steps"], "t_start": 0}
    val_fraction = saved["val_fraction"] if saved is not None else (
        recipe["val_fraction"] if val_fraction is None else float(val_fraction))
    aug_specs = saved["augment"] if saved is not None else (recipe["augment"] if augment else [])

    ds = datasets.open_dataset(dataset, data, split, cache=_cache(cache), seed=cfg.seed)
    if val_fraction > 0:
        train, val = ds.split(val_fraction, seed=cfg.seed)
    else:
        train, val = ds, None
    report = ds.prepare(progress=progress if progress is not None else "auto") if rank == 0 else {"skipped": []}
    if _world() > 1:
        report = _broadcast(report)
    size = tuple(saved["sensor_size"]) if saved is not None else (
        recipe.get("sensor_size") or ds.sensor_size or report["sensor_size"])
    if size is None:
        raise datasets.DatasetError(f"{data}: no usable samples")
    bad = [r["path"] for r in report["skipped"]]
    train = train.without(bad)
    val = val.without(bad) if val is not None else None
    conf = {"dataset": dataset, "data": os.path.abspath(os.fspath(data)), "split": split, "model": model,
            "model_options": dict(saved["model_options"] if saved is not None else (model_options or {})),
            "classes": ds.classes, "sensor_size": [int(size[0]), int(size[1])], "dt": float(grid["dt"]),
            "n_steps": int(grid["n_steps"]), "t_start": int(grid.get("t_start", 0)), "augment": aug_specs,
            "val_fraction": val_fraction, "train": cfg.to_dict(),
            "loss": cfg.loss if isinstance(cfg.loss, str) else "callable"}
    to_frame = grid_transform(conf)
    train = train.with_transform(T.from_spec(aug_specs) + [to_frame])
    if val is not None:
        val = val.with_transform([to_frame])
    opts = {"input_shape": (2, conf["sensor_size"][1], conf["sensor_size"][0]), "n_classes": len(ds.classes),
            "dt": conf["dt"], "seed": cfg.seed, **conf["model_options"]}
    net = models.build(model, **opts)
    trainer = Trainer(net, train, val, config=cfg, out=out, resume=resume, progress=progress, classes=ds.classes,
                      run_info={"data": {"dataset": dataset, "path": conf["data"], "samples": len(ds),
                                         "decode_skipped": report["skipped"]}})
    trainer.note_skipped(report["skipped"])
    if rank == 0:                  # after Trainer: a refused resume leaves the folder as it was
        from .trainer import _atomic_write
        _atomic_write(out / CONFIG, json.dumps(conf, indent=1).encode())
    try:
        history = trainer.fit()
    except BaseException:
        trainer.close(wait=False)
        raise
    trainer.close()
    info = json.loads((out / "run.json").read_text()) if rank == 0 and (out / "run.json").is_file() else {}
    return {"run": str(out), "epochs": trainer.epoch, "history": history, "final": info.get("final", {}),
            "skipped": info.get("skipped", report["skipped"]), "wall_seconds": info.get("wall_seconds"),
            "cpu_seconds": info.get("cpu_seconds"), "net": net}


def _world() -> int:
    import torch.distributed as dist
    return dist.get_world_size() if dist.is_available() and dist.is_initialized() else 1


def _broadcast(obj):
    import torch.distributed as dist
    box = [obj]
    dist.broadcast_object_list(box, src=0)
    return box[0]


def load_run(run):
    """``(network, config)`` of a run folder."""
    from .io import load
    conf = _read_config(run)
    path = Path(run) / MODEL
    if not path.is_file():
        raise FileNotFoundError(f"{run}: no {MODEL} (the run has not finished an epoch of snn train)")
    return load(path), conf


def evaluate_run(run, data, dataset: str | None = None, split: str | None = None, engine: str = "clocked",
                 mode: str = "clocked", batch_size: int = 64, cache=True, progress=None, limit: int | None = None) -> dict:
    """Accuracy of the run's network on the samples in ``data``: ``{"accuracy", "loss", "samples", "skipped",
    "engine", "seconds", ...}``. ``dataset``: the loader (default: the run's); ``engine``: ``"clocked"`` or
    ``"event"`` (``mode`` ``"exact"`` or ``"clocked"``, see ``snn.evaluation``)."""
    from .evaluation import evaluate_clocked, evaluate_events
    if engine not in ("clocked", "event"):
        raise ValueError(f"engine must be 'clocked' or 'event', not {engine!r}")
    net, conf = load_run(run)
    kind = dataset or conf["dataset"]
    if split is None and kind in ("nmnist", "ncars", "gesture") and kind == conf["dataset"]:
        split = "test"
    ds = datasets.open_dataset(kind, data, split, cache=_cache(cache))
    ds = datasets.relabel(ds, conf["classes"])
    if limit is not None:
        ds = ds.subset(range(min(int(limit), len(ds))))
    w, h = conf["sensor_size"]
    if engine == "clocked":
        res = evaluate_clocked(net, ds.with_transform([grid_transform(conf)]), batch_size=batch_size,
                               loss=conf.get("loss", "readout"), progress=progress)
    else:
        check = _InsideSensor(int(w), int(h))
        res = evaluate_events(net, ds.with_transform([check]), dt=conf["dt"], n_steps=conf["n_steps"],
                              t_start=conf.get("t_start", 0), mode=mode, loss=conf.get("loss", "readout"),
                              progress=progress)
    res["skipped_files"] = sorted(ds.skipped.items())
    return res


class _InsideSensor(T.Transform):
    """Passes events through; a sample with events outside the run's sensor is refused (and skipped)."""

    def __init__(self, width, height):
        self.width, self.height = width, height

    def __call__(self, events, size=None, rng=None):
        if len(events) and (int(events["x"].max()) >= self.width or int(events["y"].max()) >= self.height):
            raise datasets.SampleError(f"events outside the network's {self.width}x{self.height} input")
        return events


def export_run(run, path, strict: bool = True) -> Path:
    """Write the run's trained network to ``path`` as a NIR file (``nir.write``, atomically)."""
    import nir
    net, _ = load_run(run)
    from encoders._atomic import atomic_output
    path = Path(path)
    if path.parent and not path.parent.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
    graph = net.to_nir(strict=strict)
    with atomic_output(path) as tmp:               # written whole or not at all
        nir.write(tmp, graph)
    return path
