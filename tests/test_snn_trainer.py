"""snn.trainer: learning, checkpoint/resume equal to an uninterrupted run, the network holding what was
trained, seeds, optimisers and schedules, clipping, early stopping, AMP selection, logs and pictures, and the
activity metrics against the event engine's own counts."""
import csv
import json

import numpy as np
import pytest
import torch

import snn
from encoders.datasets import pad_collate
from encoders.datasets import transforms as T
from snn.metrics import Activity
from snn.trainer import TrainConfig, Trainer, amp_settings, count_logits, readout_logits

import trainkit


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return trainkit.write_dataset(tmp_path_factory.mktemp("events") / "d")


def weights(net):
    return {n: node.weight.copy() for n, node in net.nodes.items() if hasattr(node, "weight")}


def test_fit_learns_and_writes_the_run_folder(data, tmp_path):
    train, val = trainkit.load(data, augment=[T.RandomShift(1)])
    net = trainkit.net()
    before = weights(net)
    cfg = TrainConfig(epochs=6, batch_size=8, lr=1e-2, schedule="onecycle", seed=0)
    tr = Trainer(net, train, val, config=cfg, out=tmp_path / "run", progress=False)
    hist = tr.fit()
    assert len(hist) == 6 and hist[-1]["train_loss"] < hist[0]["train_loss"]
    assert hist[-1]["val_accuracy"] >= 0.8
    row = hist[-1]
    for key in ("lr", "train_accuracy", "val_loss", "synops_per_sample", "rate_hz/2", "spikes_per_sample/2",
                "seconds", "train_samples_per_s", "skipped"):
        assert key in row
    run = tmp_path / "run"
    for f in ("history.csv", "history.json", "run.json", "train.log", "checkpoint.pt", "model.h5", "curves.png",
              "confusion.png", "raster.png"):
        assert (run / f).is_file() and (run / f).stat().st_size > 0, f
    rows = list(csv.DictReader(open(run / "history.csv")))
    assert [int(r["epoch"]) for r in rows] == list(range(1, 7))
    assert abs(float(rows[-1]["val_accuracy"]) - row["val_accuracy"]) < 1e-5
    info = json.loads((run / "run.json").read_text())
    assert info["final"]["samples"] == len(val) and np.array(info["final"]["confusion"]).sum() == len(val)
    assert info["environment"]["amp"].startswith("no CUDA")
    # the network holds the trained weights, and saving it saves them
    after = weights(net)
    assert any(not np.array_equal(before[k], after[k]) for k in before)
    x = pad_collate([val[i] for i in range(6)]).x
    with torch.no_grad():
        assert torch.equal(snn.ClockedEngine(net).run(x), tr.engine.run(x))     # a fresh engine on the net agrees
    for path in (tmp_path / "saved.h5", run / "model.h5"):
        if path.name == "saved.h5":
            snn.save(net, path)
        back = weights(snn.load(path))
        assert all(np.array_equal(back[k], after[k]) for k in after)


def test_resume_gives_the_uninterrupted_weights(data, tmp_path):
    cfg = TrainConfig(epochs=4, batch_size=8, lr=5e-3, optimizer="adamw", weight_decay=1e-3, schedule="cosine",
                      grad_clip=1.0, seed=3)

    def run(out, epochs_now):
        train, val = trainkit.load(data, augment=[T.RandomDrop(0.2), T.RandomShift(1)])
        net = trainkit.net(seed=3)
        tr = Trainer(net, train, val, config=cfg, out=out, progress=False)
        tr.fit(max_epochs=epochs_now)    # 2: stopped as a killed run would be (the schedule spans 4 epochs)
        return tr

    whole = run(tmp_path / "a", 4)
    part = run(tmp_path / "b", 2)
    assert part.epoch == 2
    train, val = trainkit.load(data, augment=[T.RandomDrop(0.2), T.RandomShift(1)])
    net = trainkit.net(seed=3)
    resumed = Trainer(net, train, val, config=cfg, out=tmp_path / "b", resume=True, progress=False)
    assert resumed.epoch == 2
    resumed.fit()
    a, b = weights(whole.net), weights(net)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert [r["train_loss"] for r in whole.history] == [r["train_loss"] for r in resumed.history]
    with pytest.raises(ValueError, match="other settings"):
        Trainer(trainkit.net(seed=3), train, val, config=TrainConfig(epochs=4, lr=1.0), out=tmp_path / "b",
                resume=True)
    with pytest.raises(FileNotFoundError):
        Trainer(trainkit.net(), train, val, config=cfg, out=tmp_path / "none", resume=True)


def test_seed_controls_everything(data):
    def run(seed):
        train, val = trainkit.load(data, augment=[T.RandomShift(1)])
        net = trainkit.net(seed=seed)
        Trainer(net, train, val, config=TrainConfig(epochs=2, batch_size=8, lr=1e-2, seed=seed),
                progress=False).fit()
        return weights(net)

    a, b, c = run(1), run(1), run(2)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert not any(np.array_equal(a[k], c[k]) for k in a)


@pytest.mark.parametrize("opt, schedule", [("sgd", "step"), ("adam", "plateau"), ("adamw", "none")])
def test_optimisers_and_schedules(data, opt, schedule):
    train, val = trainkit.load(data)
    cfg = TrainConfig(epochs=3, batch_size=12, lr=5e-2 if opt == "sgd" else 1e-2, optimizer=opt, schedule=schedule,
                      step_size=1, gamma=0.5, weight_decay=1e-4)
    tr = Trainer(trainkit.net(), train, val, config=cfg, progress=False)
    hist = tr.fit()
    assert type(tr.optimizer).__name__.lower() == opt
    if schedule == "step":
        assert [round(r["lr"], 6) for r in hist] == [0.05, 0.025, 0.0125]
    assert hist[-1]["train_loss"] < hist[0]["train_loss"]


def test_gradient_clipping_bounds_the_update(data):
    train, _ = trainkit.load(data)
    net = trainkit.net()
    before = {k: v.copy() for k, v in weights(net).items()}
    tr = Trainer(net, train, None, config=TrainConfig(epochs=1, batch_size=len(train), lr=1.0, optimizer="sgd",
                                                      momentum=0.0, grad_clip=1e-3), progress=False)
    tr.fit()
    step = np.sqrt(sum(((weights(net)[k] - before[k]) ** 2).sum() for k in before))
    assert 0 < step <= 1e-3 * (1 + 1e-4)                 # one SGD step of lr 1 with |g| clipped to 1e-3


def test_early_stopping_restores_the_best_epoch(data):
    train, val = trainkit.load(data)
    net = trainkit.net()
    cfg = TrainConfig(epochs=30, batch_size=8, lr=0.3, optimizer="sgd", patience=2, monitor="val_loss")
    tr = Trainer(net, train, val, config=cfg, progress=False)
    hist = tr.fit()
    best = min(range(len(hist)), key=lambda i: hist[i]["val_loss"])
    assert tr.stopped_early and len(hist) == best + 1 + 2 < 30
    again = tr.evaluate(val, confusion=False, activity=False)
    assert abs(again["loss"] - hist[best]["val_loss"]) < 1e-5


def test_amp_selection():
    assert amp_settings("auto", "cpu")["enabled"] is False
    assert amp_settings("off", "cuda")["enabled"] is False
    on = amp_settings("auto", "cuda")
    assert on["enabled"] and on["dtype"] == torch.float16 and on["scaler"]
    bf = amp_settings("bf16", "cuda:1")
    assert bf["enabled"] and bf["dtype"] == torch.bfloat16 and not bf["scaler"]
    with pytest.warns(UserWarning, match="CUDA"):
        assert amp_settings("on", "cpu")["enabled"] is False
    with pytest.raises(ValueError, match="amp"):
        TrainConfig(amp="fp8")


def test_masked_logits():
    out = torch.arange(24, dtype=torch.float32).reshape(4, 2, 3)
    lengths = torch.tensor([4, 2])
    r = readout_logits(out, lengths)
    assert torch.allclose(r[0], out[:, 0].mean(0)) and torch.allclose(r[1], out[:2, 1].mean(0))
    c = count_logits(out, lengths)
    assert torch.allclose(c[1], out[:2, 1].sum(0))


def test_activity_counts_equal_the_event_engine():
    """Synaptic operations from the clocked engine's records == the event engine's synaptic events (clocked
    mode, same grid), on a conv -> pool -> linear network with a padded border."""
    from snn.engines.event import EventEngine
    net = snn.Sequential(snn.Conv2d(2, 3, 3, padding=1, seed=0), snn.LIF(tau=0.02, threshold=0.3), snn.SumPool2d(2),
                         snn.Flatten(), snn.Linear(3 * 4 * 4, 5, seed=1), snn.LIF(tau=0.02, threshold=0.2),
                         snn.Linear(5, 2, seed=2), snn.LI(tau=0.05), input_shape=(2, 8, 8), dt=1e-3)
    rng = np.random.default_rng(0)
    import encoders
    n = 400
    ev = encoders.make_events(np.sort(rng.integers(0, 20_000, n)), rng.integers(0, 8, n), rng.integers(0, 8, n),
                              rng.integers(0, 2, n))
    x = torch.as_tensor(T.ToFrame(dt_us=1000, t_start=0, n_steps=20)(ev, size=(8, 8)))[:, None]
    eng = snn.ClockedEngine(net)
    act = Activity(eng)
    out, rec = eng.run(x, record=act.names())
    act.add(rec)
    s = act.summary()
    ee = EventEngine(net, mode="clocked", dt=1e-3, record="all", t0=0)   # the frames' grid starts at 0
    ee.run(ev, until_t=19_999)
    assert s["synops_per_sample"] == pytest.approx(ee.counts["synaptic_events"], rel=1e-6)
    assert s["spikes_per_sample"]["1"] == ee.counts["per_node"]["1"]["spikes"] > 0
    assert s["spike_rate_hz"]["5"] == pytest.approx(ee.counts["per_node"]["5"]["spikes"] / (5 * 20 * 1e-3))


def test_close_leaves_a_process_group_the_caller_started(data, tmp_path):
    """close() ends only a group that distributed_context started; the caller's survives, close is idempotent."""
    import torch.distributed as dist
    if not dist.is_available() or not dist.is_gloo_available():
        pytest.skip("torch without gloo")
    dist.init_process_group("gloo", init_method=f"file://{tmp_path / 'store'}", rank=0, world_size=1)
    try:
        train, val = trainkit.load(data)
        with Trainer(trainkit.net(seed=1), train, val, config=TrainConfig(epochs=1, batch_size=8),
                     progress=False) as tr:
            tr.fit()
        assert tr.world == 1 and tr.model is tr.engine
        tr.close()
        assert dist.is_initialized()
    finally:
        dist.destroy_process_group()
