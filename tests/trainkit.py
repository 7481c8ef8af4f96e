"""A small labelled event dataset for the trainer tests: three classes of events on an 8x8 sensor, each
class firing in its own band of columns (a linear readout of counts separates them), written as .npy files
in class folders."""
from pathlib import Path

import numpy as np

import encoders
from encoders import datasets
from encoders.datasets import transforms as T

W = H = 8
DT_US = 10_000
STEPS = 8


def write_dataset(root: Path, per_class: int = 16, seed: int = 0, noise: float = 0.3) -> Path:
    rng = np.random.default_rng(seed)
    for c in range(3):
        (root / f"class{c}").mkdir(parents=True, exist_ok=True)
        for k in range(per_class):
            n = int(rng.integers(60, 120))
            band = rng.random(n) >= noise
            x = np.where(band, rng.integers(c * 3, c * 3 + 2, n), rng.integers(0, W, n))
            ev = encoders.make_events(np.sort(rng.integers(0, STEPS * DT_US, n)), x, rng.integers(0, H, n),
                                      rng.integers(0, 2, n))
            encoders.write(root / f"class{c}" / f"s{k:03d}.npy", ev)
    return root


def frames(augment=()):
    return list(augment) + [T.ToFrame(dt_us=DT_US, t_start=0, n_steps=STEPS, sensor_size=(W, H))]


def load(root: Path, augment=(), cache=None):
    ds = datasets.class_folders(root, cache=cache)
    train, val = ds.split(0.25, seed=0)
    return train.with_transform(frames(augment)), val.with_transform(frames())


def net(seed=0, hidden=(24,)):
    from snn import models
    return models.dense(input_shape=(2, H, W), n_classes=3, hidden=hidden, dt=DT_US * 1e-6, tau=0.05, seed=seed)
