"""HDF5 layouts through h5py: DSEC (events/{t,x,y,p}, ms_to_idx, t_offset) and MVSEC (davis/left/events).
The files are built here with h5py exactly as the datasets lay them out (DSEC's t relative to t_offset,
ms_to_idx = first event at or after each millisecond; MVSEC's N x 4 float64 x, y, t [s], p +-1)."""
import h5py
import numpy as np
import pytest

import encoders as E


def _events(n, seed=0, w=640, h=480, t0=0):
    rng = np.random.default_rng(seed)
    t = t0 + np.cumsum(rng.integers(0, 40, n))
    return E.make_events(t, rng.integers(0, w, n), rng.integers(0, h, n), rng.integers(0, 2, n))


def _dsec(path, ev, t_offset, attrs=True):
    rel = (ev["t"] - t_offset).astype(np.uint32)
    with h5py.File(path, "w") as f:
        g = f.create_group("events")
        for k, v in (("t", rel), ("x", ev["x"]), ("y", ev["y"]), ("p", ev["p"])):
            g.create_dataset(k, data=v, compression="gzip", chunks=True)
        f["t_offset"] = np.int64(t_offset)
        f["ms_to_idx"] = np.searchsorted(rel, np.arange(0, int(rel[-1]) // 1000 + 1) * 1000).astype(np.uint64)
        if attrs:
            f.attrs["width"], f.attrs["height"] = 640, 480


def test_dsec_layout_read_and_seek(tmp_path):
    t_offset = 1_600_000_000_000_000
    ev = _events(50_000, t0=t_offset + 17)
    p = tmp_path / "events.h5"
    _dsec(p, ev, t_offset)
    rec = E.read(p)
    assert rec.format == "dsec_h5" and (rec.width, rec.height) == (640, 480)
    np.testing.assert_array_equal(rec.events, ev)
    s = E.open(p)
    assert s.reader.seekable
    for k in (0, 1, 12_345, 49_999):
        t = int(ev["t"][k])
        np.testing.assert_array_equal(E.open(p, start_us=t).read().events, ev[np.searchsorted(ev["t"], t):])
    _dsec(tmp_path / "b.h5", ev, t_offset, attrs=False)
    r2 = E.read(tmp_path / "b.h5")
    assert (r2.width, r2.height) == (int(ev["x"].max()) + 1, int(ev["y"].max()) + 1)


def test_mvsec_layout(tmp_path):
    ev = _events(20_000, w=346, h=260, t0=1_506_117_000_000_000)
    a = np.column_stack([ev["x"], ev["y"], ev["t"] / 1e6, np.where(ev["p"] == 1, 1.0, -1.0)])
    p = tmp_path / "indoor_flying1_data.hdf5"
    imgs = (np.arange(3 * 260 * 346) % 256).astype(np.uint8).reshape(3, 260, 346)
    with h5py.File(p, "w") as f:
        g = f.create_group("davis/left")
        g["events"] = a
        g["image_raw"] = imgs
        g["image_raw_ts"] = ev["t"][[0, 100, 200]] / 1e6
        f.create_group("davis/right")["events"] = a[:10]
    rec = E.read(p)
    assert rec.format == "mvsec_h5" and (rec.width, rec.height) == (346, 260)
    np.testing.assert_array_equal(rec.events, ev)        # float seconds rounded to the exact microsecond
    assert len(E.read(p, camera="right")) == 10
    fr = E.read(p, load_frames=True).frames
    assert [f.t for f in fr] == ev["t"][[0, 100, 200]].tolist() and np.array_equal(fr[1].image, imgs[1])


def test_other_hdf5_is_refused_listing_the_formats(tmp_path):
    p = tmp_path / "x.h5"
    with h5py.File(p, "w") as f:
        f["something"] = np.arange(3)
    with pytest.raises(E.UnknownFormatError, match="dsec_h5"):
        E.read(p)
