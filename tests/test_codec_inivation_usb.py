"""USB word streams of iniVation cameras: hand-packed words from libcaer's documented layouts, the
decode(encode(events)) identity on every shared recording that fits each camera, and the jAER raw addresses
of the DVS128 recording as an independent check of the DVS128 address layout."""
import struct

import numpy as np
import pytest

import encoders
from encoders.codecs import inivation_usb as iu
from encoders.codecs import jaer, spif, faery_udp
from encoders.events import make_events
from encoders.recording import TRIGGER_DTYPE, empty_imu
from conftest import data_file


def _dvs_word(addr=0, ts=0):
    return struct.pack("<HH", addr, ts)


def _w16(*words):
    return struct.pack(f"<{len(words)}H", *words)


# ------------------------------------------------------------------------------------------- DVS128
def test_dvs128_hand_packed_axes_polarity_inverted():
    d = iu.Dvs128Decoder()
    # raw x = 5, raw y = 7, polarity bit 0 -> ON; ts 100
    ev, imu, tr = d.decode(_dvs_word((7 << 8) | (5 << 1) | 0, 100) + _dvs_word((0 << 8) | (127 << 1) | 1, 200))
    assert ev.tolist() == [(100, 122, 120, 1), (200, 0, 127, 0)]
    assert len(imu) == 0 and len(tr) == 0


def test_dvs128_wraps_big_wrap_and_sync():
    d = iu.Dvs128Decoder()
    wrap = _dvs_word(0, 0x8000)
    ev, _, _ = d.decode(wrap * 3 + _dvs_word(0, 5))
    assert ev["t"].tolist() == [3 * (1 << 14) + 5]
    # drive wrap_add to the last period: the next wrap is a big wrap -> overflow 1, wrap_add 0
    d = iu.Dvs128Decoder()
    d.state[iu.S_WRAP_ADD] = (1 << 31) - (1 << 14)
    ev, _, tr = d.decode(wrap + _dvs_word(0, 7) + _dvs_word(0x8000, 9))
    assert ev["t"].tolist() == [(1 << 31) + 7]
    assert tr.tolist() == [((1 << 31) + 9, iu.K_IN_RISE, 0)]
    assert d.counts["big_wraps"] == 1


def test_dvs128_reset_mid_stream_resynchronises():
    d = iu.Dvs128Decoder()
    ev, _, tr = d.decode(_dvs_word(0, 0x8000) + _dvs_word(2, 300) + _dvs_word(0, 0x4000)
                         + _dvs_word(2, 10) + _dvs_word(2, 50))
    t0 = (1 << 14) + 300
    assert ev["t"].tolist() == [t0, t0 + 10, t0 + 50]      # continues from the last time, spacing kept
    assert tr["kind"].tolist() == [iu.K_RESET] and tr["t"][0] == t0
    assert d.counts["timestamp_resets"] == 1


def test_dvs128_matches_the_raw_jaer_addresses_of_the_recording():
    """The DVS128 sends jAER's raw addresses: encoding the decoded recording gives back the file's words."""
    path = data_file("dvs128/walking.aedat")
    rec = encoders.read(path)
    from encoders.formats.aedat2 import read_header
    with open(path, "rb") as f:
        _, start = read_header(f, path)
        f.seek(start)
        raw = np.frombuffer(f.read(), ">u4").reshape(-1, 2)
    addr = raw[:, 0][(raw[:, 0] & 0x8000) == 0]
    assert len(addr) == len(rec)
    assert np.array_equal(jaer.encode_addresses(rec.events, jaer.DVS128, 128, 128), addr)
    ev = rec.events.copy()
    ev["t"] -= ev["t"][0]
    words = np.frombuffer(iu.encode_dvs128(ev), "<u4")
    event_words = words[(words >> 30) == 0]
    assert np.array_equal(event_words & 0xFFFF, addr)


# -------------------------------------------------------------------------------------------- DAVIS
def test_davis_hand_packed_words():
    d = iu.DavisDecoder(346, 260)
    words = [0x8000 | 1000,           # timestamp 1000
             0x1000 | 17,             # row 17
             0x3000 | 300,            # column 300 ON
             0x2000 | 301,            # column 301 OFF
             0x7000 | 2,              # wrap x2 -> 65536
             0x8000 | 5,
             0x2000 | 4,
             0x1000 | 999,            # row out of range: dropped, counted
             0x3000 | 400,            # column 400 out of range
             0x0003, 0x0002, 0x0004,  # external input rising / falling / pulse
             0x4000 | 123,            # APS sample: counted
             0x0008, 0x000A]          # APS frame start / end
    ev, _, tr = d.decode(_w16(*words))
    assert ev.tolist() == [(1000, 300, 17, 1), (1000, 301, 17, 0), (65541, 4, 17, 0)]
    assert tr["kind"].tolist() == [iu.K_IN_RISE, iu.K_IN_FALL, iu.K_IN_PULSE, iu.K_APS_START, iu.K_APS_END]
    assert d.counts["out_of_range"] == 2 and d.counts["aps_samples"] == 1 and d.counts["aps_frames"] == 1


def test_davis_big_wrap_and_multiplier_sum():
    d = iu.DavisDecoder(240, 180)
    # 65536 periods of 2**15 us make 2**31: the wrap that crosses it is a big wrap with the remainder kept
    ev, _, _ = d.decode(_w16(*([0x7000 | 4095] * 16), 0x7000 | 16, 0x7000 | 4, 0x8000 | 9, 0x1000, 0x3000))
    assert d.counts["big_wraps"] == 1
    assert ev["t"].tolist() == [(1 << 31) + 4 * (1 << 15) + 9]


def test_davis_imu_sample_hand_packed():
    d = iu.DavisDecoder(346, 260)
    cfg = (7 << 5) | (1 << 2) | 1      # +-4 g (8192 LSB/g), +-500 deg/s (65.536 LSB/(deg/s))
    raw = [8192, -4096, 16384, 340, 655, -131, 0]   # 1 g, -0.5 g, 2 g, 36 C, ~10, -2 deg/s, 0
    data = []
    for v in raw:
        v &= 0xFFFF
        data += [0x5000 | (v >> 8), 0x5000 | (v & 0xFF)]
    _, imu, _ = d.decode(_w16(0x8000 | 77, 0x0005, 0x5300 | cfg, *data, 0x0007))
    assert len(imu) == 1 and imu["t"][0] == 77
    s = imu[0]
    assert (s["ax"], s["ay"], s["az"]) == (1.0, -0.5, 2.0)
    assert s["temp"] == pytest.approx(36.0)
    assert s["gx"] == pytest.approx(655 / 65.536) and s["gy"] == pytest.approx(-131 / 65.536) and s["gz"] == 0
    # a sample with a byte missing is dropped and counted
    _, imu, _ = d.decode(_w16(0x0005, 0x5300 | cfg, *data[:-1], 0x0007))
    assert len(imu) == 0 and d.counts["imu_incomplete"] == 1


# ---------------------------------------------------------------------------------------- DVXplorer
def test_dvxplorer_hand_packed_groups():
    d = iu.DvxplorerDecoder(320, 240)
    words = [0x8000 | 50,
             0x1000 | 10,                          # column 10
             0x4000 | (1 << 11) | (2 << 6) | 5,    # g1 = 40, g2 = 40 - 16 = 24
             0x3000 | 0b00000101,                  # group 1, ON: y 40, 42
             0x2000 | 0x100 | 0b10000000,          # group 2, OFF: y 31
             0x1000 | 0x800 | 11,                  # column 11 with start-of-frame marker
             0x3000 | 0x100 | 1]                   # group 1 OFF: y 40
    ev, _, tr = d.decode(_w16(*words))
    assert ev.tolist() == [(50, 10, 40, 1), (50, 10, 42, 1), (50, 10, 31, 0), (50, 11, 40, 0)]
    assert tr["kind"].tolist() == [iu.K_READOUT_START]


def test_dvxplorer_imu_axes_swapped():
    d = iu.DvxplorerDecoder()
    cfg = (7 << 5) | (1 << 3) | 2    # +-4 g; gyro code 2 -> 250 * 2**2 = +-1000 deg/s... ascending 4-2
    vals = [4096, 8192, -8192, 512, 100, 200, 300]   # wire order: ay ax az temp gy gx gz
    data = []
    for v in vals:
        v &= 0xFFFF
        data += [0x5000 | (v >> 8), 0x5000 | (v & 0xFF)]
    _, imu, _ = d.decode(_w16(0x0005, 0x5300 | cfg, *data, 0x0007))
    s = imu[0]
    g_lsb = 65536 / (250 * 4)
    assert (s["ay"], s["ax"], s["az"]) == (0.5, 1.0, -1.0)
    assert s["temp"] == pytest.approx(24.0)
    assert (s["gy"], s["gx"], s["gz"]) == pytest.approx((100 / g_lsb, 200 / g_lsb, 300 / g_lsb))


# ------------------------------------------------------------------------------------- round trips
RECORDINGS = ["dvs128/walking.aedat", "inivation/davis240c_translboxes_imu.aedat", "inivation/dvxplorer.aedat4",
              "ros/libcaer_cmp_events.mcap", "ecd/excerpt_events.txt", "nmnist/train/1.bin",
              "prophesee/ncars_td.dat"]
DEVICES = {"DVS128": (128, 128), "DAVIS240": (240, 180), "DAVIS346": (346, 260), "DVXplorer": (320, 240)}


def _rebased(rec):
    ev = rec.events.copy()
    t0 = int(ev["t"][0])
    ev["t"] -= t0
    imu = rec.imu[rec.imu["t"] >= t0].copy()
    imu["t"] -= t0
    return ev, imu


def _codec(model, w, h):
    if model == "DVS128":
        return (lambda ev, imu: iu.encode_dvs128(ev)), iu.Dvs128Decoder()
    if model == "DVXplorer":
        return (lambda ev, imu: iu.encode_dvxplorer(ev, imu, width=w, height=h)), iu.DvxplorerDecoder(w, h)
    return (lambda ev, imu: iu.encode_davis(ev, imu, width=w, height=h)), iu.DavisDecoder(w, h)


@pytest.mark.parametrize("model", list(DEVICES))
@pytest.mark.parametrize("rel", RECORDINGS)
def test_decode_of_encode_is_identity(model, rel):
    rec = encoders.read(data_file(rel))
    w, h = DEVICES[model]
    if rec.width > w or rec.height > h:
        pytest.skip(f"{rel} ({rec.width}x{rec.height}) does not fit the {model}'s {w}x{h}")
    ev, imu = _rebased(rec)
    encode, dec = _codec(model, w, h)
    buf = encode(ev, imu)
    parts = [dec.decode(buf[i:i + 8191]) for i in range(0, len(buf), 8191)]   # torn words at every boundary
    out = np.concatenate([p[0] for p in parts])
    assert len(out) == len(ev) and np.array_equal(out, ev)
    assert dec.pending_bytes == 0 and set(dec.counts) <= {"timestamp_resets", "wraps", "big_wraps"}
    got_imu = np.concatenate([p[1] for p in parts])
    if model != "DVS128" and len(imu):
        a_lsb, g_lsb, _ = iu.imu_resolution("DVXplorer" if model == "DVXplorer" else "DAVIS")
        assert np.array_equal(got_imu["t"], imu["t"])
        for f, lsb in (("ax", a_lsb), ("ay", a_lsb), ("az", a_lsb), ("gx", g_lsb), ("gy", g_lsb), ("gz", g_lsb)):
            assert np.max(np.abs(got_imu[f] - imu[f])) <= lsb / 2 + 1e-6, f


def test_wrap_storm_across_two_to_the_31():
    """One wrap word per 32.768 ms across a 40-minute silence (past the 31-bit counter): exact times."""
    ev = make_events([5, 10, (1 << 31) + 400_000_000, (1 << 31) + 400_000_001], [1, 2, 3, 4], [0, 0, 0, 0],
                     [1, 0, 1, 0])
    buf = iu.encode_davis(ev, max_wrap_multiplier=1)
    assert len(buf) // 2 > 75_000   # the storm
    d = iu.DavisDecoder(346, 260)
    out, _, _ = d.decode(buf)
    assert np.array_equal(out, ev) and d.counts["big_wraps"] == 1
    d = iu.Dvs128Decoder()
    out, _, _ = d.decode(iu.encode_dvs128(ev))
    assert np.array_equal(out, ev) and d.counts["big_wraps"] == 1


def test_triggers_round_trip():
    ev = make_events([0, 100, 200], [1, 2, 3], [4, 5, 6], [1, 1, 0])
    tr = np.zeros(3, TRIGGER_DTYPE)
    tr["t"] = [50, 100, 150]
    tr["kind"] = [iu.K_IN_RISE, iu.K_IN_FALL, iu.K_GEN_RISE]
    for enc, dec in ((iu.encode_davis, iu.DavisDecoder(346, 260)), (iu.encode_dvxplorer, iu.DvxplorerDecoder())):
        out, _, got = dec.decode(enc(ev, empty_imu(0), tr))
        assert np.array_equal(out, ev)
        assert got["kind"].tolist() == [iu.K_RESET] + tr["kind"].tolist()
        assert got["t"].tolist() == [0, 50, 100, 150]
    with pytest.raises(ValueError, match="trigger kinds"):
        iu.encode_davis(ev, None, np.array([(10, 1, 0)], TRIGGER_DTYPE))


def test_encoders_refuse_bad_input():
    ev = make_events([0, 1], [400, 0], [0, 0], [1, 1])
    with pytest.raises(ValueError, match="inside"):
        iu.encode_davis(ev)
    with pytest.raises(ValueError, match="128"):
        iu.encode_dvs128(ev)
    with pytest.raises(ValueError, match="device time"):
        iu.encode_davis(make_events([1 << 50], [0], [0], [1]))


def test_random_bytes_never_crash_or_hang():
    rng = np.random.default_rng(0)
    for cls in (iu.Dvs128Decoder, iu.DavisDecoder, iu.DvxplorerDecoder):
        d = cls() if cls is not iu.DavisDecoder else cls(346, 260)
        for _ in range(20):
            ev, imu, tr = d.decode(rng.integers(0, 256, int(rng.integers(0, 5000)), np.uint8).tobytes())
            assert ev["x"].max(initial=0) < d.width and ev["y"].max(initial=0) < d.height
            assert np.all(np.diff(ev["t"]) >= 0)


# ------------------------------------------------------------------------------------- jAER / SPIF / faery
def test_jaer_records_round_trip_davis():
    rng = np.random.default_rng(1)
    ev = make_events(np.sort(rng.integers(0, 1 << 33, 1000)), rng.integers(0, 346, 1000),
                     rng.integers(0, 260, 1000), rng.integers(0, 2, 1000))
    buf = jaer.encode_records(jaer.encode_addresses(ev, jaer.DAVIS, 346, 260), ev["t"])
    d = jaer.RecordDecoder(jaer.DAVIS, 346, 260)
    out = np.concatenate([d.decode(buf[i:i + 800])[0] for i in range(0, len(buf), 800)])
    assert np.array_equal(out, ev)       # 32-bit timestamps unwrapped across buffers


def test_spif_words():
    ev = make_events([7, 7], [0, 32767], [32767, 1], [1, 0])
    w = spif.encode(ev)
    assert w.tolist() == [0x80000000 | (1 << 15) | 32767, 0x80000000 | (32767 << 16) | 1]
    out, flag_clear, tail = spif.decode(w.tobytes() + b"\x00", 99)
    assert out["x"].tolist() == [0, 32767] and out["y"].tolist() == [32767, 1] and out["p"].tolist() == [1, 0]
    assert (out["t"] == 99).all() and flag_clear == 0 and tail == 1


def test_faery_formats():
    ev = make_events([(1 << 32) - 5, (1 << 32) + 5], [1, 2], [3, 16383], [1, 0])
    for fmt in faery_udp.FORMATS:
        d = faery_udp.Decoder(fmt)
        a, _ = d.decode(faery_udp.encode(ev[:1], fmt))
        b, tail = d.decode(faery_udp.encode(ev[1:], fmt))
        assert np.array_equal(np.concatenate([a, b]), ev) and tail == 0
