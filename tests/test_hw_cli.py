"""snn map: artifacts, --json keys, one-line errors."""
import json
import os
import subprocess
import sys

import numpy as np

import snn

ENV = dict(os.environ)


def run(*args):
    return subprocess.run([sys.executable, "-m", "mahowald", *args], capture_output=True, text=True, env=ENV,
                          timeout=900)


def test_snn_map_writes_everything(tmp_path, capsys):
    from mahowald.cli import main
    w = np.random.default_rng(0).choice([-1.0, 0.0, 1.0, 2.0], size=(12, 2 * 8 * 8)).astype(np.float32)
    net = snn.Sequential(snn.Conv2d(2, 2, 3, padding=1, seed=0), snn.LIF(tau=5e-3), snn.Flatten(),
                         snn.Linear(weight=w, bias=None), snn.IF(threshold=1.5), input_shape=(2, 8, 8), dt=1e-3)
    path = tmp_path / "net.h5"
    snn.save(net, path)
    out = tmp_path / "out"
    assert main(["map", str(path), "--target", "spinnaker1", "--out", str(out), "--duration", "30ms", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert set(s) == {"target", "cores", "chips", "max_router_entries", "energy_uj_per_s", "spike_agreement_pct",
                      "fits"}
    assert s["target"] == "spinnaker1" and s["fits"] and s["spike_agreement_pct"] >= 99.0
    for f in ("mapping.json", "params.npz", "quantised.nir", "report.md", "placement.png", "link_load.png",
              "utilisation.png"):
        assert (out / f).stat().st_size > 0, f
    d = json.loads((out / "mapping.json").read_text())
    assert d["summary"]["cores"] == s["cores"] and d["routing"]["tables"]
    import nir
    back = snn.from_nir(nir.read(out / "quantised.nir"), dt=1e-3)
    assert back.nodes["3"].weight.shape == (12, 128)
    assert "Target numbers and their sources" in (out / "report.md").read_text()


def test_snn_map_runs_as_a_command(tmp_path):
    p = run("map", "--help")
    assert p.returncode == 0 and "--target" in p.stdout and "--neurons-per-core" in p.stdout


def test_snn_map_errors(tmp_path, capsys):
    from mahowald.cli import main
    assert main(["map", str(tmp_path / "missing.h5"), "--target", "spinnaker1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("snn map: error: ") and "missing.h5: no such file" in err and len(err.splitlines()) == 1
    assert main(["map", "corners", "--target", "warp-drive", "--out", str(tmp_path)]) == 2
    assert "unknown target 'warp-drive'" in capsys.readouterr().err
    # a layer with two inputs cannot be one DYNAP-CNN layer core
    net = snn.Network(input_shape=(2, 8, 8), dt=1e-3)
    net.add("c1", snn.Conv2d(2, 2, 3, padding=1))
    net.add("a", snn.IF())
    net.add("c2", snn.Conv2d(2, 2, 3, padding=1))
    net.add("c3", snn.Conv2d(2, 2, 1))
    net.add("b", snn.IF())
    for e in (("input", "c1"), ("c1", "a"), ("a", "c2"), ("c2", "b"), ("input", "c3"), ("c3", "b"), ("b", "output")):
        net.connect(*e)
    snn.save(net, tmp_path / "two.h5")
    assert main(["map", str(tmp_path / "two.h5"), "--target", "dynapcnn", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "layer 'b': 2 incoming projections; a DYNAP-CNN layer core has one input convolution" in err
    import pytest
    with pytest.raises(SystemExit):
        main(["map", str(tmp_path / "two.h5"), "--target", "spinnaker1", "--duration", "ten", "--out", str(tmp_path)])
    assert "'ten' is not a duration" in capsys.readouterr().err
