"""Neuron step rules against analytic solutions of NIR's ODEs, an independent RK4 integration, and
hand-written recursions; the event-driven numba rules against the same closed forms."""
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import snn
from snn.engines.clocked_neurons import Population
from snn.neurons import rules
from snn.neurons.alif import alif_advance, alif_margin
from snn.neurons.base import MARGIN_NONE, apply_reset, first_positive
from snn.neurons.cubalif import cubalif_advance, cubalif_margin
from snn.neurons.integrate_fire import if_advance, if_margin
from snn.neurons.lif import lif_advance, lif_margin, lif_receive

DT = 1e-3


def run_pop(neuron, q, c=None, dt=DT, method="exact", impl="auto"):
    """q: [T, N] charges for a single sample; c: [N] constant current. Returns (out, v) as numpy."""
    neuron = neuron.with_shape((q.shape[1],)) if neuron.shape is None else neuron
    pop = Population(neuron, dt, method, "cpu", impl)
    q = torch.as_tensor(np.asarray(q, np.float32))
    c = torch.zeros(q.shape[1]) if c is None else torch.as_tensor(np.asarray(c, np.float32))
    z, u, _ = pop.run(q, c, pop.initial_state(1))
    return z.numpy().astype(np.float64), pop.membrane_after(u, z).numpy().astype(np.float64)


def rk4(f, y0, t_end, n=20000):
    y, h = np.array(y0, float), t_end / n
    for _ in range(n):
        k1 = f(y)
        k2 = f(y + h / 2 * k1)
        k3 = f(y + h / 2 * k2)
        k4 = f(y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return y


def test_lif_relaxes_exactly_to_bias_current():
    tau, r, c, vl = 8e-3, 2.0, 0.3, -0.1
    T = 40
    _, v = run_pop(snn.LIF(tau=tau, r=r, v_leak=vl, threshold=1e9), np.zeros((T, 1)), [c])
    t = (np.arange(T) + 1) * DT  # state starts at rest one step before t_0
    v_inf = vl + r * c
    expected = v_inf + (vl - v_inf) * np.exp(-t / tau)
    np.testing.assert_allclose(v[:, 0], expected, rtol=1e-5, atol=1e-6)


def test_lif_delta_input_jumps_by_r_w_over_tau_then_decays():
    tau, r, w = 5e-3, 0.5, 0.01
    q = np.zeros((20, 1))
    q[3] = w
    _, v = run_pop(snn.LIF(tau=tau, r=r, threshold=1e9), q)
    expected = np.where(np.arange(20) >= 3, r * w / tau * np.exp(-(np.arange(20) - 3) * DT / tau), 0.0)
    np.testing.assert_allclose(v[:, 0], expected, rtol=1e-5, atol=1e-7)


def test_lif_euler_matches_hand_recursion():
    tau, r, c = 4e-3, 1.0, 2.0
    z, v = run_pop(snn.LIF(tau=tau, r=r, threshold=1.5, reset="subtract"), np.zeros((30, 1)), [c], method="euler")
    vv, zs, vs = 0.0, [], []
    for _ in range(30):
        vv = vv + DT / tau * (r * c - vv)
        s = vv > 1.5
        vv = vv - 1.5 if s else vv
        zs.append(float(s))
        vs.append(vv)
    np.testing.assert_array_equal(z[:, 0], zs)
    np.testing.assert_allclose(v[:, 0], vs, rtol=1e-5)


def test_lif_regular_firing_period_matches_analytic_crossing_time():
    tau, th, v_inf = 10e-3, 1.0, 1.7
    T = 400
    z, _ = run_pop(snn.LIF(tau=tau, r=1.0, threshold=th, reset="value"), np.zeros((T, 1)), [v_inf])
    t_cross = tau * math.log(v_inf / (v_inf - th))  # from v = 0 to threshold, continuous time
    isi = math.ceil(t_cross / DT)  # first grid time after the crossing
    expected = np.zeros(T)
    expected[isi - 1::isi] = 1  # the first interval starts at t_{-1}
    np.testing.assert_array_equal(z[:, 0], expected)


def test_cubalif_exact_matches_rk4_of_the_ode():
    ts, tm, r, w_in, vl, c = 3e-3, 7e-3, 1.3, 0.8, 0.05, 0.4
    q = np.zeros((25, 1))
    q[2] = 0.02
    q[9] = 0.015
    _, v = run_pop(snn.CubaLIF(tau_syn=ts, tau_mem=tm, r=r, w_in=w_in, v_leak=vl, threshold=1e9), q, [c])

    def f(y):
        i, vv = y
        return np.array([(-i + w_in * c) / ts, (vl - vv + r * i) / tm])

    y = np.array([0.0, vl])
    expected = []
    for k in range(25):
        y = rk4(f, y, DT, 400)  # free evolution over the step ...
        y[0] += w_in * q[k, 0] / ts  # ... then the delta input jumps the current
        expected.append(y[1])
    np.testing.assert_allclose(v[:, 0], expected, rtol=2e-5, atol=1e-6)


def test_cubalif_equal_time_constants_limit():
    tau = 5e-3
    q = np.zeros((15, 1))
    q[0] = 0.01
    _, v = run_pop(snn.CubaLIF(tau_syn=tau, tau_mem=tau, r=1.0, threshold=1e9), q)
    t = np.arange(15) * DT  # v(t) = r*I0 * t/tau * exp(-t/tau), I0 = w/tau
    expected = 0.01 / tau * t / tau * np.exp(-t / tau)
    np.testing.assert_allclose(v[:, 0], expected, rtol=1e-5, atol=1e-7)


def test_if_integrates_charges_and_current():
    q = np.zeros((10, 1))
    q[[1, 4], 0] = [0.3, 0.5]
    z, v = run_pop(snn.IF(r=2.0, threshold=100.0), q, [10.0])
    expected = 2.0 * 10.0 * DT * (np.arange(10) + 1) + 2.0 * np.cumsum(q[:, 0])
    np.testing.assert_allclose(v[:, 0], expected, rtol=1e-5)
    assert z.sum() == 0


def test_li_output_is_the_membrane():
    tau = 6e-3
    q = np.zeros((12, 2))
    q[0, 0], q[5, 1] = 1.0, -2.0
    y, v = run_pop(snn.LI(tau=tau), q)  # r = tau: a weight-w spike raises v by w
    k = np.arange(12)
    np.testing.assert_allclose(y[:, 0], np.exp(-k * DT / tau), rtol=1e-5)
    np.testing.assert_allclose(y[:, 1], np.where(k >= 5, -2.0 * np.exp(-(k - 5) * DT / tau), 0), rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(y, v)


def test_alif_matches_hand_recursion():
    tau, ta, beta, th = 5e-3, 30e-3, 0.5, 1.0
    c = 3.0
    z, v = run_pop(snn.ALIF(tau=tau, tau_adapt=ta, beta=beta, threshold=th, r=1.0), np.zeros((60, 1)), [c])
    a_m, rho = math.exp(-DT / tau), math.exp(-DT / ta)
    vv, aa, zs = 0.0, 0.0, []
    for _ in range(60):
        aa *= rho
        vv = a_m * vv + (1 - a_m) * c
        s = vv > th + beta * aa
        zs.append(float(s))
        if s:
            vv, aa = 0.0, aa + 1.0
    np.testing.assert_array_equal(z[:, 0], zs)
    isi = np.diff(np.flatnonzero(z[:, 0]))
    assert isi[-1] > isi[0]  # adaptation slows firing


def test_refractory_discards_inputs_for_n_steps():
    q = np.ones((12, 1)) * 10.0  # every step's input alone crosses the threshold
    z, _ = run_pop(snn.LIF(tau=5e-3, threshold=1.0, refractory=2e-3), q)
    np.testing.assert_array_equal(z[:, 0], [1, 0, 0] * 4)


def test_subtract_reset_keeps_the_excess():
    q = np.zeros((3, 1))
    q[0] = 2.5
    z, v = run_pop(snn.LIF(tau=1.0, threshold=1.0, reset="subtract"), q)
    assert z[0, 0] == 1 and v[0, 0] == pytest.approx(1.5, rel=1e-6)


def test_per_neuron_parameters():
    tau = np.array([2e-3, 20e-3])
    q = np.zeros((5, 2))
    q[0] = 1.0
    _, v = run_pop(snn.LIF(tau=tau, threshold=1e9, shape=(2,)), q)
    np.testing.assert_allclose(v[4], np.exp(-4 * DT / tau), rtol=1e-5)


def test_parameter_validation():
    with pytest.raises(ValueError, match="reset"):
        snn.LIF(reset="zero")
    with pytest.raises(ValueError, match="broadcastable"):
        snn.LIF(tau=np.ones(3), shape=(4,))
    with pytest.raises(ValueError, match="refractory"):
        snn.LIF(refractory=-1.0)


# --- event-driven rules ----------------------------------------------------------------------------

def test_event_rules_match_closed_forms_and_rk4():
    assert lif_advance(1.0, 3e-3, 5e-3, 0.2) == pytest.approx(0.2 + 0.8 * math.exp(-0.6))
    assert lif_receive(0.1, 0.02, 0.5 / 5e-3) == pytest.approx(0.1 + 2.0)  # gain r/tau
    assert if_advance(0.1, 2e-3, 2.0, 3.0) == pytest.approx(0.112)
    v, a = alif_advance(1.0, 2.0, 1e-3, 5e-3, 20e-3, 0.0)
    assert (v, a) == pytest.approx((math.exp(-0.2), 2.0 * math.exp(-0.05)))
    ts, tm, r, vl, i_inf = 2e-3, 9e-3, 1.5, 0.1, 0.3

    def f(y):
        return np.array([(i_inf - y[0]) / ts, (vl - y[1] + r * y[0]) / tm])

    exp_i, exp_v = rk4(f, [2.0, -0.3], 7e-3)
    assert cubalif_advance(2.0, -0.3, 7e-3, ts, tm, r, vl, i_inf) == pytest.approx((exp_i, exp_v), rel=1e-7)


def test_event_advance_equals_clocked_steps():
    """Lazy closed-form decay over k steps == k clocked exact steps (same model, no input)."""
    ts, tm = 3e-3, 8e-3
    q = np.zeros((30, 1))
    q[0] = 0.05
    _, v = run_pop(snn.CubaLIF(tau_syn=ts, tau_mem=tm, r=1.0, threshold=1e9), q)
    i0 = 0.05 / ts
    for k in (1, 7, 29):
        assert cubalif_advance(i0, 0.0, k * DT, ts, tm, 1.0, 0.0, 0.0)[1] == pytest.approx(v[k, 0], rel=1e-5)


def _brute_first(fun, horizon, n=200_000):
    """First time in (0, horizon] with fun > 0 on a fine scan, or inf."""
    ts = np.linspace(horizon / n, horizon, n)
    above = np.flatnonzero(fun(ts) > 0)
    return ts[above[0]] if above.size else np.inf


@settings(max_examples=60, deadline=None)
@given(c=st.floats(-2, 0), a=st.floats(-3, 3), b=st.floats(-3, 3), t1=st.floats(1e-3, 5e-2),
       t2=st.floats(1e-3, 5e-2))
def test_first_positive_matches_a_scan(c, a, b, t1, t2):
    # the root finder every model's crossing prediction uses, on margins c + a e^{-s/t1} + b e^{-s/t2}
    # that start at or below zero
    a = min(a, -c - b) if c + a + b > 0 else a

    def fun(s):
        return c + a * np.exp(-s / t1) + b * np.exp(-s / t2)
    got = first_positive(0, a, b, c, t1, t2, 0.2)
    want = _brute_first(fun, 0.2)
    if np.isinf(want):
        assert np.isinf(got) or abs(fun(got)) < 1e-6  # a touch of zero the scan missed
    else:
        assert got == pytest.approx(want, abs=2e-6)
        assert fun(got) > 0 and fun(got - 1e-9) <= 1e-6


def test_each_model_predicts_its_first_crossing():
    # LIF with bias above threshold: crossing at tau ln(v_inf / (v_inf - th)) from rest at 0
    kind, *m = lif_margin(0.0, 1.7, 10e-3, 1.0)
    assert first_positive(kind, *m, 1.0) == pytest.approx(10e-3 * math.log(1.7 / 0.7), abs=1e-12)
    assert lif_margin(0.5, 0.9, 10e-3, 1.0)[0] == MARGIN_NONE  # relaxes below threshold: never
    kind, *m = if_margin(0.0, 1.0, 100.0, 1.0)  # rises 100 per second: above 1 after 10 ms
    assert first_positive(kind, *m, 1.0) == pytest.approx(0.01, abs=1e-12)
    # CubaLIF: after a current kick the membrane rises, peaks and falls; the root of its closed form
    i0 = 3.0 / 3e-3
    kind, *m = cubalif_margin(i0, 0.0, 3e-3, 8e-3, 1.0, 0.0, 0.0, 1.0)
    s = first_positive(kind, *m, 1.0)
    assert cubalif_advance(i0, 0.0, s, 3e-3, 8e-3, 1.0, 0.0, 0.0)[1] == pytest.approx(1.0, abs=1e-6)  # 1 ps of a steep rise
    assert cubalif_advance(i0, 0.0, s * 0.999, 3e-3, 8e-3, 1.0, 0.0, 0.0)[1] < 1.0
    kind, *m = cubalif_margin(i0, 0.0, 3e-3, 8e-3, 1.0, 0.0, 0.0, 1e4)
    assert np.isinf(first_positive(kind, *m, 1.0))
    # equal time constants take the (A + B s) e^{-s/tau} form
    kind, *m = cubalif_margin(i0, 0.0, 8e-3, 8e-3, 1.0, 0.0, 0.0, 1.0)
    s = first_positive(kind, *m, 1.0)
    assert cubalif_advance(i0, 0.0, s, 8e-3, 8e-3, 1.0, 0.0, 0.0)[1] == pytest.approx(1.0, abs=1e-6)
    # ALIF: threshold 1 + 0.5 a relaxing below a constant membrane 1.2 (v_inf = 1.2)
    kind, *m = alif_margin(1.2, 1.0, 1.2, 5e-3, 20e-3, 1.0, 0.5)
    assert first_positive(kind, *m, 1.0) == pytest.approx(-20e-3 * math.log(0.2 / 0.5), abs=1e-11)
    assert apply_reset(1.7, 1.0, 0.2, 0) == pytest.approx(0.9) and apply_reset(1.7, 1.0, 0.2, 1) == 0.2


def test_rules_dispatch_to_the_models_functions():
    # the engines' dispatcher gives what each model's own function gives
    from snn.engines._event_compile import _event_table
    net = snn.Sequential(snn.Linear(weight=np.ones((3, 1)), bias=np.array([0.2, 0.0, 0.1])),
                         snn.CubaLIF(tau_syn=3e-3, tau_mem=8e-3, r=2.0, w_in=1.5, v_leak=0.1), input_shape=(1,))
    node = net.resolved().nodes["1"]
    par = _event_table(node, np.array([0.2, 0.0, 0.1]))
    v, i, a = rules.advance(node.code, par, 0, 0.3, 40.0, 0.0, 2e-3)
    assert (i, v) == cubalif_advance(40.0, 0.3, 2e-3, 3e-3, 8e-3, 2.0, 0.1, 1.5 * 0.2)
    assert rules.receive(node.code, par[0, rules.P_GAIN], 40.0, 0.5) == 40.0 + 1.5 / 3e-3 * 0.5
    assert rules.receives_current(node.code)


@pytest.mark.parametrize("sg", [snn.FastSigmoid(7.0), snn.ArcTan(1.5), snn.Triangle(0.8)])
def test_surrogate_primitive_derivative_and_kernel_versions(sg):
    from snn.engines.clocked_kernels import surrogate_derivative, surrogate_primitive

    x = torch.linspace(-2, 2, 41, dtype=torch.float64, requires_grad=True)
    sg.primitive(x).sum().backward()
    torch.testing.assert_close(x.grad, sg.derivative(x.detach()))  # primitive' == derivative
    assert sg.derivative(torch.tensor(0.0)).item() == pytest.approx(1.0 if sg.name != "triangle" else 1 / 0.8)
    for xi in x.detach().numpy()[::5]:
        assert surrogate_derivative(np.float32(xi), sg.code, sg.param) == pytest.approx(
            float(sg.derivative(torch.tensor(xi))), rel=1e-5, abs=1e-6)
        assert surrogate_primitive(np.float32(xi), sg.code, sg.param) == pytest.approx(
            float(sg.primitive(torch.tensor(xi))), rel=1e-5, abs=1e-6)
    assert snn.surrogate.from_dict(sg.to_dict()) == sg
