"""Train a small convolutional spiking network on N-MNIST with surrogate gradients, save it, load it back.

Reads the N-MNIST training samples in ../shared/data/nmnist (ATIS .bin files), turns each into the
network's input with ``snn.bridge.to_input`` ([T, 2, 34, 34] event counts on the network's 15 ms grid),
trains on 80 % and tests on the rest, then saves the network (NIR HDF5 + mahowald's metadata) and checks
that the loaded copy gives the same test accuracy: the network holds the trained weights (there is one
copy of them, the engine's parameters are views of it). On a 2-core CPU the default run takes a couple
of minutes; ``--tiny`` runs a few seconds' version (the test suite runs it).

    python examples/train_nmnist.py [--epochs 3] [--samples 1000] [--data ../shared/data/nmnist] [--out net.h5]
"""
import argparse
import sys
from pathlib import Path

import numpy as np
import torch

import encoders
import snn
from snn.bridge import to_input
from snn.train import evaluate, fit

T_BINS, BIN_S = 20, 15e-3   # 300 ms of saccades in 15 ms bins
DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "nmnist"


def network():
    return snn.Sequential(
        snn.Conv2d(2, 12, 5, stride=2, padding=2), snn.LIF(tau=20e-3),     # 17x17
        snn.SumPool2d(2), snn.Flatten(),                                   # 8x8
        snn.Linear(12 * 8 * 8, 10), snn.LI(tau=50e-3),
        input_shape=(2, 34, 34), dt=BIN_S,
    )


def load(folder: Path, net, limit: int):
    labels = dict(tuple(map(int, line.split())) for line in (folder / "train_labels.txt").read_text().split("\n")
                  if line.strip() and not line.startswith("#"))
    xs, ys = [], []
    for idx, cls in sorted(labels.items())[:limit]:
        ev = encoders.read(folder / "train" / f"{idx}.bin").events
        xs.append(to_input(ev, net, t0=0, n_steps=T_BINS).values)   # the saccades start at t = 0
        ys.append(cls)
    return torch.tensor(np.stack(xs)), torch.tensor(ys)


def batches(x, y, size, shuffle, rng):
    order = rng.permutation(len(y)) if shuffle else np.arange(len(y))
    for i in range(0, len(y), size):
        j = order[i:i + size]
        yield x[j].transpose(0, 1), y[j]          # [T, B, 2, 34, 34]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=str(DATA))
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--out", default="nmnist_snn.h5", help="where to save the trained network")
    ap.add_argument("--tiny", action="store_true", help="a few seconds' run: 60 samples, one epoch")
    args = ap.parse_args(argv)
    if args.tiny:
        args.samples, args.epochs = 60, 1
    if not (Path(args.data) / "train_labels.txt").exists():
        print(f"no N-MNIST samples in {args.data}", file=sys.stderr)
        return 2
    torch.manual_seed(0)                         # the initial weights (seed=None draws from torch's generator)
    rng = np.random.default_rng(0)               # the batch order
    net = network()
    x, y = load(Path(args.data), net, args.samples)
    n_train = int(0.8 * len(y))
    eng = snn.ClockedEngine(net)
    train, test = (x[:n_train], y[:n_train]), (x[n_train:], y[n_train:])
    for _ in range(args.epochs):
        print(fit(eng, list(batches(*train, 32, True, rng)), epochs=1, lr=2e-3, loss="readout")[-1])
    res = evaluate(eng, list(batches(*test, 100, False, rng)), loss="readout")
    print(f"test accuracy on {len(test[1])} held-out samples: {res['accuracy']:.3f}")
    path = snn.save(net, args.out)  # the trained weights: the network holds them
    back = evaluate(snn.ClockedEngine(snn.load(path)), list(batches(*test, 100, False, rng)), loss="readout")
    print(f"saved {path}; the loaded network's test accuracy: {back['accuracy']:.3f}")
    if back != res:
        print("the loaded network differs from the trained one", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
