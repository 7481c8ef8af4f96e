"""ROS bags through rosbags: ROS 2 (sqlite3 .db3, MCAP-backed folders, bare .db3) and ROS 1 .bag.

The bags are written by rosbags' own writers and serialisers (an independent implementation of CDR and of
the ROS 1 wire format) from known event arrays; what our readers decode is compared with those arrays and
with rosbags' own deserialisation of the same messages."""
import numpy as np
import pytest

import encoders as E
from encoders.codecs import event_camera_codecs as ecc

rosbags = pytest.importorskip("rosbags")
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402

PKT = ("std_msgs/Header header\nuint32 height\nuint32 width\nuint64 seq\nuint64 time_base\nstring encoding\n"
       "bool is_bigendian\nuint8[] events\n")
EVT2 = "uint16 x\nuint16 y\nbuiltin_interfaces/Time ts\nbool polarity\n"
EVT1 = "uint16 x\nuint16 y\ntime ts\nbool polarity\n"
ARR = "std_msgs/Header header\nuint32 height\nuint32 width\ndvs_msgs/Event[] events\n"
PT, AT, IT, GT = ("event_camera_msgs/msg/EventPacket", "dvs_msgs/msg/EventArray", "sensor_msgs/msg/Imu",
                  "sensor_msgs/msg/Image")


def _store(ros1):
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    types = {}
    types.update(get_types_from_msg(PKT, PT))
    types.update(get_types_from_msg(EVT1 if ros1 else EVT2, "dvs_msgs/msg/Event"))
    types.update(get_types_from_msg(ARR, AT))
    ts.register(types)
    return ts


def _events(n, seed=0, t0=1_700_000_000_000_000):
    rng = np.random.default_rng(seed)
    t = t0 + np.cumsum(rng.integers(0, 30, n))
    return E.make_events(t, rng.integers(0, 346, n), rng.integers(0, 260, n), rng.integers(0, 2, n))


def _header(ts, t_us, ros1):
    Header, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    stamp = Time(sec=int(t_us // 1_000_000), nanosec=int(t_us % 1_000_000) * 1000)
    return Header(seq=0, stamp=stamp, frame_id="cam") if ros1 else Header(stamp=stamp, frame_id="cam")


def _array_msg(ts, ev, ros1):
    Ev, Arr, Time = ts.types["dvs_msgs/msg/Event"], ts.types[AT], ts.types["builtin_interfaces/msg/Time"]
    evs = [Ev(x=int(e["x"]), y=int(e["y"]), ts=Time(sec=int(e["t"] // 1_000_000), nanosec=int(e["t"] % 1_000_000) * 1000),
              polarity=bool(e["p"])) for e in ev]
    return Arr(header=_header(ts, int(ev["t"][0]), ros1), height=260, width=346, events=evs)


def _packet_msg(ts, ev, ros1, k):
    tb, payload = ecc.encode_mono(ev)
    return ts.types[PT](header=_header(ts, int(ev["t"][0]), ros1), height=260, width=346, seq=k, time_base=tb,
                        encoding="mono", is_bigendian=False, events=np.frombuffer(payload, np.uint8))


def _imu_msg(ts, t_us, ros1, a, g):
    T = ts.types
    V, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    z = np.zeros(9)
    return T[IT](header=_header(ts, t_us, ros1), orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=z,
                 angular_velocity=V(x=g[0], y=g[1], z=g[2]), angular_velocity_covariance=z,
                 linear_acceleration=V(x=a[0], y=a[1], z=a[2]), linear_acceleration_covariance=z)


def _image_msg(ts, t_us, ros1, img):
    return ts.types[GT](header=_header(ts, t_us, ros1), height=img.shape[0], width=img.shape[1], encoding="mono8",
                        is_bigendian=0, step=img.shape[1], data=img.ravel())


def _write(path, kind, ev, ros1, storage=None, per=500):
    ts = _store(ros1)
    if ros1:
        from rosbags.rosbag1 import Writer
        w = Writer(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer
        w = Writer(path, version=8, storage_plugin=storage or StoragePlugin.SQLITE3)
    serialize = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    imu_rows, frames = [], []
    with w:
        c_ev = w.add_connection("/dvs/events", kind, typestore=ts)
        c_imu = w.add_connection("/dvs/imu", IT, typestore=ts)
        c_img = w.add_connection("/dvs/image_raw", GT, typestore=ts)
        for k in range(0, len(ev), per):
            part = ev[k:k + per]
            t0 = int(part["t"][0])
            msg = _array_msg(ts, part, ros1) if kind == AT else _packet_msg(ts, part, ros1, k // per)
            w.write(c_ev, t0 * 1000 + 5000, serialize(msg, kind))
            a, g = (0.1 * k, 9.81, -0.5), (0.01, -0.02 * k / len(ev), 0.3)
            w.write(c_imu, t0 * 1000 + 6000, serialize(_imu_msg(ts, t0, ros1, a, g), IT))
            imu_rows.append((t0, a, g))
            if k % (4 * per) == 0:
                img = (np.arange(260 * 346) % 251).astype(np.uint8).reshape(260, 346) ^ (k & 0xFF)
                w.write(c_img, t0 * 1000 + 7000, serialize(_image_msg(ts, t0, ros1, img), GT))
                frames.append((t0, img))
    return imu_rows, frames


def _check(rec, ev, imu_rows, frames, topic="/dvs/events"):
    np.testing.assert_array_equal(rec.events, ev)
    assert (rec.width, rec.height) == (346, 260) and rec.meta["topic"] == topic and not rec.skipped
    assert rec.imu["t"].tolist() == [r[0] for r in imu_rows]
    np.testing.assert_allclose(rec.imu["ax"], [r[1][0] / 9.80665 for r in imu_rows], rtol=1e-6)
    np.testing.assert_allclose(rec.imu["gz"], np.degrees([r[2][2] for r in imu_rows]), rtol=1e-6)
    assert [f.t for f in rec.frames] == [t for t, _ in frames]
    for f, (_, img) in zip(rec.frames, frames):
        np.testing.assert_array_equal(f.image, img)


@pytest.mark.parametrize("kind", [PT, AT])
def test_ros2_sqlite_bag_folder_and_bare_db3(tmp_path, kind):
    ev = _events(3000)
    bag = tmp_path / "bag"
    imu, frames = _write(bag, kind, ev, ros1=False)
    rec = E.read(bag)
    assert rec.format == "rosbag2"
    _check(rec, ev, imu, frames)
    db3 = next(bag.glob("*.db3"))
    _check(E.read(db3), ev, imu, frames)                   # the .db3 alone (no metadata.yaml needed)


def test_ros2_mcap_backed_bag_folder(tmp_path):
    from rosbags.rosbag2 import StoragePlugin
    ev = _events(2000, seed=2)
    bag = tmp_path / "mbag"
    imu, frames = _write(bag, PT, ev, ros1=False, storage=StoragePlugin.MCAP)
    rec = E.read(bag)
    _check(rec, ev, imu, frames)
    assert rec.meta["encoding"] == "mono"


@pytest.mark.parametrize("kind", [AT, PT])
def test_ros1_bag(tmp_path, kind):
    """The Event Camera Dataset / MVSEC layout: dvs_msgs/EventArray, sensor_msgs/Imu and Image in a ROS 1 bag."""
    ev = _events(2500, seed=1)
    p = tmp_path / "x.bag"
    imu, frames = _write(p, kind, ev, ros1=True)
    rec = E.read(p)
    assert rec.format == "rosbag1"
    _check(rec, ev, imu, frames)


def test_ros1_event_arrays_agree_with_rosbags_deserialiser(tmp_path):
    from rosbags.rosbag1 import Reader
    ev = _events(1200, seed=5)
    p = tmp_path / "y.bag"
    _write(p, AT, ev, ros1=True, per=300)
    ts = _store(True)
    ref = []
    with Reader(p) as r:
        for conn, _, raw in r.messages():
            if conn.msgtype == AT:
                m = ts.deserialize_ros1(raw, AT)
                ref += [(e.ts.sec * 1_000_000 + e.ts.nanosec // 1000, e.x, e.y, int(e.polarity)) for e in m.events]
    got = E.read(p).events
    assert [tuple(int(v) for v in r) for r in got.tolist()] == ref


def test_bag_without_event_topic_is_refused(tmp_path):
    from rosbags.rosbag1 import Writer
    ts = _store(True)
    p = tmp_path / "imu_only.bag"
    with Writer(p) as w:
        c = w.add_connection("/imu", IT, typestore=ts)
        w.write(c, 1000, ts.serialize_ros1(_imu_msg(ts, 1, True, (0, 0, 1), (0, 0, 0)), IT))
    with pytest.raises(E.FormatError, match="no event topic"):
        E.read(p)
