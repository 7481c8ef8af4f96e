"""encoders.datasets: the loaders on the published layouts (built from the real recordings in ../shared/data),
list files, the decode-once cache, stratified splits, corrupt samples, DataLoader use."""
import logging
import os
import struct
import subprocess
import sys
import time

import numpy as np
import pytest

import encoders
from encoders import datasets
from encoders.datasets import transforms as T
from conftest import data_file


def nmnist_labels():
    """(sample number, digit) pairs of ../shared/data/nmnist, parsed here with numpy."""
    path = data_file("nmnist/train_labels.txt")
    a = np.loadtxt(path, dtype=np.int64, comments="#")
    return a[:, 0], a[:, 1]


def nmnist_tree(tmp_path, per_class=3, split="Train"):
    """An official-layout N-MNIST folder ROOT/Train/<digit>/<n>.bin of symlinks to the shared samples."""
    ids, digits = nmnist_labels()
    root = tmp_path / "NMNIST"
    picked = []
    for d in range(10):
        (root / split / str(d)).mkdir(parents=True)
        for n in ids[digits == d][:per_class]:
            dst = root / split / str(d) / f"{n:05d}.bin"
            os.symlink(data_file(f"nmnist/train/{n}.bin"), dst)
            picked.append((dst, d))
    return root, picked


def test_nmnist_layout(tmp_path):
    root, picked = nmnist_tree(tmp_path)
    ds = datasets.nmnist(root, "train")
    assert len(ds) == 30 and ds.classes == [str(d) for d in range(10)] and ds.sensor_size == (34, 34)
    assert ds.class_counts() == {str(d): 3 for d in range(10)}
    for i in (0, 7, 29):
        ev, label = ds[i]
        path, digit = picked[i]
        assert label == digit
        truth = encoders.read(path, width=34, height=34).events
        assert np.array_equal(ev, truth)
        rec = ds[i].recording
        assert (rec.width, rec.height, rec.format, rec.path) == (34, 34, "atis_bin", str(path))
    with pytest.raises(datasets.DatasetError, match="Train\\|Test"):
        datasets.nmnist(root, "test")
    assert len(datasets.nmnist(root / "Train")) == 30        # the split folder itself


def test_list_file_shared_nmnist():
    ids, digits = nmnist_labels()
    ds = datasets.file_list(data_file("nmnist"))
    assert len(ds) == len(ids) == 1000
    assert ds.classes == [str(d) for d in range(10)]
    assert np.array_equal(ds.labels, digits)
    assert [os.path.basename(s.path) for s in ds.samples[:3]] == [f"{n}.bin" for n in ids[:3]]
    ev, label = ds[0]
    assert label == 5 and len(ev) == 4681                  # README: 1.bin has 4,681 events, class 5


def test_list_file_eval_layout_and_errors(tmp_path):
    ids, digits = nmnist_labels()
    d = tmp_path / "heldout"
    d.mkdir()
    lines = ["#sample #class"]
    for n, c in zip(ids[:12], digits[:12]):
        os.symlink(data_file(f"nmnist/train/{n}.bin"), d / f"{n}.bin")
        lines.append(f"{n} {c}")
    (d / "labels.txt").write_text("\n".join(lines) + "\n")
    ds = datasets.file_list(d)
    assert len(ds) == 12 and np.array_equal(ds.labels, digits[:12])
    assert ds.classes == [str(k) for k in range(int(digits[:12].max()) + 1)]
    # the list file itself, paths with extensions and commas
    (d / "other.csv").write_text("# sample, class\n" + "\n".join(f"{n}.bin,{c}" for n, c in zip(ids[:3], digits[:3])))
    assert np.array_equal(datasets.file_list(d / "other.csv").labels, digits[:3])
    # numbers match zero-padded file names
    z = tmp_path / "padded"
    z.mkdir()
    for n in ids[:3]:
        os.symlink(data_file(f"nmnist/train/{n}.bin"), z / f"{n:05d}.bin")
    (z / "labels.txt").write_text("#sample #class\n" + "".join(f"{n} {c}\n" for n, c in zip(ids[:3], digits[:3])))
    assert [os.path.basename(s.path) for s in datasets.file_list(z).samples] == [f"{n:05d}.bin" for n in ids[:3]]
    # errors name what was expected
    (d / "bad.txt").write_text("1 5\n99999 3\n")
    with pytest.raises(datasets.DatasetError, match="line 2: no file for sample '99999'"):
        datasets.file_list(d / "bad.txt")
    (d / "bad.txt").write_text("1\n")
    with pytest.raises(datasets.DatasetError, match="expected 'sample class'"):
        datasets.file_list(d / "bad.txt")
    with pytest.raises(datasets.DatasetError, match="no such file or folder"):
        datasets.file_list(tmp_path / "absent")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(datasets.DatasetError, match="labels.txt"):
        datasets.file_list(empty)


def test_class_folders_and_ncaltech_layout(tmp_path):
    rng = np.random.default_rng(0)
    root = tmp_path / "Caltech101"
    truth = {}
    for cls in ("airplanes", "BACKGROUND_Google", "yin_yang"):
        (root / cls).mkdir(parents=True)
        for k in range(2):
            n = 50 + k
            ev = encoders.make_events(np.sort(rng.integers(0, 10_000, n)), rng.integers(0, 200, n),
                                      rng.integers(0, 150, n), rng.integers(0, 2, n))
            encoders.write(root / cls / f"image_{k:04d}.bin", ev)
            truth[(cls, k)] = ev
    (root / "yin_yang" / "notes.md").write_text("not a sample")
    ds = datasets.ncaltech101(tmp_path)
    assert ds.classes == sorted(["airplanes", "BACKGROUND_Google", "yin_yang"]) and len(ds) == 6
    for i, s in enumerate(ds.samples):
        cls = ds.classes[s.label]
        k = int(os.path.basename(s.path)[6:10])
        assert np.array_equal(ds[i][0], truth[(cls, k)])
    folder = datasets.class_folders(root)
    assert len(folder) == 6 and folder.classes == ds.classes
    with pytest.raises(datasets.DatasetError, match="no sample files"):
        datasets.class_folders(tmp_path / "Caltech101" / "yin_yang")


def test_ncars_layout_with_the_real_sample(tmp_path):
    src = data_file("prophesee/ncars_td.dat")
    ref = np.load(data_file("prophesee/ncars_td.reference.npy"))
    root = tmp_path / "ncars"
    for split in ("train", "test"):
        for cls in ("cars", "background"):
            (root / split / cls).mkdir(parents=True)
    os.symlink(src, root / "train" / "cars" / "obj_000001_td.dat")
    os.symlink(src, root / "train" / "background" / "obj_000002_td.dat")
    os.symlink(src, root / "test" / "cars" / "obj_000003_td.dat")
    ds = datasets.ncars(root, "train")
    assert ds.classes == ["background", "cars"] and list(ds.labels) == [0, 1] and ds.sensor_size == (120, 100)
    ev, label = ds[1]
    assert label == 1 and len(ev) == len(ref) == 4407
    for f in ("t", "x", "y"):
        assert np.array_equal(ev[f].astype(np.int64), ref[f].astype(np.int64))
    assert np.array_equal(ev["p"] > 0, ref["p"] > 0)
    assert len(datasets.ncars(root, "test")) == 1
    with pytest.raises(datasets.DatasetError, match="cars,background"):
        datasets.ncars(tmp_path, "train")


# --- DVS Gesture: AEDAT 3.1 packed here from libcaer's documented layout ---------------------------------
AEDAT3_HEADER = b"#!AER-DAT3.1\r\n#Format: RAW\r\n#Source 1: DVS128\r\n#!END-HEADER\r\n"


def aedat31(path, t, x, y, p):
    """An AEDAT 3.1 file of one polarity packet (28-byte header + 8-byte events), as cAER writes."""
    body = b"".join(struct.pack("<Ii", (int(xi) << 17) | (int(yi) << 2) | (int(pi) << 1) | 1, int(ti))
                    for ti, xi, yi, pi in zip(t, x, y, p))
    n = len(t)
    head = struct.pack("<hhiiiiii", 1, 1, 8, 4, 0, n, n, n)
    path.write_bytes(AEDAT3_HEADER + head + body)


def test_dvs_gesture_segments(tmp_path):
    rng = np.random.default_rng(1)
    n = 3000
    t = np.sort(rng.integers(1_000, 2_000_000, n))
    x, y, p = rng.integers(0, 128, n), rng.integers(0, 128, n), rng.integers(0, 2, n)
    root = tmp_path / "DvsGesture"
    root.mkdir()
    for name in ("user01_fluorescent", "user24_led"):
        aedat31(root / f"{name}.aedat", t, x, y, p)
    (root / "user01_fluorescent_labels.csv").write_text(
        "class,startTime_usec,endTime_usec\n1,100000,600000\n11,700000,1500000\n")
    (root / "user24_led_labels.csv").write_text("class,startTime_usec,endTime_usec\n3,0,900000\n")
    train = datasets.dvs_gesture(tmp_path, "train")          # ROOT/DvsGesture found
    assert len(train) == 2 and list(train.labels) == [0, 10] and train.classes[10] == "other_gestures"
    ev, label = train[1]
    keep = (t >= 700_000) & (t < 1_500_000)
    assert np.array_equal(ev["t"], t[keep] - 700_000)       # re-based to the segment start
    assert np.array_equal(ev["x"], x[keep]) and np.array_equal(ev["y"], y[keep]) and np.array_equal(ev["p"], p[keep])
    assert train[1].recording.meta["segment_us"] == [700_000, 1_500_000]
    test = datasets.dvs_gesture(root, "test")
    assert len(test) == 1 and test.labels[0] == 2
    (root / "trials_to_test.txt").write_text("user01_fluorescent.aedat\n")   # the official list wins
    assert len(datasets.dvs_gesture(root, "test")) == 2
    assert len(datasets.dvs_gesture(root, None)) == 3
    (root / "user24_led_labels.csv").write_text("class,startTime_usec,endTime_usec\n12,0,10\n")
    with pytest.raises(datasets.DatasetError, match="line 2"):
        datasets.dvs_gesture(root, None)
    os.remove(root / "user24_led_labels.csv")
    with pytest.raises(datasets.DatasetError, match="no label file user24_led_labels.csv"):
        datasets.dvs_gesture(root, None)


def test_dvs_gesture_on_a_real_dvs128_recording(tmp_path):
    src = data_file("dvs128/walking.aedat")
    whole = encoders.read(src).events
    t0 = int(whole["t"][0])
    os.symlink(src, tmp_path / "user02_natural.aedat")
    segs = [(t0 + 1_000_000, t0 + 2_500_000), (t0 + 4_000_000, t0 + 6_000_000)]
    (tmp_path / "user02_natural_labels.csv").write_text(
        "class,startTime_usec,endTime_usec\n" + "".join(f"{k + 4},{a},{b}\n" for k, (a, b) in enumerate(segs)))
    ds = datasets.dvs_gesture(tmp_path, "train", cache=tmp_path / "cache")
    for i, (a, b) in enumerate(segs):
        ev, label = ds[i]
        keep = (whole["t"] >= a) & (whole["t"] < b)
        assert label == i + 3 and len(ev) == keep.sum() > 1000
        assert np.array_equal(ev["t"], whole["t"][keep] - a) and np.array_equal(ev["x"], whole["x"][keep])
        assert ev["x"].max() < 128 and ev["y"].max() < 128


# --- the decode-once cache -----------------------------------------------------------------------------------
def test_cache_decodes_once_and_notices_changes(tmp_path, monkeypatch):
    rng = np.random.default_rng(2)
    folder = tmp_path / "data"
    (folder / "a").mkdir(parents=True)

    def write(n, name="s.npy"):
        ev = encoders.make_events(np.sort(rng.integers(0, 10_000, n)), rng.integers(0, 20, n), rng.integers(0, 10, n),
                                  rng.integers(0, 2, n))
        encoders.write(folder / "a" / name, ev)
        return ev

    first = write(100)
    ds = datasets.class_folders(folder, cache=tmp_path / "cache")
    ev, _ = ds[0]
    assert np.array_equal(ev, first)
    entries = list((tmp_path / "cache").rglob("*.npy"))
    assert len(entries) == 1 and len(list((tmp_path / "cache").rglob("*.json"))) == 1
    import encoders.io as eio
    calls = []
    real_read = eio.read
    monkeypatch.setattr(eio, "read", lambda *a, **k: calls.append(a) or real_read(*a, **k))
    rec = ds.recording(0)
    assert calls == [] and np.array_equal(rec.events, first)          # served from the cache ...
    mm = np.load(entries[0], mmap_mode="r")
    assert isinstance(mm, np.memmap) and np.array_equal(mm, first)    # ... a memory-mapped .npy
    assert np.shares_memory(rec.events, rec.events) and not rec.events.flags.writeable
    time.sleep(0.01)
    second = write(130)                                               # changed file: size and mtime
    assert np.array_equal(ds[0][0], second) and len(calls) == 1
    st = os.stat(folder / "a" / "s.npy")
    third = write(130)                                                # same size, new mtime
    os.utime(folder / "a" / "s.npy", ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
    assert np.array_equal(ds[0][0], third) and len(calls) == 2
    assert len(list((tmp_path / "cache").rglob("*.npy"))) == 3
    # the reader's version is part of the key
    cls = encoders.formats.reader_for(folder / "a" / "s.npy")
    k1 = ds.cache.key(folder / "a" / "s.npy", cls)
    monkeypatch.setattr(datasets.cache, "reader_version", lambda c: "npy:another-version")
    assert ds.cache.key(folder / "a" / "s.npy", cls) != k1


def test_cache_keeps_recording_metadata(tmp_path):
    src = data_file("prophesee/ncars_td.dat")
    d = tmp_path / "d" / "cars"
    d.mkdir(parents=True)
    os.symlink(src, d / "x.dat")
    ds = datasets.class_folders(tmp_path / "d", cache=tmp_path / "c")
    a = ds[0].recording
    b = ds[0].recording                                  # second time from the cache
    assert (a.width, a.height, a.format, a.camera, a.path) == (b.width, b.height, b.format, b.camera, b.path)
    assert b.meta["Version"] == a.meta["Version"] and np.array_equal(a.events, b.events)


# --- splits ---------------------------------------------------------------------------------------------------
def test_stratified_split_is_seeded_and_stratified():
    labels = np.repeat(np.arange(5), [40, 10, 25, 5, 20])
    rest, held = datasets.stratified_split(labels, 0.2, seed=3)
    assert np.intersect1d(rest, held).size == 0 and np.union1d(rest, held).size == len(labels)
    assert np.bincount(labels[held]).tolist() == [8, 2, 5, 1, 4]
    again = datasets.stratified_split(labels, 0.2, seed=3)
    assert np.array_equal(again[1], held)
    assert not np.array_equal(datasets.stratified_split(labels, 0.2, seed=4)[1], held)
    with pytest.raises(ValueError):
        datasets.stratified_split(labels, 1.0)


def test_dataset_split_subsets_keep_ids_and_augmentation():
    ds = datasets.file_list(data_file("nmnist"), transform=[T.RandomShift(3), T.ToFrame(dt_us=50_000, t_start=0)])
    train, held = ds.split(0.2, seed=0)
    assert len(held) == 199 and len(train) == 801
    assert set(held.ids) | set(train.ids) == set(range(1000))
    # the same sample gets the same draw whether reached through the subset or the whole dataset
    k = 5
    assert np.array_equal(held[k][0], ds[int(held.ids[k])][0])
    x0 = held[k][0]
    held.set_epoch(1)
    assert not np.array_equal(held[k][0], x0)


# --- bad samples ----------------------------------------------------------------------------------------------
def corrupt_list(tmp_path):
    ids, digits = nmnist_labels()
    d = tmp_path / "mixed"
    d.mkdir()
    lines = []
    for n, c in zip(ids[:10], digits[:10]):
        os.symlink(data_file(f"nmnist/train/{n}.bin"), d / f"{n}.bin")
        lines.append(f"{n}.bin {c}")
    # out-of-sensor garbage, an empty file, a DAT file with a broken header
    (d / "garbage.bin").write_bytes(bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8)))
    (d / "empty.bin").write_bytes(b"")
    (d / "broken.dat").write_bytes(b"% Data file containing Event2D events.\n\x07\x05garbage")
    lines[3:3] = ["garbage.bin 1", "empty.bin 2", "broken.dat 3"]
    (d / "labels.txt").write_text("\n".join(lines))
    return d, digits[:10]


def test_corrupt_samples_are_skipped_counted_and_logged(tmp_path, caplog):
    d, digits = corrupt_list(tmp_path)
    ds = datasets.file_list(d, sensor_size=(34, 34), strict_geometry=True, cache=tmp_path / "cache",
                            transform=T.ToFrame(dt_us=100_000, t_start=0, n_steps=4))
    with caplog.at_level(logging.WARNING, logger="encoders.datasets"):
        out = [ds[i] for i in range(len(ds))]
    bad = [o for o in out if isinstance(o, datasets.Skipped)]
    assert [os.path.basename(b.path) for b in bad] == ["garbage.bin", "empty.bin", "broken.dat"]
    assert "outside the 34x34 sensor" in bad[0].reason
    assert "empty file" in bad[1].reason or "no events" in bad[1].reason     # the reader's or the dataset's word
    assert "FormatError" in bad[2].reason
    assert len(ds.skipped) == 3 and len([r for r in caplog.records if "skipping sample" in r.getMessage()]) == 3
    good = [o for o in out if not isinstance(o, datasets.Skipped)]
    assert [g[1] for g in good] == list(digits)
    report = ds.prepare()
    assert [os.path.basename(r["path"]) for r in report["skipped"]] == ["garbage.bin", "empty.bin", "broken.dat"]
    assert len(ds.without([r["path"] for r in report["skipped"]])) == 10


def test_dataloader_with_workers_pads_and_reports_skips(tmp_path):
    torch = pytest.importorskip("torch")
    d, digits = corrupt_list(tmp_path)
    ds = datasets.file_list(d, sensor_size=(34, 34), strict_geometry=True,
                            transform=[T.RandomDrop(0.2), T.RandomTimeStretch(0.7, 1.3), T.ToFrame(dt_us=40_000, t_start=0)])
    seen, skipped, lengths = [], [], []
    for b in torch.utils.data.DataLoader(ds, batch_size=4, num_workers=2, collate_fn=datasets.pad_collate):
        assert b.x.shape[1] == len(b.y) and b.x.shape[0] == int(b.lengths.max())
        seen += b.y.tolist()
        skipped += [os.path.basename(s.path) for s in b.skipped]
        lengths += b.lengths.tolist()
    assert seen == list(digits) and skipped == ["garbage.bin", "empty.bin", "broken.dat"]
    assert len(set(lengths)) > 1                       # stretched samples end in different 40 ms bins
    # workers draw the same augmentation as the main process
    x_main = ds[0][0]
    b = next(iter(torch.utils.data.DataLoader(ds, batch_size=1, num_workers=1, collate_fn=datasets.pad_collate)))
    assert np.array_equal(b.x[:, 0].numpy(), x_main)


def test_datasets_import_no_torch():
    code = "import encoders.datasets, sys; assert 'torch' not in sys.modules, 'torch imported'"
    subprocess.run([sys.executable, "-c", code], check=True, env=dict(os.environ))


@pytest.mark.peers
def test_nmnist_samples_equal_tonics_reader(tmp_path):
    tonic_io = pytest.importorskip("tonic.io")
    root, picked = nmnist_tree(tmp_path, per_class=1)
    ds = datasets.nmnist(root, cache=tmp_path / "cache")
    dtype = np.dtype([("x", int), ("y", int), ("t", int), ("p", int)])
    for i in range(len(ds)):
        ev, label = ds[i]
        theirs = tonic_io.read_mnist_file(str(picked[i][0]), dtype=dtype)
        assert len(ev) == len(theirs) and label == picked[i][1]
        for f in "xytp":
            assert np.array_equal(ev[f].astype(np.int64), theirs[f]), f


def test_transform_errors_skip_bad_data_and_raise_mistakes(tmp_path):
    d, digits = corrupt_list(tmp_path)
    small = datasets.file_list(d, transform=T.ToFrame(dt_us=100_000, t_start=0, sensor_size=(20, 20)))
    out = [small[i] for i in range(len(small))]
    bad = [o for o in out if isinstance(o, datasets.Skipped)]
    assert len(bad) == len(out)                               # every N-MNIST digit spills out of 20x20
    assert "events outside the 20x20 frame" in bad[0].reason

    def buggy(ev):
        raise ValueError("a bug in the pipeline")

    with pytest.raises(ValueError, match="a bug in the pipeline"):   # not data: raised, not skipped
        datasets.file_list(d, transform=buggy)[0]
