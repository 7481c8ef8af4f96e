"""encoders.datasets.transforms and the event maps they call (encoders.slicing): against numpy truth written
here, the functions they delegate to, and tonic."""
import dataclasses

import numpy as np
import pytest

import encoders
from encoders import filters, slicing
from encoders.datasets import Sample, Skipped, pad_collate
from encoders.datasets import transforms as T
from encoders.representations import voxel_grid

W, H = 34, 30


def events(n=2000, seed=0, t_max=300_000):
    rng = np.random.default_rng(seed)
    return encoders.make_events(np.sort(rng.integers(0, t_max, n)), rng.integers(0, W, n), rng.integers(0, H, n),
                                rng.integers(0, 2, n))


def histogram(ev, dt, t0, n_steps):
    """Counts [T, 2, H, W] by numpy's histogramdd: step = (t - t0) // dt."""
    k = (ev["t"] - t0) // dt
    sample = np.stack([k, ev["p"], ev["y"], ev["x"]], 1).astype(np.float64)
    h, _ = np.histogramdd(sample, bins=(n_steps, 2, H, W), range=((0, n_steps), (0, 2), (0, H), (0, W)))
    return h.astype(np.float32)


def test_to_frame_by_dt_matches_a_histogram():
    ev = events()
    x = T.ToFrame(dt_us=25_000, t_start=0)(ev, size=(W, H))
    n = int(ev["t"][-1] // 25_000) + 1
    assert x.shape == (n, 2, H, W) and x.dtype == np.float32
    assert np.array_equal(x, histogram(ev, 25_000, 0, n))
    # default start: the first event
    y = T.ToFrame(dt_us=25_000)(ev, size=(W, H))
    assert np.array_equal(y, histogram(ev, 25_000, int(ev["t"][0]), y.shape[0]))
    # n_steps pads with zeros or cuts
    pad = T.ToFrame(dt_us=25_000, t_start=0, n_steps=n + 3)(ev, size=(W, H))
    assert pad.shape[0] == n + 3 and np.array_equal(pad[:n], x) and not pad[n:].any()
    assert np.array_equal(T.ToFrame(dt_us=25_000, t_start=0, n_steps=4)(ev, size=(W, H)), x[:4])
    # an explicit sensor size wins over the one passed in
    big = T.ToFrame(dt_us=25_000, t_start=0, sensor_size=(40, 32))(ev, size=(W, H))
    assert big.shape[2:] == (32, 40) and np.array_equal(big[:, :, :H, :W], x)


def test_to_frame_by_bins():
    ev = events(seed=1)
    x = T.ToFrame(n_bins=7)(ev, size=(W, H))
    assert x.shape == (7, 2, H, W) and x.sum() == len(ev)
    span = int(ev["t"][-1]) - int(ev["t"][0]) + 1
    d = -(-span // 7)
    assert np.array_equal(x, histogram(ev, d, int(ev["t"][0]), 7))
    assert T.ToFrame(n_bins=3)(ev[:0], size=(W, H)).shape == (3, 2, H, W)
    with pytest.raises(ValueError, match="exactly one"):
        T.ToFrame(dt_us=1000, n_bins=3)
    with pytest.raises(ValueError, match="sensor size"):
        T.ToFrame(n_bins=3)(ev)


def test_to_voxel_grid_is_the_representation_as_a_sequence():
    ev = events(seed=2)
    x = T.ToVoxelGrid(5, sensor_size=(W, H))(ev)
    g = voxel_grid(ev, W, H, 5, "split")
    assert x.shape == (5, 2, H, W)
    for b in range(5):
        for p in range(2):
            assert np.array_equal(x[b, p], g[p * 5 + b])
    assert abs(x.sum() - len(ev)) < 1e-2
    s = T.ToVoxelGrid(4, polarity="signed")(ev, size=(W, H))
    assert s.shape == (4, 1, H, W) and abs(s.sum() - (2 * int(ev["p"].sum()) - len(ev))) < 1e-2


def test_event_maps():
    ev = events(seed=3)
    x, y = ev["x"].astype(int), ev["y"].astype(int)
    f = slicing.flip_lr(ev, W)
    assert np.array_equal(f["x"], W - 1 - x) and np.array_equal(f["y"], y) and np.array_equal(f["t"], ev["t"])
    assert np.array_equal(slicing.flip_ud(ev, H)["y"], H - 1 - y)
    assert np.array_equal(slicing.flip_polarity(ev)["p"], 1 - ev["p"])
    s = slicing.shift(ev, 3, -2, W, H)
    keep = (x + 3 < W) & (y - 2 >= 0)
    assert np.array_equal(s["x"], x[keep] + 3) and np.array_equal(s["y"], y[keep] - 2)
    assert np.array_equal(s["t"], ev["t"][keep])
    d = slicing.downsample(ev, 4, 3)
    assert np.array_equal(d["x"], x // 4) and np.array_equal(d["y"], y // 3)
    assert slicing.downsampled_size(W, H, 4, 3) == (9, 10)
    st = slicing.stretch_time(ev, 1.5)
    t0 = int(ev["t"][0])
    assert np.array_equal(st["t"], t0 + np.rint((ev["t"] - t0) * 1.5).astype(np.int64))
    assert encoders.is_time_ordered(st)
    ro = ev.copy()
    ro.flags.writeable = False                          # inputs (memory maps) are never written
    for out in (slicing.flip_lr(ro, W), slicing.shift(ro, 1, 1, W, H), slicing.downsample(ro, 2),
                slicing.stretch_time(ro, 0.5)):
        assert out.flags.writeable and not np.shares_memory(out, ro)


def test_event_transforms_delegate():
    ev = events(seed=4)
    assert np.array_equal(T.TimeCrop(50_000, 120_000)(ev), encoders.time_window(ev, 50_000, 120_000))
    c = T.SpatialCrop(5, 4, 20, 16)
    assert np.array_equal(c(ev), encoders.crop(ev, 5, 4, 20, 16)) and c.output_size((W, H)) == (20, 16)
    d = T.Downsample(2)
    assert np.array_equal(d(ev), slicing.downsample(ev, 2)) and d.output_size((W, H)) == (17, 15)
    assert np.array_equal(T.Denoise(3000)(ev, size=(W, H)),
                          filters.BackgroundActivityFilter(3000, width=W, height=H).apply(ev))
    assert np.array_equal(T.Refractory(20_000)(ev), filters.RefractoryFilter(20_000).apply(ev))
    assert np.array_equal(T.FlipLR()(ev, size=(W, H)), slicing.flip_lr(ev, W))
    # Compose hands each transform the sensor size after the previous ones
    pipe = T.Compose([T.SpatialCrop(2, 2, 24, 20), T.Downsample(2), T.ToFrame(n_bins=4)])
    out = pipe(ev, size=(W, H))
    assert out.shape == (4, 2, 10, 12) and pipe.output_size((W, H)) == (12, 10)
    assert out.sum() == len(encoders.crop(ev, 2, 2, 24, 20))
    with pytest.raises(dataclasses.FrozenInstanceError):
        T.Downsample(2).factor = 3


def test_random_transforms_are_reproducible_and_right():
    ev = events(n=20_000, seed=5)
    for t in (T.RandomFlip(0.5), T.RandomShift(3), T.RandomDrop(0.3), T.RandomTimeStretch(0.8, 1.2)):
        assert t.random
        with pytest.raises(ValueError, match="rng"):
            t(ev, size=(W, H))
        a = t(ev, size=(W, H), rng=np.random.default_rng(7))
        b = t(ev, size=(W, H), rng=np.random.default_rng(7))
        assert np.array_equal(a, b)
    flips = [len(T.RandomFlip(0.3)(ev[:1], size=(W, H), rng=np.random.default_rng(s))) and
             int(T.RandomFlip(0.3)(ev[:1], size=(W, H), rng=np.random.default_rng(s))["x"][0] != ev["x"][0])
             for s in range(400)]
    assert 0.22 < np.mean(flips) < 0.38                  # x != W-1-x for the chosen event (x != 16.5)
    kept = len(T.RandomDrop(0.3)(ev, rng=np.random.default_rng(1)))
    assert abs(kept - 0.7 * len(ev)) < 4 * np.sqrt(len(ev) * 0.21)
    shifts = set()
    for s in range(60):
        r = T.RandomShift(2)(ev, size=(W, H), rng=np.random.default_rng(s))
        dx, dy = np.random.default_rng(s).integers(-2, 3, 2)
        assert np.array_equal(r, slicing.shift(ev, dx, dy, W, H))
        shifts.add((int(dx), int(dy)))
    assert len(shifts) > 15 and max(max(abs(a), abs(b)) for a, b in shifts) == 2
    st = T.RandomTimeStretch(0.8, 1.2)(ev, rng=np.random.default_rng(3))
    f = (st["t"][-1] - st["t"][0]) / (ev["t"][-1] - ev["t"][0])
    assert 0.8 <= f <= 1.2 and encoders.is_time_ordered(st)
    assert T.Compose([T.RandomShift(1), T.ToFrame(n_bins=2)]).random
    assert not T.Compose([T.ToFrame(n_bins=2)]).random


def test_pad_collate():
    torch = pytest.importorskip("torch")
    a = np.ones((3, 2, 4, 5), np.float32)
    b = 2 * np.ones((5, 2, 4, 5), np.float32)
    batch = pad_collate([Sample(a, 1), Skipped("x.bin", "broken", 1), Sample(b, 0)])
    assert batch.x.shape == (5, 2, 2, 4, 5) and batch.x.dtype == torch.float32
    assert batch.y.tolist() == [1, 0] and batch.lengths.tolist() == [3, 5]
    assert (batch.x[:3, 0] == 1).all() and (batch.x[3:, 0] == 0).all() and (batch.x[:, 1] == 2).all()
    assert [s.path for s in batch.skipped] == ["x.bin"]
    bf = pad_collate([Sample(a, 1), Sample(b, 0)], time_first=False)
    assert bf.x.shape == (2, 5, 2, 4, 5)
    empty = pad_collate([Skipped("y", "bad", 0)])
    assert len(empty.y) == 0 and len(empty.skipped) == 1


@pytest.mark.peers
def test_to_frame_matches_tonic():
    tonic_t = pytest.importorskip("tonic.transforms")
    ev = events(seed=6)
    tev = np.zeros(len(ev), dtype=[("x", int), ("y", int), ("t", int), ("p", int)])
    for f in "xytp":
        tev[f] = ev[f]
    ours = T.ToFrame(dt_us=20_000)(ev, size=(W, H))
    theirs = tonic_t.ToFrame(sensor_size=(W, H, 2), time_window=20_000)(tev)
    # tonic drops the last, incomplete window; the complete ones agree
    assert theirs.shape[1:] == ours.shape[1:] and 0 < len(theirs) <= len(ours)
    assert np.array_equal(ours[:len(theirs)], theirs.astype(np.float32))
    ours_n = T.ToFrame(n_bins=5)(ev, size=(W, H))
    theirs_n = tonic_t.ToFrame(sensor_size=(W, H, 2), n_time_bins=5)(tev)
    # tonic's last bin is open at the last event, which it loses; its bins are float-length, ours whole
    # microseconds: at most the events at the 4 inner boundaries move, plus that last one
    assert ours_n.sum() == len(ev) and len(ev) - 1 <= theirs_n.sum() <= len(ev)
    assert np.abs(ours_n - theirs_n).sum() <= 2 * 4 + 1
