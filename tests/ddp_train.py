"""Worker of test_snn_ddp.py: trains the trainkit model under torchrun (or alone) and saves the weights.

    torchrun --standalone --nproc_per_node 2 tests/ddp_train.py DATA OUT.npz
"""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import trainkit  # noqa: E402
from encoders import datasets  # noqa: E402
from encoders.datasets import transforms as T  # noqa: E402
from snn.trainer import TrainConfig, Trainer  # noqa: E402


def train(data, out=None):
    ds = datasets.class_folders(data).with_transform(trainkit.frames([T.RandomShift(1), T.RandomDrop(0.1)]))
    net = trainkit.net(seed=5)
    cfg = TrainConfig(epochs=2, batch_size=8, lr=5e-3, schedule="onecycle", grad_clip=5.0, seed=5)
    tr = Trainer(net, ds, ds, config=cfg, out=out, progress=False)
    with tr:
        tr.fit()
    w = {n: node.weight for n, node in net.nodes.items() if hasattr(node, "weight")}
    w.update({f"{n}.bias": node.bias for n, node in net.nodes.items() if getattr(node, "bias", None) is not None})
    return tr, w


if __name__ == "__main__":
    tr, w = train(sys.argv[1], Path(sys.argv[2]).parent / "run")
    if tr.rank == 0:
        np.savez(sys.argv[2], world=tr.world, val_accuracy=tr.history[-1]["val_accuracy"],
                 train_loss=tr.history[-1]["train_loss"], **w)
