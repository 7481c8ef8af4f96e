"""The clocked engine: gradients (finite differences of the smooth model; a per-step autograd
reference), the numba and torch recursions against each other, layers against torch's own ops,
delays, recurrence, state keeping, and graph errors."""
import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

import snn
from snn.engines import ClockedEngine

DT = 1e-3


def spikes(shape, p=0.3, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(*shape, generator=g) < p).float()


def finite_difference(f, param, eps=1e-2, idx=None):
    num = torch.zeros_like(param)
    flat = param.data.view(-1)
    for i in (range(flat.numel()) if idx is None else idx):
        old = flat[i].item()
        flat[i] = old + eps
        lp = f().item()
        flat[i] = old - eps
        lm = f().item()
        flat[i] = old
        num.view(-1)[i] = (lp - lm) / (2 * eps)
    return num


@pytest.mark.parametrize("neuron, method", [
    (snn.LIF(tau=5e-3, reset="value", surrogate=snn.FastSigmoid(2.0)), "exact"),
    (snn.ALIF(tau=5e-3, beta=0.3, reset="subtract", surrogate=snn.ArcTan(1.0)), "euler"),
    (snn.IF(r=0.5, reset="subtract", surrogate=snn.Triangle(1.5)), "exact"),
])
def test_gradients_match_finite_differences_of_the_smooth_model(neuron, method):
    net = snn.Sequential(snn.Linear(6, 5, seed=1), neuron, snn.Linear(5, 3, seed=2), snn.LI(tau=10e-3),
                         input_shape=(6,))
    eng = ClockedEngine(net, dt=DT, method=method, smooth_spikes=True)
    x = spikes((25, 2, 6))
    target = torch.randn(25, 2, 3, generator=torch.Generator().manual_seed(3))

    def loss():
        return ((eng.run(x) - target) ** 2).mean()

    loss().backward()
    for p, eps, tol in ((eng.weights["n1_0"], 1e-2, 3e-3), (eng.biases["n1_0"], 1.0, 2e-2),
                        (eng.weights["n3_2"], 1e-2, 3e-3)):
        num = finite_difference(loss, p, eps)
        scale = num.abs().max()
        assert scale > 1e-5
        torch.testing.assert_close(p.grad, num, atol=tol * scale, rtol=0)


class _Spike(torch.autograd.Function):
    """Heaviside forward, fast-sigmoid pseudo-derivative backward (the textbook formulation)."""

    @staticmethod
    def forward(ctx, x, k):
        ctx.save_for_backward(x)
        ctx.k = k
        return (x > 0).to(x.dtype)

    @staticmethod
    def backward(ctx, g):
        (x,) = ctx.saved_tensors
        return g / (1 + ctx.k * x.abs()) ** 2, None


@pytest.mark.parametrize("reset", ["value", "subtract"])
def test_fused_backward_equals_per_step_autograd(reset):
    tau, k = 4e-3, 5.0
    torch.manual_seed(0)
    w = torch.randn(7, 5) * 0.8
    b = torch.randn(7) * 5.0
    x = spikes((40, 3, 5), 0.4)
    net = snn.Sequential(snn.Linear(weight=w.numpy(), bias=b.numpy()),
                         snn.LIF(tau=tau, r=1.0, threshold=1.0, reset=reset, surrogate=snn.FastSigmoid(k)),
                         input_shape=(5,))
    eng = ClockedEngine(net, dt=DT)
    out = eng.run(x)
    (out * torch.arange(40.0)[:, None, None]).sum().backward()
    # reference: one autograd node per step, reset detached, exact exponential decay
    w_ref, b_ref = w.clone().requires_grad_(), b.clone().requires_grad_()
    a = math.exp(-DT / tau)
    v = torch.zeros(3, 7, dtype=torch.float64)
    zs = []
    for t in range(40):
        q = x[t].double() @ w_ref.double().T
        u = a * v + (1 - a) * b_ref.double() + q / tau
        z = _Spike.apply(u - 1.0, k)
        zd = z.detach()
        v = u - zd * 1.0 if reset == "subtract" else u * (1 - zd)
        zs.append(z)
    ref = torch.stack(zs)
    (ref * torch.arange(40.0, dtype=torch.float64)[:, None, None]).sum().backward()
    np.testing.assert_array_equal(out.detach().numpy(), ref.detach().numpy())
    torch.testing.assert_close(eng.weights["n1_0"].grad.double(), w_ref.grad.double(), rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(eng.biases["n1_0"].grad.double(), b_ref.grad.double(), rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("neuron", [
    snn.LIF(tau=5e-3, reset="value", refractory=2e-3),
    snn.LIF(tau=5e-3, reset="subtract", v_leak=0.1, v_reset=-0.2),
    snn.ALIF(tau=5e-3, reset="subtract", refractory=1e-3),
    snn.IF(reset="value"),
    snn.CubaLIF(tau_syn=2e-3, tau_mem=6e-3, reset="subtract", refractory=1e-3),
    snn.CubaLIF(tau_syn=3e-3, tau_mem=3e-3),
])
def test_numba_and_torch_recursions_agree(neuron):
    import copy
    x = spikes((30, 2, 8), 0.5)
    results = []
    for impl in ("numba", "torch"):
        net = snn.Sequential(snn.Linear(8, 6, seed=4), copy.deepcopy(neuron), snn.Linear(6, 2, seed=5),
                             snn.LI(tau=8e-3), input_shape=(8,))
        eng = ClockedEngine(net, dt=DT, impl=impl)
        y, rec = eng.run(x * 2.0, record=["1"])
        y.square().sum().backward()
        results.append((y.detach(), rec["1"]["output"].detach(), rec["1"]["v"],
                        [p.grad.clone() for p in eng.parameters()]))
    (y1, s1, v1, g1), (y2, s2, v2, g2) = results
    assert s1.sum() > 0
    torch.testing.assert_close(s1, s2)
    torch.testing.assert_close(v1, v2, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(y1, y2, rtol=1e-5, atol=1e-5)
    for a, b in zip(g1, g2):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-4)


def test_conv_pool_flatten_and_bias_currents_match_torch():
    conv = snn.Conv2d(2, 4, 3, stride=1, padding=1, seed=0)
    conv.bias = np.array([1.0, -2.0, 0.5, 3.0], np.float32)
    net = snn.Network(input_shape=(2, 6, 6))
    net.add("conv", conv)
    net.add("pool", snn.SumPool2d(2, stride=2, padding=1))
    net.add("if", snn.IF(threshold=1e9))
    net.add("flat", snn.Flatten())
    for a, b in [("input", "conv"), ("conv", "pool"), ("pool", "if"), ("if", "flat"), ("flat", "output")]:
        net.connect(a, b)
    x = spikes((5, 2, 2, 6, 6), 0.5)
    _, rec = ClockedEngine(net, dt=DT).run(x, record=["if", "flat", "pool"])
    w, bias = torch.tensor(conv.weight), torch.tensor(conv.bias)
    charge = F.avg_pool2d(F.conv2d(x.reshape(10, 2, 6, 6), w, padding=1), 2, 2, 1, count_include_pad=True) * 4
    current = F.avg_pool2d(bias.view(1, 4, 1, 1).expand(1, 4, 6, 6), 2, 2, 1, count_include_pad=True) * 4
    v_ref = charge.reshape(5, 2, 4, 4, 4).cumsum(0) + current * DT * torch.arange(1, 6.0).view(5, 1, 1, 1, 1)
    torch.testing.assert_close(rec["if"]["v"], v_ref, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(rec["pool"]["output"], charge.reshape(5, 2, 4, 4, 4), rtol=1e-5, atol=1e-5)
    assert rec["flat"]["output"].shape == (5, 2, 64)


def test_grouped_strided_conv_shape_and_values():
    conv = snn.Conv2d(4, 6, (3, 2), stride=2, padding=(1, 0), dilation=1, groups=2, bias=False, seed=1)
    net = snn.Sequential(conv, snn.IF(threshold=1e9), input_shape=(4, 7, 5))
    x = spikes((3, 1, 4, 7, 5))
    _, rec = ClockedEngine(net, dt=DT).run(x, record=["0"])
    ref = F.conv2d(x.reshape(3, 4, 7, 5), torch.tensor(conv.weight), stride=2, padding=(1, 0), groups=2)
    assert net.shapes()["0"] == tuple(ref.shape[1:])
    torch.testing.assert_close(rec["0"]["output"].reshape(ref.shape), ref)


def test_keep_state_splits_a_run_exactly():
    net = snn.Sequential(snn.Linear(5, 4, seed=2), snn.CubaLIF(), snn.Delay(steps=[0, 1, 2, 3]),
                         snn.Linear(4, 3, seed=3), snn.LIF(tau=3e-3), input_shape=(5,))
    x = spikes((40, 2, 5), 0.5) * 3
    whole = ClockedEngine(net, dt=DT).run(x)
    eng = ClockedEngine(net, dt=DT, keep_state=True)
    parts = torch.cat([eng.run(x[:13]), eng.run(x[13:])])
    torch.testing.assert_close(whole, parts)
    eng.reset()
    torch.testing.assert_close(eng.run(x[:13]), whole[:13])


def test_delay_node_shifts_each_element():
    net = snn.Sequential(snn.Delay(steps=np.array([0, 2, 5])), input_shape=(3,))
    x = torch.randn(10, 2, 3)
    y = ClockedEngine(net, dt=DT).run(x)
    for i, d in enumerate([0, 2, 5]):
        torch.testing.assert_close(y[d:, :, i], x[:10 - d, :, i])
        assert (y[:d, :, i] == 0).all()
    net2 = snn.Sequential(snn.Delay(seconds=3e-3), input_shape=(3,))
    torch.testing.assert_close(ClockedEngine(net2, dt=DT).run(x)[3:], x[:-3])
    with pytest.raises(ValueError, match="multiples"):
        ClockedEngine(net2, dt=0.7e-3)


def test_linear_per_connection_delays():
    delay = np.array([[0, 1e-3, 3e-3], [2e-3, 0, 0]])
    lin = snn.Linear(weight=np.arange(6.0).reshape(2, 3), bias=None, delay=delay)
    net = snn.Sequential(lin, input_shape=(3,))
    x = torch.randn(8, 1, 3)
    y = ClockedEngine(net, dt=DT).run(x)
    steps = (delay / DT).round().astype(int)
    ref = torch.zeros(8, 1, 2)
    for o in range(2):
        for i in range(3):
            d = steps[o, i]
            ref[d:, :, o] += lin.weight[o, i] * x[:8 - d, :, i]
    torch.testing.assert_close(y, ref)


def test_recurrent_network_matches_hand_loop():
    torch.manual_seed(1)
    w_in, w_rec = np.random.default_rng(0).normal(0, 0.6, (4, 3)), np.random.default_rng(1).normal(0, 0.8, (4, 4))
    tau = 5e-3
    net = snn.Sequential(snn.Linear(weight=w_in, bias=None),
                         snn.Recurrent(snn.LIF(tau=tau, reset="subtract"), snn.Linear(weight=w_rec, bias=None)),
                         input_shape=(3,))
    assert [(e.src, e.dst) for e in net.recurrent_edges] == [("1_rec", "1")]
    x = spikes((50, 2, 3), 0.4) * 2
    y = ClockedEngine(net, dt=DT).run(x).detach().numpy()
    a = math.exp(-DT / tau)
    v, z = np.zeros((2, 4)), np.zeros((2, 4))
    ref = []
    for t in range(50):
        q = x[t].numpy().astype(np.float64) @ w_in.T + z @ w_rec.T  # recurrent spikes arrive one step later
        u = a * v + q  # r = tau: a weight-w spike raises v by w
        z = (u > 1.0).astype(float)
        v = u - z
        ref.append(z)
    np.testing.assert_array_equal(y, np.array(ref))
    assert y.sum() > 0


def test_recurrent_gradients_flow():
    net = snn.Sequential(snn.Linear(3, 4, seed=0), snn.Recurrent(snn.LIF(tau=5e-3), snn.Linear(4, 4, seed=1)),
                         snn.Linear(4, 2, seed=2), snn.LI(), input_shape=(3,))
    eng = ClockedEngine(net, dt=DT)
    eng.run(spikes((20, 2, 3), 0.5) * 3).sum().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in eng.parameters())
    assert eng.weights[[k for k in eng.weights if k.endswith("1_rec")][0]].grad.abs().sum() > 0


def test_batch_elements_are_independent():
    net = snn.Sequential(snn.Linear(5, 4, seed=2), snn.ALIF(), input_shape=(5,))
    eng = ClockedEngine(net, dt=DT)
    x = spikes((30, 3, 5), 0.5) * 2
    y = eng.run(x)
    torch.testing.assert_close(eng.run(x[:, 1:2]), y[:, 1:2])


def test_training_step_changes_the_network_weights_without_write_back():
    # one copy of the weights: the optimiser's step is in the network at once; write_back() is a no-op
    net = snn.Sequential(snn.Linear(5, 2, seed=2), snn.LIF(), input_shape=(5,))
    eng = ClockedEngine(net, dt=DT)
    opt = torch.optim.SGD(eng.parameters(), lr=0.5)
    before = net.nodes["0"].weight.copy()
    eng.run(spikes((10, 2, 5), 0.5) * 2).sum().backward()
    grad = eng.weights["n1_0"].grad.numpy().copy()
    assert np.any(grad != 0)
    opt.step()
    np.testing.assert_allclose(net.nodes["0"].weight, before - 0.5 * grad, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(net.nodes["0"].weight, eng.weights["n1_0"].detach().numpy())
    after = net.nodes["0"].weight.copy()
    assert eng.write_back() is net
    np.testing.assert_array_equal(net.nodes["0"].weight, after)


def test_graph_errors():
    net = snn.Network(input_shape=(3,))
    net.add("a", snn.Linear(3, 3))
    net.add("b", snn.LIF())
    net.connect("input", "a")
    net.connect("a", "b")
    net.connect("b", "a")  # a cycle without a recurrent mark
    net.connect("b", "output")
    with pytest.raises(snn.GraphError, match="cycle"):
        net.order()
    bad = snn.Sequential(snn.Linear(4, 3), input_shape=(3,))
    with pytest.raises(snn.GraphError, match="expects input shape"):
        bad.shapes()
    readout = snn.Sequential(snn.LI(), snn.Linear(3, 3), input_shape=(3,))
    with pytest.raises(snn.GraphError, match="readout"):
        readout.validate()
    with pytest.raises(snn.GraphError, match="reserved"):
        snn.Network().add("output", snn.LIF())
    with pytest.raises(ValueError, match="dt"):
        ClockedEngine(snn.Sequential(snn.LIF(), input_shape=(2,)))
    with pytest.raises(ValueError, match="input must be"):
        ClockedEngine(snn.Sequential(snn.LIF(), input_shape=(2,)), dt=DT).run(torch.zeros(3, 1, 4))


def test_branches_sum_at_a_node_and_multiple_outputs():
    net = snn.Network(input_shape=(2,))
    net.add("l1", snn.Linear(weight=[[1.0, 0.0]], bias=None))
    net.add("l2", snn.Linear(weight=[[0.0, 2.0]], bias=None))
    net.add("li", snn.LI(tau=1e9))  # ~no leak: output = running sum of charges
    net.add("aux", snn.Output())
    for a, b in [("input", "l1"), ("input", "l2"), ("l1", "li"), ("l2", "li"), ("li", "output"), ("l2", "aux")]:
        net.connect(a, b)
    x = torch.tensor([[[1.0, 1.0]], [[0.0, 1.0]]])
    out = ClockedEngine(net, dt=DT).run(x)
    torch.testing.assert_close(out["output"][:, 0, 0], torch.tensor([3.0, 5.0]))
    torch.testing.assert_close(out["aux"][:, 0, 0], torch.tensor([2.0, 2.0]))


def test_stepwise_path_with_delays_keeps_state_across_chunks():
    net = snn.Network(input_shape=(3,), dt=DT)
    net.add("fc", snn.Linear(3, 4, seed=0, delay=np.random.default_rng(1).integers(0, 3, (4, 3)) * DT))
    net.add("lif", snn.LIF(tau=4e-3, reset="subtract"))
    net.add("d", snn.Delay(steps=[1, 0, 2, 3]))
    net.add("fb", snn.Linear(4, 4, bias=False, seed=2))
    for a, b, r in [("input", "fc", 0), ("fc", "lif", 0), ("lif", "d", 0), ("d", "fb", 0), ("fb", "lif", 1),
                    ("lif", "output", 0)]:
        net.connect(a, b, recurrent=bool(r))
    x = spikes((30, 2, 3), 0.5) * 3
    whole = ClockedEngine(net).run(x)
    eng = ClockedEngine(net, keep_state=True)
    torch.testing.assert_close(torch.cat([eng.run(x[:11]), eng.run(x[11:])]), whole)
    assert whole.sum() > 0


@pytest.mark.parametrize("neuron", [snn.LIF(tau=5e-3), snn.CubaLIF(tau_syn=2e-3, tau_mem=5e-3)])
def test_parallel_kernels_equal_the_serial_ones_on_a_large_population(neuron, monkeypatch):
    # populations of >= PARALLEL_MIN neuron-steps run the prange variants (they once failed to compile)
    import snn.engines.clocked_kernels as K
    torch.manual_seed(0)
    net = snn.Sequential(snn.Linear(8, 4096), neuron, input_shape=(8,), dt=DT)
    x = (torch.rand(70, 1, 8) < 0.3).float() * 3
    assert 70 * 4096 >= K.PARALLEL_MIN

    def run():
        eng = ClockedEngine(net)
        out = eng.run(x)
        out.sum().backward()
        return out.detach(), eng.weights["n1_0"].grad.clone()
    par = run()
    monkeypatch.setattr(K, "PARALLEL_MIN", 1 << 40)
    ser = run()
    assert par[0].sum() > 100
    torch.testing.assert_close(par[0], ser[0], rtol=0, atol=0)
    torch.testing.assert_close(par[1], ser[1], rtol=1e-5, atol=1e-6)   # float sums over the batch x block split
