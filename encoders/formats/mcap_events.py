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

Write: the project's recording format: chunked (``chunk_size``, default 4 MiB), compressed (``lz4`` default:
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


@register_reader
class McapReader(Reader):
    """Options: ``topic`` (default: the first event topic), ``imu_topic`` (default: the first
    ``sensor_msgs/msg/Imu`` topic), ``validate_crcs``: True (default) checks every chunk's CRC, so damage
    is skipped and counted rather than decoded into wrong events; None checks uncompressed chunks only
    (a compressed chunk's framing refuses most damage, but a flipped literal byte inside an lz4/zstd chunk
    goes unnoticed) and False none. The CRC costs ~15-30 % of a mono/lz4 read."""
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

    def _linear_records(self):
        """Every record of the file in order, chunks broken up; stops (counting) where the file is damaged."""
        from mcap.stream_reader import StreamReader
        self._f.seek(0)
        reader = StreamReader(self._f, skip_magic=False, validate_crcs=self._validate)
        it = reader.records
        while True:
            try:
                rec = next(it)
            except StopIteration:
                return
            except self._errors as e:
                self.skipped["truncated_tail"] += 1
                where = getattr(getattr(reader, "_stream", None), "count", "?")
                warnings.warn(f"{self.path}: MCAP data unreadable after byte {where} "
                              f"({type(e).__name__}: {e}); events up to there were kept", stacklevel=4)
                return
            yield rec

    def _scan_definitions(self):
        from mcap.records import Channel, Message, Metadata, Schema
        channels, schemas = {}, {}
        for rec in self._linear_records():
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Metadata):
                self._add_metadata(rec)
            elif isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                sc = schemas.get(ch.schema_id) if ch is not None else None
                if sc is not None and sc.name in EVENT_TYPES:
                    break  # definitions precede messages: enough to pick the topic
        self.skipped.pop("truncated_tail", None)  # counted again when the events are read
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
        from mcap.records import Message
        cid = self._channel.id
        imu = self._imu_channel.id if (self._imu_channel is not None and on_imu is not None) else None
        if self._summary is None or not self._summary.chunk_indexes:
            for rec in self._linear_records():
                if isinstance(rec, Message):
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
        """(channel, log_time, data memoryview) of the channels ``ids`` in one chunk: parsed here without the per-record
        copies of the mcap package (the reading hot path)."""
        import struct
        import zlib
        off = ci.chunk_start_offset
        if off + ci.chunk_length > self._size:  # checked before reading: a corrupt length must not allocate
            raise FormatError(f"chunk of {ci.chunk_length} bytes runs past the end of the file", self.path, off)
        self._f.seek(off)
        rec = self._f.read(ci.chunk_length)
        if rec[0] != 0x06 or len(rec) < 9 + 8 * 3 + 4 + 4:
            raise FormatError("chunk index points at no chunk record", self.path, off)
        _, _, usize, crc, clen = struct.unpack_from("<QQQII", rec, 9)
        p = 9 + 32
        comp = rec[p:p + clen].decode("ascii", "replace")
        p += clen
        (dlen,) = struct.unpack_from("<Q", rec, p)
        p += 8
        if p + dlen > len(rec):
            raise FormatError("chunk data longer than its record", self.path, off)
        data = memoryview(rec)[p:p + dlen]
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
            body = q + 9
            if body + length > n:
                raise FormatError("record overruns its chunk", self.path, off)
            if op == 0x05 and length >= 22:
                ch, _, log_time = struct.unpack_from("<HIQ", mv, body)
                if ch in ids:
                    out.append((ch, log_time, mv[body + 22:body + length]))
            q = body + length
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
        enc = p.encoding
        if p.is_bigendian and enc in ("mono", "libcaer", "libcaer_cmp"):
            self._bad("bigendian_packet", None)
            return None, None
        if enc == "mono":
            ev, tail = ecc.decode_mono(p.events, p.time_base)
        elif enc == "libcaer":
            ev, invalid, tail = ecc.decode_libcaer(p.events, p.time_base)
            if invalid:
                self.skipped["libcaer_invalid_event"] += invalid
        elif enc == "libcaer_cmp":
            ev, dropped, unknown, tail = dec.cmp.decode(p.events, p.time_base, p.width, p.height)
            if dropped:
                self.skipped["out_of_geometry"] += dropped
            if unknown:
                self.skipped["libcaer_cmp_unknown_word"] += unknown
        elif enc == "evt3":
            d = dec.evt3_for(p.width, p.height)
            ev = d.decode(p.events)
            for k, v in d.skipped.items():
                self.skipped[k] += v
            d.skipped.clear()
            tail = 0
            origin = self.meta.get("evt3_origin_us") if self._own else None
            if origin is not None and len(ev):
                ev["t"] += int(origin)
        else:
            self.skipped["unsupported_encoding"] += 1
            return None, None
        if tail:
            self.skipped["packet_trailing_bytes"] += tail
        return ev, (p.width, p.height, enc)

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

    @classmethod
    def sniff(cls, head, path):
        return head.startswith(MAGIC)

    def close(self):
        self._f.close()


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


@register_writer
class McapWriter(Writer):
    """Options: ``encoding`` ("mono", "libcaer", "libcaer_cmp", "evt3"), ``compression`` ("lz4" default,
    "zstd", "none"), ``packet_events`` (65536), ``packet_us`` (None: no time limit), ``topic``
    ("/event_camera/events"), ``frame_id`` ("camera"), ``chunk_size`` (4 MiB)."""
    name = "mcap"
    extensions = (".mcap",)

    def __init__(self, path, width, height, meta=None, encoding: str = "mono", compression: str = "lz4",
                 packet_events: int = 65536, packet_us: int | None = None, topic: str = "/event_camera/events",
                 frame_id: str = "camera", chunk_size: int = 4 << 20, **options):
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
        self._f = open(self.path, "wb")
        self._w = _McapWriter(self._f, chunk_size=chunk_size, compression=comp[compression],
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
            self._w.add_message(self._imu_cid, log_time=t * 1000, data=msgs[k].tobytes(), publish_time=t * 1000,
                                sequence=k & 0xFFFFFFFF)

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
        self._w.add_message(ch.cid, log_time=t0 * 1000, data=cdr.encode_event_packet(msg),
                            publish_time=t0 * 1000, sequence=ch.seq & 0xFFFFFFFF)
        ch.seq += 1

    def flush(self):
        """Write every pending event as a packet, close the chunk in progress and flush the file, so that a
        process killed after this loses nothing written before it (the file then has no summary: the reader
        reads it linearly)."""
        if self._f.closed:
            return
        if not self._meta_written:
            self._write_meta()
        for ch in (self._main, *self._extra.values()):
            if len(ch.pending):
                self._emit(ch.pending, ch)
                ch.pending = np.empty(0, EVENT_DTYPE)
        self._w.flush()

    def close(self):
        if self._f.closed:
            return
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
        self._f.close()


__all__ = ["McapReader", "McapWriter", "EVENT_PACKET_MSG"]
