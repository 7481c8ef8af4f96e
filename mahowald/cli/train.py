"""``snn train``, ``snn evaluate``, ``snn export``: train a spiking network on an event dataset, measure it on
either engine, export it to NIR. A thin layer over ``snn.train.train_run`` / ``evaluate_run`` /
``export_run`` (``snn/runs.py``)."""
from __future__ import annotations

import json
import sys

from . import CLIError
from ._args import positive_duration

KINDS = ("nmnist", "ncaltech101", "ncars", "gesture", "folder", "list")   # encoders.datasets.LOADERS
# the names of snn.models.MODELS, snn.trainer.OPTIMIZERS / SCHEDULES, written out so that building the parser
# does not import torch (a test checks that they agree)
MODELS = ("dense", "gesture", "nmnist")
OPTIMIZERS = ("adam", "adamw", "sgd")
SCHEDULES = ("none", "step", "cosine", "onecycle", "plateau")


def register(sub):

    p = sub.add_parser("train", help="train a spiking network on an event dataset (BPTT, clocked engine)",
                       description="Train MODEL on the event samples in DIR into the run folder RUN (config.json, "
                                   "model.h5, checkpoint.pt, history.csv/json, run.json, curves.png, "
                                   "confusion.png, raster.png). Unset options come from the model's recipe. "
                                   "Under torchrun the work is shared by the processes (DDP).")
    p.add_argument("--data", required=True, metavar="DIR", help="the dataset folder (or list file)")
    p.add_argument("--dataset", choices=KINDS, default="list", help="its layout (default: list)")
    p.add_argument("--split", default=None, help="which part of the dataset (nmnist/ncars: train|test; default train)")
    p.add_argument("--model", choices=MODELS, default="nmnist", help="network (default: nmnist)")
    p.add_argument("--out", required=True, metavar="RUN", help="the run folder to write")
    p.add_argument("--resume", action="store_true", help="continue RUN from its last checkpoint")
    p.add_argument("--epochs", type=int, default=None)
    p.add_argument("--batch-size", type=int, default=None, help="global batch size")
    p.add_argument("--lr", type=float, default=None, help="learning rate (the peak for --schedule onecycle)")
    p.add_argument("--optimizer", choices=OPTIMIZERS, default=None)
    p.add_argument("--schedule", choices=SCHEDULES, default=None)
    p.add_argument("--weight-decay", type=float, default=None)
    p.add_argument("--grad-clip", type=float, default=None, help="max global gradient norm")
    p.add_argument("--patience", type=int, default=None, help="early stopping: epochs without improvement")
    p.add_argument("--loss", choices=("readout", "count"), default=None)
    p.add_argument("--val-fraction", type=float, default=None, help="stratified held-out fraction (default 0.2)")
    p.add_argument("--dt", type=positive_duration, default=None,
                   help="time step of the input grid (seconds; 30ms, 250us suffixes; default: the recipe's)")
    p.add_argument("--steps", type=int, default=None, help="time steps per sample")
    p.add_argument("--no-augment", action="store_true", help="train without the recipe's augmentation")
    p.add_argument("--seed", type=int, default=None, help="seed of weights, split, order, augmentation (default 0)")
    p.add_argument("--device", default=None, help="cpu (default) or cuda[:N]")
    p.add_argument("--amp", choices=("auto", "off", "on", "bf16"), default=None,
                   help="mixed precision (auto: float16 on CUDA only)")
    p.add_argument("--workers", type=int, default=None, help="DataLoader worker processes (default 0)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    _cache_args(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("evaluate", help="accuracy of a trained run on a folder of samples (clocked or event engine)",
                       description="Classify the samples in DIR with the network of RUN. --engine event feeds each "
                                   "sample's raw events to the event-driven engine.")
    p.add_argument("run", metavar="RUN")
    p.add_argument("--data", required=True, metavar="DIR")
    p.add_argument("--dataset", choices=KINDS, default=None, help="layout of DIR (default: the run's)")
    p.add_argument("--split", default=None, help="part of the dataset (default: test for nmnist/ncars/gesture)")
    p.add_argument("--engine", choices=("clocked", "event"), default="clocked")
    p.add_argument("--event-mode", choices=("clocked", "exact"), default="clocked",
                   help="event engine on the training grid (clocked, default: the clocked engine's spikes "
                        "exactly) or in continuous time (exact)")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--limit", type=int, default=None, help="only the first N samples")
    _cache_args(p)
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--json", action="store_true",
                   help="print {accuracy, loss, samples, skipped, engine, seconds} as JSON")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("export", help="write a trained run's network as a NIR file")
    p.add_argument("run", metavar="RUN")
    p.add_argument("--nir", required=True, metavar="OUT.nir")
    p.set_defaults(func=cmd_export)


def _cache_args(p):
    g = p.add_mutually_exclusive_group()
    g.add_argument("--cache", default=None, metavar="DIR",
                   help="decode-once cache folder (default: $MAHOWALD_DATASET_CACHE or ~/.cache/mahowald/datasets)")
    g.add_argument("--no-cache", action="store_true", help="decode every sample on every use")


def _cache(args):
    return None if args.no_cache else (args.cache or True)


def _wrap(fn, *a, **k):
    from encoders.datasets import DatasetError
    try:
        return fn(*a, **k)
    except DatasetError as e:
        raise CLIError(str(e)) from None


def cmd_train(args):
    from snn.train import train_run
    if args.epochs is not None and args.epochs < 0:
        raise CLIError("--epochs must be >= 0")
    settings = {"epochs": args.epochs, "batch_size": args.batch_size, "lr": args.lr, "optimizer": args.optimizer,
                "schedule": args.schedule, "weight_decay": args.weight_decay, "grad_clip": args.grad_clip,
                "patience": args.patience, "loss": args.loss, "seed": args.seed, "device": args.device,
                "amp": args.amp, "workers": args.workers, "threads": args.threads}
    progress = False if args.no_progress else None
    import logging
    lines = logging.StreamHandler(sys.stderr)          # one line per epoch, also without a terminal
    lines.setFormatter(logging.Formatter("%(message)s"))
    logger = logging.getLogger("snn.train")
    logger.addHandler(lines)
    logger.setLevel(logging.INFO)
    try:
        res = _wrap(train_run, args.data, args.out, dataset=args.dataset, model=args.model, split=args.split,
                    resume=args.resume, cache=_cache(args), progress=progress, augment=not args.no_augment,
                    val_fraction=args.val_fraction, dt=args.dt, n_steps=args.steps, **settings)
    finally:
        logger.removeHandler(lines)
    import torch.distributed as dist
    if dist.is_available() and dist.is_initialized() and dist.get_rank() != 0:
        return 0
    final, last = res["final"], (res["history"][-1] if res["history"] else {})
    summary = {"run": res["run"], "epochs": res["epochs"], "val_accuracy": final.get("accuracy"),
               "val_loss": final.get("loss"), "val_samples": final.get("samples"),
               "train_accuracy": last.get("train_accuracy"), "skipped": len(res["skipped"]),
               "seconds": res["wall_seconds"], "cpu_seconds": res["cpu_seconds"]}
    if args.json:
        print(json.dumps(summary))
        return 0
    for s in res["skipped"]:
        print(f"warning: skipped {s['path']}: {s['reason']}", file=sys.stderr)
    acc = "-" if summary["val_accuracy"] is None else f"{summary['val_accuracy']:.2%}"
    print(f"{res['run']}: {res['epochs']} epochs in {summary['seconds']:.1f} s; validation accuracy {acc} on "
          f"{summary['val_samples'] or 0} held-out samples; {summary['skipped']} skipped")
    return 0


def cmd_evaluate(args):
    from snn.train import evaluate_run
    res = _wrap(evaluate_run, args.run, args.data, dataset=args.dataset, split=args.split, engine=args.engine,
                mode=args.event_mode, batch_size=args.batch_size, cache=_cache(args),
                progress=False if args.no_progress else None, limit=args.limit)
    out = {k: res[k] for k in ("accuracy", "loss", "samples", "skipped", "engine", "seconds")}
    if args.json:
        print(json.dumps(out))
        return 0
    for path, reason in res.get("skipped_files", []):
        print(f"warning: skipped {path}: {reason}", file=sys.stderr)
    mode = f" ({res['mode']} mode)" if res["engine"] == "event" else ""
    print(f"accuracy {res['accuracy']:.2%} on {res['samples']} samples ({res['skipped']} skipped), loss "
          f"{res['loss']:.4f}, {res['engine']} engine{mode}, {res['seconds']:.1f} s")
    return 0


def cmd_export(args):
    from snn.train import export_run
    path = export_run(args.run, args.nir)
    print(f"wrote {path}")
    return 0
