"""snn.models: shapes, seeded initialisation, strict NIR export and a round trip through nir.read."""
import nir
import numpy as np
import pytest
import torch

import snn
from snn import models


@pytest.mark.parametrize("name, shape, classes", [("nmnist", (2, 34, 34), 10), ("gesture", (2, 128, 128), 11),
                                                  ("dense", (2, 16, 16), 5), ("dense", (40,), 3)])
def test_models_build_run_and_export_strictly(name, shape, classes, tmp_path):
    kw = {"input_shape": shape, "n_classes": classes}
    if name == "dense":
        kw["hidden"] = (32, 16)
    net = models.build(name, **kw)
    shapes = net.validate()
    assert shapes["output"] == (classes,) and net.input_shape == shape
    graph = net.to_nir(strict=True)
    kinds = {type(n).__name__ for n in graph.nodes.values()}
    assert "LIF" in kinds and "LI" in kinds
    nir.write(tmp_path / "m.nir", graph)
    back = snn.from_nir(nir.read(tmp_path / "m.nir"), dt=net.dt)
    x = (torch.rand(4, 2, *shape) < 0.2).float()
    a = snn.ClockedEngine(net).run(x)
    b = snn.ClockedEngine(back).run(x)
    assert a.shape == (4, 2, classes) and torch.equal(a, b)


def test_model_seed_sets_every_layer():
    a, b, c = models.nmnist(seed=3), models.nmnist(seed=3), models.nmnist(seed=4)
    wa = [n.weight for n in a.nodes.values() if hasattr(n, "weight")]
    wb = [n.weight for n in b.nodes.values() if hasattr(n, "weight")]
    wc = [n.weight for n in c.nodes.values() if hasattr(n, "weight")]
    assert len(wa) == 3 and all(np.array_equal(x, y) for x, y in zip(wa, wb))
    assert not any(np.array_equal(x, y) for x, y in zip(wa, wc))


def test_unseeded_models_follow_torch_manual_seed():
    def weights(seed):
        torch.manual_seed(seed)
        return [n.weight.copy() for n in models.dense(input_shape=(2, 4, 4), seed=None).nodes.values()
                if hasattr(n, "weight")]
    a, b, c = weights(7), weights(7), weights(8)
    assert len(a) == 2 and all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not any(np.array_equal(x, y) for x, y in zip(a, c))


def test_unknown_model():
    with pytest.raises(ValueError, match="unknown model"):
        models.build("resnet")
