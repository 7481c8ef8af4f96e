"""AEDAT 4.0: the real DVXplorer recording, the writer's round trip, seeking, damaged files, fuzzing."""
import struct

import numpy as np
import pytest
from conftest import data_file
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import encoders
from encoders.errors import EventIOError, FormatError, TruncatedFileError
from encoders.events import make_events
from encoders.formats.aedat4 import Aedat4Reader, Aedat4Writer
from encoders.recording import TRIGGER_DTYPE, Frame, empty_imu

MAGIC = b"#!AER-DAT4.0\r\n"


def read_all(path, **kw):
    r = Aedat4Reader(path, **kw)
    ev = list(r.blocks())
    ev = np.concatenate(ev) if ev else np.empty(0, encoders.events.EVENT_DTYPE)
    return r, ev


def test_dvxplorer_counts():
    # THE DVXPLORER QUESTION: 111,954 (the `aedat` decoder) or 118,651 (another library)?
    # 111,954 is right. Walking the file packet by packet (each 8-byte header + LZ4 body) finds 118
    # packets: 59 EVTS on stream 0 and 59 IMUS on stream 2 (stream 3, triggers, is declared but empty),
    # ending exactly at dataTablePosition (945,243), with the FileDataTable filling the rest of the file.
    # The table lists the same 118 packets (its ByteOffset points 8 bytes past each packet header, at
    # the body) and its NumElements sum to 111,954 events + 475 IMU samples, equal to the vector
    # lengths inside the flatbuffers. No packet is duplicated, none is cut short, every event is
    # inside 320x240 and time-ordered, and every LZ4 frame decodes completely. The 6,697 extra events
    # are not any contiguous run of packets either (checked: no run of event packets sums to 6,697),
    # so the larger figure is not a re-read tail or head; it comes from outside the file's own
    # structure. `faery` 0.7.1 also reads 111,954 events / 55,023 ON from this file.
    r, ev = read_all(data_file("inivation/dvxplorer.aedat4"))
    assert len(ev) == 111_954
    assert int(ev["p"].sum()) == 55_023
    assert int(ev["t"][0]) == 1_605_537_493_718_345
    assert int(ev["t"][-1]) == 1_605_537_494_308_262
    assert sum(len(a) for a in r.imu) == 475
    assert (r.width, r.height) == (320, 240)
    assert r.camera == "DVXplorer" and r.serial == "DXB00010"
    assert not r.skipped
    # the table and the packets agree (checked here from the table, independently of the decoder)
    assert len(r.table) == 118
    assert int(r.table["n"][r.table["sid"] == 0].sum()) == 111_954
    assert int(r.table["n"][r.table["sid"] == 2].sum()) == 475
    # gravity: the IMU is at rest-ish, so |a| is about 1 g
    imu = np.concatenate(r.imu)
    g = np.sqrt(imu["ax"] ** 2 + imu["ay"] ** 2 + imu["az"] ** 2)
    assert 0.9 < float(np.median(g)) < 1.1


@pytest.mark.peers
def test_dvxplorer_matches_aedat_package():
    aedat = pytest.importorskip("aedat")
    path = data_file("inivation/dvxplorer.aedat4")
    ref = np.concatenate([p["events"] for p in aedat.Decoder(str(path)) if "events" in p])
    _, ev = read_all(path)
    assert np.array_equal(ev["t"], ref["t"].astype(np.int64))
    assert np.array_equal(ev["x"], ref["x"]) and np.array_equal(ev["y"], ref["y"])
    assert np.array_equal(ev["p"].astype(bool), ref["on"])


def _events(n, seed=0, w=320, h=240):
    rng = np.random.default_rng(seed)
    return make_events(np.sort(rng.integers(0, 10**7, n)), rng.integers(0, w, n), rng.integers(0, h, n),
                       rng.integers(0, 2, n))


def _write(path, ev, compression="lz4", imu=None, triggers=None, frames=None, packet_events=1000):
    with Aedat4Writer(path, 320, 240, compression=compression, packet_events=packet_events) as w:
        w.write_events(ev)
        if imu is not None:
            w.write_imu(imu)
        if triggers is not None:
            w.write_triggers(triggers)
        if frames:
            w.write_frames(frames)


def _no_table(path):
    """Drop the data table: cut the file where it starts and patch dataTablePosition to -1 (the field is
    located through the IOHeader's vtable, hand-decoded here), as a recorder that died would leave it."""
    b = bytearray(path.read_bytes())
    base = len(MAGIC) + 4
    root = base + struct.unpack_from("<I", b, base)[0]
    vt = root - struct.unpack_from("<i", b, root)[0]
    field = struct.unpack_from("<H", b, vt + 4 + 2 * 1)[0]
    (table_at,) = struct.unpack_from("<q", b, root + field)
    struct.pack_into("<q", b, root + field, -1)
    path.write_bytes(bytes(b[:table_at]))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(n=st.integers(0, 3000), seed=st.integers(0, 2**16), comp=st.sampled_from(["none", "lz4", "zstd"]),
       n_imu=st.integers(0, 20), n_trig=st.integers(0, 5))
def test_writer_round_trip_bit_exact(tmp_path, n, seed, comp, n_imu, n_trig):
    rng = np.random.default_rng(seed)
    ev = _events(n, seed)
    imu = empty_imu(n_imu)
    imu["t"] = np.sort(rng.integers(0, 10**7, n_imu))
    for k in ("ax", "ay", "az", "gx", "gy", "gz", "temp", "mx", "my", "mz"):
        imu[k] = rng.normal(size=n_imu).astype(np.float32)
    tr = np.zeros(n_trig, TRIGGER_DTYPE)
    tr["t"] = np.sort(rng.integers(0, 10**7, n_trig))
    tr["kind"] = rng.integers(0, 10, n_trig)
    img = rng.integers(0, 65535, (5, 7)).astype(np.uint16)
    frames = [Frame(t=123, image=img, t_exposure_start=100, t_exposure_end=140, x0=2, y0=3)]
    p = tmp_path / f"rt_{comp}.aedat4"
    _write(p, ev, comp, imu, tr, frames, packet_events=700)
    r, out = read_all(p)
    assert out.tobytes() == ev.tobytes()
    got_imu = np.concatenate(r.imu) if r.imu else empty_imu(0)
    assert got_imu.tobytes() == imu.tobytes()
    got_tr = np.concatenate(r.triggers) if r.triggers else np.zeros(0, TRIGGER_DTYPE)
    assert np.array_equal(got_tr["t"], tr["t"]) and np.array_equal(got_tr["kind"], tr["kind"])
    (f,) = r.frames
    assert f.image.dtype == np.uint16 and np.array_equal(f.image, img)
    assert (f.t, f.t_exposure_start, f.t_exposure_end, f.x0, f.y0) == (123, 100, 140, 2, 3)
    assert r.meta["compression"] == comp and not r.skipped
    # without a data table the same bytes decode by scanning
    _no_table(p)
    r2, out2 = read_all(p)
    assert r2.table is None and not r2.seekable
    assert out2.tobytes() == ev.tobytes()


@pytest.mark.peers
@pytest.mark.parametrize("comp", ["none", "lz4", "zstd"])
def test_aedat_package_reads_our_files(tmp_path, comp):
    aedat = pytest.importorskip("aedat")
    ev = _events(5000, 3)
    imu = empty_imu(4)
    imu["t"] = [1, 2, 3, 4]
    imu["ay"] = -1.0
    tr = np.zeros(2, TRIGGER_DTYPE)
    tr["t"], tr["kind"] = [10, 20], [1, 2]
    frames = [Frame(t=50, image=np.arange(12, dtype=np.uint8).reshape(3, 4))]
    p = tmp_path / f"peer_{comp}.aedat4"
    _write(p, ev, comp, imu, tr, frames)
    d = aedat.Decoder(str(p))
    got = {"events": [], "imus": [], "triggers": [], "frame": []}
    for packet in d:
        for k in got:
            if k in packet:
                got[k].append(packet[k])
    e = np.concatenate(got["events"])
    assert np.array_equal(e["t"], ev["t"]) and np.array_equal(e["x"], ev["x"])
    assert np.array_equal(e["y"], ev["y"]) and np.array_equal(e["on"], ev["p"] == 1)
    i = np.concatenate(got["imus"])
    assert np.array_equal(i["t"], [1, 2, 3, 4]) and np.all(i["accelerometer_y"] == -1.0)
    t = np.concatenate(got["triggers"])
    assert np.array_equal(t["t"], [10, 20])
    assert np.array_equal(got["frame"][0]["pixels"], frames[0].image)


def test_seek_uses_the_table(tmp_path):
    ev = _events(20000, 1)
    p = tmp_path / "seek.aedat4"
    _write(p, ev, "lz4", packet_events=1000)
    r = Aedat4Reader(p)
    assert r.seekable
    start = int(ev["t"][12345])
    first = next(r.blocks(start))
    # the first block is the packet that holds `start`: 1000-event packets -> packet 12
    assert int(first["t"][0]) == int(ev["t"][12000])
    s = encoders.open(p, start_us=start)
    got = s.read().events
    assert int(got["t"][0]) >= start and len(got) == int((ev["t"] >= start).sum())


def test_wrong_magic(tmp_path):
    p = tmp_path / "bad.aedat4"
    p.write_bytes(b"#!AER-DAT9.9\r\n" + b"\0" * 40)
    with pytest.raises(FormatError) as e:
        Aedat4Reader(p)
    assert e.value.offset == 0 and str(p) in str(e.value)


def test_truncated_header(tmp_path):
    p = tmp_path / "hdr.aedat4"
    _write(p, _events(10))
    b = p.read_bytes()
    (tmp_path / "cut.aedat4").write_bytes(b[:40])
    with pytest.raises(TruncatedFileError) as e:
        Aedat4Reader(tmp_path / "cut.aedat4")
    assert e.value.offset == len(MAGIC)


def test_corrupt_header_flatbuffer(tmp_path):
    p = tmp_path / "c.aedat4"
    n = 64
    p.write_bytes(MAGIC + struct.pack("<I", n) + struct.pack("<I", 10**6) + b"\0" * (n - 4))
    with pytest.raises(FormatError):
        Aedat4Reader(p)


@pytest.mark.parametrize("table", [True, False])
def test_truncated_file_keeps_the_complete_packets(tmp_path, table):
    """A cut AEDAT 4 file (a recording interrupted, a copy cut short) returns every complete packet and
    counts the cut bytes; strict=True refuses it."""
    p = tmp_path / "t.aedat4"
    ev = _events(5000)
    _write(p, ev, "none", packet_events=1000)
    if not table:
        _no_table(p)
    b = p.read_bytes()
    p.write_bytes(b[:len(b) - 500 - (0 if not table else 200)])   # (with a table: the table is lost too)
    rec = encoders.read(p)
    assert len(rec) in (3000, 4000) and rec.skipped["truncated_bytes"] > 0
    np.testing.assert_array_equal(rec.events, encoders.as_events(ev)[:len(rec)])
    with pytest.raises(TruncatedFileError) as e:
        encoders.read(p, strict=True)
    assert e.value.offset > 0


def test_garbage_packet_is_skipped_and_counted(tmp_path):
    p = tmp_path / "g.aedat4"
    ev = _events(3000, 2)
    _write(p, ev, "lz4", packet_events=1000)
    r = Aedat4Reader(p)
    pos, size = int(r.table["pos"][1]), int(r.table["size"][1])
    r.close()
    b = bytearray(p.read_bytes())
    b[pos + 8:pos + 8 + size] = bytes(size)  # the second packet's body is zeros: not an LZ4 frame
    p.write_bytes(bytes(b))
    r, out = read_all(p)
    assert r.skipped["bad_compression"] == 1
    assert out.tobytes() == np.concatenate([ev[:1000], ev[2000:]]).tobytes()


def _small_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("fz") / "small.aedat4"
    imu = empty_imu(3)
    imu["t"] = [1, 2, 3]
    _write(p, _events(300, 5), "none", imu=imu, packet_events=100)
    return p.read_bytes()


@pytest.fixture(scope="module")
def small_bytes(tmp_path_factory):
    return _small_file(tmp_path_factory)


def _decode_or_clean_error(path):
    try:
        r = Aedat4Reader(path)
        for _ in r.blocks():
            pass
        r.close()
    except EventIOError:
        pass


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzz_mutated(tmp_path, small_bytes, data):
    b = bytearray(small_bytes)
    for _ in range(data.draw(st.integers(1, 8))):
        i = data.draw(st.integers(0, len(b) - 1))
        b[i] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(len(MAGIC), len(b)))
    p = tmp_path / "m.aedat4"
    p.write_bytes(bytes(b[:cut]))
    _decode_or_clean_error(p)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(body=st.binary(max_size=400))
def test_fuzz_random(tmp_path, body):
    p = tmp_path / "r.aedat4"
    p.write_bytes(MAGIC + body)
    _decode_or_clean_error(p)


def test_convert_jaer_recording_through_the_front_door(tmp_path):
    src = encoders.read(data_file("dvs128/walking.aedat"))
    out = tmp_path / "walking.aedat4"
    report = encoders.write(out, src, compression="zstd")
    assert report["events"] == 70_304 and report["format"] == "aedat4"
    back = encoders.read(out)
    assert back.events.tobytes() == src.events.tobytes()
    assert (back.width, back.height, back.camera) == (128, 128, "DVS128")


def test_trigger_kinds_outside_trigger_source_are_counted(tmp_path):
    tr = np.zeros(3, TRIGGER_DTYPE)
    tr["t"], tr["kind"] = [1, 2, 3], [1, 12, 9]   # 12 is a libcaer code with no AEDAT 4 TriggerSource
    p = tmp_path / "k.aedat4"
    w = Aedat4Writer(p, 10, 10)
    w.write_triggers(tr)
    w.close()
    assert w.unwritten["triggers"] == 1
    r, _ = read_all(p)
    assert np.concatenate(r.triggers)["kind"].tolist() == [1, 9]


@settings(max_examples=60, deadline=None)
@given(buf=st.binary(max_size=300), prefixed=st.booleans())
def test_fuzz_flatbuffer_reader(buf, prefixed):
    from encoders.codecs import flatbuffers_lite as fb
    try:
        t = fb.root(buf, size_prefixed=prefixed)
        t.struct_vector(0, np.dtype("<i8"))
        t.table_vector_columns(0, {"a": (0, "<i8", 0), "b": (3, "<f4", 0)})
        t.string(1)
        t.scalar(2, "q", 0)
    except fb.FlatError:
        pass
