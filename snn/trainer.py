"""Training a ``snn.Network`` on event data: BPTT with surrogate gradients on the clocked engine.

    from snn.trainer import Trainer, TrainConfig
    cfg = TrainConfig(epochs=20, batch_size=32, lr=3e-3, schedule="onecycle", seed=0)
    trainer = Trainer(net, train_ds, val_ds, config=cfg, out="runs/nmnist")
    history = trainer.fit()              # the network now holds the trained weights
    trainer.evaluate(test_ds)            # {"accuracy", "loss", "samples", "skipped", "seconds", ...}

**Data.** ``train`` / ``val`` are map-style datasets whose items are ``(x, label)`` with ``x`` ``[T, ...]``
(an ``encoders.datasets.EventDataset`` ending in ``ToFrame`` / ``ToVoxelGrid``, or any such dataset);
batches are made by a ``torch.utils.data.DataLoader`` with ``encoders.datasets.pad_collate`` (shorter
samples zero-padded; the loss only looks at each sample's own steps) and a ``DistributedSampler`` seeded by
``config.seed`` (one process: ``num_replicas=1``), so the order of every epoch is a function of the seed and
the epoch, the same in one process or many. Skipped samples (corrupt files) are counted per epoch and listed
in ``run.json`` and ``train.log``.

**Loss.** Cross-entropy on per-class logits from the output ``[T, B, C]``: ``"readout"`` the mean over
each sample's steps (an ``LI`` readout's membrane), ``"count"`` the sum (output spike counts), or any
callable ``(out, lengths) -> [B, C]``.

**Optimiser.** ``adam`` / ``adamw`` / ``sgd`` (``momentum``, ``nesterov``), ``weight_decay``; schedules
``none``, ``step`` (``step_size`` epochs, ``gamma``), ``cosine`` / ``onecycle`` (per batch, over the whole
run), ``plateau`` (on the validation loss); ``grad_clip`` clips the global gradient norm. Mixed precision
(``amp``): ``"auto"`` uses float16 autocast with a gradient scaler on CUDA devices and nothing elsewhere,
``"bf16"`` bfloat16 autocast on CUDA, ``"off"`` never; ``amp_settings`` is the rule.

**Reproducibility.** ``seed`` seeds torch (``torch.manual_seed``), the sampler and the datasets' random
transforms (``dataset.seed``); the network's initial weights come from its layers' seeds (``snn.models``
give layer ``k`` ``seed + k``) or, for layers built with ``seed=None``, from torch's generator when they were
built (seed torch before building the network). After each epoch the run folder gets ``checkpoint.pt`` (weights, optimiser, schedule,
scaler, early-stopping state, history, torch RNG), written atomically; ``resume=True`` continues from it
and ends with the same weights as a run that was never interrupted (tested).

**Early stopping.** With ``patience`` set and a validation set, training stops after ``patience`` epochs
without an improvement of ``monitor`` (``val_loss`` or ``val_accuracy``) by more than ``min_delta``;
``restore_best`` (default) then puts the best epoch's weights back. Without ``patience`` the last epoch's
weights are kept (the validation set only measures).

**After ``fit``** (and during it: the ``ClockedEngine``'s parameters are the layers' own arrays, one copy,
nothing to write back) the network object holds the weights that were trained (with early stopping and
``restore_best``, the best epoch's): ``snn.save(net, ...)`` saves them; the run folder gets ``model.h5`` too.

**Output** (rank 0): a tqdm bar per epoch (when attached to a terminal, or ``progress=True``);
``history.csv`` / ``history.json`` (per epoch: loss and accuracy on both sets, learning rate, spike rate per
population (Hz), spikes and synaptic operations per validation sample, seconds, samples/s, skipped);
``run.json`` (config, data, skipped samples, final metrics, environment); ``train.log``; pictures
``curves.png``, ``confusion.png`` (validation set), ``raster.png`` (one validation sample through every
layer).

**Several processes** (``torchrun --nproc_per_node N``, or ``torch.distributed`` initialised by the caller):
the network is wrapped in ``DistributedDataParallel`` (gradients averaged by torch's collectives: gloo on
CPU, NCCL on CUDA), each process takes ``batch_size / N`` samples of every global batch through the
``DistributedSampler``, metrics are summed over processes, and only rank 0 logs, draws and writes
checkpoints. With a dataset size that is a multiple of the global batch, the weights equal one process's
on the same global batch, within float tolerance (tested with 2 gloo processes). ``fit`` returns in every
process together; end a script with ``trainer.close()`` (or ``with Trainer(...) as trainer:``), which
destroys the process group the trainer started.
"""
from __future__ import annotations

import csv
import io
import json
import logging
import math
import os
import platform
import sys
import time
import warnings
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F

from .engines import ClockedEngine
from .metrics import Activity

log = logging.getLogger("snn.train")


# --------------------------------------------------------------------------------------------------
# configuration
# --------------------------------------------------------------------------------------------------
@dataclass
class TrainConfig:
    """Everything ``Trainer`` needs besides the network and the data (see the module docstring)."""
    epochs: int = 10
    batch_size: int = 32                 # global: split over the processes
    eval_batch_size: int | None = None   # default: 2 x batch_size
    lr: float = 1e-3
    optimizer: str = "adam"              # adam | adamw | sgd
    momentum: float = 0.9
    nesterov: bool = False
    weight_decay: float = 0.0
    schedule: str = "none"               # none | step | cosine | onecycle | plateau
    step_size: int = 10
    gamma: float = 0.1
    grad_clip: float | None = None       # max global gradient norm
    loss: str = "readout"                # readout | count
    amp: str = "auto"                    # auto | off | on | bf16
    patience: int | None = None          # early stopping (needs validation data)
    monitor: str = "val_loss"            # val_loss | val_accuracy
    min_delta: float = 0.0
    restore_best: bool = True
    seed: int = 0
    device: str = "cpu"
    workers: int = 0
    threads: int | None = None           # torch CPU threads (None: torch's default)

    def __post_init__(self):
        choices = {"optimizer": OPTIMIZERS, "schedule": SCHEDULES, "amp": ("auto", "off", "on", "bf16"),
                   "monitor": ("val_loss", "val_accuracy")}
        for k, allowed in choices.items():
            if getattr(self, k) not in allowed:
                raise ValueError(f"{k} must be one of {', '.join(allowed)}, not {getattr(self, k)!r}")
        if not isinstance(self.loss, str) or self.loss not in LOGITS:
            if not callable(self.loss):
                raise ValueError(f"loss must be one of {', '.join(LOGITS)} or a callable, not {self.loss!r}")
        if self.epochs < 0 or self.batch_size < 1 or not self.lr > 0:
            raise ValueError("epochs >= 0, batch_size >= 1 and lr > 0 are needed")

    def to_dict(self) -> dict:
        d = asdict(self)
        if callable(self.loss):
            d["loss"] = getattr(self.loss, "__name__", "callable")
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


OPTIMIZERS = ("adam", "adamw", "sgd")
SCHEDULES = ("none", "step", "cosine", "onecycle", "plateau")
# settings a resumed run must share with the checkpoint (the rest, e.g. workers, may change)
_RESUME_KEYS = ("epochs", "batch_size", "lr", "optimizer", "momentum", "nesterov", "weight_decay", "schedule",
                "step_size", "gamma", "grad_clip", "loss", "seed", "patience", "monitor", "min_delta")


# --------------------------------------------------------------------------------------------------
# losses on padded batches
# --------------------------------------------------------------------------------------------------
def step_mask(lengths, T: int, device) -> torch.Tensor:
    """``[T, B]`` float: 1 where step ``t`` is inside sample ``b``'s ``lengths[b]`` steps."""
    lengths = torch.as_tensor(lengths, device=device)
    return (torch.arange(T, device=device)[:, None] < lengths[None, :]).to(torch.float32)


def readout_logits(out: torch.Tensor, lengths=None) -> torch.Tensor:
    """Mean over each sample's steps: ``[T, B, C]`` -> ``[B, C]`` (an LI readout's time-averaged membrane)."""
    if lengths is None:
        return out.mean(0)
    m = step_mask(lengths, out.shape[0], out.device)
    return (out * m[..., None]).sum(0) / m.sum(0).clamp(min=1)[:, None]


def count_logits(out: torch.Tensor, lengths=None) -> torch.Tensor:
    """Sum over each sample's steps (output spike counts): ``[T, B, C]`` -> ``[B, C]``."""
    if lengths is None:
        return out.sum(0)
    m = step_mask(lengths, out.shape[0], out.device)
    return (out * m[..., None]).sum(0)


LOGITS = {"readout": readout_logits, "count": count_logits}


def logits_fn(loss) -> Callable:
    if callable(loss):
        return loss
    if loss not in LOGITS:
        raise ValueError(f"loss must be one of {sorted(LOGITS)} or a callable, got {loss!r}")
    return LOGITS[loss]


# --------------------------------------------------------------------------------------------------
# mixed precision, processes
# --------------------------------------------------------------------------------------------------
def amp_settings(amp: str, device) -> dict:
    """What mixed precision a run uses: ``{"enabled", "dtype", "scaler", "reason"}``. Autocast only on CUDA:
    ``"auto"``/``"on"`` float16 with a gradient scaler, ``"bf16"`` bfloat16 without one; on any other
    device (or ``"off"``) nothing (``"on"``/``"bf16"`` there warn)."""
    dev = torch.device(device)
    if amp == "off":
        return {"enabled": False, "dtype": None, "scaler": False, "reason": "off"}
    if dev.type != "cuda":
        if amp in ("on", "bf16"):
            warnings.warn(f"warning: mixed precision needs a CUDA device; training in float32 on {dev.type}",
                          stacklevel=2)
        return {"enabled": False, "dtype": None, "scaler": False, "reason": f"no CUDA ({dev.type})"}
    if amp == "bf16":
        return {"enabled": True, "dtype": torch.bfloat16, "scaler": False, "reason": "bf16 on CUDA"}
    return {"enabled": True, "dtype": torch.float16, "scaler": True, "reason": "float16 on CUDA"}


_STARTED_GROUP = False        # whether distributed_context started the process group (Trainer.close ends it)


def distributed_context() -> tuple[int, int]:
    """``(rank, world_size)``; starts the process group from torchrun's environment (``WORLD_SIZE`` > 1)
    when nobody has yet (gloo on CPU, NCCL when CUDA is there)."""
    global _STARTED_GROUP
    import torch.distributed as dist
    if not dist.is_available():
        return 0, 1
    if not dist.is_initialized() and int(os.environ.get("WORLD_SIZE", "1")) > 1:
        backend = "nccl" if torch.cuda.is_available() else "gloo"
        dist.init_process_group(backend)
        _STARTED_GROUP = True
    if dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def _all_sum(t: torch.Tensor, world: int) -> torch.Tensor:
    if world > 1:
        import torch.distributed as dist
        t = t.clone()
        dist.all_reduce(t)
    return t


class _Shard(torch.utils.data.Sampler):
    """Positions ``rank, rank + world, ...`` in order (evaluation: no padding, no duplicates)."""

    def __init__(self, n, rank, world):
        self.idx = list(range(rank, n, world))

    def __iter__(self):
        return iter(self.idx)

    def __len__(self):
        return len(self.idx)


def _collate(batch):
    from encoders.datasets import pad_collate
    return pad_collate(batch)


def _atomic_write(path: Path, data: bytes):
    """Write ``data`` to ``path`` through ``<path>.partial`` (``encoders._atomic``: renamed when complete)."""
    from encoders._atomic import atomic_output
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)


# --------------------------------------------------------------------------------------------------
# the trainer
# --------------------------------------------------------------------------------------------------
class Trainer:
    """Train ``net`` on ``train`` (validate on ``val``); see the module docstring."""

    def __init__(self, net, train, val=None, config: TrainConfig | None = None, out=None, resume: bool = False,
                 progress=None, classes=None, run_info: dict | None = None, engine: ClockedEngine | None = None):
        self.cfg = config or TrainConfig()
        self.net = net
        self.train_data, self.val_data = train, val
        self.out = None if out is None else Path(out)
        self.resume = resume
        self.progress = progress
        self.classes = list(classes) if classes is not None else list(getattr(train, "classes", []) or [])
        self.run_info = dict(run_info or {})
        self.rank, self.world = distributed_context()
        if self.cfg.batch_size % self.world:
            raise ValueError(f"batch_size {self.cfg.batch_size} must be a multiple of the {self.world} processes")
        if self.cfg.threads:
            torch.set_num_threads(int(self.cfg.threads))
        torch.manual_seed(self.cfg.seed)
        for d in (train, val):
            if d is not None and hasattr(d, "seed"):
                d.seed = int(self.cfg.seed)
        self.device = torch.device(self.cfg.device)
        self.engine = engine if engine is not None else ClockedEngine(net, device=self.device)
        self.model = self.engine
        if self.world > 1:
            from torch.nn.parallel import DistributedDataParallel
            self.model = DistributedDataParallel(self.engine, device_ids=None if self.device.type == "cpu"
                                                 else [self.device.index or 0])
        self.amp = amp_settings(self.cfg.amp, self.device)
        self.scaler = torch.amp.GradScaler("cuda") if self.amp["scaler"] else None
        self.logits_of = logits_fn(self.cfg.loss)
        self.optimizer = self._optimizer()
        self.steps_per_epoch = math.ceil(len(train) / self.cfg.batch_size) if len(train) else 0
        self.scheduler = self._scheduler()
        self.history: list[dict] = []
        self.epoch = 0
        self.best = {"value": None, "epoch": None, "state": None, "bad_epochs": 0}
        self.skipped: dict[str, str] = {}
        self.stopped_early = False
        self._logfile = None
        if self.out is not None and self.rank == 0:
            self.out.mkdir(parents=True, exist_ok=True)
            self._logfile = logging.FileHandler(self.out / "train.log")
            self._logfile.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
            for name in ("snn.train", "encoders.datasets"):
                logging.getLogger(name).addHandler(self._logfile)
            log.setLevel(min(log.level or logging.INFO, logging.INFO))
        if resume:
            self._load_checkpoint()

    # --- pieces --------------------------------------------------------------------------------------
    def _optimizer(self):
        c, params = self.cfg, list(self.engine.parameters())
        if c.optimizer == "adam":
            return torch.optim.Adam(params, lr=c.lr, weight_decay=c.weight_decay)
        if c.optimizer == "adamw":
            return torch.optim.AdamW(params, lr=c.lr, weight_decay=c.weight_decay)
        return torch.optim.SGD(params, lr=c.lr, momentum=c.momentum, nesterov=c.nesterov, weight_decay=c.weight_decay)

    def _scheduler(self):
        c, opt = self.cfg, self.optimizer
        total = max(1, c.epochs * self.steps_per_epoch)
        if c.schedule == "step":
            return torch.optim.lr_scheduler.StepLR(opt, c.step_size, c.gamma)
        if c.schedule == "cosine":
            return torch.optim.lr_scheduler.CosineAnnealingLR(opt, total)
        if c.schedule == "onecycle":
            return torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=c.lr, total_steps=total)
        if c.schedule == "plateau":
            return torch.optim.lr_scheduler.ReduceLROnPlateau(opt, factor=c.gamma, patience=max(1, c.step_size // 5))
        return None

    def _per_batch_schedule(self) -> bool:
        return self.cfg.schedule in ("cosine", "onecycle")

    def _loader(self, data, train: bool):
        from torch.utils.data import DataLoader, DistributedSampler
        c = self.cfg
        if train:
            sampler = DistributedSampler(data, num_replicas=self.world, rank=self.rank, shuffle=True, seed=c.seed,
                                         drop_last=False)
            sampler.set_epoch(self.epoch)
            bs = c.batch_size // self.world
        else:
            sampler = _Shard(len(data), self.rank, self.world)
            bs = max(1, (c.eval_batch_size or 2 * c.batch_size) // self.world)
        return DataLoader(data, batch_size=bs, sampler=sampler, collate_fn=_collate, num_workers=c.workers)

    def _bar(self, it, desc, total):
        show = self.progress if self.progress is not None else None   # None: tqdm decides (a terminal)
        if self.rank != 0 or show is False:
            return it
        from tqdm.auto import tqdm
        return tqdm(it, desc=desc, total=total, leave=False, disable=None if show is None else False)

    def _autocast(self):
        if not self.amp["enabled"]:
            return torch.autocast(self.device.type, enabled=False)
        return torch.autocast(self.device.type, dtype=self.amp["dtype"])

    def note_skipped(self, items) -> int:
        """Record (and log once, in ``train.log``) samples left out: ``Skipped`` records or
        ``{"path", "reason"}`` dicts (e.g. what ``EventDataset.prepare`` found before training)."""
        n = 0
        for s in items:
            path, reason = (s["path"], s["reason"]) if isinstance(s, dict) else (s.path, s.reason)
            if path not in self.skipped and self.rank == 0:
                log.warning("skipped sample %s: %s", path, reason)
            self.skipped[path] = reason
            n += 1
        return n

    def _note_skipped(self, batch):
        return self.note_skipped(batch.skipped)

    # --- one epoch -----------------------------------------------------------------------------------
    def _train_epoch(self) -> dict:
        c = self.cfg
        for d in (self.train_data,):
            if hasattr(d, "set_epoch"):
                d.set_epoch(self.epoch)
        loader = self._loader(self.train_data, train=True)
        self.model.train()
        sums = torch.zeros(4, dtype=torch.float64)    # loss * n, correct, n, skipped
        bar = self._bar(loader, f"epoch {self.epoch + 1}/{c.epochs}", len(loader))
        params = list(self.engine.parameters())
        for batch in bar:
            sums[3] += self._note_skipped(batch)
            x, y, lengths = batch.x.to(self.device), batch.y.to(self.device), batch.lengths.to(self.device)
            self.optimizer.zero_grad(set_to_none=True)
            if len(y) == 0:                            # every sample skipped: keep the processes in step
                loss = sum(p.sum() for p in params) * 0.0
                loss.backward()
            else:
                self.engine.reset()
                with self._autocast():
                    out = self.model(x)
                    logits = self.logits_of(out.float(), lengths)
                    loss = F.cross_entropy(logits, y)
                (self.scaler.scale(loss) if self.scaler else loss).backward()
                sums[0] += float(loss.detach()) * len(y)
                sums[1] += float((logits.detach().argmax(1) == y).sum())
                sums[2] += len(y)
            if c.grad_clip:
                if self.scaler:
                    self.scaler.unscale_(self.optimizer)
                torch.nn.utils.clip_grad_norm_(params, c.grad_clip)
            if self.scaler:
                self.scaler.step(self.optimizer)
                self.scaler.update()
            else:
                self.optimizer.step()
            if self.scheduler is not None and self._per_batch_schedule():
                self.scheduler.step()
            if hasattr(bar, "set_postfix") and sums[2] > 0:
                bar.set_postfix(loss=f"{sums[0] / sums[2]:.4f}", acc=f"{sums[1] / sums[2]:.3f}")
        sums = _all_sum(sums, self.world)
        n = max(float(sums[2]), 1.0)
        return {"train_loss": float(sums[0]) / n, "train_accuracy": float(sums[1]) / n,
                "train_samples": int(sums[2]), "skipped": int(sums[3])}

    @torch.no_grad()
    def evaluate(self, data, confusion: bool = True, activity: bool = True, desc: str = "evaluating") -> dict:
        """Loss, accuracy, confusion matrix and activity of the current weights on ``data`` (summed over the
        processes): ``{"accuracy", "loss", "samples", "skipped", "seconds", "confusion", "activity"}``."""
        t0 = time.perf_counter()
        self.model.eval()
        loader = self._loader(data, train=False)
        k = max(len(self.classes), 1)
        sums = torch.zeros(3, dtype=torch.float64)     # loss sum, correct, n
        conf = torch.zeros((k, k), dtype=torch.float64)
        skipped = 0
        act = Activity(self.engine) if activity else None
        record = act.names() if act else []
        for batch in self._bar(loader, desc, len(loader)):
            skipped += self._note_skipped(batch)
            if len(batch.y) == 0:
                continue
            x, y, lengths = batch.x.to(self.device), batch.y.to(self.device), batch.lengths.to(self.device)
            self.engine.reset()
            with self._autocast():
                res = self.engine.run(x, record=record)
            out, rec = (res if record else (res, None))
            logits = self.logits_of(out.float(), lengths)
            sums[0] += float(F.cross_entropy(logits, y, reduction="sum"))
            pred = logits.argmax(1)
            sums[1] += float((pred == y).sum())
            sums[2] += len(y)
            if confusion:
                if logits.shape[1] > conf.shape[0]:
                    conf = F.pad(conf, (0, logits.shape[1] - conf.shape[1], 0, logits.shape[1] - conf.shape[0]))
                for a, b in zip(y.tolist(), pred.tolist()):
                    conf[a, b] += 1
            if act:
                act.add(rec, lengths)
        sums = _all_sum(sums, self.world)
        conf = _all_sum(conf, self.world)
        skipped = int(_all_sum(torch.tensor([float(skipped)]), self.world)[0])
        n = int(sums[2])
        res = {"accuracy": float(sums[1]) / max(n, 1), "loss": float(sums[0]) / max(n, 1), "samples": n,
               "skipped": skipped, "seconds": time.perf_counter() - t0}
        if confusion:
            res["confusion"] = conf.to(torch.int64).tolist()
        if act:
            act.load(_all_sum(act.state(), self.world))
            res["activity"] = act.summary()
        return res

    # --- the loop ------------------------------------------------------------------------------------
    def fit(self, max_epochs: int | None = None) -> list[dict]:
        """Train for the configured epochs (from the checkpoint's epoch when resuming); returns the history.
        ``max_epochs``: run at most that many epochs in this call (the run can be resumed later)."""
        c = self.cfg
        stop_at = c.epochs if max_epochs is None else min(c.epochs, self.epoch + int(max_epochs))
        run_t0 = time.perf_counter()
        cpu_t0 = time.process_time()
        if self.rank == 0 and not self.history:
            log.info("training %d samples%s for %d epochs on %s (%d process%s)", len(self.train_data),
                     f", validating on {len(self.val_data)}" if self.val_data is not None else "", c.epochs,
                     self.device, self.world, "" if self.world == 1 else "es")
        while self.epoch < stop_at and not self.stopped_early:
            t0 = time.perf_counter()
            row = {"epoch": self.epoch + 1, "lr": self.optimizer.param_groups[0]["lr"]}
            row.update(self._train_epoch())
            train_s = time.perf_counter() - t0
            if self.val_data is not None and len(self.val_data):
                v = self.evaluate(self.val_data, confusion=False, desc="validating")
                row.update(val_loss=v["loss"], val_accuracy=v["accuracy"], val_samples=v["samples"])
                row["skipped"] += v["skipped"]
                a = v["activity"]
                row["synops_per_sample"] = a["synops_per_sample"]
                row.update({f"rate_hz/{k}": r for k, r in a["spike_rate_hz"].items()})
                row.update({f"spikes_per_sample/{k}": r for k, r in a["spikes_per_sample"].items()})
            row["seconds"] = time.perf_counter() - t0
            row["train_samples_per_s"] = row["train_samples"] / max(train_s, 1e-9)
            if self.scheduler is not None and not self._per_batch_schedule():
                if c.schedule == "plateau":
                    self.scheduler.step(row.get("val_loss", row["train_loss"]))
                else:
                    self.scheduler.step()
            self.history.append(row)
            self.epoch += 1
            self._early_stopping(row)
            if self.rank == 0:
                log.info("%s", _epoch_line(row, c.epochs))
                self._write_logs()
                self._save_checkpoint()
        if c.patience is not None and c.restore_best and self.best["state"] is not None \
                and self.best["epoch"] != self.epoch:
            self.engine.load_state_dict(self.best["state"])
        if self.out is not None:
            eval_data = self.val_data if self.val_data is not None and len(self.val_data) else self.train_data
            final = self.evaluate(eval_data, desc="final evaluation") if eval_data is not None and len(eval_data) \
                else {}                                       # every process takes part (sums over processes)
            if self.rank == 0:
                self._finish(time.perf_counter() - run_t0, time.process_time() - cpu_t0, final,
                             eval_data is self.val_data)
        self._wait_for_all()        # no process leaves fit while rank 0 still writes the run's files
        return self.history

    def _wait_for_all(self):
        if self.world > 1:
            import torch.distributed as dist
            if dist.is_initialized():
                dist.barrier()

    def close(self, wait: bool = True):
        """End this process's part in a distributed run; a no-op in a single process, safe to call twice.
        Waits for every process (``wait``; pass False after an error, when the others may be gone), unwraps
        the ``DistributedDataParallel`` model and, when :func:`distributed_context` started the process group,
        destroys it. A torchrun worker that exits without this can abort in torch's teardown
        ("terminate called without an active exception") while another process still works.
        ``with Trainer(...) as tr:`` calls it on leaving the block."""
        global _STARTED_GROUP
        if self.model is not self.engine:
            if wait:
                self._wait_for_all()
            self.model = self.engine                      # drop DDP (its reducer holds the process group)
            import gc
            gc.collect()
        import torch.distributed as dist
        if _STARTED_GROUP and dist.is_available() and dist.is_initialized():
            dist.destroy_process_group()
            _STARTED_GROUP = False

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close(wait=exc_type is None)
        return False

    def _early_stopping(self, row):
        c = self.cfg
        key = c.monitor
        if key not in row:
            return
        value = row[key]
        better = (self.best["value"] is None or
                  (value < self.best["value"] - c.min_delta if key == "val_loss" else
                   value > self.best["value"] + c.min_delta))
        if better:
            self.best.update(value=value, epoch=row["epoch"], bad_epochs=0,
                             state={k: v.detach().clone() for k, v in self.engine.state_dict().items()})
        else:
            self.best["bad_epochs"] += 1
            if c.patience is not None and self.best["bad_epochs"] >= c.patience:
                self.stopped_early = True
                if self.rank == 0:
                    log.info("early stop after epoch %d: no %s improvement for %d epochs (best %.4g at epoch %d)",
                             row["epoch"], key, c.patience, self.best["value"], self.best["epoch"])

    # --- files ---------------------------------------------------------------------------------------
    def _checkpoint_state(self) -> dict:
        return {"epoch": self.epoch, "engine": self.engine.state_dict(), "optimizer": self.optimizer.state_dict(),
                "scheduler": self.scheduler.state_dict() if self.scheduler is not None else None,
                "scaler": self.scaler.state_dict() if self.scaler else None, "best": self.best,
                "history": self.history, "skipped": self.skipped, "stopped_early": self.stopped_early,
                "config": self.cfg.to_dict(), "torch_rng": torch.get_rng_state()}

    def _save_checkpoint(self):
        if self.out is None:
            return
        buf = io.BytesIO()
        torch.save(self._checkpoint_state(), buf)
        _atomic_write(self.out / "checkpoint.pt", buf.getvalue())

    def _load_checkpoint(self):
        path = None if self.out is None else self.out / "checkpoint.pt"
        if path is None or not path.is_file():
            raise FileNotFoundError(f"{path}: no checkpoint to resume from")
        ck = torch.load(path, map_location=self.device, weights_only=False)
        old, new = ck["config"], self.cfg.to_dict()
        diff = [k for k in _RESUME_KEYS if old.get(k) != new.get(k)]
        if diff:
            raise ValueError(f"{path}: the run was started with other settings ({', '.join(f'{k} {old.get(k)!r}' for k in diff)}); "
                             "resume with the same ones")
        self.engine.load_state_dict(ck["engine"])
        self.optimizer.load_state_dict(ck["optimizer"])
        if self.scheduler is not None and ck["scheduler"] is not None:
            self.scheduler.load_state_dict(ck["scheduler"])
        if self.scaler and ck["scaler"]:
            self.scaler.load_state_dict(ck["scaler"])
        self.epoch, self.best, self.history = ck["epoch"], ck["best"], ck["history"]
        self.skipped, self.stopped_early = ck.get("skipped", {}), ck.get("stopped_early", False)
        torch.set_rng_state(ck["torch_rng"])
        if self.rank == 0:
            log.info("resumed %s at epoch %d", path, self.epoch)

    def _write_logs(self):
        if self.out is None:
            return
        _atomic_write(self.out / "history.json", json.dumps(self.history, indent=1).encode())
        cols = []
        for row in self.history:
            cols += [k for k in row if k not in cols]
        s = io.StringIO()
        w = csv.DictWriter(s, fieldnames=cols)
        w.writeheader()
        for row in self.history:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
        _atomic_write(self.out / "history.csv", s.getvalue().encode())

    def _finish(self, wall: float, cpu: float, final: dict, on_val: bool):
        from . import io as snn_io
        from . import report
        from encoders._atomic import atomic_output
        with atomic_output(self.out / "model.h5") as tmp:
            snn_io.save(self.net, tmp)
        pictures = []
        try:
            pictures.append(report.plot_curves(self.history, self.out / "curves.png"))
            if final:
                eval_data = self.val_data if on_val else self.train_data
                pictures.append(report.plot_confusion(np.array(final["confusion"]), self.classes,
                                                      self.out / "confusion.png",
                                                      title=f"{'validation' if on_val else 'training'} set: "
                                                            f"{final['accuracy']:.1%} of {final['samples']}"))
                pictures.append(report.plot_raster(self.engine, eval_data, self.out / "raster.png",
                                                   classes=self.classes))
        except ImportError as e:
            log.warning("no pictures: %s", e)
        info = {"config": self.cfg.to_dict(), "classes": self.classes, "epochs_run": self.epoch,
                "stopped_early": self.stopped_early, "best_epoch": self.best["epoch"],
                "best": self.best["value"], "final": final, "train_samples": len(self.train_data),
                "val_samples": 0 if self.val_data is None else len(self.val_data),
                "skipped": [{"path": p, "reason": r} for p, r in sorted(self.skipped.items())],
                "wall_seconds": wall, "cpu_seconds": cpu, "pictures": [str(p) for p in pictures if p],
                "environment": {"python": sys.version.split()[0], "torch": torch.__version__,
                                "platform": platform.platform(), "device": str(self.device),
                                "threads": torch.get_num_threads(), "processes": self.world,
                                "amp": self.amp["reason"], "loadavg": _loadavg()},
                **self.run_info}
        _atomic_write(self.out / "run.json", json.dumps(info, indent=1, default=str).encode())
        if self._logfile is not None:
            for name in ("snn.train", "encoders.datasets"):
                logging.getLogger(name).removeHandler(self._logfile)
            self._logfile.close()


def _epoch_line(row: dict, epochs: int) -> str:
    """``epoch 3/20: train loss 0.5213 acc 81.2% | val loss 0.4120 acc 86.9% | 8.3e+06 synops/sample | 12.3 s``"""
    parts = [f"epoch {row['epoch']}/{epochs}: train loss {row['train_loss']:.4f} acc {row['train_accuracy']:.1%}"]
    if "val_loss" in row:
        parts.append(f"val loss {row['val_loss']:.4f} acc {row['val_accuracy']:.1%}")
    if "synops_per_sample" in row:
        parts.append(f"{row['synops_per_sample']:.3g} synops/sample")
    parts.append(f"lr {row['lr']:.3g}, {row['seconds']:.1f} s ({row['train_samples_per_s']:.1f} samples/s)"
                 + (f", {row['skipped']} skipped" if row.get("skipped") else ""))
    return " | ".join(parts)


def _loadavg():
    try:
        return [float(v) for v in open("/proc/loadavg").read().split()[:3]]
    except OSError:
        return None


__all__ = ["TrainConfig", "Trainer", "amp_settings", "distributed_context", "readout_logits", "count_logits",
           "step_mask", "LOGITS", "logits_fn", "OPTIMIZERS", "SCHEDULES"]
