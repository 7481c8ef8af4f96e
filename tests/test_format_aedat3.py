"""AEDAT 3.1 and the libcaer packet codec. No real AEDAT 3.1 recording is in the shared data, so the
files are built here with struct.pack from the layouts documented in libcaer's events/*.h (an
independent packer: nothing from the decoder under test is used to build them)."""
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from encoders.codecs import libcaer
from encoders.errors import EventIOError, FormatError, TruncatedFileError
from encoders.formats.aedat3 import Aedat3Reader

HEADER = (b"#!AER-DAT3.1\r\n#Format: RAW\r\n#Source 1: DAVIS240C\r\n"
          b"#Start-Time: 2026-01-01 00:00:00 (TZ+0000)\r\n#!END-HEADER\r\n")


def packet(ev_type, size, events, overflow=0, source=1, ts_offset=4):
    """28-byte header (int16 type, int16 source, int32 size, tsOffset, tsOverflow, capacity, number,
    valid) + the event bytes."""
    n = len(events)
    valid = sum(1 for e in events if struct.unpack_from("<I", e)[0] & 1)
    return struct.pack("<hhiiiiii", ev_type, source, size, ts_offset, overflow, n, n, valid) + b"".join(events)


def polarity(x, y, on, ts, valid=True):
    return struct.pack("<Ii", (x << 17) | (y << 2) | (int(on) << 1) | int(valid), ts)


def special(kind, data, ts, valid=True):
    return struct.pack("<Ii", (data << 8) | (kind << 1) | int(valid), ts)


def imu6(ts, ax, ay, az, gx, gy, gz, temp, valid=True):
    return struct.pack("<Ii7f", int(valid), ts, ax, ay, az, gx, gy, gz, temp)


def frame(ts_exp0, ts_exp1, img, pos=(0, 0), max_pixels=None):
    h, w = img.shape
    info = 1 | (1 << 1)  # valid, one colour channel
    body = struct.pack("<Iiiiiiiii", info, ts_exp0 - 10, ts_exp1 + 10, ts_exp0, ts_exp1, w, h, *pos)
    px = img.astype("<u2").tobytes()
    pad = 2 * ((max_pixels or w * h) - w * h)
    return body + px + b"\0" * pad


def write(path, packets, header=HEADER):
    path.write_bytes(header + b"".join(packets))
    return path


def read_all(path, **kw):
    r = Aedat3Reader(path, **kw)
    ev = list(r.blocks())
    return r, (np.concatenate(ev) if ev else np.empty(0))


def test_polarity_valid_bit_and_overflow(tmp_path):
    p = write(tmp_path / "a.aedat", [
        packet(1, 8, [polarity(3, 4, 1, 100), polarity(5, 6, 0, 101, valid=False), polarity(239, 179, 0, 102)]),
        packet(1, 8, [polarity(1, 2, 1, 7)], overflow=2),     # t = 2 << 31 | 7
    ])
    r, ev = read_all(p)
    assert ev.tolist() == [(100, 3, 4, 1), (102, 239, 179, 0), ((2 << 31) | 7, 1, 2, 1)]
    assert r.skipped["invalid_event"] == 1
    assert (r.camera, r.width, r.height) == ("DAVIS240C", 240, 180)
    assert r.meta["aedat_version"] == "3.1" and r.meta["sources"] == {1: "DAVIS240C"}


def test_special_imu_frame(tmp_path):
    img = np.arange(12, dtype=np.uint16).reshape(3, 4) * 1000
    p = write(tmp_path / "b.aedat", [
        packet(0, 8, [special(1, 0, 5), special(2, 0xABCDE, 50)]),           # timestamp reset, ext. rising edge
        packet(3, 36, [imu6(60, 0.0, -1.0, 0.5, 10.0, -20.0, 30.0, 36.5), imu6(61, *[0.0] * 7, valid=False)]),
        packet(2, 36 + 2 * 20, [frame(1000, 2000, img, pos=(7, 8), max_pixels=20)]),
        packet(1, 8, [polarity(0, 0, 1, 70)]),
    ])
    r, ev = read_all(p)
    assert len(ev) == 1
    (tr,) = r.triggers
    assert tr.tolist() == [(5, 1, 0), (50, 2, 0xABCDE)]
    (imu,) = r.imu
    assert len(imu) == 1 and imu["t"][0] == 60
    assert [float(imu[k][0]) for k in ("ax", "ay", "az", "gx", "gy", "gz", "temp")] == \
           [0.0, -1.0, 0.5, 10.0, -20.0, 30.0, 36.5]
    assert np.isnan(imu["mx"][0])
    (f,) = r.frames
    assert np.array_equal(f.image, img) and f.image.dtype == np.uint16
    assert (f.t_exposure_start, f.t_exposure_end, f.x0, f.y0) == (1000, 2000, 7, 8)
    assert r.skipped["invalid_event"] == 1


def test_unknown_packet_type_skipped(tmp_path):
    p = write(tmp_path / "c.aedat", [packet(7, 12, [struct.pack("<Iii", 1, 0, 0)]),
                                     packet(1, 8, [polarity(1, 1, 0, 3)])])
    r, ev = read_all(p)
    assert len(ev) == 1 and r.skipped["packet_type_7"] == 1


def test_decode_polarity_packet_direct():
    buf = packet(1, 8, [polarity(10, 20, 1, 5), polarity(11, 21, 0, 6, valid=False)], overflow=1)
    ev, invalid = libcaer.decode_polarity_packet(buf)
    assert ev.tolist() == [((1 << 31) | 5, 10, 20, 1)] and invalid == 1
    with pytest.raises(libcaer.LibcaerError):
        libcaer.decode_polarity_packet(buf[:-9])


def test_geometry_from_events_without_camera(tmp_path):
    hdr = b"#!AER-DAT3.1\r\n#!END-HEADER\r\n"
    p = write(tmp_path / "d.aedat", [packet(1, 8, [polarity(99, 49, 1, 1)])], hdr)
    r, _ = read_all(p)
    assert (r.width, r.height) == (100, 50)


def test_truncated_packet(tmp_path):
    """A cut file keeps the complete packets before the cut and counts the rest; strict=True refuses it."""
    one = packet(1, 8, [polarity(1, 1, 1, 1)] * 10)
    b = HEADER + one + packet(1, 8, [polarity(2, 2, 2, 0)] * 10)
    (tmp_path / "t.aedat").write_bytes(b[:-5])
    r, ev = read_all(tmp_path / "t.aedat", width=240, height=180)
    assert len(ev) == 10 and r.skipped["truncated_bytes"] == len(one) - 5
    with pytest.raises(TruncatedFileError) as e:
        read_all(tmp_path / "t.aedat", width=240, height=180, strict=True)
    assert e.value.offset == len(HEADER) + len(one)


def test_corrupt_packet_header(tmp_path):
    bad = struct.pack("<hhiiiiii", 1, 1, -8, 4, 0, 1, 1, 1) + b"\0" * 8
    p = write(tmp_path / "h.aedat", [bad])
    with pytest.raises(FormatError) as e:
        read_all(p, width=10, height=10)
    assert e.value.offset == len(HEADER)


def test_header_without_end(tmp_path):
    (tmp_path / "n.aedat").write_bytes(b"#!AER-DAT3.1\r\n#Source 1: DVS128\r\n")
    with pytest.raises(TruncatedFileError):
        Aedat3Reader(tmp_path / "n.aedat")
    (tmp_path / "m.aedat").write_bytes(b"#!AER-DAT2.0\r\n")
    with pytest.raises(FormatError):
        Aedat3Reader(tmp_path / "m.aedat")


def _check(path):
    try:
        r = Aedat3Reader(path, width=240, height=180)
        for _ in r.blocks():
            pass
    except EventIOError:
        pass


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(body=st.binary(max_size=500))
def test_fuzz_random(tmp_path, body):
    p = tmp_path / "r.aedat"
    p.write_bytes(HEADER + body)
    _check(p)


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzz_mutated(tmp_path, data):
    img = np.ones((2, 2), np.uint16)
    b = bytearray(HEADER + packet(1, 8, [polarity(i, i, i & 1, i) for i in range(20)])
                  + packet(3, 36, [imu6(1, *[1.0] * 7)]) + packet(0, 8, [special(2, 1, 3)])
                  + packet(2, 44, [frame(1, 2, img)]))
    for _ in range(data.draw(st.integers(1, 8))):
        b[data.draw(st.integers(len(HEADER), len(b) - 1))] = data.draw(st.integers(0, 255))
    p = tmp_path / "m.aedat"
    p.write_bytes(bytes(b[:data.draw(st.integers(len(HEADER), len(b)))]))
    _check(p)


@settings(max_examples=60, deadline=None)
@given(buf=st.one_of(st.binary(max_size=200),
                     st.builds(lambda n, tail: struct.pack("<hhiiiiii", 1, 1, 8, 4, 0, n, n, n) + tail,
                               st.integers(0, 40), st.binary(max_size=200))))
def test_fuzz_decode_polarity_packet(buf):
    # the codec used directly (by the MCAP reader): either events or a LibcaerError, nothing else
    try:
        ev, invalid = libcaer.decode_polarity_packet(buf)
    except libcaer.LibcaerError:
        return
    assert len(ev) + invalid == struct.unpack_from("<i", buf, 20)[0]
