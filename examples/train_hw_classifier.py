"""Train the small N-MNIST classifier that the hardware-mapping tests and docs use.

A spiking network with only what every target maps: Conv2d -> LIF -> SumPool2d -> Linear -> LIF, the class
read from the output spike counts (``loss="count"``; TrueNorth has no non-spiking readout). Trained with
``snn.train`` on 800 of the 1,000 N-MNIST samples in ../shared/data/nmnist, tested on the other 200, saved
with ``snn.save`` (NIR HDF5 + metadata) to tests/data/nmnist_hw_classifier.h5.

    python examples/train_hw_classifier.py [--epochs 4] [--out tests/data/nmnist_hw_classifier.h5] [--tiny]

``--tiny``: 60 samples, one epoch (the test suite runs it with ``--out`` in a temporary folder).
"""
import argparse
from pathlib import Path

import numpy as np
import torch

import encoders
import snn
from encoders.representations import windows
from snn.train import evaluate, fit

T_BINS, BIN_US = 16, 20_000   # 320 ms of saccades in 20 ms steps
ROOT = Path(__file__).resolve().parents[1]


def load_nmnist(folder: Path, t_bins=T_BINS, bin_us=BIN_US, limit=None):
    labels = dict(tuple(map(int, line.split())) for line in (folder / "train_labels.txt").read_text().split("\n")
                  if line.strip() and not line.startswith("#"))
    xs, ys = [], []
    for idx, cls in sorted(labels.items())[:limit]:
        ev = encoders.read(folder / "train" / f"{idx}.bin").events
        x = windows(ev, 34, 34, "count", polarity="split", duration_us=bin_us, t_start=0)[:t_bins]
        pad = np.zeros((t_bins, 2, 34, 34), np.float32)
        pad[:len(x)] = x
        xs.append(pad)
        ys.append(cls)
    return np.stack(xs), np.array(ys)


def build(dt=BIN_US * 1e-6, seed=0):
    return snn.Sequential(
        snn.Conv2d(2, 8, 5, stride=2, padding=2, bias=False, seed=seed), snn.LIF(tau=0.1),   # 8 x 17 x 17
        snn.SumPool2d(2), snn.Flatten(),                                                   # 8 x 8 x 8
        snn.Linear(8 * 8 * 8, 10, bias=False, seed=seed + 1), snn.LIF(tau=0.1),
        input_shape=(2, 34, 34), dt=dt)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "nmnist"))
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--out", default=str(ROOT / "tests" / "data" / "nmnist_hw_classifier.h5"))
    ap.add_argument("--tiny", action="store_true", help="60 samples, one epoch (a quick check)")
    args = ap.parse_args(argv)
    n_train, n = (48, 60) if args.tiny else (800, None)
    if args.tiny:
        args.epochs = 1
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    x, y = load_nmnist(Path(args.data), limit=n)
    x, y = torch.tensor(x), torch.tensor(y)
    net = build()
    eng = snn.ClockedEngine(net)

    def batches(xx, yy, size, shuffle):
        order = rng.permutation(len(yy)) if shuffle else np.arange(len(yy))
        return [(xx[order[i:i + size]].transpose(0, 1), yy[order[i:i + size]]) for i in range(0, len(yy), size)]

    for _ in range(args.epochs):
        print(fit(eng, batches(x[:n_train], y[:n_train], 32, True), epochs=1, lr=3e-3, loss="count")[-1])
    res = evaluate(eng, batches(x[n_train:], y[n_train:], 100, False), loss="count")
    print(f"test accuracy on {len(y) - n_train} held-out samples: {res['accuracy']:.3f}")
    snn.save(net, args.out)   # the trained weights: the engine's parameters are the network's arrays
    print("saved", args.out)


if __name__ == "__main__":
    main()
