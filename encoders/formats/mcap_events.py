"""MCAP recordings (ROS 2 profile) of event-camera messages: the reader for ROS bags and the project's
own recording format.

Read: ``event_camera_msgs/msg/EventPacket`` (encodings ``mono``, ``libcaer``, ``libcaer_cmp``, ``evt3``;
see ``encoders/codecs/event_camera_codecs.py``) and ``dvs_msgs/msg/EventArray``, both CDR. The event topic
is the first channel (by id) carrying one of these types, or ``topic=``; IMU samples come from the first
``sensor_msgs/msg/Imu`` channel (or ``imu_topic=``), converted from m/s^2 and rad/s to g and deg/s. The
MCAP summary is read with the ``mcap`` package; chunks and messages are parsed here (without the package's
per-record copies) and decoded with ``encoders/codecs/cdr.py``.

Time: packets give nanoseconds; the record keeps microseconds (``t = t_ns // 1000``). Seeking uses the
chunk index by *log time*: in the project's own files the log time of a message is the time of its first
event, so a seek is exact; in foreign files the log time is when the message was recorded, usually a few
ms after its events. The reader seeks there only when the first message's events lie within 1 s of its log
time, starts one message early (the last one logged at or before the target; the first chunk is found by
chunk *end* times, which out-of-order messages in a chunk cannot distort) and lets the stream trim;
otherwise (and for ``evt3``, whose decoder state spans messages) it is not seekable and scans.

Write: the project's recording format: chunked by size and time (a chunk closes before it would pass
``chunk_size``, default 1 MiB, or span ``chunk_us``, default 1 s, so that a cut or damaged file loses at
most one chunk; each finished chunk goes straight to the OS, so a killed recorder leaves every complete
chunk readable), compressed (``lz4`` default:
it decompresses ~2x faster than zstd, and decompression is most of a read; ``zstd`` is ~30 % smaller; or
``none``), fully indexed (summary, chunk and message indexes, statistics), ROS 2 profile, one
``event_camera_msgs/msg/EventPacket`` (schema in ``ros2msg``) per ``packet_events`` events (default 65536) or
per ``packet_us`` microseconds, whichever closes first. ``encoding="mono"`` by default: its fixed 8-byte
layout decodes an order of magnitude faster than EVT 3.0 (figures in docs/formats-mcap-text.md). ``evt3``
packets continue one EVT 3.0 stream whose clock starts at the first event (``evt3_origin_us`` in the
metadata), as a Prophesee camera's ROS driver would. Geometry and provenance go into an MCAP metadata record
named ``mahowald``; IMU samples into ``sensor_msgs/msg/Imu`` messages on ``/imu``.
"""
from __future__ import annotations

import os
import warnings

import numpy as np

from ..codecs import cdr
from ..codecs import event_camera_codecs as ecc
from ..errors import FormatError
from ..events import EVENT_DTYPE, concat_events
from ..recording import empty_imu
from . import register_reader, register_writer
from .base import Reader, Writer

MAGIC = b"\x89MCAP0\r\n"
PACKET_TYPE = "event_camera_msgs/msg/EventPacket"
ARRAY_TYPE = "dvs_msgs/msg/EventArray"
IMU_TYPE = "sensor_msgs/msg/Imu"
G = 9.80665  # m/s^2 per g: ROS gives m/s^2 and rad/s, the record g and deg/s
EVENT_TYPES = (PACKET_TYPE, ARRAY_TYPE)
OWN_RECORD = "mahowald"
SEEK_TOLERANCE_NS = 1_000_000_000
MAX_CHUNK_BYTES = 1 << 30  # a corrupt size field must not make the decompressor allocate more

_SEP = "=" * 80 + "\n"
EVENT_PACKET_MSG = (
    "# This message contains a packet of camera events\n"
    "std_msgs/Header header   # standard ROS header\n"
    "uint32 height            # image height\n"
    "uint32 width             # image width\n"
    "uint64 seq               # sequence number to detect lost messages\n"
    "uint64 time_base         # event ros time = time_base + decoded event_time\n"
    "string encoding          # the encoding scheme to use\n"
    "bool is_bigendian        # true if machine stores in big endian format\n"
    "uint8[] events\n"
    + _SEP + "MSG: std_msgs/Header\n"
    "# Standard metadata for higher-level stamped data types.\n"
    "builtin_interfaces/Time stamp\n"
    "string frame_id\n"
    + _SEP + "MSG: builtin_interfaces/Time\n"
    "int32 sec\n"
    "uint32 nanosec\n")

IMU_MSG = (
    "std_msgs/Header header\n"
    "geometry_msgs/Quaternion orientation\n"
    "float64[9] orientation_covariance # Row major about x, y, z axes\n"
    "geometry_msgs/Vector3 angular_velocity\n"
    "float64[9] angular_velocity_covariance # Row major about x, y, z axes\n"
    "geometry_msgs/Vector3 linear_acceleration\n"
    "float64[9] linear_acceleration_covariance # Row major x, y z\n"
    + _SEP + "MSG: std_msgs/Header\n"
    "builtin_interfaces/Time stamp\n"
    "string frame_id\n"
    + _SEP + "MSG: builtin_interfaces/Time\n"
    "int32 sec\n"
    "uint32 nanosec\n"
    + _SEP + "MSG: geometry_msgs/Quaternion\n"
    "float64 x 0\n"
    "float64 y 0\n"
    "float64 z 0\n"
    "float64 w 1\n"
    + _SEP + "MSG: geometry_msgs/Vector3\n"
    "float64 x\n"
    "float64 y\n"
    "float64 z\n")


def _software_version() -> str:
    try:
        from importlib.metadata import version
        return version("mahowald")
    except Exception:  # running from a source tree that is not installed
        return "unknown"


def _mcap_errors():
    import struct
    import zlib

    from mcap.exceptions import McapError
    from mcap.stream_reader import CRCValidationError
    errs = [McapError, CRCValidationError, struct.error, zlib.error, ValueError, KeyError, EOFError,
            UnicodeDecodeError, IndexError, MemoryError, OSError,
            OverflowError]  # OSError: seeks before the start; OverflowError: absurd lengths
    try:
        import zstandard
        errs.append(zstandard.ZstdError)
    except ImportError:
        pass
    try:
        import lz4.frame  # noqa: F401
        errs.append(RuntimeError)  # lz4 reports corrupt frames as RuntimeError
    except ImportError:
        pass
    return tuple(errs)


class _Msg:
    """A message record (channel, log time, payload view)."""
    __slots__ = ("channel_id", "log_time", "data")

    def __init__(self, channel_id, log_time, data):
        self.channel_id, self.log_time, self.data = channel_id, log_time, data


class _Def:
    """A schema, channel or metadata record: the attributes the reader uses, named as the mcap package names
    them (``id``, ``name``, ``schema_id``, ``topic``, ``message_encoding``, ``metadata``)."""

    def __init__(self, kind, **fields):
        self.kind = kind
        self.__dict__.update(fields)


def _parse_record(op, mv):
    """Schema (0x03), channel (0x04) or metadata (0x0C) record body -> ``_Def``; None if it does not parse."""
    import struct

    def string(p):
        (k,) = struct.unpack_from("<I", mv, p)
        if p + 4 + k > len(mv):
            raise ValueError("string past the record")
        return bytes(mv[p + 4:p + 4 + k]).decode("utf8"), p + 4 + k

    def mapping(p):
        (k,) = struct.unpack_from("<I", mv, p)
        end, p, out = p + 4 + k, p + 4, {}
        while p < end:
            key, p = string(p)
            out[key], p = string(p)
        return out, p

    try:
        if op == 0x03:
            (sid,) = struct.unpack_from("<H", mv, 0)
            name, p = string(2)
            enc, p = string(p)
            return _Def("schema", id=sid, name=name, encoding=enc)
        if op == 0x04:
            cid, sid = struct.unpack_from("<HH", mv, 0)
            topic, p = string(4)
            enc, p = string(p)
            meta, p = mapping(p)
            return _Def("channel", id=cid, schema_id=sid, topic=topic, message_encoding=enc, metadata=meta)
        if op == 0x0C:
            name, p = string(0)
            meta, p = mapping(p)
            return _Def("metadata", name=name, metadata=meta)
    except (struct.error, ValueError, UnicodeDecodeError):
        return None
    return None


@register_reader
class McapReader(Reader):
    """Options: ``topic`` (default: the first event topic), ``imu_topic`` (default: the first
    ``sensor_msgs/msg/Imu`` topic), ``validate_crcs``: True (default) checks every chunk's CRC, so damage
    is skipped and counted rather than decoded into wrong events; None checks uncompressed chunks only
    (a compressed chunk's framing refuses most damage, but a flipped literal byte inside an lz4/zstd chunk
    goes unnoticed) and False none. The CRC costs ~15-30 % of a mono/lz4 read."""
    description = "an MCAP file"
    magic = (MAGIC,)
    container_keys = frozenset({"mcap_index", "mcap_topics", "mcap_metadata", "topic", "message_type", "encoding",
                                "imu_topic", "evt3_origin_us", "time_unit", "software", "software_version",
                                "width", "height"})
    name = "mcap"
    extensions = (".mcap",)
    seekable = True

    def __init__(self, path, topic: str | None = None, imu_topic: str | None = None,
                 validate_crcs: bool | None = True, **options):
        super().__init__(path, **options)
        self._errors = _mcap_errors()
        # the summary, uncompressed chunks and the linear read of a file without an index (a damaged one)
        # are checked unless validate_crcs=False; indexed compressed chunks only with validate_crcs=True (default)
        self._validate = validate_crcs is None or bool(validate_crcs)
        self._crc_compressed = bool(validate_crcs)
        self._zstd = None
        self._f = open(self.path, "rb")
        self._size = os.fstat(self._f.fileno()).st_size
        try:  # close the file on any refusal
            self._read_definitions()
            self._pick_topic(topic, imu_topic)
            self._own = OWN_RECORD in self.meta.get("mcap_metadata", {})
            self._probe_first_message()
        except BaseException:
            self._f.close()
            raise

    def _read_definitions(self):
        head = self._f.read(len(MAGIC))
        if len(head) < len(MAGIC):
            self.truncated(f"file ends inside the MCAP magic ({len(head)} of 8 bytes)", 0)
        if head != MAGIC:
            self.fail(f"not an MCAP file (magic {head!r}, expected {MAGIC!r})", 0)
        self._summary = self._read_summary()
        if self._summary is not None:
            channels, schemas = self._summary.channels, self._summary.schemas
            for m in self._iter_metadata():
                self._add_metadata(m)
        else:
            channels, schemas = self._scan_definitions()
        self._channels, self._schemas = channels, schemas

    # -- container ---------------------------------------------------------------------------------
    def _read_summary(self):
        from mcap.reader import SeekingReader
        try:
            self._f.seek(0)
            s = SeekingReader(self._f, validate_crcs=self._validate).get_summary()
        except self._errors + (StopIteration,) as e:
            warnings.warn(f"{self.path}: MCAP summary unreadable ({type(e).__name__}: {e}); reading the file "
                          "linearly (no seeking; a truncated tail is skipped and counted)", stacklevel=3)
            self.meta["mcap_index"] = "missing"
            return None
        if s is None or not s.chunk_indexes:
            self.meta["mcap_index"] = "missing" if s is None else "no chunk index"
        return s

    def _iter_metadata(self):
        from mcap.records import Metadata
        from mcap.stream_reader import StreamReader
        for idx in self._summary.metadata_indexes:
            try:
                self._f.seek(idx.offset)
                rec = next(StreamReader(self._f, skip_magic=True).records)
            except self._errors + (StopIteration,):
                self.skipped["bad_metadata"] += 1
                continue
            if isinstance(rec, Metadata):
                yield rec

    def _add_metadata(self, m):
        # by name; a repeated name keeps the last record (rosbag2 writes its own at the start and the end)
        self.meta.setdefault("mcap_metadata", {})[m.name] = dict(m.metadata)
        if m.name == OWN_RECORD:
            own = dict(m.metadata)
            for k, v in own.items():
                if k in ("width", "height"):
                    continue
                self.meta.setdefault(k, v)
            self.camera = own.get("camera") or self.camera
            self.serial = own.get("serial") or self.serial
            try:
                self._own_geometry = (int(own["width"]), int(own["height"]))
            except (KeyError, ValueError):
                pass

    # -- reading a file without a summary (cut off, killed while recording, damaged footer) --------------
    def _linear_records(self):
        """Every record of a file without a usable summary, in file order, chunks opened: ``_Def`` records
        (schemas, channels, metadata) and ``_Msg`` records. Recovery rules: a chunk that does not decompress,
        fails its CRC or has a record overrunning it is skipped and counted (``skipped["bad_chunk"]``) and the
        scan goes on after it; a record whose length runs past the end of the file is either the cut-off tail
        (its bytes counted in ``skipped["truncated_bytes"]``) or a corrupt length, in which case the scan
        resynchronises at the next well-formed chunk record (the bytes in between counted in
        ``skipped["resync_bytes"]``). So a cut or damaged file loses the damaged chunks only."""
        import struct
        f, size = self._f, self._size
        pos = len(MAGIC)
        warned = False
        while pos + 9 <= size:
            f.seek(pos)
            head = f.read(9)
            op = head[0]
            (length,) = struct.unpack_from("<Q", head, 1)
            end = pos + 9 + length
            if end > size or op == 0 or op > 0x0F:
                nxt = self._resync(pos + 1)
                if nxt is None:
                    if op == 0x02 or (op == 0x0F and end > size):
                        return   # footer / data end cut: nothing lost
                    self.skipped["truncated_bytes"] += size - pos
                    if self.strict:
                        self.truncated("file ends inside an MCAP record", pos)
                    warnings.warn(f"{self.path}: MCAP file cut at byte {pos} (a record of {length} bytes runs past "
                                  f"its end); every complete chunk before it was kept", stacklevel=4)
                    return
                self.skipped["resync_bytes"] += nxt - pos
                self.skipped["bad_chunk"] += 1
                if not warned:
                    warnings.warn(f"{self.path}: corrupt MCAP record at byte {pos}; resumed at the next chunk "
                                  f"(byte {nxt})", stacklevel=4)
                    warned = True
                pos = nxt
                continue
            if op == 0x0F or op == 0x02:   # data end / footer: the summary follows (unreadable, or we'd not be here)
                return
            if op in (0x03, 0x04, 0x05, 0x06, 0x0C):
                body = f.read(length)
                if op == 0x06:
                    try:
                        recs = self._chunk_records(body, pos, None, definitions=True)
                    except self._errors + (FormatError,) as e:
                        self.skipped["bad_chunk"] += 1
                        warnings.warn(f"{self.path}: MCAP chunk at byte {pos} unreadable ({type(e).__name__}: "
                                      f"{e}); skipped", stacklevel=4)
                        recs = ()
                    yield from recs
                else:
                    rec = _parse_record(op, memoryview(body))
                    if rec is not None:
                        yield rec
            pos = end

    def _resync(self, start):
        """Offset of the next well-formed chunk record at or after ``start``, or None."""
        import struct
        f, size = self._f, self._size
        pos = start
        block = 1 << 20
        while pos + 9 + 40 <= size:
            f.seek(pos)
            buf = f.read(block + 64)
            k = 0
            while True:
                k = buf.find(b"\x06", k)
                if k < 0 or k + 49 > len(buf):
                    break
                (length,) = struct.unpack_from("<Q", buf, k + 1)
                t0, t1, usize, _, clen = struct.unpack_from("<QQQII", buf, k + 9)
                # opcode, length, start / end time, uncompressed size, CRC, compression string, records
                if (pos + k + 9 + length <= size and t0 <= t1 and usize <= MAX_CHUNK_BYTES and clen <= 8
                        and k + 41 + clen + 8 <= len(buf)
                        and bytes(buf[k + 41:k + 41 + clen]) in (b"", b"lz4", b"zstd")):
                    (rlen,) = struct.unpack_from("<Q", buf, k + 41 + clen)
                    if 32 + clen + 8 + rlen == length:
                        return pos + k
                k += 1
            pos += block
        return None

    def _scan_definitions(self):
        channels, schemas = {}, {}
        for rec in self._linear_records():
            if isinstance(rec, _Msg):
                ch = channels.get(rec.channel_id)
                sc = schemas.get(ch.schema_id) if ch is not None else None
                if sc is not None and sc.name in EVENT_TYPES:
                    break  # definitions precede messages: enough to pick the topic
            elif rec.kind == "schema":
                schemas[rec.id] = rec
            elif rec.kind == "channel":
                channels[rec.id] = rec
            elif rec.kind == "metadata":
                self._add_metadata(rec)
        for k in ("truncated_bytes", "resync_bytes", "bad_chunk"):   # counted again when the events are read
            self.skipped.pop(k, None)
        return channels, schemas

    def _pick_topic(self, topic, imu_topic=None):
        ev_channels = []
        for cid in sorted(self._channels):
            ch = self._channels[cid]
            sc = self._schemas.get(ch.schema_id)
            if sc is not None and sc.name in EVENT_TYPES:
                ev_channels.append((ch, sc))
        self.meta["mcap_topics"] = {c.topic: (self._schemas[c.schema_id].name if c.schema_id in self._schemas
                                              else "") for c in self._channels.values()}
        if topic is not None:
            ev_channels = [cs for cs in ev_channels if cs[0].topic == topic]
            if not ev_channels:
                self.fail(f"no event topic {topic!r} (event topics: "
                          f"{[t for t, n in self.meta['mcap_topics'].items() if n in EVENT_TYPES]})")
        if not ev_channels:
            self.fail(f"no event topic (expected {' or '.join(EVENT_TYPES)}; found "
                      f"{self.meta['mcap_topics']})")
        ch, sc = ev_channels[0]
        if ch.message_encoding != "cdr":
            self.fail(f"topic {ch.topic} is {ch.message_encoding!r}-encoded; only ROS 2 'cdr' is supported")
        self._channel, self._type = ch, sc.name
        self.meta["topic"] = ch.topic
        self.meta["message_type"] = sc.name
        self._imu_channel = None
        for cid in sorted(self._channels):
            c = self._channels[cid]
            s = self._schemas.get(c.schema_id)
            if s is not None and s.name == IMU_TYPE and c.message_encoding == "cdr" and \
                    (imu_topic is None or c.topic == imu_topic):
                self._imu_channel = c
                self.meta["imu_topic"] = c.topic
                break

    def _probe_first_message(self):
        """Geometry, encoding and the log-time / event-time relation, from the first decodable message."""
        self.width = self.height = None
        for log_time, data in self._messages(None):
            evs, info = self._decode(data, _Decoders())
            if info is None:
                continue
            w, h, enc = info
            self.width, self.height = (w or None), (h or None)
            if enc is not None:
                self.meta["encoding"] = enc
            if len(evs):
                if abs(int(evs["t"][0]) * 1000 - log_time) > SEEK_TOLERANCE_NS and not self._own:
                    self.seekable = False
                break
        geo = getattr(self, "_own_geometry", None)
        if geo is not None:
            self.width, self.height = geo
        if self.meta.get("encoding") == "evt3" or self._summary is None or not self._summary.chunk_indexes:
            self.seekable = False
        self.skipped.clear()

    def _chunks(self, start_ns):
        """Chunk indexes holding our channels, in file order; with ``start_ns``, from the chunk before the
        first one that ends at or after it (end times, not start times: a chunk that also holds messages
        written out of time order, such as IMU samples appended at the end, cannot hide earlier chunks)."""
        ids = self._ids()
        idx = sorted((c for c in self._summary.chunk_indexes
                      if not c.message_index_offsets or ids & set(c.message_index_offsets)),
                     key=lambda c: c.chunk_start_offset)
        if start_ns is not None and idx:
            cid = self._channel.id
            ev = [i for i, c in enumerate(idx) if not c.message_index_offsets or cid in c.message_index_offsets]
            k = next((j for j, i in enumerate(ev) if idx[i].message_end_time >= start_ns), len(ev))
            idx = idx[ev[max(k - 1, 0)]:] if ev else idx
        return idx

    def _ids(self) -> set:
        return {self._channel.id} | ({self._imu_channel.id} if self._imu_channel is not None else set())

    def _messages(self, start_ns, on_imu=None):
        """(log_time, data) of the event channel in file order (IMU messages go to ``on_imu``). With
        ``start_ns``: from the last event message logged at or before it (its events may reach past it)."""
        cid = self._channel.id
        imu = self._imu_channel.id if (self._imu_channel is not None and on_imu is not None) else None
        if self._summary is None or not self._summary.chunk_indexes:
            for rec in self._linear_records():
                if isinstance(rec, _Msg):
                    if rec.channel_id == cid:
                        yield rec.log_time, rec.data
                    elif rec.channel_id == imu:
                        on_imu(rec.data)
            return
        pending = None
        for ci in self._chunks(start_ns):
            try:
                recs = self._chunk_messages(ci, self._ids())
            except self._errors + (FormatError,) as e:
                self.skipped["bad_chunk"] += 1
                warnings.warn(f"{self.path}: MCAP chunk at byte {ci.chunk_start_offset} unreadable "
                              f"({type(e).__name__}: {e}); skipped", stacklevel=4)
                continue
            for ch, log_time, data in recs:
                if ch != cid:
                    if ch == imu:
                        on_imu(data)
                    continue
                if start_ns is not None:
                    if log_time <= start_ns:
                        pending = (log_time, data)  # a later message still logged before the target wins
                        continue
                    if pending is not None:
                        yield pending
                    pending, start_ns = None, None
                yield log_time, data
        if pending is not None:
            yield pending

    def _chunk_messages(self, ci, ids) -> list:
        """(channel, log_time, data memoryview) of the channels ``ids`` in one indexed chunk: parsed here
        without the per-record copies of the mcap package (the reading hot path)."""
        off = ci.chunk_start_offset
        if off + ci.chunk_length > self._size:  # checked before reading: a corrupt length must not allocate
            raise FormatError(f"chunk of {ci.chunk_length} bytes runs past the end of the file", self.path, off)
        self._f.seek(off)
        rec = self._f.read(ci.chunk_length)
        if len(rec) < 9 or rec[0] != 0x06:
            raise FormatError("chunk index points at no chunk record", self.path, off)
        return [(m.channel_id, m.log_time, m.data) for m in self._chunk_records(memoryview(rec)[9:], off, ids)]

    def _chunk_records(self, body, off, ids, definitions=False) -> list:
        """The records of a chunk record's body (the bytes after its opcode and length): messages of the
        channels ``ids`` (all channels when None) as ``_Msg``, and with ``definitions`` the schemas, channels
        and metadata in it. Raises FormatError (or a decompressor's error) on a damaged chunk."""
        import struct
        import zlib
        if len(body) < 8 * 3 + 4 + 4:
            raise FormatError("chunk record too short", self.path, off)
        _, _, usize, crc, clen = struct.unpack_from("<QQQII", body, 0)
        p = 32
        comp = bytes(body[p:p + clen]).decode("ascii", "replace")
        p += clen
        if p + 8 > len(body):
            raise FormatError("chunk record too short", self.path, off)
        (dlen,) = struct.unpack_from("<Q", body, p)
        p += 8
        if p + dlen > len(body):
            raise FormatError("chunk data longer than its record", self.path, off)
        data = memoryview(body)[p:p + dlen]
        if usize > MAX_CHUNK_BYTES:
            raise FormatError(f"chunk claims {usize} uncompressed bytes (limit {MAX_CHUNK_BYTES})", self.path, off)
        if comp == "zstd":
            import zstandard
            if self._zstd is None:
                self._zstd = zstandard.ZstdDecompressor()
            data = self._zstd.decompress(data, max_output_size=usize)
        elif comp == "lz4":
            import lz4.frame
            data = lz4.frame.decompress(data)
        elif comp != "":
            raise FormatError(f"unsupported chunk compression {comp!r}", self.path, off)
        if len(data) != usize:
            raise FormatError(f"chunk decompresses to {len(data)} bytes, its header says {usize}", self.path, off)
        if crc and (self._crc_compressed if comp else self._validate) and zlib.crc32(data) != crc:
            raise FormatError("chunk CRC mismatch (corrupted data)", self.path, off)
        mv = memoryview(data)
        out = []
        q, n = 0, len(mv)
        while q + 9 <= n:
            op = mv[q]
            (length,) = struct.unpack_from("<Q", mv, q + 1)
            b0 = q + 9
            if b0 + length > n:
                raise FormatError("record overruns its chunk", self.path, off)
            if op == 0x05 and length >= 22:
                ch, _, log_time = struct.unpack_from("<HIQ", mv, b0)
                if ids is None or ch in ids:
                    out.append(_Msg(ch, log_time, mv[b0 + 22:b0 + length]))
            elif definitions and op in (0x03, 0x04, 0x0C):
                rec = _parse_record(op, mv[b0:b0 + length])
                if rec is not None:
                    out.append(rec)
            q = b0 + length
        return out

    # -- messages ----------------------------------------------------------------------------------
    def _decode(self, data, dec):
        """(events, (width, height, encoding)) of one message; (None, None) when it is skipped."""
        try:
            if self._type == ARRAY_TYPE:
                a = cdr.decode_event_array(data)
                return a.events, (a.width, a.height, None)
            return self._decode_packet(cdr.decode_event_packet(data), dec)
        except FormatError as e:
            self._bad("bad_message", e)
            return None, None

    def _decode_packet(self, p, dec):
        origin = self.meta.get("evt3_origin_us") if self._own else None
        ev, info = decode_packet(p, dec, self.skipped, self.triggers, origin)
        if ev is None:
            if info == "bigendian_packet":
                self._bad("bigendian_packet", None)
            return None, None
        return ev, info

    def _bad(self, reason, err):
        if not self.skipped[reason] and err is not None:
            warnings.warn(f"{self.path}: skipping undecodable {self.meta.get('topic')} message(s): {err}",
                          stacklevel=5)
        self.skipped[reason] += 1

    def blocks(self, start_us=None):
        for k in [k for k in self.skipped if k != "bad_metadata"]:  # counts are per pass
            del self.skipped[k]
        start_ns = None if start_us is None or not self.seekable else max(int(start_us), 0) * 1000
        dec = _Decoders()
        parts, have = [], 0
        target = self.block_events // 16  # batch small messages; large ones pass through uncopied
        imu_rows = []

        def on_imu(data):
            try:
                imu_rows.append(cdr.decode_imu(data))
            except FormatError:
                self.skipped["bad_imu_message"] += 1
            if len(imu_rows) >= 4096:
                self._flush_imu(imu_rows)

        for _, data in self._messages(start_ns, on_imu):
            ev, info = self._decode(data, dec)
            if ev is None or not len(ev):
                continue
            if not parts and len(ev) >= target:
                yield ev
                continue
            parts.append(ev)
            have += len(ev)
            if have >= target:
                yield concat_events(parts)
                parts, have = [], 0
        if parts:
            yield concat_events(parts)
        self._flush_imu(imu_rows)

    def _flush_imu(self, rows):
        if not rows:
            return
        a = empty_imu(len(rows))
        a["t"] = [r[0] for r in rows]
        acc = np.array([r[1] for r in rows]) / G
        gyro = np.degrees(np.array([r[2] for r in rows]))
        for i, f in enumerate("xyz"):
            a["a" + f] = acc[:, i]
            a["g" + f] = gyro[:, i]
        a["temp"] = np.nan
        self.imu.append(a)
        rows.clear()

    def close(self):
        self._f.close()


def decode_packet(p, dec, skipped, triggers, evt3_origin=None):
    """Events of one decoded ``event_camera_msgs/EventPacket`` (any encoding), with the per-topic decoder
    state ``dec`` (a ``_Decoders``): (events, (width, height, encoding)), or (None, reason) when the packet is
    skipped (counted in ``skipped``). EVT 3.0 triggers go to ``triggers``. Shared by the MCAP and ROS bag
    readers."""
    enc = p.encoding
    if p.is_bigendian and enc in ("mono", "libcaer", "libcaer_cmp"):
        return None, "bigendian_packet"
    if enc == "mono":
        ev, tail = ecc.decode_mono(p.events, p.time_base)
    elif enc == "libcaer":
        ev, invalid, tail = ecc.decode_libcaer(p.events, p.time_base)
        if invalid:
            skipped["libcaer_invalid_event"] += invalid
    elif enc == "libcaer_cmp":
        ev, dropped, unknown, tail = dec.cmp.decode(p.events, p.time_base, p.width, p.height)
        if dropped:
            skipped["out_of_geometry"] += dropped
        if unknown:
            skipped["libcaer_cmp_unknown_word"] += unknown
    elif enc == "evt3":
        d = dec.evt3_for(p.width, p.height)
        ev = d.decode(p.events)
        for k, v in d.skipped.items():
            skipped[k] += v
        d.skipped.clear()
        tail = 0
        if evt3_origin is not None and len(ev):
            ev["t"] += int(evt3_origin)
        if d.triggers:   # EXT_TRIGGER words: triggers, as the RAW reader keeps them
            for tr in d.triggers:
                if evt3_origin is not None:
                    tr["t"] += int(evt3_origin)
                triggers.append(tr)
            d.triggers.clear()
    else:
        skipped["unsupported_encoding"] += 1
        return None, "unsupported_encoding"
    if tail:
        skipped["packet_trailing_bytes"] += tail
    return ev, (p.width, p.height, enc)


class _Decoders:
    """Per-pass decoder state (libcaer_cmp carries x between packets; evt3 its clock)."""

    def __init__(self):
        self.cmp = ecc.LibcaerCmpDecoder()
        self._evt3 = None

    def evt3_for(self, width, height):
        if self._evt3 is None:
            from ..codecs.evt3 import Evt3Decoder
            self._evt3 = Evt3Decoder(width or None, height or None)
        return self._evt3


class _EventChannel:
    """Per-topic writer state: the MCAP channel, events waiting to fill a packet, the packet sequence."""

    def __init__(self, topic, cid):
        self.topic, self.cid = topic, cid
        self.pending = np.empty(0, EVENT_DTYPE)
        self.seq = 0
        self.last_t = None


class _DirectFile:
    """A file object without a user-space buffer (the ``mcap`` writer wraps raw files in a BufferedWriter,
    which a killed process would lose): each ``write`` reaches the OS before it returns."""

    def __init__(self, raw):
        self._raw = raw

    def write(self, data) -> int:
        mv = memoryview(data).cast("B")
        done = 0
        while done < len(mv):
            done += self._raw.write(mv[done:])
        return done

    def tell(self) -> int:
        return self._raw.tell()

    def flush(self):
        pass

    def close(self):
        self._raw.close()


@register_writer
class McapWriter(Writer):
    """Options: ``encoding`` ("mono", "libcaer", "libcaer_cmp", "evt3"), ``compression`` ("lz4" default,
    "zstd", "none"), ``packet_events`` (65536), ``packet_us`` (None: no time limit), ``topic``
    ("/event_camera/events"), ``frame_id`` ("camera"), ``chunk_size`` (1 MiB: uncompressed bytes per chunk),
    ``chunk_us`` (1 s of log time per chunk)."""
    name = "mcap"
    extensions = (".mcap",)

    def __init__(self, path, width, height, meta=None, encoding: str = "mono", compression: str = "lz4",
                 packet_events: int = 65536, packet_us: int | None = None, topic: str = "/event_camera/events",
                 frame_id: str = "camera", chunk_size: int = 1 << 20, chunk_us: int = 1_000_000, **options):
        super().__init__(path, width, height, meta, **options)
        from mcap.writer import CompressionType, IndexType
        from mcap.writer import Writer as _McapWriter
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        if compression not in comp:
            raise ValueError(f"compression must be one of {sorted(comp)}")
        if encoding not in ecc.WRITE_ENCODINGS + ("evt3",):
            raise ValueError(f"encoding must be one of {ecc.WRITE_ENCODINGS + ('evt3',)}")
        if packet_events <= 0 or (packet_us is not None and packet_us <= 0):
            raise ValueError("packet_events and packet_us must be positive")
        self.encoding = encoding
        self.packet_events = int(packet_events)
        max_span = {"mono": ecc.MONO_MAX_SPAN_NS // 1000, "libcaer": (1 << 31) - 1,
                    "libcaer_cmp": ecc.LIBCAER_CMP_MAX_SPAN_US, "evt3": None}[encoding]
        spans = [s for s in (packet_us, max_span) if s is not None]
        self.packet_us = min(spans) if spans else None
        self.frame_id = frame_id
        self._evt3 = None
        self._origin = None
        self._f = _DirectFile(self._open(buffering=0))   # every finished chunk goes to the OS at once
        if chunk_size <= 0 or chunk_us <= 0:
            raise ValueError("chunk_size and chunk_us must be positive")
        self.chunk_size, self.chunk_ns = int(chunk_size), int(chunk_us) * 1000
        self._chunk_bytes = 0        # message bytes in the open chunk
        self._chunk_t0 = None        # log time of its first message
        # the mcap writer's own size rule is switched off (it closes a chunk only after passing the size);
        # _add closes chunks before they would pass either limit
        self._w = _McapWriter(self._f, chunk_size=1 << 62, compression=comp[compression],
                              index_types=IndexType.ALL, use_chunking=True, use_statistics=True,
                              use_summary_offsets=True, enable_crcs=True)
        self._w.start(profile="ros2", library=f"mahowald {_software_version()}")
        self._sid = self._w.register_schema(name=PACKET_TYPE, encoding="ros2msg", data=EVENT_PACKET_MSG.encode())
        cid = self._w.register_channel(topic=topic, message_encoding="cdr", schema_id=self._sid,
                                       metadata={"offered_qos_profiles": ""})
        self._main = _EventChannel(topic, cid)
        self._extra: dict = {}
        self._meta_written = False
        self._imu_cid = None

    def _write_meta(self):
        m = {str(k): str(v) for k, v in self.meta.items() if isinstance(v, (str, int, float, bool))}
        m.update(width=str(self.width or 0), height=str(self.height or 0), encoding=self.encoding,
                 time_unit="us", software="mahowald", software_version=_software_version())
        if self._origin is not None:
            m["evt3_origin_us"] = str(self._origin)
        self._w.add_metadata(OWN_RECORD, m)
        self._meta_written = True

    def write_events(self, events, topic: str | None = None):
        """Append time-ordered events to the main event topic, or to ``topic`` (registered on first use; extra
        topics, e.g. a detector's output beside its input, need a self-contained encoding, not evt3)."""
        ev = np.ascontiguousarray(events, EVENT_DTYPE)
        if not len(ev):
            return
        ch = self._channel(topic)
        t = ev["t"]
        if int(t.min()) < 0:
            raise ValueError(f"{self.path}: MCAP log times are unsigned: event times must be >= 0 us")
        if (ch.last_t is not None and int(t[0]) < ch.last_t) or np.any(t[1:] < t[:-1]):
            raise ValueError(f"{self.path}: events must be written in non-decreasing time")
        ch.last_t = int(t[-1])
        if self._origin is None and self.encoding == "evt3":
            self._origin = int(t[0])
        if not self._meta_written:  # first, so that a linear reader meets it before the messages
            if self.width is None and self.height is None:
                self.width, self.height = int(ev["x"].max()) + 1, int(ev["y"].max()) + 1
            self._write_meta()
        buf = np.concatenate([ch.pending, ev]) if len(ch.pending) else ev
        i = 0
        while True:
            j = self._packet_end(buf, i)
            if j is None:
                break
            self._emit(buf[i:j], ch)
            i = j
        ch.pending = buf[i:].copy()

    def _channel(self, topic):
        if topic is None or topic == self._main.topic:
            return self._main
        if topic not in self._extra:
            if self.encoding == "evt3":
                raise ValueError("extra event topics need a self-contained encoding (mono, libcaer, libcaer_cmp), "
                                 "not evt3")
            cid = self._w.register_channel(topic=topic, message_encoding="cdr", schema_id=self._sid,
                                           metadata={"offered_qos_profiles": ""})
            self._extra[topic] = _EventChannel(topic, cid)
        return self._extra[topic]

    def _packet_end(self, buf, i, final=False):
        """End index of the packet starting at ``i``, or None when more events may still join it."""
        n = len(buf)
        if i >= n:
            return None
        j = min(i + self.packet_events, n)
        if self.packet_us is not None:
            j = min(j, i + int(np.searchsorted(buf["t"][i:j], int(buf["t"][i]) + self.packet_us, "left")))
            if j < n and buf["t"][j] >= buf["t"][i] + self.packet_us:
                return max(j, i + 1)
        if j - i == self.packet_events:
            return j
        return n if final else None

    def write_imu(self, imu):
        """IMU samples as ``sensor_msgs/msg/Imu`` on ``/imu`` (m/s^2, rad/s; orientation unknown). Samples with
        t < 0 cannot be ROS times: counted in ``unwritten``."""
        a = np.asarray(imu)
        if not len(a):
            return
        ok = a["t"] >= 0
        if not ok.all():
            self.unwritten["imu"] += int((~ok).sum())
            a = a[ok]
        if self._imu_cid is None:
            sid = self._w.register_schema(name=IMU_TYPE, encoding="ros2msg", data=IMU_MSG.encode())
            self._imu_cid = self._w.register_channel(topic="/imu", message_encoding="cdr", schema_id=sid,
                                                     metadata={"offered_qos_profiles": ""})
        acc = np.column_stack([a["ax"], a["ay"], a["az"]]).astype(np.float64) * G
        gyro = np.radians(np.column_stack([a["gx"], a["gy"], a["gz"]]).astype(np.float64))
        msgs = cdr.encode_imu_messages(a["t"], acc, gyro, "imu")
        for k, t in enumerate(a["t"].tolist()):  # one call per message: the mcap writer's API
            self._add(self._imu_cid, t * 1000, msgs[k].tobytes(), k)

    def add_channel(self, topic: str, schema_name: str, schema_text: str) -> int:
        """Register a ROS 2 (CDR) channel of another message type beside the events, e.g. a task's output
        (``tasks.flow`` writes ``sensor_msgs/msg/PointCloud2``); returns its id for ``write_message``.
        ``schema_text`` is the ros2msg definition with its dependencies, as ROS 2 tools write it."""
        sid = self._w.register_schema(name=schema_name, encoding="ros2msg", data=schema_text.encode())
        return self._w.register_channel(topic=topic, message_encoding="cdr", schema_id=sid,
                                        metadata={"offered_qos_profiles": ""})

    def write_message(self, channel_id: int, t_us: int, data: bytes, sequence: int = 0):
        """Append one serialised (CDR) message to a channel from ``add_channel``, logged at ``t_us``."""
        if int(t_us) < 0:
            raise ValueError(f"{self.path}: MCAP log times are unsigned: t must be >= 0 us")
        if not self._meta_written:
            self._write_meta()
        self._add(channel_id, int(t_us) * 1000, bytes(data), int(sequence))

    def _emit(self, pk, ch):
        if self.encoding == "evt3":
            if self._evt3 is None:
                from ..codecs.evt3 import Evt3Encoder
                self._evt3 = Evt3Encoder()
            shifted = pk.copy()
            shifted["t"] -= self._origin
            data, time_base = self._evt3.encode(shifted), int(pk["t"][0]) * 1000
        else:
            enc = {"mono": ecc.encode_mono, "libcaer": ecc.encode_libcaer,
                   "libcaer_cmp": ecc.encode_libcaer_cmp}[self.encoding]
            time_base, data = enc(pk)
        t0 = int(pk["t"][0])
        msg = cdr.EventPacket(cdr.Header(t0 // 1_000_000, (t0 % 1_000_000) * 1000, self.frame_id),
                              int(self.height or 0), int(self.width or 0), ch.seq, time_base,
                              self.encoding, False, np.frombuffer(data, np.uint8))
        self._add(ch.cid, t0 * 1000, cdr.encode_event_packet(msg), ch.seq)
        ch.seq += 1

    def _add(self, cid, log_ns, data, seq):
        """One message, closing the open chunk first when the message would take it past ``chunk_size`` bytes
        or ``chunk_us`` of log time (either way: IMU samples appended after the events go back in time)."""
        size = len(data) + 31   # the message record's header
        if self._chunk_t0 is not None and (self._chunk_bytes + size > self.chunk_size
                                           or abs(log_ns - self._chunk_t0) >= self.chunk_ns):
            self._close_chunk()
        if self._chunk_t0 is None:
            self._chunk_t0 = log_ns
        self._chunk_bytes += size
        self._w.add_message(cid, log_time=log_ns, data=data, publish_time=log_ns, sequence=seq & 0xFFFFFFFF)

    def _close_chunk(self):
        self._w.flush()     # finishes the chunk and its message index (mcap >= 1.2); on disk at once
        self._chunk_bytes, self._chunk_t0 = 0, None

    def flush(self):
        """Write every pending event as a packet and close the chunk in progress, so that a process killed
        after this loses nothing written before it (the file, ``<name>.partial`` until close, then has no
        summary: the reader scans it and keeps every complete chunk)."""
        if self._closed:
            return
        if not self._meta_written:
            self._write_meta()
        for ch in (self._main, *self._extra.values()):
            if len(ch.pending):
                self._emit(ch.pending, ch)
                ch.pending = np.empty(0, EVENT_DTYPE)
        self._close_chunk()

    def _finish(self):
        for ch in (self._main, *self._extra.values()):
            i = 0
            while True:
                j = self._packet_end(ch.pending, i, final=True)
                if j is None:
                    break
                self._emit(ch.pending[i:j], ch)
                i = j
            ch.pending = np.empty(0, EVENT_DTYPE)
        if not self._meta_written:
            self._write_meta()
        self._w.finish()


__all__ = ["McapReader", "McapWriter", "EVENT_PACKET_MSG", "decode_packet"]
