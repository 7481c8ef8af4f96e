"""ROS bags, read through ``rosbags`` (PyPI): ROS 2 bags (a folder with ``metadata.yaml`` and its sqlite3
``.db3`` or ``.mcap`` files, or a bare ``.db3``) and ROS 1 ``.bag`` files (the Event Camera Dataset, MVSEC).

Topics: ``event_camera_msgs/msg/EventPacket`` (every encoding the MCAP reader decodes: mono, libcaer,
libcaer_cmp, evt3, with the same decoder) and ``dvs_msgs/msg/EventArray`` -> events; ``sensor_msgs/msg/Imu``
-> ``imu`` (m/s^2, rad/s -> g, deg/s); ``sensor_msgs/msg/Image`` (mono8 / mono16 / rgb8 / bgr8) -> frames
(``load_frames=False`` skips them). The event topic is the first one of an event type (``topic=`` picks
another), likewise ``imu_topic=`` / ``image_topic=``. rosbags finds the messages; their bytes are decoded
here: CDR by ``encoders/codecs/cdr.py``, ROS 1 ``dvs_msgs/EventArray`` by one numpy view of its 13-byte
events, IMU and image messages (few) by rosbags' own deserialisers. Geometry comes from the messages.

``rosbags`` is an optional dependency (``pip install rosbags``, in the ``dev`` and ``ros`` extras); without
it these files are refused with a line that says so.
"""
from __future__ import annotations

import os
import warnings

import numpy as np

from ..codecs import cdr
from ..errors import FormatError
from ..events import EVENT_DTYPE, concat_events
from ..recording import Frame, empty_imu
from . import register_reader
from .base import Reader
from .mcap_events import G, _Decoders, decode_packet

PACKET_TYPE = "event_camera_msgs/msg/EventPacket"
ARRAY_TYPE = "dvs_msgs/msg/EventArray"
IMU_TYPE = "sensor_msgs/msg/Imu"
IMAGE_TYPE = "sensor_msgs/msg/Image"
EVENT_TYPES = (PACKET_TYPE, ARRAY_TYPE)
SQLITE_MAGIC = b"SQLite format 3\x00"
ROS1_MAGIC = b"#ROSBAG V2.0"

# ROS 1 dvs_msgs/Event: uint16 x, uint16 y, time ts (uint32 sec, uint32 nsec), bool polarity
_ROS1_EVENT = np.dtype([("x", "<u2"), ("y", "<u2"), ("sec", "<u4"), ("nsec", "<u4"), ("p", "u1")])


def _rosbags():
    try:
        import rosbags  # noqa: F401
    except ImportError:
        raise FormatError("reading ROS bags needs the rosbags package (pip install rosbags)") from None


def decode_ros1_event_array(data) -> tuple[np.ndarray, int, int]:
    """(events, width, height) of one ROS 1 ``dvs_msgs/EventArray`` message."""
    mv = memoryview(data)
    n = len(mv)
    if n < 16:
        raise FormatError("ROS 1 EventArray shorter than its header")
    flen = int.from_bytes(mv[12:16], "little")
    p = 16 + flen
    if p + 12 > n:
        raise FormatError("ROS 1 EventArray header runs past the message")
    height = int.from_bytes(mv[p:p + 4], "little")
    width = int.from_bytes(mv[p + 4:p + 8], "little")
    count = int.from_bytes(mv[p + 8:p + 12], "little")
    p += 12
    if p + 13 * count > n:
        raise FormatError(f"ROS 1 EventArray of {count} events runs past the message")
    raw = np.frombuffer(mv, _ROS1_EVENT, count, p)
    ev = np.empty(count, EVENT_DTYPE)
    ev["t"] = raw["sec"].astype(np.int64) * 1_000_000 + raw["nsec"] // 1000
    ev["x"], ev["y"], ev["p"] = raw["x"], raw["y"], raw["p"] != 0
    return ev, width, height


class _RosBagReader(Reader):
    """The shared reading of both bag generations (subclasses say how to open the bag and decode)."""
    seekable = False
    ros1 = False

    def __init__(self, path, topic: str | None = None, imu_topic: str | None = None,
                 image_topic: str | None = None, load_frames: bool = True, **options):
        super().__init__(path, **options)
        _rosbags()
        self._want = (topic, imu_topic, image_topic)
        self._load_frames = bool(load_frames)
        try:
            self._bag = self._open_bag()
            self._bag.open()
        except FormatError:
            raise
        except Exception as e:  # noqa: BLE001 - rosbags raises its own types for damaged bags
            self.fail(f"not a readable ROS bag ({type(e).__name__}: {e})")
        try:
            self._pick_topics()
            self._probe()
        except BaseException:
            self._bag.close()
            raise

    def _pick_topics(self):
        conns = list(self._bag.connections)
        self.meta["ros_topics"] = {c.topic: c.msgtype for c in conns}
        topic, imu_topic, image_topic = self._want

        def first(types, want):
            for c in conns:
                if c.msgtype in types and (want is None or c.topic == want):
                    return c
            return None
        self._ev_conn = first(EVENT_TYPES, topic)
        if self._ev_conn is None:
            known = [t for t, m in self.meta["ros_topics"].items() if m in EVENT_TYPES]
            what = f"no event topic {topic!r} (event topics: {known})" if topic else \
                f"no event topic (expected {' or '.join(EVENT_TYPES)}; found {self.meta['ros_topics']})"
            self.fail(what)
        self._imu_conn = first((IMU_TYPE,), imu_topic)
        self._img_conn = first((IMAGE_TYPE,), image_topic) if self._load_frames else None
        self.meta["topic"] = self._ev_conn.topic
        self.meta["message_type"] = self._ev_conn.msgtype
        if self._imu_conn is not None:
            self.meta["imu_topic"] = self._imu_conn.topic
        if self._img_conn is not None:
            self.meta["image_topic"] = self._img_conn.topic

    def _probe(self):
        for conn, _, raw in self._bag.messages(connections=[self._ev_conn]):
            got = self._events(raw, _Decoders())
            if got is None:
                continue
            ev, (w, h, enc) = got
            self.width, self.height = (w or None), (h or None)
            if enc:
                self.meta["encoding"] = enc
            break
        self.skipped.clear()
        self.triggers = []

    def _events(self, raw, dec):
        try:
            if self._ev_conn.msgtype == ARRAY_TYPE:
                if self.ros1:
                    ev, w, h = decode_ros1_event_array(raw)
                else:
                    a = cdr.decode_event_array(raw)
                    ev, w, h = a.events, a.width, a.height
                return ev, (w, h, None)
            p = self._packet(raw)
        except FormatError as e:
            if not self.skipped["bad_message"]:
                warnings.warn(f"{self.path}: skipping undecodable {self._ev_conn.topic} message(s): {e}",
                              stacklevel=4)
            self.skipped["bad_message"] += 1
            return None
        ev, info = decode_packet(p, dec, self.skipped, self.triggers)
        if ev is None:
            if info == "bigendian_packet":
                self.skipped["bigendian_packet"] += 1
            return None
        return ev, info

    def _packet(self, raw):
        return cdr.decode_event_packet(raw)

    def blocks(self, start_us=None):
        self.skipped.clear()
        self.reset_extras()
        dec = _Decoders()
        conns = [c for c in (self._ev_conn, self._imu_conn, self._img_conn) if c is not None]
        parts, have = [], 0
        target = self.block_events // 16
        imu_rows = []
        for conn, _, raw in self._bag.messages(connections=conns):
            if conn is self._ev_conn or conn.id == self._ev_conn.id:
                got = self._events(raw, dec)
                if got is None or not len(got[0]):
                    continue
                ev = got[0]
                if not parts and len(ev) >= target:
                    yield ev
                    continue
                parts.append(ev)
                have += len(ev)
                if have >= target:
                    yield concat_events(parts)
                    parts, have = [], 0
            elif self._imu_conn is not None and conn.id == self._imu_conn.id:
                row = self._imu(raw)
                if row is None:
                    self.skipped["bad_imu_message"] += 1
                else:
                    imu_rows.append(row)
            else:
                fr = self._image(raw)
                if fr is None:
                    self.skipped["bad_image_message"] += 1
                else:
                    self.frames.append(fr)
        if parts:
            yield concat_events(parts)
        if imu_rows:
            a = empty_imu(len(imu_rows))
            v = np.array(imu_rows, np.float64)
            a["t"] = v[:, 0].astype(np.int64)
            for k, f in enumerate(("ax", "ay", "az")):
                a[f] = v[:, 1 + k] / G
            for k, f in enumerate(("gx", "gy", "gz")):
                a[f] = np.degrees(v[:, 4 + k])
            a["temp"] = np.nan
            self.imu.append(a)

    # IMU and image messages are few: rosbags deserialises them
    def _deserialize(self, raw, msgtype):
        if self.ros1:
            return self._store.deserialize_ros1(raw, msgtype)
        return self._store.deserialize_cdr(raw, msgtype)

    @property
    def _store(self):
        if getattr(self, "_ts", None) is None:
            from rosbags.typesys import Stores, get_typestore
            self._ts = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_HUMBLE)
        return self._ts

    def _imu(self, raw):
        try:
            m = self._deserialize(raw, IMU_TYPE)
        except Exception:  # noqa: BLE001 - a damaged message: counted
            return None
        st = m.header.stamp
        t = int(st.sec) * 1_000_000 + int(getattr(st, "nanosec", getattr(st, "nsec", 0))) // 1000
        a, g = m.linear_acceleration, m.angular_velocity
        return (t, a.x, a.y, a.z, g.x, g.y, g.z)

    def _image(self, raw):
        try:
            m = self._deserialize(raw, IMAGE_TYPE)
            h, w, enc = int(m.height), int(m.width), str(m.encoding)
            data = np.asarray(m.data, np.uint8)
            if enc in ("mono8", "8UC1"):
                img = data.reshape(h, int(m.step))[:, :w].copy()
            elif enc in ("mono16", "16UC1"):
                img = data.view("<u2" if not m.is_bigendian else ">u2").reshape(h, int(m.step) // 2)[:, :w]
                img = img.astype(np.uint16)
            elif enc in ("rgb8", "bgr8"):
                img = data.reshape(h, int(m.step))[:, :3 * w].reshape(h, w, 3)
                img = (img[:, :, ::-1] if enc == "rgb8" else img).copy()   # frames keep BGR (as AEDAT 4)
            else:
                self.skipped["image_encoding_" + enc] += 1
                return None
        except Exception:  # noqa: BLE001 - a damaged message: counted
            return None
        st = m.header.stamp
        t = int(st.sec) * 1_000_000 + int(getattr(st, "nanosec", getattr(st, "nsec", 0))) // 1000
        return Frame(t=t, image=img)

    def close(self):
        bag = getattr(self, "_bag", None)
        if bag is not None:
            try:
                bag.close()
            except Exception:  # noqa: BLE001
                pass


@register_reader
class Ros2BagReader(_RosBagReader):
    """A ROS 2 bag: its folder (``metadata.yaml`` beside the ``.db3`` / ``.mcap`` files) or a bare ``.db3``."""
    description = "a ROS 2 bag"
    magic = (SQLITE_MAGIC,)
    container_keys = frozenset({"ros_topics", "topic", "message_type", "imu_topic", "image_topic", "encoding"})
    name = "rosbag2"
    extensions = (".db3", "/")

    @classmethod
    def sniff(cls, head, path):
        if os.path.isdir(path):
            return os.path.exists(os.path.join(path, "metadata.yaml"))
        return cls.claims(head)

    def _open_bag(self):
        from rosbags.rosbag2 import Reader as Bag
        return Bag(self.path)


@register_reader
class Ros1BagReader(_RosBagReader):
    """A ROS 1 bag (``#ROSBAG V2.0``), e.g. the Event Camera Dataset's and MVSEC's."""
    description = "a ROS 1 bag"
    magic = (ROS1_MAGIC,)
    container_keys = Ros2BagReader.container_keys
    name = "rosbag1"
    extensions = (".bag",)
    ros1 = True

    def _open_bag(self):
        from rosbags.rosbag1 import Reader as Bag
        return Bag(self.path)

    def _packet(self, raw):
        return decode_ros1_event_packet(raw)


def decode_ros1_event_packet(data) -> cdr.EventPacket:
    """One ROS 1 ``event_camera_msgs/EventPacket`` (little-endian, unaligned: header, height, width, seq,
    time_base, encoding, is_bigendian, events)."""
    import struct
    mv = memoryview(data)
    try:
        seq, sec, nsec, flen = struct.unpack_from("<IIII", mv, 0)
        p = 16 + flen
        frame_id = bytes(mv[16:p]).decode("utf8", "replace")
        height, width, pseq, time_base, elen = struct.unpack_from("<IIQQI", mv, p)
        p += 28
        encoding = bytes(mv[p:p + elen]).decode("ascii")
        p += elen
        big = mv[p] != 0
        (n,) = struct.unpack_from("<I", mv, p + 1)
        p += 5
    except (struct.error, IndexError, UnicodeDecodeError) as e:
        raise FormatError(f"ROS 1 EventPacket header does not parse ({e})") from None
    if p + n > len(mv):
        raise FormatError(f"ROS 1 EventPacket of {n} bytes runs past the message")
    return cdr.EventPacket(cdr.Header(sec, nsec, frame_id), height, width, pseq, time_base, encoding, big,
                           np.frombuffer(mv, np.uint8, n, p))
