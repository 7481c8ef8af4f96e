"""Pictures of a training run (matplotlib, imported when a picture is drawn): learning curves, a confusion
matrix, and a spike raster of one sample through every layer of the network."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np


def _plt():
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    return plt


def _stamp(fig, text=""):
    fig.text(0.99, 0.005, (text + "  " if text else "") + time.strftime("%Y-%m-%d %H:%M:%S"), ha="right",
             va="bottom", fontsize=7, color="0.4")


def plot_curves(history: list[dict], path) -> Path:
    """Loss and accuracy per epoch, training and validation sets."""
    plt = _plt()
    ep = [r["epoch"] for r in history]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    for key, ax, label in (("loss", a, "cross-entropy loss"), ("accuracy", b, "accuracy")):
        ax.plot(ep, [r[f"train_{key}"] for r in history], "o-", label="training")
        if any(f"val_{key}" in r for r in history):
            ax.plot(ep, [r.get(f"val_{key}", np.nan) for r in history], "s-", label="validation")
        ax.set_xlabel("epoch")
        ax.xaxis.get_major_locator().set_params(integer=True)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend()
    if history:
        b.set_title(f"last epoch: training {history[-1]['train_accuracy']:.1%}"
                    + (f", validation {history[-1]['val_accuracy']:.1%}" if "val_accuracy" in history[-1] else ""))
    fig.tight_layout()
    _stamp(fig)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_confusion(conf: np.ndarray, classes, path, title: str = "") -> Path:
    """Rows: true class, columns: predicted class; counts in the cells."""
    plt = _plt()
    conf = np.asarray(conf)
    k = conf.shape[0]
    names = list(classes) if classes and len(classes) == k else [str(i) for i in range(k)]
    size = max(4.0, 0.45 * k + 2)
    fig, ax = plt.subplots(figsize=(size + 1, size))
    im = ax.imshow(conf, cmap="Blues")
    fig.colorbar(im, ax=ax, label="samples")
    ax.set_xticks(range(k), names, rotation=90 if max(len(n) for n in names) > 3 else 0)
    ax.set_yticks(range(k), names)
    ax.set_xlabel("predicted class")
    ax.set_ylabel("true class")
    if k <= 30:
        top = conf.max() if conf.size else 0
        for i in range(k):
            for j in range(k):
                if conf[i, j]:
                    ax.text(j, i, int(conf[i, j]), ha="center", va="center", fontsize=7,
                            color="white" if conf[i, j] > top / 2 else "black")
    ax.set_title(title or "confusion matrix")
    fig.tight_layout()
    _stamp(fig)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_raster(engine, data, path, index: int | None = None, classes=None, max_points: int = 200_000) -> Path | None:
    """The first usable sample of ``data`` (or ``index``) run through ``engine``: its input events and the
    spikes of every population (time in seconds against neuron index), and the readout's membrane per
    class."""
    import torch

    from .neurons import Neuron
    plt = _plt()
    order = range(len(data)) if index is None else [index]
    sample = None
    for i in order:
        s = data[i]
        if isinstance(s, tuple) and len(s) == 2:
            sample, idx = s, i
            break
    if sample is None:
        return None
    x = torch.as_tensor(np.asarray(sample[0]), dtype=torch.float32)[:, None]
    net = engine.net
    pops = [n for n, node in net.nodes.items() if isinstance(node, Neuron)]
    engine.reset()
    with torch.no_grad():
        _, rec = engine.run(x.to(engine.device), record=["input"] + pops)
    dt = float(engine.dt)
    rows = ["input"] + pops
    fig, axes = plt.subplots(len(rows), 1, figsize=(9, 1.6 + 1.5 * len(rows)), sharex=True)
    axes = np.atleast_1d(axes)
    T = x.shape[0]
    t_axis = (np.arange(T) + 0.5) * dt
    for ax, name in zip(axes, rows):
        y = rec[name]["output"][:, 0].reshape(T, -1).cpu().numpy()
        node = net.nodes[name]
        if name != "input" and not node.spiking:
            for c in range(y.shape[1]):
                label = (classes[c] if classes and c < len(classes) else str(c))
                ax.plot(t_axis, y[:, c], lw=2.5 if c == sample[1] else 1, label=label)
            ax.set_ylabel(f"{name}\nmembrane")
            ax.legend(ncol=min(6, y.shape[1]), fontsize=7, loc="upper left", title="class", title_fontsize=7)
            continue
        t_idx, n_idx = np.nonzero(y)
        counts = y[t_idx, n_idx]
        if len(t_idx) > max_points:
            keep = np.random.default_rng(0).choice(len(t_idx), max_points, replace=False)
            t_idx, n_idx, counts = t_idx[keep], n_idx[keep], counts[keep]
        jitter = np.random.default_rng(1).uniform(0.05, 0.95, len(t_idx))
        ax.scatter((t_idx + jitter) * dt, n_idx, s=1.5, c="k" if name != "input" else "tab:blue", lw=0)
        kind = "events" if name == "input" else f"{type(node).__name__} spikes"
        total = int(y.sum())
        ax.set_ylabel(f"{name}\nneuron")
        ax.set_ylim(-0.5, y.shape[1] - 0.5)
        shape = "x".join(str(v) for v in (net.input_shape if name == "input" else node.shape))
        ax.set_title(f"{name}: {kind}, {total} in {T} steps, {y.shape[1]} neurons ({shape})", fontsize=8, loc="left")
    axes[-1].set_xlabel(f"time (s), steps of {dt * 1e3:g} ms")
    label = classes[sample[1]] if classes and sample[1] < len(classes) else sample[1]
    fig.suptitle(f"sample {idx} (class {label}) through every layer", fontsize=10)
    fig.tight_layout()
    _stamp(fig)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
