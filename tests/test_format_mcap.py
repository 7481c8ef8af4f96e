"""MCAP recordings: the ROS 2 bag in the shared data, the project's own writer, the packet encodings and
bad input. Expected values come from the shared data README, hand-built packets (built with ``struct``
from the encodings' definitions) and the ``mcap`` package's own reader."""
import struct
import warnings

import numpy as np
import pytest
from conftest import data_file
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import encoders as E
from encoders.codecs import cdr
from encoders.codecs import event_camera_codecs as ecc
from encoders.errors import FormatError, TruncatedFileError
from encoders.events import EVENT_DTYPE, make_events
from encoders.formats.mcap_events import McapReader

ROS_FILE = "ros/libcaer_cmp_events.mcap"


def _events(n, seed=0, t0=1_000_000, width=640, height=480, dt_max=5):
    rng = np.random.default_rng(seed)
    t = t0 + np.cumsum(rng.integers(0, dt_max, n))
    return make_events(t, rng.integers(0, width, n), rng.integers(0, height, n), rng.integers(0, 2, n))


# ------------------------------------------------------------------------------ the ROS 2 bag
def test_ros_bag_matches_readme_figures():
    rec = E.read(data_file(ROS_FILE))
    ev = rec.events
    assert len(ev) == 571_266
    assert int((ev["p"] == 0).sum()) == 360_223 and int((ev["p"] == 1).sum()) == 211_043
    assert int(ev["t"][0]) == 1_744_227_144_732_712
    assert (rec.width, rec.height) == (346, 260)  # DAVIS346, from the messages
    assert rec.meta["encoding"] == "libcaer_cmp" and rec.meta["topic"] == "/event_camera/events"
    assert "rosbag2" in rec.meta["mcap_metadata"]
    assert not rec.skipped
    assert E.is_time_ordered(ev) and int(ev["x"].max()) < 346 and int(ev["y"].max()) < 260


def test_ros_bag_seek_is_exact():
    p = data_file(ROS_FILE)
    full = E.read(p).events
    s = E.open(p)
    assert s.reader.seekable  # its events lie within ms of their log times
    for k in (0, 12_345, 300_000, len(full) - 1):
        t = int(full["t"][k])
        got = E.open(p, start_us=t).read().events
        want = full[np.searchsorted(full["t"], t, "left"):]
        np.testing.assert_array_equal(got, want)


def test_ros_bag_rewritten_reads_back_identically(tmp_path):
    rec = E.read(data_file(ROS_FILE))
    out = tmp_path / "copy.mcap"
    E.write(out, rec)
    back = E.read(out)
    np.testing.assert_array_equal(back.events, rec.events)
    assert (back.width, back.height) == (346, 260)
    assert back.meta["source_format"] == "mcap" and back.meta["source_path"] == "libcaer_cmp_events.mcap"


# ------------------------------------------------------------------------------ the writer's file
def test_written_file_structure_seen_by_the_mcap_package(tmp_path):
    from mcap.reader import make_reader
    ev = _events(50_000)
    p = tmp_path / "rec.mcap"
    E.write(p, E.Recording(events=ev, width=640, height=480, camera="synthetic", format="npy"),
            packet_events=10_000)
    with open(p, "rb") as f:
        r = make_reader(f)
        assert r.get_header().profile == "ros2"
        s = r.get_summary()
        assert s.statistics.message_count == 5 and s.chunk_indexes
        assert all(c.compression == "lz4" and c.message_index_offsets for c in s.chunk_indexes)
        (schema,) = s.schemas.values()
        assert schema.name == "event_camera_msgs/msg/EventPacket" and schema.encoding == "ros2msg"
        text = schema.data.decode()
        sep = "=" * 80
        assert f"{sep}\nMSG: std_msgs/Header\n" in text and f"{sep}\nMSG: builtin_interfaces/Time\n" in text
        assert "uint8[] events" in text and "std_msgs/Header header" in text
        (ch,) = s.channels.values()
        assert ch.message_encoding == "cdr"
        meta = {m.name: m.metadata for m in r.iter_metadata()}
        assert meta["mahowald"]["width"] == "640" and meta["mahowald"]["height"] == "480"
        assert meta["mahowald"]["camera"] == "synthetic" and meta["mahowald"]["source_format"] == "npy"
        # decode the mono packets by hand from the encoding's definition, without the project's reader
        got = []
        for _, _, m in r.iter_messages():
            d = m.data
            assert d[:4] == b"\x00\x01\x00\x00"  # CDR little endian
            sec, nsec, flen = struct.unpack_from("<iII", d, 4)
            o = 16 + flen
            o += (-(o - 4)) % 4
            height, width = struct.unpack_from("<II", d, o)
            o += 8
            o += (-(o - 4)) % 8
            seq, time_base = struct.unpack_from("<QQ", d, o)
            o += 16
            (elen,) = struct.unpack_from("<I", d, o)
            enc = d[o + 4:o + 4 + elen - 1].decode()
            o += 4 + elen + 1  # + is_bigendian
            o += (-(o - 4)) % 4
            (n,) = struct.unpack_from("<I", d, o)
            w = np.frombuffer(d, "<u8", count=n // 8, offset=o + 4)
            assert (enc, width, height) == ("mono", 640, 480)
            assert m.log_time == time_base and sec * 10**9 + nsec == time_base
            got.append(make_events((time_base + (w & 0xFFFFFFFF)) // 1000, (w >> 32) & 0xFFFF,
                                   (w >> 48) & 0x7FFF, w >> 63))
    np.testing.assert_array_equal(np.concatenate(got), ev)


@pytest.mark.parametrize("encoding", ["mono", "libcaer", "libcaer_cmp", "evt3"])
@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_round_trip_every_encoding(tmp_path, encoding, compression):
    ev = _events(30_000, width=346, height=260)
    p = tmp_path / f"{encoding}.mcap"
    E.write(p, ev, width=346, height=260, encoding=encoding, compression=compression, packet_us=7_000)
    rec = E.read(p)
    np.testing.assert_array_equal(rec.events, ev)
    assert (rec.width, rec.height) == (346, 260) and rec.meta["encoding"] == encoding and not rec.skipped


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(n=st.integers(1, 3000), seed=st.integers(0, 2**32 - 1), gap=st.sampled_from([1, 50, 10_000_000]),
       encoding=st.sampled_from(["mono", "libcaer", "libcaer_cmp", "evt3"]),
       packet=st.sampled_from([1, 7, 1000, 65536]), t0=st.sampled_from([0, 1_744_227_144_732_712]))
def test_round_trip_is_bit_exact(tmp_path, n, seed, gap, encoding, packet, t0):
    ev = _events(n, seed=seed, t0=t0, width=2048, height=2048, dt_max=gap)
    p = tmp_path / "rt.mcap"
    E.write(p, ev, encoding=encoding, packet_events=packet)
    np.testing.assert_array_equal(E.read(p).events, ev)


def test_own_file_seek_and_streaming(tmp_path):
    ev = _events(200_000)
    p = tmp_path / "s.mcap"
    E.write(p, ev, width=640, height=480, packet_events=4096, chunk_size=64 << 10)
    s = E.open(p)
    assert s.reader.seekable
    for t in (int(ev["t"][0]) - 5, int(ev["t"][77_777]), int(ev["t"][4096]), int(ev["t"][-1]) + 1):
        got = E.open(p, start_us=t).read().events
        np.testing.assert_array_equal(got, ev[np.searchsorted(ev["t"], t):])
    sizes = [len(c) for c in E.open(p, chunk_events=10_000)]
    assert sum(sizes) == len(ev) and max(sizes) == 10_000


def test_imu_round_trip_and_seek_past_appended_imu(tmp_path):
    from mcap.reader import make_reader

    from encoders.recording import empty_imu
    ev = make_events(np.arange(0, 2_000_000, 10) + 100, 1, 2, 1)
    imu = empty_imu(1000)
    imu["t"] = np.arange(1000) * 2000
    imu["az"] = 1.0
    imu["ax"] = np.arange(1000) / 1000
    imu["gx"] = 90.0
    p = tmp_path / "imu.mcap"
    E.write(p, E.Recording(events=ev, width=10, height=10, imu=imu), packet_events=5000, chunk_size=100_000)
    with open(p, "rb") as f:
        r = make_reader(f)
        topics = {c.topic: r.get_summary().schemas[c.schema_id].name for c in r.get_summary().channels.values()}
        assert topics["/imu"] == "sensor_msgs/msg/Imu"
        m = next(m for _, c, m in r.iter_messages(topics=["/imu"]))
        # after the header (stamp, "imu\0") and padding to 8: orientation, its covariance, then the gyro
        v = struct.unpack_from("<37d", m.data, 4 + 16)
        assert v[3] == 1.0 and v[4] == -1.0                                   # orientation unknown
        assert v[13] == pytest.approx(np.pi / 2) and v[27] == pytest.approx(9.80665)  # rad/s, m/s^2
    rec = E.read(p)
    np.testing.assert_array_equal(rec.events, ev)
    np.testing.assert_array_equal(rec.imu["t"], imu["t"])
    np.testing.assert_allclose(rec.imu["ax"], imu["ax"], atol=1e-6)
    np.testing.assert_allclose(rec.imu["az"], 1.0, atol=1e-6)
    np.testing.assert_allclose(rec.imu["gx"], 90.0, atol=1e-4)
    for t in (150_000, 1_950_100, 1_999_000):  # the IMU chunks come after the last event chunk
        np.testing.assert_array_equal(E.open(p, start_us=t).read().events, ev[np.searchsorted(ev["t"], t):])


def test_packets_by_time_slice(tmp_path):
    from mcap.reader import make_reader
    ev = make_events(np.arange(0, 100_000, 10) + 5, 1, 2, 1)  # 10,000 events over 0.1 s
    p = tmp_path / "slices.mcap"
    E.write(p, ev, width=4, height=4, packet_us=10_000)
    with open(p, "rb") as f:
        logs = [m.log_time for _, _, m in make_reader(f).iter_messages()]
    assert logs == [(5 + 10_000 * k) * 1000 for k in range(10)]


def test_negative_times_are_refused(tmp_path):
    with pytest.raises(ValueError, match=">= 0"):
        E.write(tmp_path / "neg.mcap", make_events([-1, 2], [0, 0], [0, 0], [0, 1]), width=1, height=1)


# ------------------------------------------------------------------------------ foreign message types
def _write_foreign(path, schema_name, messages, topic="/dvs/events"):
    from mcap.writer import Writer
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(schema_name, "ros2msg", b"")
        other = w.register_schema("sensor_msgs/msg/Imu", "ros2msg", b"")
        w.register_channel("/imu", "cdr", other)
        cid = w.register_channel(topic, "cdr", sid)
        for log_time, data in messages:
            w.add_message(cid, log_time=log_time, data=data, publish_time=log_time)
        w.finish()


def _dvs_array_by_hand(events, width=240, height=180):
    """dvs_msgs/msg/EventArray in CDR, laid out by hand: alignment counted from after the 4-byte header."""
    out = bytearray(b"\x00\x01\x00\x00")
    out += struct.pack("<iI", 5, 6) + struct.pack("<I", 4) + b"cam\x00"
    out += struct.pack("<III", height, width, len(events))
    for x, y, sec, nsec, p in events:
        if (len(out) - 4) % 2:
            out += b"\x00"
        out += struct.pack("<HH", x, y)
        while (len(out) - 4) % 4:
            out += b"\x00"
        out += struct.pack("<iI", sec, nsec) + bytes([p])
    return bytes(out)


def test_dvs_msgs_event_array(tmp_path):
    evs = [(1, 2, 10, 500, 1), (3, 4, 10, 999_999_999, 0), (239, 179, 11, 1000, 1)]
    p = tmp_path / "dvs.mcap"
    _write_foreign(p, "dvs_msgs/msg/EventArray", [(10_000_000_500, _dvs_array_by_hand(evs)),
                                                  (11_000_000_000, _dvs_array_by_hand(evs[2:]))])
    rec = E.read(p)
    assert rec.meta["topic"] == "/dvs/events" and (rec.width, rec.height) == (240, 180)
    np.testing.assert_array_equal(rec.events["t"], [10_000_000, 10_999_999, 11_000_001, 11_000_001])
    np.testing.assert_array_equal(rec.events["x"], [1, 3, 239, 239])
    np.testing.assert_array_equal(rec.events["p"], [1, 0, 1, 1])
    assert cdr.decode_event_array(cdr.encode_event_array(cdr.Header(5, 6, "cam"), 180, 240, rec.events)) \
        .events.tobytes() == rec.events.tobytes()


def test_topic_option(tmp_path):
    p = tmp_path / "dvs.mcap"
    _write_foreign(p, "dvs_msgs/msg/EventArray", [(1, _dvs_array_by_hand([(1, 1, 0, 1000, 1)]))])
    assert len(E.read(p, topic="/dvs/events")) == 1
    with pytest.raises(FormatError, match="no event topic"):
        E.open(p, topic="/imu")


def _packet_by_hand(encoding, payload, time_base, width=346, height=260):
    out = bytearray(b"\x00\x01\x00\x00") + struct.pack("<iI", 0, 0) + struct.pack("<I", 1) + b"\x00"
    while (len(out) - 4) % 4:
        out += b"\x00"
    out += struct.pack("<II", height, width)
    while (len(out) - 4) % 8:
        out += b"\x00"
    out += struct.pack("<QQ", 7, time_base)
    e = encoding.encode() + b"\x00"
    out += struct.pack("<I", len(e)) + e + b"\x00"
    while (len(out) - 4) % 4:
        out += b"\x00"
    return bytes(out + struct.pack("<I", len(payload)) + payload)


def test_libcaer_packets_by_hand():
    def pol(x, y, p, ts, valid=1):
        return struct.pack("<Ii", (x << 17) | (y << 2) | (p << 1) | valid, ts)
    payload = pol(5, 6, 1, 100) + pol(7, 8, 0, 2**31 - 1) + pol(9, 9, 1, 3) + pol(1, 1, 1, 5, valid=0)
    pk = cdr.decode_event_packet(_packet_by_hand("libcaer", payload, 2_000_000_000_500))
    assert (pk.encoding, pk.width, pk.height, pk.seq, pk.time_base) == ("libcaer", 346, 260, 7, 2_000_000_000_500)
    ev, invalid, tail = ecc.decode_libcaer(pk.events, pk.time_base)
    # ts in us on top of time_base (ns); the counter rolls over (2**31 us) between the 2nd and 3rd event
    np.testing.assert_array_equal(ev["t"], [2_000_000_100, 2_000_000_000 + 2**31 - 1, 2_000_000_000 + 2**31 + 3])
    np.testing.assert_array_equal(ev["x"], [5, 7, 9])
    np.testing.assert_array_equal(ev["p"], [1, 0, 1])
    assert invalid == 1 and tail == 0


def test_libcaer_cmp_words_by_hand():
    words = [0x0001,            # TIME_HIGH 1  -> 4096 us
             0x1002,            # TIME_LOW 2   -> 4098 us
             0x2000 | 17,       # ADDR_X 17
             0x3000 | 0x800 | 40,  # ADDR_Y 40, ON
             0x4000 | 100,      # VECT_BASE_Y 100, OFF
             0x5000 | 0b101,    # VECT_8: y 100 and 102
             0x5000 | 0b1,      # VECT_8 again: base moved to 108
             0x3000 | 300,      # y 300 is outside a 260-row sensor: dropped
             0xF123]            # unknown code
    buf = struct.pack(f"<{len(words)}H", *words)
    d = ecc.LibcaerCmpDecoder()
    ev, dropped, unknown, tail = d.decode(buf, 1_000_000, 346, 260)
    np.testing.assert_array_equal(ev["t"], [1000 + 4098] * 4)
    np.testing.assert_array_equal(ev["x"], [17] * 4)
    np.testing.assert_array_equal(ev["y"], [40, 100, 102, 108])
    np.testing.assert_array_equal(ev["p"], [1, 0, 0, 0])
    assert (dropped, unknown, tail) == (1, 1, 0)
    ev2, *_ = d.decode(struct.pack("<H", 0x3000 | 5), 0, 346, 260)  # x carries over to the next packet
    assert int(ev2["x"][0]) == 17 and int(ev2["t"][0]) == 0


def test_mono_by_hand():
    w = (123 | (10 << 32) | (20 << 48) | (1 << 63), 5000 | (1 << 32) | (2 << 48))
    ev, tail = ecc.decode_mono(struct.pack("<QQ", *w) + b"\x01", 1_000_000_000)
    np.testing.assert_array_equal(ev["t"], [1_000_000, 1_000_005])
    np.testing.assert_array_equal(ev["x"], [10, 1])
    np.testing.assert_array_equal(ev["y"], [20, 2])
    np.testing.assert_array_equal(ev["p"], [1, 0])
    assert tail == 1


# ------------------------------------------------------------------------------ bad input
def test_wrong_magic_and_short_file(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"\x89MCAQ0\r\n" + b"\x00" * 100)
    with pytest.raises(FormatError) as e:
        E.open(p)
    assert e.value.offset == 0 and str(p) in str(e.value)
    p.write_bytes(b"\x89MC")
    with pytest.raises(TruncatedFileError):
        E.open(p)


def test_truncated_file_keeps_what_is_there(tmp_path):
    ev = _events(100_000)
    p = tmp_path / "t.mcap"
    E.write(p, ev, width=640, height=480, packet_events=5000, chunk_size=100_000)
    data = p.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:len(data) * 6 // 10])
    with pytest.warns(UserWarning):
        s = E.open(cut)
        rec = s.read()
    assert not s.reader.seekable and rec.meta["mcap_index"] == "missing"
    assert 0 < len(rec) < len(ev) and rec.skipped["truncated_bytes"] > 0
    np.testing.assert_array_equal(rec.events, ev[:len(rec)])  # a prefix, nothing invented
    assert (rec.width, rec.height) == (640, 480)


# ------------------------------------------------------------------------------ recovery
def _chunk_indexes(p):
    from mcap.reader import make_reader
    with open(p, "rb") as f:
        return make_reader(f).get_summary().chunk_indexes


def test_chunks_close_by_size_and_time_and_the_mcap_package_reads_them(tmp_path):
    """Own recordings chunk by ~1 MiB or 1 s (whichever first): a cut or damaged file loses one chunk."""
    from mcap.reader import make_reader
    rng = np.random.default_rng(0)
    n = 400_000    # 8 s at 50 k ev/s: the time limit closes chunks of ~100 k events (0.8 MB in mono)
    t = 1_000_000 + np.cumsum(rng.integers(0, 40, n))
    ev = make_events(t, rng.integers(0, 640, n), rng.integers(0, 480, n), rng.integers(0, 2, n))
    p = tmp_path / "c.mcap"
    E.write(p, ev, width=640, height=480, packet_events=4096)
    cis = _chunk_indexes(p)
    assert len(cis) >= 8
    for ci in cis:
        assert ci.message_end_time - ci.message_start_time < 1_000_000_000          # 1 s of log time
        assert ci.uncompressed_size <= (1 << 20) + 4096 * 8 + 200                 # 1 MiB (+ one packet's slack)
    dense = make_events(np.arange(n) // 100 + 10, ev["x"], ev["y"], ev["p"])     # 4 ms: by size only
    E.write(tmp_path / "d.mcap", dense, width=640, height=480, packet_events=4096)
    assert max(ci.uncompressed_size for ci in _chunk_indexes(tmp_path / "d.mcap")) <= (1 << 20) + 200
    with open(p, "rb") as f:   # the official reader: every message, the right schema
        msgs = list(make_reader(f).iter_messages())
    assert sum(len(ecc.decode_mono(cdr.decode_event_packet(m.data).events, 0)[0]) for _, _, m in msgs) == n
    np.testing.assert_array_equal(E.read(p).events, ev)


_RECORDER = """
import sys, numpy as np, encoders as E
from encoders.formats.mcap_events import McapWriter
rng = np.random.default_rng(1)
w = McapWriter(sys.argv[1], 640, 480, packet_events=2000, chunk_size=64 << 10)
t = 0
for k in range(10_000):   # writes until killed
    n = 2000
    tt = t + np.cumsum(rng.integers(1, 5, n)); t = int(tt[-1])
    w.write_events(E.make_events(tt, rng.integers(0, 640, n), rng.integers(0, 480, n), rng.integers(0, 2, n)))
    if k == 40:
        print("ready", flush=True)
"""


def test_recording_killed_with_sigkill_keeps_every_complete_chunk(tmp_path):
    """A recorder killed mid-write (SIGKILL: no Python cleanup at all) leaves ``<name>.partial`` with no
    summary; every complete chunk reads back, and what comes back is exactly the recorder's events."""
    import os
    import signal
    import subprocess
    import sys
    out = tmp_path / "live.mcap"
    proc = subprocess.Popen([sys.executable, "-c", _RECORDER, str(out)], stdout=subprocess.PIPE, text=True,
                            env=dict(os.environ))
    try:
        assert proc.stdout.readline().strip() == "ready"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    part = tmp_path / "live.mcap.partial"
    assert part.exists() and not out.exists()
    size = part.stat().st_size
    with pytest.warns(UserWarning):
        rec = E.read(part)
    assert rec.meta["mcap_index"] == "missing" and len(rec) >= 40 * 2000 - 64_000 // 8
    # the same generator, replayed: the recovered events are a prefix of what was written, nothing invented
    rng = np.random.default_rng(1)
    t, want = 0, []
    while sum(len(w) for w in want) < len(rec):
        tt = t + np.cumsum(rng.integers(1, 5, 2000))
        t = int(tt[-1])
        want.append(E.make_events(tt, rng.integers(0, 640, 2000), rng.integers(0, 480, 2000),
                                  rng.integers(0, 2, 2000)))
    np.testing.assert_array_equal(rec.events, np.concatenate(want)[:len(rec)])
    assert len(rec) % 2000 == 0                                    # whole packets only
    assert rec.skipped.get("truncated_bytes", 0) < 64 << 10 and size > 0


def _no_summary(data: bytes) -> bytes:
    """The file up to its DataEnd record (as a recorder that died before finish() leaves it)."""
    from mcap.reader import make_reader
    import io
    summary = make_reader(io.BytesIO(data)).get_summary()
    last = max(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    return data[:last.chunk_start_offset + last.chunk_length + last.message_index_length]


def test_summaryless_file_with_a_corrupt_chunk_and_a_corrupt_length(tmp_path):
    ev = _events(60_000)
    p = tmp_path / "c.mcap"
    E.write(p, ev, width=640, height=480, packet_events=5000, chunk_size=100_000, compression="lz4")
    cis = sorted(_chunk_indexes(p), key=lambda c: c.chunk_start_offset)
    data = bytearray(_no_summary(p.read_bytes()))
    assert len(cis) == 6
    # chunk 1: its CRC made wrong (data intact) -> that chunk only is lost, counted
    at = cis[1].chunk_start_offset + 1 + 8 + 8 + 8 + 8
    data[at:at + 4] = struct.pack("<I", struct.unpack_from("<I", data, at)[0] ^ 1)
    # chunk 3: its record length made absurd -> the scan resynchronises at chunk 4
    at = cis[3].chunk_start_offset + 1
    data[at:at + 8] = struct.pack("<Q", 1 << 50)
    q = tmp_path / "d.mcap"
    q.write_bytes(bytes(data))
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        rec = E.read(q)
    assert any("resumed at the next chunk" in str(x.message) for x in w)
    assert rec.skipped["bad_chunk"] == 2 and rec.skipped["resync_bytes"] > 0
    keep = np.ones(len(ev), bool)   # six chunks of two 5000-event packets: chunk k holds events 10000 k ...
    for k in (1, 3):
        keep[10_000 * k:10_000 * (k + 1)] = False
    np.testing.assert_array_equal(rec.events, ev[keep])


def test_cut_summaryless_file_strict(tmp_path):
    ev = _events(30_000)
    p = tmp_path / "c.mcap"
    E.write(p, ev, width=640, height=480, packet_events=5000, chunk_size=50_000)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(p.read_bytes()[:p.stat().st_size // 2])
    with pytest.raises(TruncatedFileError):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            E.read(cut, strict=True)


def test_evt3_triggers_inside_mcap_messages_come_out(tmp_path):
    """EXT_TRIGGER words in EVT 3.0 payloads are triggers on the MCAP path too (as the RAW reader keeps them)."""
    words = np.array([0x8000 | 1, 0x6000 | 5, 0x0000 | 7, 0x2000 | 3,        # time 4101 us: event (3, 7)
                      0xA000 | (2 << 8) | 1,                                   # trigger channel 2, rising
                      0x6000 | 9, 0xA000 | (2 << 8) | 0, 0x2000 | 0x800 | 4], np.uint16)
    msg = _packet_by_hand("evt3", words.tobytes(), 0, width=640, height=480)
    p = tmp_path / "t.mcap"
    _write_foreign(p, "event_camera_msgs/msg/EventPacket", [(1, msg)], topic="/events")
    rec = E.read(p)
    assert rec.events["t"].tolist() == [4101, 4105] and rec.events["x"].tolist() == [3, 4]
    assert rec.triggers["t"].tolist() == [4101, 4105]
    assert rec.triggers["kind"].tolist() == [2, 2] and rec.triggers["value"].tolist() == [1, 0]


def test_corrupted_chunk_is_skipped_and_counted(tmp_path):
    from mcap.reader import make_reader
    ev = _events(60_000)
    p = tmp_path / "c.mcap"
    E.write(p, ev, width=640, height=480, packet_events=5000, chunk_size=100_000, compression="none")
    with open(p, "rb") as f:
        cis = make_reader(f).get_summary().chunk_indexes
    data = bytearray(p.read_bytes())
    victim = cis[1]
    mid = victim.chunk_start_offset + victim.chunk_length // 2
    data[mid:mid + 64] = bytes(range(64))
    p.write_bytes(bytes(data))
    with pytest.warns(UserWarning, match=f"chunk at byte {victim.chunk_start_offset}"):
        rec = E.read(p)
    assert rec.skipped["bad_chunk"] == 1 and 0 < len(rec) < len(ev)
    assert np.isin(rec.events["t"], ev["t"]).all()


@pytest.mark.parametrize("compression", ["lz4", "none"])
def test_chunk_crc_checked_by_default(tmp_path, compression):
    # the stored CRC of the second chunk is made wrong (its data stay intact): refused (skipped, counted) by
    # default; validate_crcs=None refuses it only where the chunk is uncompressed; False reads it
    from mcap.reader import make_reader
    ev = _events(60_000)
    p = tmp_path / "crc.mcap"
    E.write(p, ev, width=640, height=480, packet_events=5000, chunk_size=100_000, compression=compression)
    with open(p, "rb") as f:
        victim = make_reader(f).get_summary().chunk_indexes[1]
    data = bytearray(p.read_bytes())
    at = victim.chunk_start_offset + 1 + 8 + 8 + 8 + 8  # opcode, length, start/end time, uncompressed size
    data[at:at + 4] = struct.pack("<I", struct.unpack_from("<I", data, at)[0] ^ 1)
    p.write_bytes(bytes(data))
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        default, checked = E.read(p), E.read(p, validate_crcs=True)
        unchecked, framing_only = E.read(p, validate_crcs=False), E.read(p, validate_crcs=None)
    np.testing.assert_array_equal(unchecked.events, ev)
    assert checked.skipped["bad_chunk"] == 1 and 0 < len(checked) < len(ev)
    np.testing.assert_array_equal(default.events, checked.events)
    if compression == "none":
        assert framing_only.skipped["bad_chunk"] == 1 and len(framing_only) == len(checked)
    else:
        np.testing.assert_array_equal(framing_only.events, ev)


def test_garbage_messages_are_skipped(tmp_path):
    good = _packet_by_hand("mono", struct.pack("<Q", 5 | (1 << 32) | (2 << 48)), 10_000)
    msgs = [(1, good), (2, b"\x00\x01\x00\x00\xff\xff"), (3, b"garbage!"), (4, good[:-3]),
            (5, _packet_by_hand("zz_unknown", b"1234", 0)), (6, good)]
    p = tmp_path / "g.mcap"
    _write_foreign(p, "event_camera_msgs/msg/EventPacket", msgs, topic="/events")
    with pytest.warns(UserWarning, match="undecodable"):
        rec = E.read(p)
    assert len(rec) == 2 and rec.skipped["bad_message"] == 3 and rec.skipped["unsupported_encoding"] == 1


def test_non_mcap_extension_is_sniffed(tmp_path):
    p = tmp_path / "rec.unknownext"
    E.write(tmp_path / "a.mcap", _events(10), width=640, height=480)
    p.write_bytes((tmp_path / "a.mcap").read_bytes())
    assert E.open(p).format == "mcap"


# ------------------------------------------------------------------------------ fuzzing
@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=400))
def test_fuzz_cdr_decoders(data):
    for f in (cdr.decode_event_packet, cdr.decode_event_array):
        try:
            f(data)
        except FormatError:
            pass


@settings(max_examples=80, deadline=None)
@given(st.binary(min_size=4, max_size=3000), st.integers(0, 2**62 - 1), st.integers(0, 2048), st.integers(0, 2048))
def test_fuzz_packet_codecs(data, time_base, width, height):
    ev, _ = ecc.decode_mono(data, time_base)
    assert len(ev) == len(data) // 8
    ev, invalid, _ = ecc.decode_libcaer(data, time_base)
    assert len(ev) + invalid == len(data) // 8
    ev, dropped, unknown, _ = ecc.LibcaerCmpDecoder().decode(data, time_base, width, height)
    assert ev.dtype == EVENT_DTYPE and len(ev) <= 8 * (len(data) // 2)
    assert (ev["x"] < max(width, 1)).all() and (ev["y"] < max(height, 1)).all()


def test_time_base_out_of_range_is_a_format_error():
    for f in (lambda: ecc.decode_mono(b"\0" * 8, 2**63), lambda: ecc.decode_libcaer(b"\1" + b"\0" * 7, 2**62),
              lambda: ecc.LibcaerCmpDecoder().decode(b"\0\x30", 2**64 - 1, 10, 10)):
        with pytest.raises(FormatError, match="time_base"):
            f()


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_fuzz_mutated_real_message(data):
    with open(data_file(ROS_FILE), "rb") as f:
        from mcap.reader import make_reader
        msg = next(make_reader(f).iter_messages())[2].data
    b = bytearray(msg)
    for _ in range(data.draw(st.integers(1, 20))):
        b[data.draw(st.integers(0, len(b) - 1))] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(b)))
    try:
        pk = cdr.decode_event_packet(bytes(b[:cut]))
    except FormatError:
        return
    ev, *_ = ecc.LibcaerCmpDecoder().decode(pk.events, pk.time_base, min(pk.width, 4096), min(pk.height, 4096))
    assert ev.dtype == EVENT_DTYPE


def test_registered_for_the_extension(tmp_path):
    from encoders.formats import reader_for, writer_for
    p = tmp_path / "x.mcap"
    E.write(p, _events(5), width=640, height=480)
    assert reader_for(p) is McapReader and writer_for(p).name == "mcap"


@pytest.fixture(scope="module")
def small_mcap(tmp_path_factory):
    p = tmp_path_factory.mktemp("m") / "small.mcap"
    E.write(p, _events(3000, width=100, height=100), width=100, height=100, packet_events=500, chunk_size=2000,
            compression="none")
    return p.read_bytes()


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_fuzz_mutated_container(tmp_path, small_mcap, data):
    b = bytearray(small_mcap)
    for _ in range(data.draw(st.integers(1, 12))):
        b[data.draw(st.integers(0, len(b) - 1))] = data.draw(st.integers(0, 255))
    b = b[:data.draw(st.integers(0, len(b)))] if data.draw(st.booleans()) else b
    p = tmp_path / "fuzz.mcap"
    p.write_bytes(bytes(b))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            rec = E.read(p)
        except E.EventIOError:
            return
    assert rec.events.dtype == EVENT_DTYPE


def test_extra_event_topic_round_trips_beside_the_main_one(tmp_path):
    """A detector's output (e.g. corner events) can travel in the same file as its input."""
    from encoders.formats.mcap_events import McapWriter
    n = 5000
    ev = E.make_events(np.arange(n) * 10, np.arange(n) % 100, np.arange(n) % 80, np.arange(n) % 2)
    corners = ev[::7]
    p = tmp_path / "both.mcap"
    with McapWriter(p, 100, 80, packet_events=1000) as w:
        w.write_events(ev[:2500])
        w.write_events(corners[corners["t"] < 25_000], topic="/corners")
        w.write_events(ev[2500:])
        w.write_events(corners[corners["t"] >= 25_000], topic="/corners")
    assert np.array_equal(E.read(p).events, ev)
    assert np.array_equal(E.read(p, topic="/corners").events, corners)
    with pytest.raises(ValueError, match="self-contained"):
        with McapWriter(tmp_path / "x.mcap", 10, 10, encoding="evt3") as w:
            w.write_events(ev[:10], topic="/corners")
