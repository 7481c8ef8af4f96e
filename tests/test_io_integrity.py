"""Data integrity across every format: glitched times cost the glitched events only, writes are atomic,
files that are empty, cut, mislabelled or implausible are refused or reported, not silently accepted.

Glitches are injected into the bytes of each format (as a flipped bit or a wild value would be). Every
event is made identifiable by its pixel (unique x, y), so "at most the glitched events are lost" is
checked exactly: the events missing from the result must be among those whose decoded time the glitch
changed (found by decoding with ``on_disorder="keep"``)."""
import os
import struct
import subprocess
import sys
import warnings

import numpy as np
import pytest

import encoders as E
from encoders.errors import EventIOError, FormatError, TruncatedFileError, UnknownFormatError

N = 4000


def _events(n=N, t0=1_000_000, seed=0, dt=(1, 25)):
    rng = np.random.default_rng(seed)
    t = t0 + np.cumsum(rng.integers(dt[0], dt[1], n))
    i = np.arange(n)
    return E.make_events(t, i % 200, i // 200, rng.integers(0, 2, n))   # (x, y) unique per event


def _read(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return E.read(path, **kw)


def _ids(ev):
    return ev["y"].astype(np.int64) * 200 + ev["x"]


def _check_only_glitched_lost(path, orig, min_glitched=1, **kw):
    """The policy's result loses only events whose time the glitch changed; returns (lost, glitched)."""
    raw = _read(path, on_disorder="keep", **kw).events
    rec = _read(path, **kw)
    got = rec.events
    assert np.all(np.diff(got["t"]) >= 0) or rec.meta.get("time_reset_count")
    by_id = dict(zip(_ids(orig).tolist(), orig["t"].tolist()))
    glitched = {i for i, t in zip(_ids(raw).tolist(), raw["t"].tolist()) if by_id.get(i) != t}
    lost = set(by_id) - set(_ids(got).tolist())
    assert len(glitched) >= min_glitched, "the injection changed nothing"
    assert lost <= glitched, f"lost {len(lost - glitched)} events whose time was fine"
    assert len(got) >= len(orig) - len(glitched)
    return lost, glitched, rec


def _glitch_at(ev, i):
    return int(np.searchsorted(ev["t"], ev["t"][i]))


# ------------------------------------------------------------------------------ glitches, per format
def test_glitch_npy(tmp_path):
    ev = _events()
    p = tmp_path / "g.npy"
    E.write(p, ev)
    a = np.load(p, mmap_mode="r+")
    a["t"][1234] += 10**9            # the case: one event at t + 1e9
    a.flush()
    del a
    lost, glitched, rec = _check_only_glitched_lost(p, ev)
    assert lost == glitched and len(rec) == N - 1 and rec.skipped["time_glitch"] == 1


def test_glitch_dat(tmp_path):
    ev = _events()
    p = tmp_path / "g.dat"
    E.write(p, ev, width=200, height=20)
    b = bytearray(p.read_bytes())
    off = len(b) - 8 * N + 8 * 2000 + 3          # the top byte of record 2000's time
    b[off] ^= 0x10                                 # one flipped bit: +2**28 us
    p.write_bytes(bytes(b))
    lost, glitched, rec = _check_only_glitched_lost(p, ev)
    assert len(glitched) == 1 and lost == glitched


def test_glitch_atis_bin(tmp_path):
    ev = _events()
    p = tmp_path / "g.bin"
    E.write(p, ev, width=200, height=20)
    b = bytearray(p.read_bytes())
    b[5 * 777 + 2] ^= 0x40                         # time bit 22 of record 777: +4.2 s
    p.write_bytes(bytes(b))
    lost, glitched, _ = _check_only_glitched_lost(p, ev, width=200, height=20)
    assert lost == glitched and len(glitched) == 1


@pytest.mark.parametrize("evt", ["3.0", "2.0", "2.1"])
def test_glitch_prophesee_raw(tmp_path, evt):
    ev = _events()
    p = tmp_path / f"g{evt}.raw"
    E.write(p, ev, width=200, height=20, evt=evt)
    b = bytearray(p.read_bytes())
    data = b.index(b"% end\n") + 6
    if evt == "3.0":
        w = np.frombuffer(bytes(b[data:]), "<u2")
        k = int(np.flatnonzero((w >> 12) == 0x6)[len(w) // 3])   # a TIME_LOW word a third of the way in
        w = w.copy()
        w[k] |= 0x800                                            # +2048 us until the next TIME_LOW
    elif evt == "2.0":
        w = np.frombuffer(bytes(b[data:]), "<u4").copy()
        highs = np.flatnonzero((w >> 28) == 0x8)
        w[highs[len(highs) // 3]] ^= 1 << 12                    # a TIME_HIGH word: +262 ms for its 64 us
    else:
        w = np.frombuffer(bytes(b[data:]), "<u4").copy()
        highs = np.flatnonzero(((w >> 28) == 0x8) & (np.arange(len(w)) % 2 == 1))   # the upper halves
        w[highs[len(highs) // 3]] ^= 1 << 12
    p.write_bytes(bytes(b[:data]) + w.tobytes())
    lost, glitched, _ = _check_only_glitched_lost(p, ev)
    assert len(glitched) < 200                                   # one time word's worth of events


def test_glitch_aedat4(tmp_path):
    ev = _events(t0=1_600_000_000_000_000)
    p = tmp_path / "g.aedat4"
    E.write(p, ev, width=200, height=20, compression="none")
    b = bytearray(p.read_bytes())
    needle = struct.pack("<q", int(ev["t"][2222])) + struct.pack("<hh", int(ev["x"][2222]), int(ev["y"][2222]))
    at = b.index(needle)
    b[at:at + 8] = struct.pack("<q", int(ev["t"][2222]) - 10**7)  # 10 s early
    p.write_bytes(bytes(b))
    lost, glitched, _ = _check_only_glitched_lost(p, ev)
    assert lost == glitched and len(glitched) == 1


def test_glitch_aedat2(tmp_path):
    ev = _events(dt=(1, 3))
    ev["x"] %= 128
    ev["y"] = (np.arange(N) // 128) % 128
    words = [((((127 - int(y)) << 8) | ((127 - int(x)) << 1) | (1 - int(p))), int(t))
             for t, x, y, p in zip(ev["t"], ev["x"], ev["y"], ev["p"])]
    words[3000] = (words[3000][0], words[3000][1] ^ (1 << 27))    # one flipped timestamp bit
    hdr = b"#!AER-DAT2.0\r\n# AEChip: ch.unizh.ini.jaer.chip.retina.DVS128\r\n"
    p = tmp_path / "g.aedat"
    p.write_bytes(hdr + b"".join(struct.pack(">II", a, t) for a, t in words))
    orig = ev.copy()
    orig["x"], orig["y"] = ev["x"], ev["y"]
    raw = _read(p, on_disorder="keep").events
    rec = _read(p)
    assert len(raw) == N and len(rec) == N - 1 and rec.skipped["time_glitch"] == 1
    np.testing.assert_array_equal(rec.events, np.delete(raw, 3000))


def test_glitch_aedat3(tmp_path):
    hdr = b"#!AER-DAT3.1\r\n#Source 1: DVS128\r\n#!END-HEADER\r\n"
    ts = np.arange(1000) * 10 + 5
    ts[400] += 1 << 30                                        # a wild 31-bit timestamp
    body = b"".join(struct.pack("<Ii", (int(i % 128) << 17) | (int(i // 128) << 2) | 3, int(t))
                    for i, t in enumerate(ts))
    head = struct.pack("<hhiiiiii", 1, 1, 8, 4, 0, 1000, 1000, 1000)
    p = tmp_path / "g.aedat"
    p.write_bytes(hdr + head + body)
    rec = _read(p)
    assert len(rec) == 999 and rec.skipped["time_glitch"] == 1
    assert 1 << 30 not in (rec.events["t"] - 5).tolist()


def test_glitch_ecd_text(tmp_path):
    ev = _events()
    p = tmp_path / "events.txt"
    E.write(p, ev)
    lines = p.read_text().splitlines()
    t, rest = lines[1500].split(" ", 1)
    lines[1500] = f"{float(t) + 1000:.9f} {rest}"
    p.write_text("\n".join(lines) + "\n")
    lost, glitched, _ = _check_only_glitched_lost(p, ev)
    assert lost == glitched and len(glitched) == 1


def test_glitch_mcap(tmp_path):
    ev = _events()
    p = tmp_path / "g.mcap"
    E.write(p, ev, width=200, height=20, compression="none", packet_events=1000)
    b = bytearray(p.read_bytes())
    from mcap.reader import make_reader
    import io
    cis = make_reader(io.BytesIO(bytes(b))).get_summary().chunk_indexes
    # mono events are 8 bytes: the low 32 bits a ns offset from the packet's time_base; find event 2500
    k = 2500
    base = int(ev["t"][2000]) * 1000
    word = (int(ev["t"][k]) * 1000 - base) | (int(ev["x"][k]) << 32) | (int(ev["y"][k]) << 48) | (int(ev["p"][k]) << 63)
    at = b.index(struct.pack("<Q", word))
    b[at + 3] ^= 0x40                                           # +1.07 s on that one event
    for ci in cis:                                              # CRCs off: the glitch must reach the decoder
        c = ci.chunk_start_offset + 1 + 8 + 8 + 8 + 8
        b[c:c + 4] = b"\0\0\0\0"
    p.write_bytes(bytes(b))
    lost, glitched, _ = _check_only_glitched_lost(p, ev)
    assert lost == glitched and len(glitched) == 1


def test_glitch_event_stream_is_a_jump_that_later_events_follow(tmp_path):
    ev = _events()
    p = tmp_path / "g.es"
    E.write(p, ev, width=200, height=20)
    b = bytearray(p.read_bytes())
    b[20 + 5 * 2000 + 40] = 0xFF                               # one more overflow byte: every later time +127 us
    p.write_bytes(bytes(b))
    rec = _read(p)
    assert len(rec) >= N - 2 and not rec.skipped.get("time_glitch")   # delta-coded: shifted, not lost


def test_glitch_dsec_h5(tmp_path):
    h5py = pytest.importorskip("h5py")
    ev = _events()
    t = (ev["t"] - 1_000_000).astype(np.uint32)
    t[999] += 1 << 30
    p = tmp_path / "g.h5"
    with h5py.File(p, "w") as f:
        for k, v in (("t", t), ("x", ev["x"]), ("y", ev["y"]), ("p", ev["p"])):
            f[f"events/{k}"] = v
        f["t_offset"] = np.int64(1_000_000)
    lost, glitched, _ = _check_only_glitched_lost(p, ev)
    assert lost == glitched and len(glitched) == 1


def test_glitch_mvsec_h5(tmp_path):
    h5py = pytest.importorskip("h5py")
    ev = _events(t0=1_506_117_000_000_000)
    a = np.column_stack([ev["x"], ev["y"], ev["t"] / 1e6, np.where(ev["p"] == 1, 1.0, -1.0)])
    a[2500, 2] += 3600.0                                        # one event an hour late
    p = tmp_path / "g_data.hdf5"
    with h5py.File(p, "w") as f:
        f["davis/left/events"] = a
    lost, glitched, _ = _check_only_glitched_lost(p, ev)
    assert lost == glitched and len(glitched) == 1


@pytest.mark.parametrize("ros1", [True, False])
def test_glitch_ros_bags(tmp_path, ros1):
    pytest.importorskip("rosbags")
    import test_format_rosbag as R
    ev = R._events(3000)
    bad = ev.copy()
    bad["t"][1777] += 3_000_000_000                             # 50 minutes late
    p = tmp_path / ("g.bag" if ros1 else "g2")
    R._write(p, R.AT, bad, ros1=ros1)
    rec = _read(p)
    np.testing.assert_array_equal(rec.events, np.delete(ev, 1777))
    assert rec.skipped["time_glitch"] == 1


# ------------------------------------------------------------------------------ atomic writes
def test_failed_write_leaves_nothing_under_the_target(tmp_path):
    ev = _events()

    def chunks():
        yield ev[:1000]
        raise RuntimeError("the source broke")

    for name in ("a.raw", "a.dat", "a.npy", "a.aedat4", "a.mcap", "events.txt", "a.bin", "a.es"):
        out = tmp_path / name
        with pytest.raises(RuntimeError):
            E.write(out, chunks(), width=200, height=20)
        assert not out.exists() and not (tmp_path / (name + ".partial")).exists(), name


def test_write_targets_refused_in_one_line(tmp_path):
    ev = _events(10)
    with pytest.raises(EventIOError, match="does not exist"):
        E.write(tmp_path / "no" / "such" / "x.npy", ev)
    assert not (tmp_path / "no").exists()                       # not silently created
    (tmp_path / "d.npy").mkdir()
    with pytest.raises(EventIOError, match="is a folder"):
        E.write(tmp_path / "d.npy", ev)
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if os.access(ro, os.W_OK):
            pytest.skip("running as a user who can write anywhere")
        with pytest.raises(EventIOError, match="not writable"):
            E.write(ro / "x.npy", ev)
    finally:
        ro.chmod(0o700)


def test_convert_that_fails_leaves_no_file_info_accepts(tmp_path):
    """snn convert of a file that breaks half-way: exit non-zero, no output (partial or not)."""
    ev = _events(50_000)
    src = tmp_path / "src.npy"
    E.write(src, ev)
    b = bytearray(src.read_bytes())
    b[200:208] = b"\xff" * 8                                   # a wild first time: still readable
    out = tmp_path / "out.raw"
    env = dict(os.environ)
    code = ("import sys, encoders, encoders.formats.prophesee, mahowald.cli as c\n"
            "orig = encoders.formats.prophesee.RawWriter.write_events\n"
            "def boom(self, e):\n    raise OSError(28, 'No space left on device')\n"
            "encoders.formats.prophesee.RawWriter.write_events = boom\n"
            "sys.exit(c.main(['convert', sys.argv[1], sys.argv[2]]))\n")
    r = subprocess.run([sys.executable, "-c", code, str(src), str(out)], capture_output=True, text=True, env=env)
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert not out.exists() and not (tmp_path / "out.raw.partial").exists()


# ------------------------------------------------------------------------------ cut, empty, mislabelled
def test_empty_file_is_an_error(tmp_path):
    for name in ("e.raw", "e.dat", "e.bin", "e.npy", "e.aedat", "e.aedat4", "e.mcap", "e.es", "events.txt"):
        p = tmp_path / name
        p.write_bytes(b"")
        with pytest.raises(FormatError, match="empty file"):
            E.open(p)


def test_cut_npy_keeps_the_prefix(tmp_path):
    ev = _events()
    p = tmp_path / "c.npy"
    E.write(p, ev)
    b = p.read_bytes()
    (tmp_path / "cut.npy").write_bytes(b[:len(b) - 13 * 100 - 5])
    rec = E.read(tmp_path / "cut.npy")
    np.testing.assert_array_equal(rec.events, ev[:N - 101])
    assert rec.skipped["truncated_bytes"] == 13 * 100 + 5
    with pytest.raises(TruncatedFileError):
        E.read(tmp_path / "cut.npy", strict=True)


@pytest.mark.parametrize("header", [b"{'descr': [('t', '<i8'", b"{'descr': 12, 'fortran_order': False, 'shape': (3,), }",
                                    b"\x00\x01garbage"])
def test_damaged_npy_header_is_one_line(tmp_path, header):
    p = tmp_path / "bad.npy"
    body = header + b" " * (118 - len(header)) + b"\n"
    p.write_bytes(b"\x93NUMPY\x01\x00" + struct.pack("<H", len(body)) + body + b"\0" * 40)
    with pytest.raises(FormatError) as e:
        E.read(p)
    assert "\n" not in str(e.value) and "header" in str(e.value)


def test_content_that_contradicts_the_extension_or_format(tmp_path):
    ev = _events(100)
    E.write(tmp_path / "a.raw", ev, width=200, height=20)
    E.write(tmp_path / "b.dat", ev, width=200, height=20)
    (tmp_path / "a_renamed.aedat").write_bytes((tmp_path / "a.raw").read_bytes())
    with pytest.raises(FormatError, match="Prophesee RAW file .prophesee_raw."):
        E.open(tmp_path / "a_renamed.aedat")
    with pytest.raises(FormatError, match="Prophesee DAT"):
        E.open(tmp_path / "b.dat", format="aedat2")
    (tmp_path / "junk.aedat").write_bytes(os.urandom(4096))
    with pytest.raises(UnknownFormatError, match="formats read: .*aedat2"):
        E.open(tmp_path / "junk.aedat")
    (tmp_path / "x.weird").write_bytes(os.urandom(100))
    with pytest.raises(UnknownFormatError, match="event_stream .*rosbag1"):
        E.open(tmp_path / "x.weird")


def test_partial_file_is_read_by_its_content_with_a_warning(tmp_path):
    ev = _events(100)
    E.write(tmp_path / "r.mcap", ev, width=200, height=20)
    os.rename(tmp_path / "r.mcap", tmp_path / "r.mcap.partial")
    with pytest.warns(UserWarning, match="partial file"):
        rec = E.read(tmp_path / "r.mcap.partial")
    assert len(rec) == 100


# ------------------------------------------------------------------------------ implausible values
def test_implausible_values_are_counted_and_warned(tmp_path):
    ev = _events()
    ev["t"][-1] += 5 * 86_400 * 10**6                         # the last event: nothing after it to deny it
    ev["x"][10] = 250                                         # outside a 200-wide sensor
    p = tmp_path / "odd.npy"
    E.write(p, ev, width=200, height=20)
    rec = E.read(p)
    rec.width, rec.height = 200, 20                            # (.npy holds no geometry)
    with pytest.warns(UserWarning, match=r"implausible values: 1 events outside the 200x20 sensor, 1 time jumps"):
        info = E.summarize(rec)
    assert info["implausible"] == {"outside_sensor": 1, "time_jumps": 1}


# ------------------------------------------------------------------------------ headers and time origins
def test_epoch_times_to_raw_stay_small_and_round_trip(tmp_path):
    from conftest import data_file
    rec = E.read(data_file("inivation/dvxplorer.aedat4"))
    out = tmp_path / "dvx.raw"
    E.write(out, rec)
    assert out.stat().st_size < 20 * len(rec)                  # was 383 MB: TIME_HIGH walked up from 1970
    text = out.read_bytes()[:4000].split(b"% end")[0].decode()
    assert f"% t0 {rec.t_first}" in text
    for key in ("compression", "data_table_position", "aedat_version", "info_xml", "streams"):
        assert f"% {key} " not in text                         # the source container's layout stays behind
    assert "% camera DVXplorer" in text and "% source_format aedat4" in text
    back = E.read(out)
    np.testing.assert_array_equal(back.events, rec.events)
    faery = pytest.importorskip("faery")
    f = faery.events_stream_from_file(out).to_array()          # faery reads the same t0 key
    np.testing.assert_array_equal(f["t"].astype(np.int64), rec.events["t"])
