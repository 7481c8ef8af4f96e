"""Training on the clocked engine.

The trainer: ``Trainer`` / ``TrainConfig`` (``snn.trainer``: optimisers, schedules, clipping, mixed precision,
early stopping, checkpoint and resume, metrics, logs, pictures, DDP) and the run-folder functions behind
``snn train`` / ``snn evaluate`` / ``snn export``: ``train_run``, ``evaluate_run``, ``export_run``
(``snn.runs``). Below them, the minimal helpers: losses on spike counts or on an LI readout, an Adam loop
with a tqdm progress bar over ready-made batches, and evaluation.

    eng = snn.ClockedEngine(net, dt=1e-3)
    history = snn.train.fit(eng, train_batches, epochs=5, lr=2e-3, loss="count")
    snn.train.evaluate(eng, test_batches, loss="count")   # {"loss": ..., "accuracy": ...}
    snn.save(net, "trained.h5")                            # the network holds the trained weights

A batch is ``(x, y)`` with ``x`` ``[T, B, *input_shape]`` (``time_first=False``: ``[B, T, ...]``, as a
``torch.utils.data.DataLoader`` yields) and ``y`` integer class labels ``[B]``.
"""
from __future__ import annotations

from typing import Callable, Iterable

import torch
import torch.nn.functional as F
from tqdm.auto import tqdm


def count_logits(out: torch.Tensor) -> torch.Tensor:
    """Spike counts per class over time: ``[T, B, C]`` -> ``[B, C]``."""
    return out.sum(0)


def readout_logits(out: torch.Tensor) -> torch.Tensor:
    """Time-averaged LI membrane per class: ``[T, B, C]`` -> ``[B, C]``."""
    return out.mean(0)


LOGITS = {"count": count_logits, "readout": readout_logits}


def _logits_fn(loss) -> Callable:
    if callable(loss):
        return loss
    if loss not in LOGITS:
        raise ValueError(f"loss must be one of {sorted(LOGITS)} or a callable, got {loss!r}")
    return LOGITS[loss]


def _batch(x, y, time_first, device):
    x = torch.as_tensor(x, dtype=torch.float32, device=device)
    if not time_first:
        x = x.transpose(0, 1)
    return x, torch.as_tensor(y, device=device).long()


def fit(engine, batches: Iterable, epochs: int = 1, lr: float = 1e-3, loss="count", time_first: bool = True,
        optimizer: torch.optim.Optimizer | None = None, progress: bool = True) -> list[dict]:
    """Train ``engine`` with Adam (or ``optimizer``) and cross-entropy on ``loss``'s logits
    (``"count"``: spike counts, ``"readout"``: mean LI membrane, or a callable ``out -> [B, C]``).
    ``batches`` is re-iterated each epoch. Returns one ``{"epoch", "loss", "accuracy"}`` per epoch."""
    logits_of = _logits_fn(loss)
    opt = optimizer or torch.optim.Adam(engine.parameters(), lr=lr)
    history = []
    for epoch in range(epochs):
        total, correct, seen = 0.0, 0, 0
        bar = tqdm(batches, desc=f"epoch {epoch + 1}/{epochs}", disable=not progress, leave=False)
        for x, y in bar:
            x, y = _batch(x, y, time_first, engine.device)
            engine.reset()
            logits = logits_of(engine.run(x))
            value = F.cross_entropy(logits, y)
            opt.zero_grad(set_to_none=True)
            value.backward()
            opt.step()
            total += value.item() * len(y)
            correct += (logits.argmax(1) == y).sum().item()
            seen += len(y)
            bar.set_postfix(loss=f"{total / seen:.4f}", acc=f"{correct / seen:.3f}")
        history.append({"epoch": epoch + 1, "loss": total / max(seen, 1), "accuracy": correct / max(seen, 1)})
    return history


@torch.no_grad()
def evaluate(engine, batches: Iterable, loss="count", time_first: bool = True) -> dict:
    """Mean cross-entropy and accuracy of ``engine`` on ``batches``."""
    logits_of = _logits_fn(loss)
    total, correct, seen = 0.0, 0, 0
    for x, y in batches:
        x, y = _batch(x, y, time_first, engine.device)
        engine.reset()
        logits = logits_of(engine.run(x))
        total += F.cross_entropy(logits, y, reduction="sum").item()
        correct += (logits.argmax(1) == y).sum().item()
        seen += len(y)
    return {"loss": total / max(seen, 1), "accuracy": correct / max(seen, 1)}


from .runs import evaluate_run, export_run, load_run, train_run  # noqa: E402
from .trainer import TrainConfig, Trainer, amp_settings  # noqa: E402

__all__ = ["fit", "evaluate", "count_logits", "readout_logits", "LOGITS", "Trainer", "TrainConfig", "amp_settings",
           "train_run", "evaluate_run", "export_run", "load_run"]
