"""A trained N-MNIST classifier (examples/train_hw_classifier.py) mapped onto SpiNNaker: >= 99 % spike
agreement with the float model and the same accuracy within 1 point; TrueNorth refuses it clearly."""
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import snn
from hw.mapping import MappingError, map_network
from hw.sim import spinnaker as S

from conftest import data_file

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "tests" / "data" / "nmnist_hw_classifier.h5"


def _held_out(n):
    data_file("nmnist/train_labels.txt")
    sys.path.insert(0, str(ROOT / "examples"))
    from train_hw_classifier import load_nmnist
    x, y = load_nmnist(ROOT.parent / "shared" / "data" / "nmnist")
    return x[800:800 + n], y[800:800 + n]


@pytest.mark.slow
def test_classifier_on_spinnaker_agrees_with_the_float_model():
    x, y = _held_out(100)
    net = snn.load(MODEL)
    with torch.no_grad():
        out, rec = snn.ClockedEngine(net).run(torch.tensor(x).transpose(0, 1), record=["1", "5"])
    float_pred = out.sum(0).argmax(1).numpy()
    m = map_network(net, "spinnaker1", input=x[0])
    assert m.fits and m.summary()["cores"] >= 10
    prog = S.build(m)
    inter = union = 0
    hw_pred = []
    for i in range(len(y)):
        r = S.simulate(m, x[i], prog=prog)
        for name in ("1", "5"):
            h = r.raster(name, m.graph.populations[name].size).astype(bool)
            f = rec[name]["output"][:, i].reshape(x.shape[1], -1).numpy().astype(bool)
            inter += int((h & f).sum())
            union += int((h | f).sum())
        hw_pred.append(int(r.raster("5", 10).sum(0).argmax()))
    agreement = 100.0 * inter / union
    acc_float = float((float_pred == y).mean())
    acc_hw = float((np.array(hw_pred) == y).mean())
    assert acc_float > 0.6                       # a trained classifier, not chance
    assert agreement >= 99.0
    assert abs(acc_hw - acc_float) <= 0.01


def test_classifier_does_not_fit_truenorth_and_says_why():
    net = snn.load(MODEL)
    with pytest.raises(MappingError, match=r"layer '5': neuron 0 has \d+ distinct inputs.*256 axons per core"):
        map_network(net, "truenorth")
