"""The simulator as a foundation: one copy of the weights (train -> save -> load gives the same outputs,
with no write-back), reproducible initialisation (explicit seeds and torch.manual_seed, checked against
torch.nn's own layers), engines that leave the network alone, and an event engine that runs without
torch."""
import copy
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch

import snn
from snn import train
from snn.engines import ClockedEngine, EventEngine
from snn.engines.event import make_spikes


def rate_task(n=48, T=25, seed=0):
    g = torch.Generator().manual_seed(seed)
    y = torch.randint(0, 2, (n,), generator=g)
    rates = torch.full((n, 8), 0.05)
    rates[y == 0, :4] = 0.5
    rates[y == 1, 4:] = 0.5
    x = (torch.rand(T, n, 8, generator=g) < rates).float()
    return [(x[:, i:i + 16], y[i:i + 16]) for i in range(0, n, 16)]


def small_net():
    return snn.Sequential(snn.Linear(8, 16), snn.LIF(tau=5e-3), snn.Linear(16, 2), snn.LI(tau=20e-3),
                          input_shape=(8,), dt=1e-3)


def test_train_save_load_gives_the_same_outputs(tmp_path):
    torch.manual_seed(0)
    net = small_net()
    w0 = net.nodes["0"].weight.copy()
    eng = ClockedEngine(net)
    data = rate_task()
    train.fit(eng, data, epochs=3, lr=2e-2, loss="readout", progress=False)
    # the network holds the trained weights, without write_back: they are the engine's parameters
    assert not np.array_equal(net.nodes["0"].weight, w0)
    np.testing.assert_array_equal(net.nodes["0"].weight, eng.weights["n1_0"].detach().numpy())
    x = data[0][0]
    with torch.no_grad():
        want = eng.run(x).numpy()
    back = snn.load(snn.save(net, tmp_path / "trained.h5"))
    with torch.no_grad():
        got = ClockedEngine(back).run(x).numpy()
    np.testing.assert_array_equal(got, want)
    # and NIR export reads the trained values too
    np.testing.assert_array_equal(net.to_nir().nodes["0"].weight, eng.weights["n1_0"].detach().numpy())


def test_a_parameter_that_no_longer_shares_memory_is_read_back():
    # as on a GPU (or after code replaced .data): the layer's array follows the Parameter when read
    torch.manual_seed(1)
    net = small_net()
    eng = ClockedEngine(net)
    p = eng.weights["n1_0"]
    p.data = p.data.clone()
    with torch.no_grad():
        p.mul_(0.5)
    np.testing.assert_array_equal(net.nodes["0"].weight, p.detach().numpy())
    # and a new array assigned to the layer reaches the engine
    new = np.full((16, 8), 0.25, np.float32)
    net.nodes["0"].weight = new
    np.testing.assert_array_equal(eng.weights["n1_0"].detach().numpy(), new)
    # an event engine built now compiles the current values
    ev = EventEngine(net, mode="clocked")
    assert np.all(ev.program.W[:128] == 0.25)
    dup = copy.deepcopy(net)  # a copy holds values, not the engine's Parameters
    np.testing.assert_array_equal(dup.nodes["0"].weight, new)
    assert "_bound" not in dup.nodes["0"].__dict__


def test_same_seed_same_weights_and_training():
    def trained():
        torch.manual_seed(7)
        net = small_net()
        eng = ClockedEngine(net)
        train.fit(eng, rate_task(), epochs=2, lr=1e-2, loss="readout", progress=False)
        return [net.nodes[k].weight.copy() for k in ("0", "2")]
    a, b = trained(), trained()
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    torch.manual_seed(8)
    c = small_net().nodes["0"].weight
    assert not np.array_equal(c, small_net().nodes["0"].weight)  # the generator moved on


def test_seed_none_draws_what_torch_nn_draws():
    torch.manual_seed(3)
    ours = snn.Linear(12, 5)
    torch.manual_seed(3)
    ref = torch.nn.Linear(12, 5)
    np.testing.assert_array_equal(ours.weight, ref.weight.detach().numpy())
    np.testing.assert_array_equal(ours.bias, ref.bias.detach().numpy())
    torch.manual_seed(4)
    ours = snn.Conv2d(4, 6, 3, groups=2)
    torch.manual_seed(4)
    ref = torch.nn.Conv2d(4, 6, 3, groups=2)
    np.testing.assert_array_equal(ours.weight, ref.weight.detach().numpy())
    np.testing.assert_array_equal(ours.bias, ref.bias.detach().numpy())


def test_explicit_seed_ignores_the_global_generators():
    torch.manual_seed(0)
    a = snn.Conv2d(2, 3, 3, seed=11)
    torch.manual_seed(99)
    b = snn.Conv2d(2, 3, 3, seed=11)
    np.testing.assert_array_equal(a.weight, b.weight)
    np.testing.assert_array_equal(a.bias, b.bias)
    assert not np.array_equal(a.weight, snn.Conv2d(2, 3, 3, seed=12).weight)
    bound = 1 / np.sqrt(2 * 9)
    assert np.abs(a.weight).max() <= bound and np.abs(a.weight).max() > 0.5 * bound
    g = np.random.default_rng(5)
    assert np.array_equal(snn.Linear(4, 3, seed=g).weight, snn.Linear(4, 3, seed=np.random.default_rng(5)).weight)


def test_engines_leave_the_network_alone():
    net = snn.Sequential(snn.Conv2d(2, 3, 3, padding=1, bias=False, seed=0), snn.LIF(tau=5e-3),
                         input_shape=None, dt=1e-3)
    w = net.nodes["0"].weight.copy()
    EventEngine(net, input_shape=(2, 6, 6)).run(make_spikes([0, 10], [3, 40]))
    assert net.input_shape is None and net.nodes["1"].shape is None
    net.input_shape = (2, 6, 6)
    EventEngine(net, mode="clocked").run(make_spikes([0, 10], [3, 40]))
    ClockedEngine(net).run(torch.zeros(3, 1, 2, 6, 6))
    assert net.nodes["1"].shape is None and len(net.edges) == 3
    np.testing.assert_array_equal(net.nodes["0"].weight, w)


_NO_TORCH = """
import importlib.abc, sys
class _Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            raise ImportError("torch is blocked in this test")
sys.meta_path.insert(0, _Block())
"""


def test_event_engine_runs_without_torch():
    code = _NO_TORCH + textwrap.dedent("""
        import numpy as np
        import snn
        from snn.engines.event import make_spikes
        np.random.seed(0)
        net = snn.Sequential(snn.Conv2d(1, 2, 3, padding=1), snn.LIF(tau=5e-3, threshold=0.2),
                             snn.Flatten(), snn.Linear(2 * 25, 3, bias=True), snn.LIF(tau=5e-3, threshold=0.1),
                             input_shape=(1, 5, 5), dt=1e-3)
        for mode in ("exact", "clocked"):
            eng = snn.EventEngine(net, mode=mode)
            sp = eng.run(make_spikes(np.arange(0, 20_000, 50), np.arange(400) % 25))
            assert eng.counts["input_events"] == 400 and len(sp) > 0, (mode, eng.counts)
        assert "torch" not in sys.modules
        try:
            snn.ClockedEngine
        except ImportError:
            print("ok")
    """)
    env = dict(os.environ)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.stdout.strip().endswith("ok")
