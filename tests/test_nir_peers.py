"""NIR interoperability against the simulators that install from PyPI (snnTorch, Norse, sinabs, Rockpool,
Spyx): the agreement matrix of docs/nir.md, minimal reproductions of where a peer departs from NIR's
equations (analytic answers; xfail with the reason), graphs written by the peers' exporters run in both
engines against the exporter's own spikes, and ``snn nir check``.

Each peer test skips cleanly when the peer is not installed (``pip install -e .[nir-peers]``)."""
import copy

import numpy as np
import pytest

import snn
from snn import nir_peers as P

DT = 1e-4


def _need(sim):
    pytest.importorskip({"spyx": "spyx.nir", "sinabs": "sinabs.nir"}.get(sim, sim))


NETS = P.reference_networks(DT)

# --- the agreement matrix: every reference graph x every peer, through to_nir(for_simulator=...) -----

EXACT = {("linear_lif", "snntorch"), ("linear_lif", "norse"), ("if", "snntorch"), ("if", "norse"),
         ("conv_sumpool_lif", "snntorch"), ("conv_sumpool_lif", "norse"), ("recurrent_lif", "norse")}
SAME_STEP = "its membrane sees a synaptic input in the step it arrives (NIR: v is continuous, so one step later)"
SUBTRACT = "it resets by subtracting the threshold (NIR: v -> v_reset) and may emit several spikes per step"
SPYX = "its spike of step k tests the membrane of step k-1 and it resets by subtraction (NIR: v -> v_reset)"
PEER_BUGS = {
    ("cubalif", "snntorch"): SAME_STEP, ("cubalif", "norse"): SAME_STEP, ("cubalif", "rockpool"): SAME_STEP,
    ("recurrent_lif", "snntorch"): "its RNN subgraph routes the layer's input through the recurrent weights",
    ("linear_lif", "rockpool"): "Rockpool 3.1 reads nir.LIF's tau as node.tau_mem (AttributeError)",
    ("recurrent_lif", "rockpool"): "Rockpool 3.1 reads nir.LIF's tau as node.tau_mem (AttributeError)",
    ("conv_sumpool_lif", "rockpool"): "Rockpool reads no Conv2d",
    ("conv_sumpool_lif", "sinabs"): "sinabs tests any(v_leak) on a 3-D array (ValueError)",
}
NOT_WRITABLE = {("cubalif", "sinabs"): "no CubaLIF", ("if", "rockpool"): "no nir.IF"}
for g in NETS:
    if (g, "sinabs") not in NOT_WRITABLE:
        PEER_BUGS.setdefault((g, "sinabs"), SUBTRACT)
    PEER_BUGS.setdefault((g, "spyx"), SPYX)

CASES = []
for g in NETS:
    for sim in P.PEERS:
        marks = [pytest.mark.peers]
        if sim == "spyx":
            marks.append(pytest.mark.slow)  # jax compiles each graph (~3 s)
        if (g, sim) in PEER_BUGS:
            marks.append(pytest.mark.xfail(reason=f"{sim}: {PEER_BUGS[g, sim]}", strict=True))
        CASES.append(pytest.param(g, sim, marks=marks, id=f"{g}-{sim}"))


@pytest.fixture(scope="module")
def ours():
    out = {}
    for g, net in NETS.items():
        x = P.input_spikes(net.input_shape, 100, 4, 0.2, 0)
        out[g] = (x, P.run_ours(net, x, DT))
    return out


@pytest.mark.parametrize("graph,sim", CASES)
def test_peer_runs_our_export_with_the_same_spikes(graph, sim, ours):
    _need(sim)
    x, y = ours[graph]
    assert y.sum() > 50  # every reference graph fires
    if (graph, sim) in NOT_WRITABLE:
        with pytest.raises(snn.GraphError, match=NOT_WRITABLE[graph, sim]):
            NETS[graph].to_nir(for_simulator=sim, dt=DT)
        return
    theirs = P.run_peer(NETS[graph].to_nir(for_simulator=sim, dt=DT), sim, x, DT)
    a = P.agreement(y, theirs)
    assert a["agree_pct"] == 100.0 and a["first_divergence"] is None, a


@pytest.mark.peers
@pytest.mark.parametrize("sim", ["snntorch", "norse"])
def test_cubalif_peers_fire_exactly_one_step_early(sim, ours):
    """The CubaLIF divergence is exactly the integration order: theirs[k] == ours[k + 1]."""
    _need(sim)
    x, y = ours["cubalif"]
    theirs = P.run_peer(NETS["cubalif"].to_nir(for_simulator=sim, dt=DT), sim, x, DT)
    assert P.agreement(y, theirs)["agree_pct"] < 50
    a = P.agreement(y, theirs, lag=1)
    assert a["agree_pct"] == 100.0 and a["spikes_ours"] > 50, a


@pytest.mark.peers
def test_sinabs_agrees_on_subtractive_reset():
    """Given a network that resets by subtraction (sinabs' rule), sinabs' reader gives our spikes: the
    tau-in-steps, gain and >= conventions are all folded into the graph."""
    _need("sinabs")
    net = copy.deepcopy(NETS["linear_lif"])
    for node in net.neurons().values():
        node.reset = "subtract"
        node.threshold = 1.0
    x = P.input_spikes(net.input_shape, 100, 4, 0.2, 0)
    y = P.run_ours(net, x, DT)
    theirs = P.run_peer(net.to_nir(for_simulator="sinabs", dt=DT), "sinabs", x, DT)
    assert theirs.max() == 1  # no step with several spikes (sinabs' MultiSpike; we emit one)
    a = P.agreement(y, theirs)
    assert a["agree_pct"] == 100.0 and y.sum() > 30, a


def test_corner_detector_is_not_writable_for_any_peer():
    from tasks.corners.spiking import build_network

    net = build_network(12, 12)
    for sim in P.PEERS:
        with pytest.raises(snn.GraphError, match=f"{sim} cannot run this graph"):
            net.to_nir(for_simulator=sim, dt=1e-6)


def test_for_simulator_needs_a_known_name_and_dt():
    net = NETS["linear_lif"]
    with pytest.raises(ValueError, match="for_simulator"):
        net.to_nir(for_simulator="brian2", dt=DT)
    with pytest.raises(ValueError, match="needs dt"):
        snn.Sequential(snn.Linear(2, 2), snn.LIF(), input_shape=(2,)).to_nir(for_simulator="norse")
    with pytest.raises(snn.GraphError, match="v_reset"):
        snn.Sequential(snn.Linear(2, 2), snn.LIF(v_reset=-0.5), input_shape=(2,)).to_nir(for_simulator="norse", dt=DT)


@pytest.mark.parametrize("sim", ["snntorch", "norse"])
def test_for_simulator_and_from_simulator_are_inverse(sim):
    """Both directions without the peer: the graph written for ``sim``, read back with ``sim``'s meaning,
    gives our spikes (the two conversions are each other's inverse)."""
    for g in ("linear_lif", "if", "conv_sumpool_lif", "recurrent_lif"):
        net = NETS[g]
        x = P.input_spikes(net.input_shape, 100, 2, 0.2, 1)
        graph = net.to_nir(for_simulator=sim, dt=DT)
        back = snn.from_nir(graph, from_simulator=sim, dt=DT)
        a = P.agreement(P.run_ours(net, x, DT), P.run_ours(back, x, DT))
        assert a["agree_pct"] == 100.0 and a["spikes_ours"] > 20, (g, a)


# --- minimal reproductions: where a peer departs from NIR's own equations --------------------------

def _one_neuron(neuron, w=1.0):
    return snn.Sequential(snn.Linear(weight=np.array([[w]]), bias=None), neuron, input_shape=(1,), dt=DT)


def _pulses(values, steps=6):
    x = np.zeros((steps, 1, 1), np.float32)
    x[:len(values), 0, 0] = values
    return x


def test_minimal_graphs_analytic_answers_in_our_engines():
    """The analytic answers the reproductions below hold the peers to (both engines)."""
    # IF (r = 1, threshold 1): 0.55 then 0.5 integrate to 1.05 > 1 -> one spike at step 1
    np.testing.assert_array_equal(P.run_ours(_one_neuron(snn.IF(threshold=1.0)), _pulses([0.55, 0.5]), DT)[:, 0, 0],
                                  [0, 1, 0, 0, 0, 0])
    net = snn.Sequential(snn.Linear(weight=np.array([[0.55, 0.5]]), bias=None), snn.IF(threshold=1.0), input_shape=(2,))
    x = np.zeros((6, 1, 2), np.float32)
    x[0, 0, 0] = x[1, 0, 1] = 1
    for eng in ("clocked", "event"):  # the same as weighted spikes, in both engines
        np.testing.assert_array_equal(P.run_ours(net, x, DT, engine=eng)[:, 0, 0], [0, 1, 0, 0, 0, 0])
    # CubaLIF: v is continuous, so a delta at t=0 cannot make it fire at t=0, however large
    net = _one_neuron(snn.CubaLIF(tau_syn=2e-3, tau_mem=5e-3, threshold=0.5), w=1e3)
    y = P.run_ours(net, _pulses([1.0]), DT)[:, 0, 0]
    assert y[0] == 0 and y[1] == 1
    # LIF, weight 1.5 > threshold 1: one spike at step 0, then v = v_reset = 0 (0.6 later: no spike)
    net = _one_neuron(snn.LIF(tau=1e3, threshold=1.0))
    np.testing.assert_array_equal(P.run_ours(net, _pulses([2.5, 0.6]), DT)[:, 0, 0], [1, 0, 0, 0, 0, 0])


@pytest.mark.peers
@pytest.mark.xfail(strict=True, reason="snnTorch reads nir.IF as Leaky(beta=0.9) with subtractive reset")
def test_snntorch_reads_if_with_a_leak():
    _need("snntorch")
    graph = _one_neuron(snn.IF(threshold=1.0)).to_nir()  # plain NIR: IF(r=1, v_threshold=1)
    y = P.run_peer(graph, "snntorch", _pulses([0.55, 0.5]), DT)[:, 0, 0]
    np.testing.assert_array_equal(y, [0, 1, 0, 0, 0, 0])  # 0.55*0.9 + 0.5 = 0.995: snnTorch misses it


@pytest.mark.peers
@pytest.mark.xfail(strict=True, reason="snnTorch's RNN subgraph feeds the layer's input through W_rec")
def test_snntorch_recurrent_lif_with_zero_feedback():
    """W_rec = 0 makes the recurrent LIF a feed-forward one; snnTorch then never fires."""
    _need("snntorch")
    net = snn.Network(input_shape=(1,), dt=DT)
    net.add("fc", snn.Linear(weight=np.array([[1.0]]), bias=None))
    net.add("lif", snn.LIF(tau=5e-3, threshold=1.0))
    net.add("rec", snn.Linear(weight=np.zeros((1, 1)), bias=None))
    for a, b, r in (("input", "fc", 0), ("fc", "lif", 0), ("lif", "rec", 0), ("rec", "lif", 1), ("lif", "output", 0)):
        net.connect(a, b, recurrent=bool(r))
    y = P.run_peer(net.to_nir(for_simulator="snntorch", dt=DT), "snntorch", _pulses([1.5]), DT)[:, 0, 0]
    np.testing.assert_array_equal(y, [1, 0, 0, 0, 0, 0])


@pytest.mark.peers
@pytest.mark.parametrize("sim", [pytest.param(s, marks=pytest.mark.xfail(strict=True, reason=f"{s}: {SAME_STEP}"))
                                 for s in ("snntorch", "norse")])
def test_cubalif_cannot_fire_in_the_step_of_its_input(sim):
    _need(sim)
    net = _one_neuron(snn.CubaLIF(tau_syn=2e-3, tau_mem=5e-3, threshold=0.5), w=1e3)
    y = P.run_peer(net.to_nir(for_simulator=sim, dt=DT), sim, _pulses([1.0]), DT)[:, 0, 0]
    assert y[0] == 0 and y[1] == 1


@pytest.mark.peers
@pytest.mark.xfail(strict=True, reason="sinabs emits floor(v/threshold) spikes and subtracts (NIR: one, v -> 0)")
def test_sinabs_one_spike_and_reset_to_value():
    _need("sinabs")
    net = _one_neuron(snn.LIF(tau=1e3, threshold=1.0))
    y = P.run_peer(net.to_nir(for_simulator="sinabs", dt=DT), "sinabs", _pulses([2.5, 0.6]), DT)[:, 0, 0]
    np.testing.assert_array_equal(y, [1, 0, 0, 0, 0, 0])  # sinabs: 2 spikes, then v = 0.5 + 0.6 fires again


@pytest.mark.peers
def test_sinabs_threshold_test_is_folded_into_the_graph():
    """v == threshold does not fire by NIR (v > threshold); sinabs tests v >= threshold. The plain graph
    fires in sinabs, the for_simulator graph (threshold = next float32 up) does not."""
    _need("sinabs")
    net = _one_neuron(snn.IF(threshold=1.0))
    x = _pulses([1.0])
    assert P.run_peer(net.to_nir(), "sinabs", x, DT)[0, 0, 0] == 1
    assert P.run_peer(net.to_nir(for_simulator="sinabs", dt=DT), "sinabs", x, DT).sum() == 0
    assert P.run_ours(net, x, DT).sum() == 0


@pytest.mark.peers
@pytest.mark.xfail(strict=True, reason="Norse resets to 0 whatever v_reset says")
def test_norse_ignores_v_reset():
    _need("norse")
    graph = _one_neuron(snn.IF(threshold=1.0, v_reset=-0.5)).to_nir()
    y = P.run_peer(graph, "norse", _pulses([1.2, 1.2]), DT)[:, 0, 0]
    np.testing.assert_array_equal(y, [1, 0, 0, 0, 0, 0])  # -0.5 + 1.2 = 0.7: no second spike


@pytest.mark.peers
@pytest.mark.xfail(strict=True, raises=AttributeError, reason="Rockpool 3.1 reads nir.LIF's tau as tau_mem")
def test_rockpool_reads_nir_lif():
    _need("rockpool")
    graph = _one_neuron(snn.LIF(tau=5e-3, threshold=1.0)).to_nir(for_simulator="rockpool", dt=DT)
    y = P.run_peer(graph, "rockpool", _pulses([1.5]), DT)[:, 0, 0]
    np.testing.assert_array_equal(y, [1, 0, 0, 0, 0, 0])


@pytest.mark.peers
@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="Spyx's spike of step k tests the membrane of step k-1")
def test_spyx_fires_in_the_step_of_the_input():
    _need("spyx")
    graph = _one_neuron(snn.LIF(tau=5e-3, threshold=1.0)).to_nir(for_simulator="spyx", dt=DT)
    y = P.run_peer(graph, "spyx", _pulses([1.5]), DT)[:, 0, 0]
    np.testing.assert_array_equal(y, [1, 0, 0, 0, 0, 0])


@pytest.mark.peers
@pytest.mark.xfail(strict=True, reason="Norse 1.1's to_nir writes tau = dt / tau_mem_inv (= dt * tau)")
def test_norse_exporter_writes_tau():
    _need("norse")
    import norse.torch as nt
    import torch

    mod = nt.SequentialState(torch.nn.Linear(2, 2), nt.LIFBoxCell(nt.LIFBoxParameters(tau_mem_inv=torch.tensor(200.0))))
    with P._quiet():
        graph = nt.to_nir(mod, torch.zeros(2), dt=1e-3)
    lif = [n for n in graph.nodes.values() if type(n).__name__ == "LIF"][0]
    np.testing.assert_allclose(np.asarray(lif.tau), 1 / 200.0)  # Norse writes 5e-6


# --- the import corpus: graphs written by the peers' exporters, run in both engines -----------------

T, B, N = 80, 3, 10
X = P.input_spikes((N,), T, B, 0.3, 1)


def _both_engines(net, theirs, lag=0):
    for eng in ("clocked", "event"):
        a = P.agreement(P.run_ours(net, X, engine=eng), theirs, lag=lag)
        assert a["agree_pct"] == 100.0 and a["spikes_theirs"] > 10, (eng, a)


def _torch_steps(mod, x, stateful):
    import torch

    outs, state = [], None
    with torch.no_grad():
        for t in range(x.shape[0]):
            if stateful:
                o, state = mod(x[t], state)
            else:
                o = mod(x[t])
            outs.append(o)
    return torch.stack(outs).numpy()


@pytest.mark.peers
def test_corpus_snntorch_leaky_and_synaptic():
    _need("snntorch")
    import snntorch
    import torch
    from snntorch.export_nir import export_to_nir

    torch.manual_seed(0)
    x = torch.from_numpy(X)
    leaky = torch.nn.Sequential(torch.nn.Linear(N, 6), snntorch.Leaky(
        beta=torch.full((6,), 0.9), threshold=torch.full((6,), 0.5), init_hidden=True, reset_mechanism="zero"))
    theirs = _torch_steps(leaky, x, False)
    with P._quiet():
        graph = export_to_nir(leaky, x[0, 0])
    _both_engines(snn.from_nir(graph, from_simulator="snntorch"), theirs)
    # Synaptic (CubaLIF): syn then mem in the same step -> our spikes one step later (documented)
    for m in leaky.modules():
        if isinstance(m, snntorch.Leaky):
            m.reset_hidden()
    syn = torch.nn.Sequential(torch.nn.Linear(N, 6, bias=False), snntorch.Synaptic(
        alpha=torch.full((6,), 0.8), beta=torch.full((6,), 0.9), threshold=torch.full((6,), 0.5), init_hidden=True,
        reset_mechanism="zero", reset_delay=False))  # the reset its own NIR reader applies
    theirs = _torch_steps(syn, x, False)
    with P._quiet():
        graph = export_to_nir(syn, x[0, 0])
    _both_engines(snn.from_nir(graph, from_simulator="snntorch"), theirs, lag=1)


@pytest.mark.peers
def test_corpus_norse_lif_box_and_iaf():
    _need("norse")
    import norse.torch as nt
    import torch

    torch.manual_seed(1)
    x = torch.from_numpy(X)
    dt = 1e-3
    for cell in (nt.LIFBoxCell(nt.LIFBoxParameters(tau_mem_inv=torch.tensor(200.0), v_th=torch.tensor(0.02)), dt=dt),
                 nt.IAFCell(nt.IAFParameters(v_th=torch.tensor(0.5)), dt=dt)):
        mod = nt.SequentialState(torch.nn.Linear(N, 6), cell)
        theirs = _torch_steps(mod, x, True)
        with P._quiet():
            graph = nt.to_nir(mod, x[0, 0], dt=dt)
        net = snn.from_nir(graph, from_simulator="norse", dt=dt)
        _both_engines(net, theirs)


@pytest.mark.peers
def test_corpus_sinabs_lif_and_iaf():
    _need("sinabs")
    import sinabs.layers as sl
    import sinabs.nir
    import torch

    torch.manual_seed(2)
    xb = torch.from_numpy(X).transpose(0, 1).reshape(B * T, N)
    for layer in (sl.LIFSqueeze(tau_mem=20.0, batch_size=B, norm_input=False, spike_threshold=1.0),
                  sl.IAFSqueeze(batch_size=B, spike_threshold=1.0, min_v_mem=None)):
        mod = torch.nn.Sequential(torch.nn.Linear(N, 6), layer)
        with torch.no_grad():
            theirs = mod(xb).reshape(B, T, 6).transpose(0, 1).numpy()
        assert theirs.max() == 1  # one spike per step at most (we emit one; MultiSpike would emit more)
        layer.reset_states()
        with P._quiet():
            graph = sinabs.nir.to_nir(mod, xb[:B])
        _both_engines(snn.from_nir(graph, from_simulator="sinabs", dt=1e-3), theirs)


@pytest.mark.peers
def test_corpus_rockpool_lif_torch():
    """Rockpool's LIFTorch exports as CubaLIF; its membrane sees the synaptic input in the same step, so
    its spikes are ours one step early, exactly."""
    _need("rockpool")
    import torch
    from rockpool.nn.combinators import Sequential
    from rockpool.nn.modules import LIFTorch, LinearTorch
    from rockpool.nn.modules.torch.nir import to_nir as rockpool_to_nir

    torch.manual_seed(3)
    mod = Sequential(LinearTorch((N, 6)), LIFTorch(6, dt=1e-3, tau_mem=5e-3, tau_syn=2e-3, threshold=2.0))
    with torch.no_grad():
        y, _, _ = mod(torch.from_numpy(X).transpose(0, 1))
    theirs = y.transpose(0, 1).numpy()
    assert theirs.max() == 1
    with P._quiet():
        graph = rockpool_to_nir(mod)
    _both_engines(snn.from_nir(graph, from_simulator="rockpool", dt=1e-3), theirs, lag=1)


# --- the CLI -----------------------------------------------------------------------------------------

@pytest.mark.peers
def test_cli_nir_check_prints_the_agreement(tmp_path, capsys):
    _need("norse")
    import nir

    from mahowald.cli import main

    nir.write(tmp_path / "g.nir", NETS["linear_lif"].to_nir())
    np.save(tmp_path / "x.npy", P.input_spikes((20,), 50, 2, 0.2, 3))
    assert main(["nir", "check", str(tmp_path / "g.nir"), "--against", "norse", "--dt", "100us",
                 "--input", str(tmp_path / "x.npy")]) == 0
    out = capsys.readouterr().out
    rows = [line.split() for line in out.splitlines() if line.startswith("norse")]
    assert [r[1] for r in rows] == ["clocked", "event"] and all(r[2] == "100.0" for r in rows), out


def test_cli_nir_check_errors(tmp_path, capsys):
    from mahowald.cli import main

    assert main(["nir", "check", str(tmp_path / "missing.nir")]) == 2
    (tmp_path / "bad.nir").write_bytes(b"not hdf5")
    assert main(["nir", "check", str(tmp_path / "bad.nir")]) == 2
    assert main(["nir", "check", str(tmp_path / "bad.nir"), "--against", "brian2"]) == 2
    with pytest.raises(SystemExit) as exc:                      # argparse: the shared duration type
        main(["nir", "check", str(tmp_path / "bad.nir"), "--dt=-1ms"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "no such file" in err and "not a NIR graph" in err and "brian2" in err and "must be positive" in err
