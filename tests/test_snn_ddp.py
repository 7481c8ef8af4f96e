"""DDP: two gloo processes started by torchrun train to the weights of one process on the same global batch."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import trainkit

HERE = Path(__file__).resolve().parent


def test_two_gloo_processes_equal_one(tmp_path):
    pytest.importorskip("torch.distributed")
    import torch.distributed as dist
    if not dist.is_gloo_available():
        pytest.skip("torch was built without gloo")
    data = trainkit.write_dataset(tmp_path / "data", per_class=16)      # 48 samples: 6 global batches of 8
    out = tmp_path / "ddp" / "w.npz"
    out.parent.mkdir()
    env = dict(os.environ, OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           str(HERE / "ddp_train.py"), str(data), str(out)]
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    got = np.load(out)
    assert int(got["world"]) == 2
    sys.path.insert(0, str(HERE))
    from ddp_train import train
    tr, want = train(data)
    assert tr.world == 1
    for k, v in want.items():
        np.testing.assert_allclose(got[k], v, rtol=1e-4, atol=1e-6, err_msg=k)
    assert abs(float(got["train_loss"]) - tr.history[-1]["train_loss"]) < 1e-4
    assert float(got["val_accuracy"]) == tr.history[-1]["val_accuracy"]
    # only rank 0 wrote the run folder's files
    run = tmp_path / "ddp" / "run"
    assert (run / "checkpoint.pt").is_file() and (run / "model.h5").is_file()
