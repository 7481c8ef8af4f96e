"""Prophesee RAW (EVT 2.0 / 2.1 / 3.0) and DAT: real recordings against the shared-data figures and peer
decodings, hand-built words of every type, round trips through the writers, bad input and fuzzing."""
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import data_file
from encoders.codecs import evt2, evt3
from encoders.errors import EventIOError, FormatError, TruncatedFileError
from encoders.events import EVENT_DTYPE, make_events
from encoders.formats import reader_for, writer_for
from encoders.formats.prophesee import DatReader, RawReader
from encoders.stream import EventStream

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def read(path, **kw):
    return EventStream(reader_for(path)(path, **kw)).read()


def payload(path):
    r = RawReader(path)
    with open(path, "rb") as f:
        f.seek(r.data_offset)
        return f.read()


def i64(a):
    return np.asarray(a).astype(np.int64)


# --- real recordings: figures from the shared-data README (expelliarmus 1.1.12) ---------------------------

@pytest.mark.parametrize("name, n, t0, t1, on, w, h", [
    ("evt3_small.raw", 5000, 5840504, None, 2894, 1280, 720),
    ("evt3_gen41.raw", 219596, 11718656, None, 115532, 1280, 720),
    ("evt2_gen3.raw", 539481, 1317888, 1367888, 367855, 640, 480),
    ("ncars_td.dat", 4407, 0, 99937, 1671, None, None),
])
def test_shared_recording_figures(name, n, t0, t1, on, w, h):
    rec = read(data_file("prophesee/" + name))
    ev = rec.events
    assert len(ev) == n
    assert int(ev["p"].sum()) == on
    assert int(ev["t"][0]) == t0
    if t1 is not None:
        assert int(ev["t"][-1]) == t1
    assert np.all(np.diff(ev["t"]) >= 0)
    assert not rec.skipped
    if w is not None:
        assert (rec.width, rec.height) == (w, h)
        assert ev["x"].max() < w and ev["y"].max() < h


def test_gen41_extremes_and_header_meta():
    rec = read(data_file("prophesee/evt3_gen41.raw"))
    assert int(rec.events["x"].max()) == 1279 and int(rec.events["y"].max()) == 719
    assert rec.meta["evt"] == "3.0" and rec.meta["plugin_name"] == "hal_plugin_gen41_evk3"
    assert rec.serial == "00000307" and rec.meta["system_ID"] == "48"
    assert len(rec.meta["header_lines"]) == 7


def test_dat_equals_reference_exactly():
    ev = read(data_file("prophesee/ncars_td.dat")).events
    ref = np.load(data_file("prophesee/ncars_td.reference.npy"))
    for f in "txyp":
        np.testing.assert_array_equal(i64(ev[f]), i64(ref[f]))


@pytest.mark.parametrize("name", ["evt3_small", "evt3_gen41"])
def test_evt3_equals_reference_xyp_and_t_modulo_peer_wrap(name):
    """x, y, p match expelliarmus' decoding exactly. Its times run ahead by 4096 us at every TIME_LOW wrap
    (it counts the wrap on top of the TIME_HIGH word that already carries it), so the difference must be a
    non-negative, non-decreasing multiple of 4096 that is 0 at the start."""
    ev = read(data_file(f"prophesee/{name}.raw")).events
    ref = np.load(data_file(f"prophesee/{name}.reference.npy"))
    assert len(ev) == len(ref)
    for f in "xyp":
        np.testing.assert_array_equal(i64(ev[f]), i64(ref[f]))
    d = i64(ref["t"]) - i64(ev["t"])
    assert d[0] == 0 and np.all(d % 4096 == 0) and np.all(np.diff(d) >= 0)
    # our times are continuous: no jump anywhere near a whole TIME_LOW period
    assert np.diff(ev["t"]).max() < 4096 // 2


@pytest.mark.parametrize("name", ["evt3_small", "evt3_gen41"])
def test_evt3_first_and_last_times_from_the_words(name):
    """Hand decoding: the first / last event's time is (TIME_HIGH << 12) | TIME_LOW of the last time words
    before that event's word (neither file is long enough to wrap)."""
    w = np.frombuffer(payload(data_file(f"prophesee/{name}.raw")), "<u2").astype(np.int64)
    typ = w >> 12
    ev_words = np.flatnonzero((typ == 2) | (((typ == 4) | (typ == 5)) & ((w & 0xFFF) != 0)))

    def time_at(k):
        hi = w[np.flatnonzero(typ[:k] == 8)[-1]] & 0xFFF
        lo = w[np.flatnonzero(typ[:k] == 6)[-1]] & 0xFFF
        return (hi << 12) | lo
    ev = read(data_file(f"prophesee/{name}.raw")).events
    assert int(ev["t"][0]) == time_at(ev_words[0]) and int(ev["t"][-1]) == time_at(ev_words[-1])


def test_split_buffers_decode_like_whole():
    raw = payload(data_file("prophesee/evt3_gen41.raw"))
    whole = evt3.decode(raw)
    dec = evt3.Evt3Decoder()
    rng = np.random.default_rng(0)
    cuts = np.sort(rng.integers(0, len(raw), 40))
    parts = [dec.decode(raw[a:b] if k % 2 else np.frombuffer(raw[a:b], np.uint8))   # bytes or uint8 arrays
             for k, (a, b) in enumerate(zip(np.r_[0, cuts], np.r_[cuts, len(raw)]))]
    assert dec.finish() == 0
    np.testing.assert_array_equal(np.concatenate(parts), whole)


# --- hand-built words of every type -------------------------------------------------------------------------

def words16(*w):
    return np.array(w, "<u2").tobytes()


def test_evt3_every_word_type():
    d = evt3.Evt3Decoder()
    buf = words16(
        0x2005,            # ADDR_X before any TIME_HIGH: no time yet, dropped
        0x8001,            # TIME_HIGH 1       -> time base 4096
        0x6010,            # TIME_LOW 16       -> 4112
        0x0007,            # ADDR_Y 7
        0x2805,            # ADDR_X x=5 p=1
        0x3064,            # VECT_BASE_X x=100 p=0
        0x4805,            # VECT_12 bits 0, 2, 11 -> 100, 102, 111; base 112
        0x5081,            # VECT_8 bits 0, 7 -> 112, 119; base 120
        0xA301,            # EXT_TRIGGER id 3 value 1
        0xE123, 0x7004, 0xF456,   # OTHERS, CONTINUED_4, CONTINUED_12: skipped
        0x1234, 0x9000,    # reserved types: invalid
        0x8FFF, 0x6FFF,    # TIME_HIGH 4095, TIME_LOW 4095 -> 2**24 - 1
        0x2001,            # x=1 p=0
        0x8000, 0x6000,    # TIME_HIGH back to 0: the 24-bit time base wrapped -> 2**24
        0x2002,
    )
    ev = d.decode(buf)
    expect = make_events([4112] * 6 + [2 ** 24 - 1, 2 ** 24], [5, 100, 102, 111, 112, 119, 1, 2], [7] * 8,
                         [1, 0, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(ev, expect)
    assert d.triggers[0].tolist() == [(4112, 3, 1)]
    assert d.skipped == {"evt3_before_time": 1, "evt3_others": 1, "evt3_continued": 2, "evt3_reserved": 2}


def test_evt3_out_of_sensor_events_are_counted():
    d = evt3.Evt3Decoder(width=10, height=10)
    ev = d.decode(words16(0x8000, 0x6000, 0x0003, 0x2009, 0x200A, 0x3008, 0x400F))
    assert ev["x"].tolist() == [9, 8, 9]
    assert d.skipped["evt3_out_of_bounds"] == 3


def test_evt2_every_word_type_and_wrap():
    def cd(p, tl, x, y):
        return (p << 28) | (tl << 22) | (x << 11) | y
    w = [cd(1, 0, 1, 1),                      # before TIME_HIGH: dropped
         0x80000002,                          # TIME_HIGH 2 -> 128 us
         cd(1, 5, 639, 479), cd(0, 63, 3, 4),
         0xA0000000 | (7 << 22) | (17 << 8) | 1,   # trigger at 135, id 17, value 1
         0xE0000000, 0xF0000000, 0x20000000,
         0x8FFFFFFF, cd(0, 1, 2, 2),          # 2**34 - 64 + 1
         0x80000000, cd(1, 0, 3, 3)]          # TIME_HIGH wrapped -> 2**34
    d = evt2.Evt2Decoder()
    ev = d.decode(np.array(w, "<u4").tobytes())
    np.testing.assert_array_equal(ev, make_events([133, 191, 2 ** 34 - 63, 2 ** 34], [639, 3, 2, 3],
                                                  [479, 4, 2, 3], [1, 0, 0, 1]))
    assert d.triggers[0].tolist() == [(135, 17, 1)]
    assert d.skipped == {"evt2_before_time": 1, "evt2_others": 1, "evt2_continued": 1, "evt2_reserved": 1}


@pytest.mark.parametrize("legacy", [False, True])
def test_evt21_vectorised_words(legacy):
    hi_cd = (0 << 28) | (9 << 22) | (64 << 11) | 10      # EVT_NEG, time low 9, x base 64, y 10
    words = [(0x80000001, 0), (hi_cd, 0x80000005), ((0xA << 28) | (2 << 22) | (4 << 8), 0), ((0xE << 28), 0)]
    pairs = [(hi, lo) if legacy else (lo, hi) for hi, lo in words]
    buf = np.array(pairs, "<u4").tobytes()
    d = evt2.Evt21Decoder(legacy=legacy)
    ev = d.decode(buf)
    np.testing.assert_array_equal(ev, make_events([73] * 3, [64, 66, 95], [10] * 3, [0] * 3))
    assert d.triggers[0].tolist() == [(66, 4, 0)]
    assert d.skipped == {"evt2_others": 1}


# --- round trips ---------------------------------------------------------------------------------------------

@st.composite
def event_arrays(draw, max_n=200):
    n = draw(st.integers(0, max_n))
    gaps = draw(st.lists(st.one_of(st.integers(0, 3), st.integers(0, 5000), st.integers(0, 40_000_000),
                                   st.just((1 << 24) - 1), st.just(1 << 24), st.just(3 << 24)),
                         min_size=n, max_size=n))
    t = np.cumsum(np.array(gaps, np.int64)) + draw(st.integers(0, 100_000_000))
    x = np.array(draw(st.lists(st.integers(0, 1279), min_size=n, max_size=n)), np.int64)
    y = np.array(draw(st.lists(st.integers(0, 719), min_size=n, max_size=n)), np.int64)
    p = np.array(draw(st.lists(st.integers(0, 1), min_size=n, max_size=n)), np.int64)
    if n and draw(st.booleans()):   # a dense row burst: vector words
        k = min(n, 40)
        t[:k] = t[0]
        y[:k] = y[0]
        p[:k] = p[0]
        x[:k] = np.sort(np.random.default_rng(n).choice(1280, k, replace=False))
    return make_events(t, x, y, p)


@FUZZ
@given(ev=event_arrays(), cut=st.integers(0, 200), evt=st.sampled_from(["3.0", "2.0", "2.1"]))
def test_raw_writer_round_trip(tmp_path_factory, ev, cut, evt):
    path = tmp_path_factory.mktemp("rt") / "x.raw"
    with writer_for(path)(path, 1280, 720, meta={"serial_number": "abc"}, evt=evt) as w:
        w.write_events(ev[:cut])
        w.write_events(ev[cut:])
    rec = read(path)
    np.testing.assert_array_equal(rec.events, ev)
    assert (rec.width, rec.height) == (1280, 720) and rec.serial == "abc"
    assert rec.meta["evt"] == evt and not rec.skipped


def test_evt3_wrap_many_times_and_long_gaps():
    t = np.array([0, 1, (1 << 24) - 1, 1 << 24, (1 << 24) + 4095, 5 * (1 << 24) + 7, 10 ** 10], np.int64)
    ev = make_events(t, np.arange(7), np.arange(7), np.arange(7) % 2)
    np.testing.assert_array_equal(evt3.decode(evt3.encode(ev)), ev)


def test_time_base_round_trip():
    """Words carry t - time_base; a decoder given the same base restores the absolute times."""
    base = 1_744_227_144_732_712
    ev = make_events(base + np.array([0, 5, 20_000_000]), [1, 2, 3], [4, 5, 6], [1, 0, 1])
    buf = evt3.encode(ev, time_base=base)
    np.testing.assert_array_equal(evt3.decode(buf)["t"], [0, 5, 20_000_000])
    d = evt3.Evt3Decoder(time_base=base)
    np.testing.assert_array_equal(d.decode(buf), ev)
    assert d.clock_us == base + 20_000_000
    with pytest.raises(ValueError):
        evt3.encode(ev, time_base=base + 1)


def test_encoder_refuses_what_it_cannot_hold():
    with pytest.raises(ValueError):
        evt3.encode(make_events([5, 4], [0, 0], [0, 0], [0, 0]))
    with pytest.raises(ValueError):
        evt3.encode(make_events([5], [2048], [0], [0]))
    with pytest.raises(ValueError):
        evt2.encode(make_events([-1], [0], [0], [0]))


def test_dat_writer_round_trip_and_seek(tmp_path):
    rng = np.random.default_rng(1)
    ev = make_events(np.sort(rng.integers(0, 2 ** 32, 5000)), rng.integers(0, 16384, 5000),
                     rng.integers(0, 16384, 5000), rng.integers(0, 2, 5000))
    path = tmp_path / "x.dat"
    with writer_for(path)(path, 16384, 16384) as w:
        w.write_events(ev[:100])
        w.write_events(ev[100:])
    rec = read(path)
    np.testing.assert_array_equal(rec.events, ev)
    assert (rec.width, rec.height) == (16384, 16384)
    t_mid = int(ev["t"][2500])
    rest = np.concatenate(list(EventStream(DatReader(path)).seek(t_mid)))
    assert int(rest["t"][0]) == t_mid and len(rest) == 5000 - np.searchsorted(ev["t"], t_mid)


def test_dat_version_1_layout(tmp_path):
    rec = np.array([(10, 5 | (7 << 9) | (1 << 17)), (20, 300 | (200 << 9))], [("t", "<u4"), ("d", "<u4")])
    path = tmp_path / "v1.dat"
    path.write_bytes(b"% Data file containing Event2D events.\n% Version 1\n" + bytes([0, 8]) + rec.tobytes())
    ev = read(path).events
    np.testing.assert_array_equal(ev, make_events([10, 20], [5, 300], [7, 200], [1, 0]))


# --- header variants and bad input ---------------------------------------------------------------------------

def test_header_format_line_geometry_and_end(tmp_path):
    body = evt3.encode(make_events([1, 2], [3, 4], [5, 6], [1, 0]))
    path = tmp_path / "f.raw"
    path.write_bytes(b"% camera_integrator_name Prophesee\n% format EVT3;height=480;width=640\n% end\n" + body)
    rec = read(path)
    assert (rec.width, rec.height) == (640, 480) and len(rec) == 2
    path.write_bytes(b"% evt 3.0\n% sensor_generation 4.2\n" + body)   # no % end, generation fallback
    rec = read(path)
    assert (rec.width, rec.height) == (1280, 720) and rec.events["t"].tolist() == [1, 2]
    path.write_bytes(b"% geometry 320x320\n% format EVT21;endianness=legacy\n% end\n")
    r = RawReader(path)
    assert (r.encoding, r.legacy, r.width) == ("2.1", True, 320)


@pytest.mark.parametrize("content, error", [
    (b"\x00\x80\x01\x60" * 4, FormatError),                 # no header
    (b"% evt 9.9\n% end\n\x00\x80", FormatError),            # unknown encoding
    (b"% date 2020\n% end\n\x00\x80", FormatError),          # no encoding named
    (b"% evt 3.0\n% serial_num", TruncatedFileError),       # file ends inside the header
    (b"% evt 3.0 " + b"x" * 5000, FormatError),              # runaway header line
])
def test_bad_raw_files(tmp_path, content, error):
    path = tmp_path / "bad.raw"
    path.write_bytes(content)
    with pytest.raises(error) as e:
        read(path)
    assert str(path) in str(e.value)


def test_odd_trailing_bytes_are_counted(tmp_path):
    path = tmp_path / "t.raw"
    body = evt3.encode(make_events([1, 2], [3, 4], [5, 6], [1, 0]))
    path.write_bytes(b"% evt 3.0\n% end\n" + body + b"\x01")
    rec = read(path)
    assert len(rec) == 2 and rec.skipped["truncated_bytes"] == 1
    path.write_bytes(b"% evt 2.1\n% end\n" + evt2.encode(rec.events, "2.1") + b"\x01\x02\x03")
    rec = read(path)
    assert len(rec) == 2 and rec.skipped["truncated_bytes"] == 3


@pytest.mark.parametrize("content, error", [
    (b"% Data file containing Event2D events.\n% Version 2\n", TruncatedFileError),
    (b"% Data file containing Event2D events.\n% Version 2\n\x00\x10" + b"\x00" * 16, FormatError),
    (b"% Data file containing Event2D events.\n% Version 2\n\x07\x08" + b"\x00" * 16, FormatError),
    (b"\x00\x08" + b"\x00" * 16, FormatError),
])
def test_bad_dat_files(tmp_path, content, error):
    path = tmp_path / "bad.dat"
    path.write_bytes(content)
    with pytest.raises(error):
        read(path)


def test_dat_partial_last_record_is_counted(tmp_path):
    path = tmp_path / "p.dat"
    src = data_file("prophesee/ncars_td.dat").read_bytes()
    path.write_bytes(src + b"\x01\x02\x03")
    rec = read(path)
    assert len(rec) == 4407 and rec.skipped["truncated_bytes"] == 3


# --- fuzzing: any bytes decode (within the sensor) or raise an encoders.errors exception ---------------------

def _check_fuzzed(path, w=None, h=None):
    try:
        rec = EventStream(reader_for(path)(path), on_disorder="keep").read()
    except EventIOError:
        return
    ev = rec.events
    assert ev.dtype == EVENT_DTYPE
    if len(ev) and w:
        assert int(ev["x"].max()) < w and int(ev["y"].max()) < h


@FUZZ
@given(data=st.binary(max_size=3000), evt=st.sampled_from([b"3.0", b"2.0", b"2.1"]))
def test_fuzz_random_payload(tmp_path_factory, data, evt):
    path = tmp_path_factory.mktemp("fz") / "r.raw"
    path.write_bytes(b"% evt " + evt + b"\n% geometry 640x480\n% end\n" + data)
    _check_fuzzed(path, 640, 480)
    for enc, dec in ((b"3.0", evt3.Evt3Decoder), (b"2.0", evt2.Evt2Decoder), (b"2.1", evt2.Evt21Decoder)):
        if enc == evt:
            d = dec(640, 480)
            d.decode(data)
            d.finish()


@FUZZ
@given(data=st.binary(max_size=2000))
def test_fuzz_random_whole_files(tmp_path_factory, data):
    d = tmp_path_factory.mktemp("fw")
    for name in ("a.raw", "a.dat"):
        (d / name).write_bytes(data)
        _check_fuzzed(d / name)
        (d / name).write_bytes(b"% " + data)
        _check_fuzzed(d / name)


@FUZZ
@given(seed=st.integers(0, 2 ** 32 - 1), n=st.integers(1, 60),
       name=st.sampled_from(["evt3_small.raw", "evt2_gen3.raw", "ncars_td.dat"]))
def test_fuzz_mutated_real_files(tmp_path_factory, seed, n, name):
    src = bytearray(data_file("prophesee/" + name).read_bytes()[:40000])
    rng = np.random.default_rng(seed)
    pos = rng.integers(0, len(src), n)
    src_arr = np.frombuffer(src, np.uint8).copy()
    src_arr[pos] = rng.integers(0, 256, n)
    path = tmp_path_factory.mktemp("fm") / name
    path.write_bytes(src_arr.tobytes())
    _check_fuzzed(path)


# --- peers ---------------------------------------------------------------------------------------------------

@pytest.mark.peers
@pytest.mark.parametrize("name, encoding", [("evt2_gen3.raw", "evt2"), ("evt3_small.raw", "evt3"),
                                            ("evt3_gen41.raw", "evt3"), ("ncars_td.dat", "dat")])
def test_against_expelliarmus(name, encoding):
    expelliarmus = pytest.importorskip("expelliarmus")
    path = data_file("prophesee/" + name)
    ref = expelliarmus.Wizard(encoding=encoding).read(str(path))
    ev = read(path).events
    assert len(ev) == len(ref)
    for f in "xyp":
        np.testing.assert_array_equal(i64(ev[f]), i64(ref[f]))
    if encoding != "evt3":   # expelliarmus' EVT3 times: see test_evt3_equals_reference_xyp_and_t_modulo_peer_wrap
        np.testing.assert_array_equal(i64(ev["t"]), i64(ref["t"]))


@pytest.mark.peers
@pytest.mark.parametrize("name", ["evt2_gen3.raw", "evt3_small.raw", "evt3_gen41.raw"])
def test_against_faery(name):
    """faery (Rust) decodes the same x, y, p; its times agree except that it never lets a TIME_LOW step
    backwards (evt3_gen41 has one 811 -> 800 step), so it may run up to 11 us ahead, never behind."""
    faery = pytest.importorskip("faery")
    path = data_file("prophesee/" + name)
    ref = np.concatenate(list(faery.events_stream_from_file(str(path))))
    ev = read(path).events
    assert len(ev) == len(ref)
    np.testing.assert_array_equal(i64(ev["x"]), i64(ref["x"]))
    np.testing.assert_array_equal(i64(ev["y"]), i64(ref["y"]))
    np.testing.assert_array_equal(i64(ev["p"]), i64(ref["on"]))
    d = i64(ref["t"]) - i64(ev["t"])
    if name == "evt3_gen41.raw":
        assert d.min() == 0 and d.max() <= 11
    else:
        assert not d.any()
