"""The scripts in ``examples/`` run in the suite on tiny settings, so they cannot rot.

Each example has a ``--tiny`` flag (a few seconds' run); a new example must be added to ``EXAMPLES``
(``test_every_example_is_listed`` fails otherwise).
"""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import data_file

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = {"train_nmnist.py": "nmnist/train_labels.txt",   # script -> the shared data it needs
            "train_hw_classifier.py": "nmnist/train_labels.txt", "task_pictures.py": None,
            "flow_pictures.py": None}


def _run(script, *args, cwd=None, timeout=900):
    return subprocess.run([sys.executable, str(ROOT / "examples" / script), *args], capture_output=True,
                          text=True, env=dict(os.environ), timeout=timeout, cwd=cwd)


def test_every_example_is_listed():
    assert {p.name for p in (ROOT / "examples").glob("*.py")} == set(EXAMPLES)


def test_train_nmnist_tiny_trains_saves_and_loads(tmp_path):
    labels = data_file(EXAMPLES["train_nmnist.py"])
    out = tmp_path / "net.h5"
    res = subprocess.run([sys.executable, str(ROOT / "examples" / "train_nmnist.py"), "--tiny",
                          "--data", str(labels.parent), "--out", str(out)],
                         capture_output=True, text=True, env=dict(os.environ), timeout=900, cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "test accuracy on 12 held-out samples" in res.stdout
    assert "the loaded network's test accuracy" in res.stdout
    # the saved file holds the trained weights, not the initial ones the script started from
    import torch

    import snn
    sys.path.insert(0, str(ROOT / "examples"))
    try:
        import train_nmnist
    finally:
        sys.path.pop(0)
    torch.manual_seed(0)
    initial = train_nmnist.network()
    saved = snn.load(out)
    assert not np.array_equal(saved.nodes["0"].weight, initial.nodes["0"].weight)
    assert saved.nodes["0"].weight.shape == initial.nodes["0"].weight.shape


def test_an_example_without_its_data_says_so(tmp_path):
    res = subprocess.run([sys.executable, str(ROOT / "examples" / "train_nmnist.py"), "--tiny",
                          "--data", str(tmp_path)], capture_output=True, text=True, env=dict(os.environ),
                         timeout=300)
    assert res.returncode == 2 and "no N-MNIST samples" in res.stderr


def test_train_hw_classifier_tiny_saves_a_spiking_classifier(tmp_path):
    labels = data_file(EXAMPLES["train_hw_classifier.py"])
    out = tmp_path / "hw.h5"
    res = _run("train_hw_classifier.py", "--tiny", "--data", str(labels.parent), "--out", str(out), cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "test accuracy on 12 held-out samples" in res.stdout
    import snn
    net = snn.load(out)
    assert [type(n).__name__ for n in net.nodes.values()][1:] == ["Conv2d", "LIF", "SumPool2d", "Flatten",
                                                                 "Linear", "LIF", "Output"]


def test_task_pictures_tiny_writes_both_frames(tmp_path):
    res = _run("task_pictures.py", "--tiny", "--out", str(tmp_path), cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    import cv2
    for name in ("slotcar.png", "linefollow.png"):
        img = cv2.imread(str(tmp_path / name))
        assert img is not None and img.shape[0] > 50 and img.std() > 1, name


def test_flow_pictures_tiny_writes_the_scene_pictures(tmp_path):
    res = _run("flow_pictures.py", "--tiny", "--out", str(tmp_path), cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    import cv2
    for name in ("flow_leaves_snn.png", "flow_leaves_planefit.png", "flow_pinwheel_snn.png", "lifetime_bars.png"):
        img = cv2.imread(str(tmp_path / name))
        assert img is not None and img.shape[0] > 50 and img.std() > 1, name
