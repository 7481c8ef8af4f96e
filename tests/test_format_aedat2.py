"""jAER AEDAT 2.0 / 1.0: the real DVS128 and DAVIS240C recordings, address conventions on hand-packed
words, IMU / APS / special words, timestamp wrap, damaged files, fuzzing."""
import struct

import numpy as np
import pytest
from conftest import data_file
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import encoders
from encoders.errors import EventIOError, FormatError, TruncatedFileError
from encoders.formats.aedat2 import Aedat2Reader

HDR2 = b"#!AER-DAT2.0\r\n# This is a raw AE data file - do not edit\r\n"


def read_all(path, **kw):
    r = Aedat2Reader(path, **kw)
    ev = [b for b in r.blocks()]
    return r, (np.concatenate(ev) if ev else np.empty(0, encoders.events.EVENT_DTYPE))


def pack2(words, header=HDR2):
    """Big-endian (address, timestamp) records, as jAER writes them."""
    return header + b"".join(struct.pack(">II", a & 0xFFFFFFFF, t & 0xFFFFFFFF) for a, t in words)


def raw_records(path):
    """Independent reading of a jAER file: skip '#' lines, then big-endian uint32 pairs."""
    b = path.read_bytes()
    i = 0
    while b[i:i + 1] == b"#":
        i = b.index(b"\n", i) + 1
    w = np.frombuffer(b[i:], ">u4").reshape(-1, 2)
    return w[:, 0].astype(np.int64), w[:, 1].astype(np.int64)


def test_dvs128_walking():
    path = data_file("dvs128/walking.aedat")
    r, ev = read_all(path)
    assert len(ev) == 70_304                                     # shared data README
    assert abs((int(ev["t"][-1]) - int(ev["t"][0])) / 1e6 - 9.24) < 0.01
    assert (r.camera, r.width, r.height) == ("DVS128", 128, 128)
    assert any("AEChip: ch.unizh.ini.jaer.chip.retina.DVS128" in l for l in r.meta["header"])
    assert r.meta["aedat_version"] == "2.0" and r.meta["time_backsteps"] == 0
    a, t = raw_records(path)
    # DVS128 wire polarity: bit 0 clear = ON (jAER: type = (1 - addr) & 1)
    assert int(ev["p"].sum()) == int(((a & 1) == 0).sum())
    # both axes inverted: x = 127 - raw x, y = 127 - raw y
    assert np.array_equal(ev["x"], 127 - ((a >> 1) & 127))
    assert np.array_equal(ev["y"], 127 - ((a >> 8) & 127))
    assert np.array_equal(ev["t"], t)


def test_davis240c_imu_file():
    path = data_file("inivation/davis240c_translboxes_imu.aedat")
    r, ev = read_all(path)
    assert len(ev) == 162_771                                    # shared data README
    assert (r.camera, r.width, r.height) == ("DAVIS240", 240, 180)
    assert abs((int(ev["t"][-1]) - int(ev["t"][0])) / 1e6 - 2.07) < 0.01
    imu = np.concatenate(r.imu)
    # README: "about 4,830 IMU samples (7 words each)". The file holds 4,834 code-0 words; the last
    # sample is cut by the end of the file after 6 of its 7 words -> 4,833 complete + 1 partial.
    a, _ = raw_records(path)
    imu_words = (a & 0x80000C00) == 0x80000C00
    assert int((((a >> 28) & 7)[imu_words] == 0).sum()) == 4_834
    assert len(imu) == 4_833 and r.skipped["imu_partial_sample"] == 1
    assert r.meta["imu_full_scale"] == {"accel_g": 8, "gyro_dps": 1000}  # from the header preferences
    g = np.sqrt(imu["ax"] ** 2 + imu["ay"] ** 2 + imu["az"] ** 2)
    assert abs(float(np.median(g)) - 1.0) < 0.05                 # gravity, with the header's full scale
    assert 15 < float(imu["temp"].mean()) < 45                   # room temperature in C
    assert np.isnan(imu["mx"]).all()
    assert not r.frames and not r.triggers


DAVIS_HDR = HDR2 + b"# AEChip: eu.seebetter.ini.chips.davis.DAVIS240C\r\n"


def dvs_word(x, y, p):
    return (y << 22) | (x << 12) | (p << 11)


def imu_words(raw7):
    return [(1 << 31) | (3 << 10) | (code << 28) | ((v & 0xFFFF) << 12) for code, v in enumerate(raw7)]


def test_davis_words_by_hand(tmp_path):
    words = [(dvs_word(5, 0, 1), 10), (dvs_word(239, 179, 0), 11),
             ((1 << 10) | 0x1234, 12)]                           # external-input special event
    # IMU raw: ax=4096 (G8 -> 1 g, jAER negates x), ay=-4096, az=0, temp=340 (-> 36 C), gx=328, gy=-328, gz=0
    words += [(w, 20) for w in imu_words([4096, -4096, 0, 340, 328, -328, 0])]
    hdr = DAVIS_HDR + b'#<entry key="ImuAccelScale" value="ImuAccelScaleG8"/>\r\n' \
                      b'#<entry key="ImuGyroScale" value="GyroFullScaleDegPerSec1000"/>\r\n'
    p = tmp_path / "davis.aedat"
    p.write_bytes(pack2(words, hdr))
    r, ev = read_all(p)
    # jAER's DavisEventExtractor: x = 239 - raw x, and y counts from the bottom (y = 179 - raw y); bit 11 ON
    assert ev.tolist() == [(10, 234, 179, 1), (11, 0, 0, 0)]
    (tr,) = r.triggers
    assert tr["t"].tolist() == [12] and tr["value"].tolist() == [(1 << 10) | 0x1234]
    (imu,) = r.imu
    assert imu["t"].tolist() == [20]
    np.testing.assert_allclose([imu["ax"][0], imu["ay"][0], imu["az"][0]], [-1.0, -1.0, 0.0])
    np.testing.assert_allclose([imu["gx"][0], imu["gy"][0], imu["gz"][0]], [-10.0, -10.0, 0.0], rtol=1e-6)
    np.testing.assert_allclose(imu["temp"][0], 36.0)


def test_davis_default_imu_scale(tmp_path):
    p = tmp_path / "d.aedat"
    p.write_bytes(pack2([(w, 5) for w in imu_words([8192, 0, 0, 0, 655, 0, 0])], DAVIS_HDR))
    r, _ = read_all(p)
    (imu,) = r.imu  # no full-scale entries: jAER's MPU-6150 defaults, 8192 LSB/g and 65.5 LSB/(deg/s)
    np.testing.assert_allclose([imu["ax"][0], imu["gx"][0], imu["temp"][0]], [-1.0, -10.0, 35.0], rtol=1e-6)


def test_davis_aps_frame(tmp_path):
    w, h = 240, 180
    yy, xx = np.mgrid[0:h, 0:w]
    raw_y = (h - 1 - yy).ravel()                                 # wire rows count from the bottom
    expected = ((xx + 3 * yy) % 900).astype(np.int64)             # intended image, top-left origin
    reset = np.full(w * h, 1000)
    signal = reset - expected.ravel()
    base = (1 << 31) | (raw_y << 22) | (xx.ravel() << 12)
    a = np.concatenate([base | (0 << 10) | reset, base | (1 << 10) | signal, [dvs_word(1, 1, 1)]])
    t = np.concatenate([np.full(w * h, 100), np.full(w * h, 5000), [6000]])
    body = np.stack([a, t], axis=1).astype(">u4").tobytes()
    p = tmp_path / "aps.aedat"
    p.write_bytes(DAVIS_HDR + body)
    r, ev = read_all(p)
    assert len(ev) == 1                                           # APS words never become events
    (f,) = r.frames
    assert f.image.shape == (h, w) and np.array_equal(f.image, expected)
    assert (f.t, f.t_exposure_start, f.t_exposure_end) == (100, 100, 5000)


def test_davis_dvs_events_land_on_the_aps_pixels_jaer_draws_them_on(tmp_path):
    """jAER draws a DVS event at x = sizeX-1-raw x and an APS sample at x = raw x into the same picture
    (DavisBaseCamera.DavisEventExtractor, DavisRenderer.getIndex): so an edge seen by both sensors has
    mirrored raw DVS and APS column addresses, and must come out at one x."""
    w, h = 240, 180
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.where(xx < 60, 900, 100)                    # bright left quarter (top-left frame)
    raw_x_aps, raw_y = xx.ravel(), (h - 1 - yy).ravel()
    reset = np.full(w * h, 1000)
    base = (1 << 31) | (raw_y << 22) | (raw_x_aps << 12)
    a = [base | (0 << 10) | reset, base | (1 << 10) | (reset - img.ravel())]
    # DVS events along the edge column x = 59, at every row: raw x = 239 - 59
    dvs = np.array([dvs_word(w - 1 - 59, h - 1 - y, 1) for y in range(h)])
    words = np.concatenate(a + [dvs])
    t = np.concatenate([np.full(w * h, 100), np.full(w * h, 5000), 6000 + np.arange(h)])
    p = tmp_path / "edge.aedat"
    p.write_bytes(DAVIS_HDR + np.stack([words, t], axis=1).astype(">u4").tobytes())
    r, ev = read_all(p)
    (f,) = r.frames
    edge = np.flatnonzero(np.diff(f.image[0].astype(int)) != 0)
    assert edge.tolist() == [59] and set(ev["x"].tolist()) == {59}      # the same column in both
    assert sorted(ev["y"].tolist()) == list(range(h))


def test_davis346_against_tonic(tmp_path):
    """tonic's read_davis_346 (x = 345 - raw x, y = 259 - raw y, as jAER) decodes the same file alike."""
    tonic_io = pytest.importorskip("tonic.io")
    rng = np.random.default_rng(3)
    n = 2000
    rx, ry, p = rng.integers(0, 346, n), rng.integers(0, 260, n), rng.integers(0, 2, n)
    words = [(dvs_word(int(a), int(b), int(c)), 100 + k) for k, (a, b, c) in enumerate(zip(rx, ry, p))]
    path = tmp_path / "d346.aedat"
    path.write_bytes(pack2(words, HDR2 + b"# AEChip: eu.seebetter.ini.chips.davis.Davis346B\r\n"))
    r, ev = read_all(path)
    assert (r.width, r.height) == (346, 260)
    _, _, ref = tonic_io.read_davis_346(str(path))
    np.testing.assert_array_equal(ev["x"], ref["x"])
    np.testing.assert_array_equal(ev["y"], ref["y"])
    np.testing.assert_array_equal(ev["p"], ref["p"])
    np.testing.assert_array_equal(ev["t"], ref["t"])


def test_timestamp_wrap(tmp_path):
    p = tmp_path / "wrap.aedat"
    p.write_bytes(pack2([(0, 2**32 - 10), (0, 2**32 - 1), (0, 5), (0, 6)]))
    r, ev = read_all(p)
    assert ev["t"].tolist() == [2**32 - 10, 2**32 - 1, 2**32 + 5, 2**32 + 6]
    assert r.meta["time_wraps"] == 1


def test_dvs128_special_and_aedat1(tmp_path):
    p = tmp_path / "v1.aedat"
    recs = [(0x0000, 1), (0x8000, 2), ((3 << 8) | (4 << 1) | 1, 3)]  # ON at raw (0,0); sync; OFF at raw (4,3)
    p.write_bytes(b"# old jAER file\r\n" + b"".join(struct.pack(">HI", a, t) for a, t in recs))
    r, ev = read_all(p)
    assert r.meta["aedat_version"] == "1.0" and r.camera == "DVS128"
    assert ev.tolist() == [(1, 127, 127, 1), (3, 123, 124, 0)]
    assert r.triggers[0]["t"].tolist() == [2]


def test_truncated_record_counted(tmp_path):
    p = tmp_path / "cut.aedat"
    p.write_bytes(pack2([(0, 1), (2, 2)])[:-3])
    r, ev = read_all(p)
    assert len(ev) == 1 and r.skipped["truncated_bytes"] == 5
    with pytest.raises(TruncatedFileError):
        encoders.read(p, strict=True)


def test_wrong_version_and_cut_header(tmp_path):
    p = tmp_path / "v9.aedat"
    p.write_bytes(b"#!AER-DAT9.9\r\n" + b"\0" * 16)
    with pytest.raises(FormatError) as e:
        Aedat2Reader(p)
    assert e.value.offset == 0
    p.write_bytes(b"#!AER-DAT2.0\r\n# a header line cut off")
    with pytest.raises(TruncatedFileError) as e:
        Aedat2Reader(p)
    assert e.value.offset == 14


def test_open_picks_aedat2():
    s = encoders.open(data_file("dvs128/walking.aedat"))
    assert s.reader.name == "aedat2"


def _check(path):
    try:
        r = Aedat2Reader(path)
        for _ in r.blocks():
            pass
    except EventIOError:
        pass


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(body=st.binary(max_size=600), davis=st.booleans())
def test_fuzz_random(tmp_path, body, davis):
    p = tmp_path / "f.aedat"
    p.write_bytes((DAVIS_HDR if davis else HDR2) + body)
    _check(p)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzz_mutated(tmp_path, data):
    words = [(dvs_word(i % 240, i % 180, i & 1), i) for i in range(50)]
    words += [(w, 60) for w in imu_words([1, 2, 3, 4, 5, 6, 7])]
    b = bytearray(pack2(words, DAVIS_HDR))
    for _ in range(data.draw(st.integers(1, 10))):
        b[data.draw(st.integers(0, len(b) - 1))] = data.draw(st.integers(0, 255))
    p = tmp_path / "m.aedat"
    p.write_bytes(bytes(b[:data.draw(st.integers(0, len(b)))]))
    _check(p)
