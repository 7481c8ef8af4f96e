"""snn train / evaluate / export on a small dataset, their error paths, and the parser's names."""
import json
import os

import nir
import numpy as np
import pytest

import snn
from mahowald.cli import main
from mahowald.cli import train as cli_train

import trainkit


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One short training run of the dense model, shared by the tests below."""
    base = tmp_path_factory.mktemp("cli")
    data = trainkit.write_dataset(base / "data", per_class=12)
    out = base / "run"
    rc = main(["train", "--data", str(data), "--dataset", "folder", "--model", "dense", "--out", str(out),
               "--epochs", "4", "--lr", "0.01", "--batch-size", "8", "--dt", "10ms", "--steps", "8",
               "--cache", str(base / "cache"), "--no-progress", "--json"])
    assert rc == 0
    return data, out, base


def test_train_writes_a_run(run, capsys):
    data, out, _ = run
    conf = json.loads((out / "config.json").read_text())
    assert conf["dataset"] == "folder" and conf["classes"] == ["class0", "class1", "class2"]
    assert conf["sensor_size"] == [8, 8] and conf["dt"] == 0.01 and conf["n_steps"] == 8
    assert conf["train"]["epochs"] == 4 and conf["train"]["lr"] == 0.01
    hist = json.loads((out / "history.json").read_text())
    assert len(hist) == 4
    for f in ("model.h5", "checkpoint.pt", "curves.png", "confusion.png", "raster.png", "history.csv"):
        assert (out / f).is_file()


def test_evaluate_json_keys_and_engines(run, capsys):
    data, out, base = run
    capsys.readouterr()
    assert main(["evaluate", str(out), "--data", str(data), "--json", "--no-progress"]) == 0
    clocked = json.loads(capsys.readouterr().out)
    assert list(clocked) == ["accuracy", "loss", "samples", "skipped", "engine", "seconds"]
    assert clocked["samples"] == 36 and clocked["skipped"] == 0 and clocked["engine"] == "clocked"
    assert clocked["accuracy"] >= 0.8
    assert main(["evaluate", str(out), "--data", str(data), "--engine", "event", "--json", "--no-progress"]) == 0
    grid = json.loads(capsys.readouterr().out)                 # the default: the event engine on the grid
    assert grid["engine"] == "event" and grid["samples"] == 36
    assert grid["accuracy"] == clocked["accuracy"] and abs(grid["loss"] - clocked["loss"]) < 1e-4
    assert main(["evaluate", str(out), "--data", str(data), "--engine", "event", "--event-mode", "exact", "--json",
                 "--no-progress"]) == 0
    exact = json.loads(capsys.readouterr().out)
    assert exact["samples"] == 36 and abs(exact["accuracy"] - clocked["accuracy"]) <= 0.1
    assert main(["evaluate", str(out), "--data", str(data), "--limit", "5", "--no-progress"]) == 0
    assert "on 5 samples" in capsys.readouterr().out


def test_export_nir(run, tmp_path, capsys):
    _, out, _ = run
    assert main(["export", str(out), "--nir", str(tmp_path / "net.nir")]) == 0
    g = nir.read(tmp_path / "net.nir")
    assert {type(n).__name__ for n in g.nodes.values()} >= {"Affine", "LIF", "LI", "Flatten"}
    net = snn.load(out / "model.h5")
    assert np.array_equal(g.nodes["1"].weight, net.nodes["1"].weight)


def test_resume_continues_the_run(run, tmp_path, capsys):
    data, out, base = run
    import shutil
    copy = tmp_path / "run"
    shutil.copytree(out, copy)
    # the same run with more epochs is a different schedule: refused; the same settings continue (nothing left)
    rc = main(["train", "--data", str(data), "--dataset", "folder", "--model", "dense", "--out", str(copy),
               "--resume", "--epochs", "6", "--no-progress"])
    assert rc == 2 and "other settings" in capsys.readouterr().err
    rc = main(["train", "--data", str(data), "--out", str(copy), "--resume", "--no-progress", "--json"])
    assert rc == 0 and json.loads(capsys.readouterr().out)["epochs"] == 4
    rc = main(["train", "--data", str(data), "--dataset", "folder", "--out", str(copy), "--no-progress"])
    assert rc == 2 and "already holds a training run" in capsys.readouterr().err


def test_errors_are_one_line(tmp_path, capsys):
    rc = main(["train", "--data", str(tmp_path / "nope"), "--dataset", "nmnist", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and err.startswith("snn train: error:") and "Train|Test" in err
    (tmp_path / "empty").mkdir()
    rc = main(["train", "--data", str(tmp_path / "empty"), "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 2 and "labels.txt" in err and err.count("\n") == 1
    rc = main(["evaluate", str(tmp_path / "norun"), "--data", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "not a training run folder" in err
    rc = main(["export", str(tmp_path / "norun"), "--nir", str(tmp_path / "x.nir")])
    assert rc == 2 and "snn export: error:" in capsys.readouterr().err


def test_parser_names_match_the_library():
    from encoders.datasets import LOADERS
    from snn.models import MODELS
    from snn.trainer import OPTIMIZERS, SCHEDULES
    assert set(cli_train.KINDS) == set(LOADERS) and set(cli_train.MODELS) == set(MODELS)
    assert tuple(cli_train.OPTIMIZERS) == OPTIMIZERS and tuple(cli_train.SCHEDULES) == SCHEDULES


def test_corrupt_files_are_listed_in_the_run_log(tmp_path, capsys):
    data = trainkit.write_dataset(tmp_path / "data", per_class=6)
    (data / "class1" / "zz_broken.npy").write_bytes(b"\x93NUMPY garbage")
    out = tmp_path / "run"
    rc = main(["train", "--data", str(data), "--dataset", "folder", "--model", "dense", "--out", str(out),
               "--epochs", "1", "--dt", "10ms", "--steps", "8", "--no-cache", "--no-progress"])
    captured = capsys.readouterr()
    assert rc == 0 and "; 1 skipped" in captured.out
    assert "warning: skipped" in captured.err and "zz_broken.npy" in captured.err
    info = json.loads((out / "run.json").read_text())
    assert [os.path.basename(s["path"]) for s in info["data"]["decode_skipped"]] == ["zz_broken.npy"]
    assert "zz_broken.npy" in (out / "train.log").read_text()
    assert info["train_samples"] + info["val_samples"] == 18            # every other sample was used
