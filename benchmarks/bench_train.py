"""Training throughput on N-MNIST: mahowald's trainer against snnTorch with tonic's ToFrame, same network,
same samples, same time grid, interleaved epoch by epoch in one run. Prints one JSON object per line.

    python benchmarks/bench_train.py [--data ../shared/data/nmnist] [--repeats 3] [--samples 800]

The network is the default ``snn.models.nmnist`` recipe's: conv 5x5 (2->16) -> LIF -> sum-pool 2 -> conv 3x3
(16->32) -> LIF -> sum-pool 2 -> linear (2048->10) -> LI readout, T = 10 steps of 30 ms, batch 32, Adam,
cross-entropy on the time-averaged readout. Both sides see the same 800 training samples in the same seeded
order each epoch, without augmentation.

- ``ours``: ``EventDataset`` (events decoded once into the ``.npy`` cache beforehand) -> ``ToFrame`` ->
  ``pad_collate`` -> ``Trainer`` (clocked engine: each layer over all steps at once, fused numba LIF
  recursions).
- ``snntorch_tonic``: tonic's ``NMNIST`` way of reading samples (``tonic.io.read_mnist_file`` per access)
  -> ``tonic.transforms.ToFrame(time_window=30 ms)`` (frames padded/cut to 10) -> the same layers in torch
  with ``snntorch.Leaky`` neurons stepped one time step at a time (snnTorch's documented training loop).
- ``snntorch_tonic_cached`` (``--peer-cached``): the same, with the events read once into memory (tonic's
  ToFrame and the snnTorch loop still run every epoch), to separate file reading from the rest.
- ``*_model``: forward + backward + Adam on ready-made frame tensors only (no data pipeline).

Figures: samples/s per epoch (wall), median over ``repeats`` epochs after a warm-up epoch each, and samples
per CPU-second (the process's CPU time: steadier than wall time on a shared machine); the ratio is ours / peer
from the same run. The load average is printed beside them.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

import snn
from encoders import datasets
from encoders.datasets import transforms as T
from snn import models
from snn.trainer import TrainConfig, Trainer

ROOT = Path(__file__).resolve().parents[1]
DT_US, STEPS, BATCH, LR, TAU = 30_000, 10, 32, 3e-3, 0.05


def loadavg():
    try:
        return [float(v) for v in open("/proc/loadavg").read().split()[:3]]
    except OSError:
        return None


def timed(fn):
    t, c = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - t, time.process_time() - c


# --- ours ---------------------------------------------------------------------------------------------
def ours(train_ds):
    net = models.nmnist(channels=(16, 32), dt=DT_US * 1e-6, tau=TAU, seed=0)
    cfg = TrainConfig(epochs=10 ** 6, batch_size=BATCH, lr=LR, seed=0)
    tr = Trainer(net, train_ds, None, config=cfg, progress=False)
    return lambda: tr.fit(max_epochs=1)


def ours_model(x, y):
    net = models.nmnist(channels=(16, 32), dt=DT_US * 1e-6, tau=TAU, seed=0)
    eng = snn.ClockedEngine(net)
    opt = torch.optim.Adam(eng.parameters(), lr=LR)

    def epoch():
        for i in range(0, len(y), BATCH):
            out = eng.run(x[:, i:i + BATCH])
            loss = F.cross_entropy(out.mean(0), y[i:i + BATCH])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
    return epoch


# --- the peer -----------------------------------------------------------------------------------------
class PeerNet(torch.nn.Module):
    """The same layers with snnTorch neurons, stepped in time (snnTorch's tutorials' loop)."""

    def __init__(self):
        super().__init__()
        import snntorch
        beta = math.exp(-DT_US * 1e-6 / TAU)
        self.conv1 = torch.nn.Conv2d(2, 16, 5, padding=2)
        self.conv2 = torch.nn.Conv2d(16, 32, 3, padding=1)
        self.fc = torch.nn.Linear(32 * 8 * 8, 10)
        self.lif1 = snntorch.Leaky(beta=beta, threshold=1.0, reset_mechanism="zero")
        self.lif2 = snntorch.Leaky(beta=beta, threshold=1.0, reset_mechanism="zero")
        self.out = snntorch.Leaky(beta=math.exp(-DT_US * 1e-6 / (2 * TAU)), reset_mechanism="none")

    def forward(self, x):                     # x [T, B, 2, 34, 34]
        m1, m2, m3 = self.lif1.init_leaky(), self.lif2.init_leaky(), self.out.init_leaky()
        mems = []
        for t in range(x.shape[0]):
            s1, m1 = self.lif1(self.conv1(x[t]), m1)
            p1 = F.avg_pool2d(s1, 2) * 4                          # sum pooling
            s2, m2 = self.lif2(self.conv2(p1), m2)
            p2 = F.avg_pool2d(s2, 2) * 4
            _, m3 = self.out(self.fc(p2.flatten(1)), m3)
            mems.append(m3)
        return torch.stack(mems)


class TonicNMNIST(torch.utils.data.Dataset):
    """tonic's NMNIST dataset's way: read the .bin file per access, then the transform."""

    def __init__(self, paths, labels, cached: bool):
        import tonic
        self.read = tonic.io.read_mnist_file
        self.dtype = np.dtype([("x", int), ("y", int), ("t", int), ("p", int)])
        self.to_frame = tonic.transforms.ToFrame(sensor_size=(34, 34, 2), time_window=DT_US)
        self.paths, self.labels = list(paths), list(labels)
        self.events = [self.read(p, dtype=self.dtype) for p in self.paths] if cached else None

    def __len__(self):
        return len(self.paths)

    def __getitem__(self, i):
        ev = self.events[i] if self.events is not None else self.read(self.paths[i], dtype=self.dtype)
        f = self.to_frame(ev).astype(np.float32)[:STEPS]
        if len(f) < STEPS:
            f = np.concatenate([f, np.zeros((STEPS - len(f),) + f.shape[1:], np.float32)])
        return f, self.labels[i]


def peer(dataset):
    torch.manual_seed(0)
    net = PeerNet()
    opt = torch.optim.Adam(net.parameters(), lr=LR)
    sampler = torch.utils.data.DistributedSampler(dataset, num_replicas=1, rank=0, shuffle=True, seed=0)
    state = {"epoch": 0}

    def epoch():
        sampler.set_epoch(state["epoch"])
        state["epoch"] += 1
        for x, y in torch.utils.data.DataLoader(dataset, batch_size=BATCH, sampler=sampler):
            out = net(x.transpose(0, 1))
            loss = F.cross_entropy(out.mean(0), y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
    return epoch


def peer_model(x, y):
    torch.manual_seed(0)
    net = PeerNet()
    opt = torch.optim.Adam(net.parameters(), lr=LR)

    def epoch():
        for i in range(0, len(y), BATCH):
            out = net(x[:, i:i + BATCH])
            loss = F.cross_entropy(out.mean(0), y[i:i + BATCH])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
    return epoch


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "nmnist"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--samples", type=int, default=800)
    ap.add_argument("--cache", default=None, help="decode cache folder (default: a temporary one)")
    ap.add_argument("--skip-model", action="store_true", help="only the end-to-end comparison")
    ap.add_argument("--peer-cached", action="store_true", help="also the peer with its events read into memory")
    args = ap.parse_args()
    import tempfile
    cache = args.cache or tempfile.mkdtemp(prefix="bench-train-cache-")
    ds = datasets.file_list(args.data, cache=cache)
    train = ds.subset(np.sort(np.random.default_rng(0).permutation(len(ds))[:args.samples]))
    train.prepare()
    frames = T.ToFrame(dt_us=DT_US, t_start=0, n_steps=STEPS, sensor_size=(34, 34))
    ours_ds = train.with_transform([frames])
    n = len(train)
    jobs = {"ours": ours(ours_ds)}
    try:
        import snntorch  # noqa: F401
        import tonic  # noqa: F401
        jobs["snntorch_tonic"] = peer(TonicNMNIST([s.path for s in train.samples], train.labels, cached=False))
        if args.peer_cached:
            jobs["snntorch_tonic_cached"] = peer(TonicNMNIST([s.path for s in train.samples], train.labels,
                                                             cached=True))
        have_peer = True
    except ImportError as e:
        print(json.dumps({"note": f"peer not installed: {e}"}))
        have_peer = False
    if not args.skip_model:
        x = torch.as_tensor(np.stack([ours_ds[i][0] for i in range(n)])).transpose(0, 1).contiguous()
        y = torch.as_tensor(train.labels)
        jobs["ours_model"] = ours_model(x, y)
        if have_peer:
            jobs["snntorch_model"] = peer_model(x, y)
    wall = {k: [] for k in jobs}
    cpu = {k: [] for k in jobs}
    for name, fn in jobs.items():                         # warm-up epoch each (numba JIT, allocator)
        fn()
    for rep in range(args.repeats):                        # interleaved
        for name, fn in jobs.items():
            w, c = timed(fn)
            wall[name].append(w)
            cpu[name].append(c)
            print(json.dumps({"name": name, "repeat": rep, "samples": n, "wall_s": round(w, 3), "cpu_s": round(c, 3),
                              "samples_per_s": round(n / w, 2), "loadavg": loadavg()}), flush=True)
    res = {}
    for name in jobs:
        res[name] = {"samples_per_s": n / statistics.median(wall[name]),
                     "samples_per_cpu_s": n / statistics.median(cpu[name])}
    out = {"name": "summary", "samples": n, "steps": STEPS, "batch": BATCH, "threads": torch.get_num_threads(),
           "loadavg": loadavg(), "python": sys.version.split()[0], "torch": torch.__version__}
    for name, r in res.items():
        out[f"{name}_samples_per_s"] = round(r["samples_per_s"], 2)
        out[f"{name}_samples_per_cpu_s"] = round(r["samples_per_cpu_s"], 2)
    pairs = [("ours", "snntorch_tonic"), ("ours", "snntorch_tonic_cached"), ("ours_model", "snntorch_model")]
    for a, b in pairs:
        if a in res and b in res:
            out[f"speedup_{a}_vs_{b}"] = round(res[a]["samples_per_s"] / res[b]["samples_per_s"], 2)
            out[f"speedup_cpu_{a}_vs_{b}"] = round(res[a]["samples_per_cpu_s"] / res[b]["samples_per_cpu_s"], 2)
    print(json.dumps(out))
    if args.cache is None:
        import shutil
        shutil.rmtree(cache, ignore_errors=True)


if __name__ == "__main__":
    main()
