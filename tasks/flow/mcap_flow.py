"""Per-event flow in MCAP, beside the events: ``sensor_msgs/msg/PointCloud2`` messages (a standard ROS 2
type that ROS 2 tools, Foxglove and rosbags read), one per event packet, one point per event in the
events' order, with the fields

    t_us (FLOAT64, event time in us), x, y (UINT16), p (UINT8), vx, vy (FLOAT32 px/s, NaN: no flow),
    lifetime (FLOAT32 s, 0: none)

on topic ``/flow/<method>``; the events themselves go on ``/event_camera/events`` (``McapWriter``).
"""
from __future__ import annotations

import numpy as np

from encoders.codecs import cdr
from encoders.formats.mcap_events import McapWriter

from .base import FLOW_DTYPE

POINTCLOUD2_TYPE = "sensor_msgs/msg/PointCloud2"
_SEP = "=" * 80 + "\n"
POINTCLOUD2_MSG = (
    "std_msgs/Header header\n"
    "uint32 height\n"
    "uint32 width\n"
    "PointField[] fields\n"
    "bool is_bigendian\n"
    "uint32 point_step\n"
    "uint32 row_step\n"
    "uint8[] data\n"
    "bool is_dense\n"
    + _SEP + "MSG: std_msgs/Header\n"
    "builtin_interfaces/Time stamp\n"
    "string frame_id\n"
    + _SEP + "MSG: builtin_interfaces/Time\n"
    "int32 sec\n"
    "uint32 nanosec\n"
    + _SEP + "MSG: sensor_msgs/PointField\n"
    "uint8 INT8    = 1\n"
    "uint8 UINT8   = 2\n"
    "uint8 INT16   = 3\n"
    "uint8 UINT16  = 4\n"
    "uint8 INT32   = 5\n"
    "uint8 UINT32  = 6\n"
    "uint8 FLOAT32 = 7\n"
    "uint8 FLOAT64 = 8\n"
    "string name\n"
    "uint32 offset\n"
    "uint8  datatype\n"
    "uint32 count\n")

#: the point layout (little endian) and its PointField datatypes
POINT_DTYPE = np.dtype({"names": ["t_us", "x", "y", "p", "vx", "vy", "lifetime"],
                        "formats": ["<f8", "<u2", "<u2", "u1", "<f4", "<f4", "<f4"],
                        "offsets": [0, 8, 10, 12, 16, 20, 24], "itemsize": 28})
_DATATYPE = {"<f8": 8, "<u2": 4, "u1": 2, "|u1": 2, "<f4": 7}


def encode_pointcloud2(points: np.ndarray, t0_us: int, frame_id: str = "camera") -> bytes:
    """CDR bytes of a PointCloud2 (height 1) holding ``points`` (``POINT_DTYPE``), stamped at ``t0_us``."""
    b = cdr._Builder()
    cdr._write_header(b, cdr.Header(int(t0_us) // 1_000_000, (int(t0_us) % 1_000_000) * 1000, frame_id))
    b.prim("I", 4, 1)
    b.prim("I", 4, len(points))
    names = POINT_DTYPE.names
    b.prim("I", 4, len(names))
    for name in names:
        fmt, off = POINT_DTYPE.fields[name]
        b.string(name)
        b.prim("I", 4, off)
        b.prim("B", 1, _DATATYPE[fmt.str])
        b.prim("I", 4, 1)
    b.prim("?", 1, False)
    b.prim("I", 4, POINT_DTYPE.itemsize)
    b.prim("I", 4, POINT_DTYPE.itemsize * len(points))
    raw = np.ascontiguousarray(points, POINT_DTYPE).tobytes()
    b.prim("I", 4, len(raw))
    b.out += raw
    b.prim("?", 1, True)
    return bytes(b.out)


def decode_pointcloud2(data) -> np.ndarray:
    """``POINT_DTYPE`` points of a PointCloud2 written by ``encode_pointcloud2`` (field layout checked)."""
    c = cdr._Cursor(data)
    cdr._read_header(c)
    height, width = c.u32("height"), c.u32("width")
    fields = []
    for _ in range(c.u32("fields")):
        fields.append((c.string("field.name"), c.u32("field.offset"), c.prim("B", 1, "field.datatype"),
                       c.u32("field.count")))
    c.prim("?", 1, "is_bigendian")
    step = c.u32("point_step")
    c.u32("row_step")
    n = c.u32("data")
    expect = [(nm, POINT_DTYPE.fields[nm][1], _DATATYPE[POINT_DTYPE.fields[nm][0].str], 1) for nm in POINT_DTYPE.names]
    if fields != expect or step != POINT_DTYPE.itemsize or n != step * height * width:
        from encoders.errors import FormatError
        raise FormatError(f"not a flow point cloud (fields {fields}, point_step {step})", None, c.pos)
    c.need(n, "data")
    out = np.frombuffer(bytes(c.buf[c.pos:c.pos + n]), POINT_DTYPE).copy()
    return out


def flow_points(events, flow) -> np.ndarray:
    pts = np.empty(len(events), POINT_DTYPE)
    pts["t_us"] = events["t"]
    pts["x"], pts["y"], pts["p"] = events["x"], events["y"], events["p"]
    pts["vx"], pts["vy"], pts["lifetime"] = flow["vx"], flow["vy"], flow["lifetime"]
    return pts


class FlowMcapWriter:
    """An MCAP with the events on ``/event_camera/events`` and each method's flow on ``/flow/<method>``:
    ``write(events, {method: flow rows})`` per chunk (time order), then ``close()``."""

    def __init__(self, path, width: int, height: int, meta=None, packet_events: int = 65536):
        self.packet_events = int(packet_events)
        self._w = McapWriter(path, width, height, meta=meta, packet_events=packet_events)
        self._ch: dict = {}
        self._seq: dict = {}
        self.path = self._w.path

    def write(self, events, flows: dict):
        self._w.write_events(events)
        for name, fl in flows.items():
            if len(fl) != len(events):
                raise ValueError(f"{name}: {len(fl)} flow rows for {len(events)} events")
            if name not in self._ch:
                self._ch[name] = self._w.add_channel(f"/flow/{name}", POINTCLOUD2_TYPE, POINTCLOUD2_MSG)
                self._seq[name] = 0
            for a in range(0, len(events), self.packet_events):
                e = events[a:a + self.packet_events]
                self._w.write_message(self._ch[name], int(e["t"][0]),
                                      encode_pointcloud2(flow_points(e, fl[a:a + self.packet_events]), int(e["t"][0])),
                                      self._seq[name])
                self._seq[name] += 1

    def close(self):
        """Finish the file (it appears under its name only now)."""
        self._w.close()

    def abort(self):
        """Give up: remove the partial file, leave nothing under the target name."""
        self._w.abort()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()


def read_flow(path, topic: str) -> tuple[np.ndarray, np.ndarray]:
    """(events, ``FLOW_DTYPE`` rows) of a flow topic written by ``FlowMcapWriter``."""
    from mcap.reader import make_reader

    from encoders.events import make_events
    parts = []
    with open(path, "rb") as f:
        for _, channel, msg in make_reader(f).iter_messages(topics=[topic]):
            parts.append(decode_pointcloud2(msg.data))
    if not parts:
        raise ValueError(f"{path}: no messages on {topic!r}")
    pts = np.concatenate(parts)
    ev = make_events(pts["t_us"].astype(np.int64), pts["x"], pts["y"], pts["p"])
    fl = np.empty(len(pts), FLOW_DTYPE)
    fl["vx"], fl["vy"], fl["lifetime"], fl["cuts"] = pts["vx"], pts["vy"], pts["lifetime"], -1
    return ev, fl
