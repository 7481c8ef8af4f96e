"""iniVation AEDAT 4.0 (DV / dv-processing), read and write.

Layout (little-endian throughout)::

    "#!AER-DAT4.0\\r\\n"                       14 bytes
    uint32 n, IOHeader flatbuffer (n bytes)   identifier "IOHE": compression (int32 enum), dataTablePosition
                                              (int64, -1 = no table), infoNode (XML string naming the streams)
    packets: int32 streamId, uint32 size, body (size bytes)
             body = compressed (per IOHeader) size-prefixed flatbuffer whose identifier names the
             stream's type: "EVTS" EventPacket, "IMUS" IMUPacket, "TRIG" TriggerPacket, "FRME" Frame
    FileDataTable at dataTablePosition       compressed size-prefixed flatbuffer "FTAB": one entry per
                                              packet (ByteOffset of the *body*, i.e. after the 8-byte
                                              packet header, {streamId, size}, NumElements, t start, t end)

Schemas (dv-processing ``*.fbs``): ``struct Event {int64 t; int16 x; int16 y; bool on}`` (16 bytes with
padding) in a vector of structs; IMU and Trigger are tables (IMU: t, temperature C, accelerometer x/y/z
in g, gyroscope x/y/z in deg/s, magnetometer x/y/z in uT; Trigger: t, source enum); Frame is one table
per packet (t, begin/end of frame, begin/end of exposure, format, width, height, offset x/y, pixels).

The reader uses the data table to seek (``seekable``) and to walk packets; without one (position -1,
or a table that fails to decode) it scans the packets front to back.
"""
from __future__ import annotations

import os
import struct
import xml.etree.ElementTree as ET
from xml.sax.saxutils import escape

import numba
import numpy as np

from ..codecs import flatbuffers_lite as fb
from ..errors import EventIOError
from ..events import EVENT_DTYPE
from ..recording import IMU_DTYPE, TRIGGER_DTYPE, Frame
from . import register_reader, register_writer
from .base import Reader, Writer

MAGIC = b"#!AER-DAT4.0\r\n"
COMPRESSION = {"none": 0, "lz4": 1, "lz4_high": 2, "zstd": 3, "zstd_high": 4}
COMPRESSION_NAME = {v: k for k, v in COMPRESSION.items()}

# Event struct of an EventPacket vector (flatbuffer structs are padded to their alignment: 13 -> 16 bytes)
FB_EVENT = np.dtype({"names": ["t", "x", "y", "on"], "formats": ["<i8", "<i2", "<i2", "u1"],
                     "offsets": [0, 8, 10, 12], "itemsize": 16})
# IMU table: vtable slot of each field
IMU_SLOTS = {"t": 0, "temp": 1, "ax": 2, "ay": 3, "az": 4, "gx": 5, "gy": 6, "gz": 7, "mx": 8, "my": 9, "mz": 10}
# TriggerSource enum (dv-processing): 0 timestamp reset, 1/2/3 external signal rising/falling/pulse,
# 4/5 external generator rising/falling, 6/7 frame begin/end, 8/9 exposure begin/end.
TRIGGER_SOURCES = ("timestamp_reset", "external_rising", "external_falling", "external_pulse",
                   "generator_rising", "generator_falling", "frame_begin", "frame_end",
                   "exposure_begin", "exposure_end")
# Frame formats are OpenCV type codes: (channels, dtype)
FRAME_FORMATS = {0: (1, np.uint8), 2: (1, np.uint16), 16: (3, np.uint8), 18: (3, np.uint16),
                 24: (4, np.uint8), 26: (4, np.uint16)}
TYPE_OF_ID = {"EVTS": "events", "IMUS": "imu", "TRIG": "triggers", "FRME": "frames"}


MAX_RATIO = 300  # lz4 / zstd never expand data more than ~255x: a larger stated size is corruption


def _decompressor(kind):
    """bytes -> bytes-like for the IOHeader's compression; safe to call from several threads (each thread's
    result may be overwritten by its next call)."""
    if kind == 0:
        return lambda b: b
    if kind in (1, 2):
        import lz4.frame

        def lz4_(b):
            size = lz4.frame.get_frame_info(b).get("content_size") or 0
            if size > MAX_RATIO * len(b) + (1 << 20):
                raise ValueError("implausible LZ4 content size")
            return lz4.frame.decompress(b)
        return lz4_
    if kind in (3, 4):
        import threading

        import zstandard
        local = threading.local()  # a ZstdDecompressor must not be shared between threads

        def zstd(b):
            d = getattr(local, "d", None)
            if d is None:
                d = local.d = zstandard.ZstdDecompressor()
                local.buf = bytearray(0)
            size = zstandard.frame_content_size(b)
            if size > MAX_RATIO * len(b) + (1 << 20):
                raise ValueError("implausible zstd content size")
            if size < 0:  # no content size in the frame (DV writes those): stream it
                return d.decompressobj().decompress(b)
            # into this thread's reused buffer: ~20 % faster than a new bytes object per packet (no fresh
            # pages to fault in); the view is valid until this thread's next call, and every packet decoder
            # copies what it keeps
            if len(local.buf) < size:
                local.buf = bytearray(max(size, 2 * len(local.buf)))
            view = memoryview(local.buf)[:size]
            got = 0
            with d.stream_reader(b) as r:
                while got < size:
                    k = r.readinto(view[got:])
                    if not k:
                        break
                    got += k
            if got != size:
                raise ValueError(f"zstd frame holds {got} bytes, its header says {size}")
            return view
        return zstd
    return None


def _compressor(kind):
    if kind == 0:
        return lambda b: b
    if kind in (1, 2):
        import lz4.frame
        level = 9 if kind == 2 else 0
        return lambda b: lz4.frame.compress(b, compression_level=level)
    import zstandard
    c = zstandard.ZstdCompressor(level=19 if kind == 4 else 3)
    return c.compress


def parse_info(xml: str) -> dict:
    """Stream id -> {"type": EVTS/IMUS/..., "width", "height", "source", ...} from the IOHeader XML."""
    streams = {}
    root = ET.fromstring(xml)
    out = next((n for n in root if n.tag == "node" and n.get("name") == "outInfo"), None)
    if out is None:
        return streams
    for node in out:
        if node.tag != "node" or not (node.get("name") or "").lstrip("-").isdigit():
            continue
        s = {}
        for a in node.iter("attr"):
            s[a.get("key")] = (a.text or "").strip()
        d = {"type": s.get("typeIdentifier", ""), "name": s.get("originalOutputName", "")}
        if s.get("sizeX", "").isdigit() and s.get("sizeY", "").isdigit():
            d["width"], d["height"] = int(s["sizeX"]), int(s["sizeY"])
        if "source" in s:
            d["source"] = s["source"]
        streams[int(node.get("name"))] = d
    return streams


@register_reader
class Aedat4Reader(Reader):
    """Options: ``threads`` (packets decoded in parallel; default min(4, CPUs) for compressed files,
    1 for uncompressed ones)."""
    description = "an AEDAT 4.0 file"
    magic = (MAGIC,)
    container_keys = frozenset({"aedat_version", "compression", "streams", "info_xml", "data_table_position"})
    name = "aedat4"
    extensions = (".aedat4",)
    seekable = True

    def __init__(self, path, **options):
        super().__init__(path, **options)
        self._mm = None
        self._f = open(self.path, "rb")
        self._size = os.fstat(self._f.fileno()).st_size
        head = self._f.read(len(MAGIC) + 4)
        if head[:len(MAGIC)] != MAGIC:
            if head and len(head) < len(MAGIC) and MAGIC.startswith(head):
                self.truncated("file ends inside the AEDAT 4.0 magic", len(head))
            self.fail(f"not an AEDAT 4.0 file (magic {head[:len(MAGIC)]!r})", 0)
        if len(head) < len(MAGIC) + 4:
            self.truncated("file ends before the IOHeader size", len(MAGIC))
        (n,) = struct.unpack_from("<I", head, len(MAGIC))
        if n > self._size - len(MAGIC) - 4:
            self.truncated(f"IOHeader of {n} bytes runs past the end of the file", len(MAGIC))
        hbuf = self._f.read(n)
        try:
            h = fb.root(hbuf, identifier=None)
            self.compression = h.scalar(0, "i", 0)
            self.data_table_position = h.scalar(1, "q", -1)
            info = h.string(2) or ""
        except (fb.FlatError, struct.error) as e:
            self.fail(f"corrupt IOHeader ({e})", len(MAGIC) + 4 + (getattr(e, "offset", 0) or 0))
        self._decompress = _decompressor(self.compression)
        if self._decompress is None:
            self.fail(f"unknown compression type {self.compression}", len(MAGIC) + 4)
        try:
            self.streams = parse_info(info)
        except ET.ParseError as e:
            self.fail(f"IOHeader info node is not valid XML ({e})", len(MAGIC) + 4)
        self.data_start = len(MAGIC) + 4 + n
        self.meta.update({"aedat_version": "4.0", "compression": COMPRESSION_NAME[self.compression],
                          "streams": self.streams, "info_xml": info,
                          "data_table_position": self.data_table_position})
        for s in self.streams.values():
            if s["type"] == "EVTS" and "width" in s:
                self.width, self.height = s["width"], s["height"]
                break
        src = next((s["source"] for s in self.streams.values() if "source" in s), None)
        if src:
            self.camera, _, serial = src.partition("_")
            self.serial = serial or None
        self.table = self._read_table()
        self.seekable = self.table is not None
        if self.compression == 0 and self._size:
            import mmap
            self._mm = memoryview(mmap.mmap(self._f.fileno(), 0, access=mmap.ACCESS_READ))

    # ------------------------------------------------------------------ packet index

    def _read_table(self):
        """The FileDataTable as a structured array (offset of packet header, stream, size, n, t0, t1),
        or None (no table, or a damaged one: then counted and the file is scanned instead)."""
        pos = self.data_table_position
        if pos < 0:
            return None
        if pos >= self._size and pos >= self.data_start:
            return None   # the file was cut before its table: scanned (the cut is counted there)
        if pos < self.data_start:
            self.skipped["bad_data_table"] += 1
            return None
        self._f.seek(pos)
        raw = self._f.read()
        try:
            body = self._decompress(raw)
            t = fb.root(body, size_prefixed=True, identifier=b"FTAB")
            cols = t.table_vector_columns(0, {"off": (0, "<i8", 0), "sid": (1, "<i4", 0),
                                              "n": (2, "<i8", 0), "t0": (3, "<i8", 0), "t1": (4, "<i8", 0)})
            # PacketHeader is an inline struct {int32 StreamID; int32 Size}: read Size at slot offset + 4
            sz = t.table_vector_columns(0, {"size": (1, "<i8", 0)})["size"] >> 32
        except Exception:  # noqa: BLE001 - any decoding failure of the table means: scan instead
            self.skipped["bad_data_table"] += 1
            return None
        tab = np.zeros(len(cols["off"]), [("pos", "<i8"), ("sid", "<i4"), ("size", "<i8"), ("n", "<i8"),
                                          ("t0", "<i8"), ("t1", "<i8")])
        tab["pos"] = cols["off"] - 8
        tab["sid"], tab["size"], tab["n"] = cols["sid"], sz, cols["n"]
        tab["t0"], tab["t1"] = cols["t0"], cols["t1"]
        ok = (tab["pos"] >= self.data_start) & (tab["pos"] + 8 + tab["size"] <= pos) & (tab["size"] >= 0)
        if not ok.all():
            self.skipped["bad_data_table"] += 1
            return None
        return tab

    def _scan(self):
        """(offset, stream id, size) of each packet, read front to back."""
        pos = self.data_start
        end = self.data_table_position if self.data_table_position >= self.data_start else self._size
        end = min(end, self._size)
        while pos < end:
            self._f.seek(pos)
            hdr = self._f.read(8)
            if len(hdr) < 8:
                self.cut(end - pos, "file ends inside a packet header", pos)
                return
            sid, size = struct.unpack("<iI", hdr)
            if pos + 8 + size > end:
                self.cut(end - pos, f"packet of {size} bytes (stream {sid}) runs past the end of the data", pos)
                return
            yield pos, sid, size
            pos += 8 + size

    # ------------------------------------------------------------------ decoding
    #
    # Packets are independent (each is its own compressed flatbuffer). With ``threads`` > 1 (the default
    # for compressed files: min(4, CPUs)) they are read, decompressed and decoded in a thread pool
    # (lz4 / zstandard and the numba kernel release the GIL) with a bounded window of 2 x threads
    # packets in flight; results are consumed in file order, so side streams and skip counts are
    # booked in order by this thread only. Uncompressed files are memory-mapped and decoded in this
    # thread: a packet body is decoded without a copy and there is nothing to overlap.

    def blocks(self, start_us=None):
        self.reset_extras()
        if self.table is not None:
            tab = self.table
            i0 = 0
            if start_us is not None:
                ev = np.flatnonzero((tab["t1"] >= start_us) & np.isin(tab["sid"], self._event_ids()))
                i0 = int(ev[0]) if len(ev) else len(tab)
            packets = ((int(r["pos"]), int(r["sid"]), int(r["size"])) for r in tab[i0:])
        else:
            packets = self._scan()
        default = 1 if self.compression == 0 else min(4, os.cpu_count() or 1)
        threads = int(self.options.get("threads", default))
        if threads <= 1:
            for pos, sid, size in packets:
                out = self._record(self._decode_packet(pos, sid, size))
                if out is not None:
                    yield out
            return
        from concurrent.futures import ThreadPoolExecutor
        from collections import deque
        pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="aedat4")
        window = deque()
        try:
            for pos, sid, size in packets:
                window.append(pool.submit(self._decode_packet, pos, sid, size))
                if len(window) >= 2 * threads:
                    out = self._record(window.popleft().result())
                    if out is not None:
                        yield out
            while window:
                out = self._record(window.popleft().result())
                if out is not None:
                    yield out
        finally:
            for f in window:
                f.cancel()
            pool.shutdown(wait=True)

    def _event_ids(self):
        return [k for k, s in self.streams.items() if s["type"] == "EVTS"]

    def _record(self, result):
        """Book one decoded packet (in file order): side streams, skip counts; return its events."""
        kind, value, skips, pos = result
        for reason, n in skips:
            self.skipped[reason] += n
        if kind == "truncated":
            self.cut(max(0, self._size - pos), "file ends inside a packet body", pos)
            return None
        if kind == "events":
            return value if len(value) else None
        if kind == "imu":
            self.imu.append(value)
        elif kind == "triggers":
            self.triggers.append(value)
        elif kind == "frame":
            self.frames.append(value)
        return None

    def _decode_packet(self, pos, sid, size):
        """(kind, value, [(skip reason, count)], pos) for the packet at ``pos``; touches no reader state."""
        if self._mm is not None:
            raw = self._mm[pos + 8:pos + 8 + size]
        else:
            raw = os.pread(self._f.fileno(), size, pos + 8)
        if len(raw) < size:
            return "truncated", None, [], pos
        stream = self.streams.get(sid)
        if stream is None:
            return None, None, [("unknown_stream", 1)], pos
        try:
            body = self._decompress(raw)
        except Exception:  # noqa: BLE001 - lz4 / zstd raise their own types
            return None, None, [("bad_compression", 1)], pos
        kind = stream["type"]
        try:
            if fb.identifier_of(body, True) != kind.encode():
                return None, None, [("identifier_mismatch", 1)], pos
            r = fb.root(body, size_prefixed=True)
            if kind == "EVTS":
                ev, bad = _events(r, stream)
                return "events", ev, [("out_of_range", bad)] if bad else [], pos
            if kind == "IMUS":
                return "imu", _imu(r), [], pos
            if kind == "TRIG":
                return "triggers", _triggers(r), [], pos
            if kind == "FRME":
                f = _frame(r)
                return ("frame", f, [], pos) if f is not None else (None, None, [("bad_frame", 1)], pos)
            return None, None, [("unsupported_stream", 1)], pos
        except (fb.FlatError, struct.error, ValueError):
            return None, None, [("bad_packet", 1)], pos

    def close(self):
        self._f.close()


@numba.njit(cache=True, nogil=True)
def _event_kernel(words, out, width, height):
    """EventPacket structs (viewed as int64 pairs: t, then x | y << 16 | on << 32) -> ``out`` (the
    project's packed record), dropping coordinates outside the sensor. Returns (kept, dropped)."""
    n = min(words.shape[0] // 2, out.shape[0])
    j = 0
    bad = 0
    for i in range(n):
        v = words[2 * i + 1]
        x = v & 0xFFFF          # int16 on the wire: a negative value reads >= 32768, so out of range
        y = (v >> 16) & 0xFFFF
        if x >= width or y >= height:
            bad += 1
            continue
        out[j].t = words[2 * i]
        out[j].x = x
        out[j].y = y
        out[j].p = 1 if (v >> 32) & 0xFF else 0
        j += 1
    return j, bad


def _events(r, stream):
    v = r.vector(0, FB_EVENT.itemsize)
    if v is None:
        return np.empty(0, EVENT_DTYPE), 0
    start, n = v
    words = np.frombuffer(r.buf, "<i8", 2 * n, start)
    if not words.flags.aligned:
        words = words.copy()
    out = np.empty(n, EVENT_DTYPE)
    w = stream.get("width") or 32768
    h = stream.get("height") or 32768
    k, bad = _event_kernel(words, out, min(w, 32768), min(h, 32768))
    return (out if k == n else out[:k]), bad


def _imu(r):
    cols = r.table_vector_columns(0, {k: (s, "<i8" if k == "t" else "<f4", 0) for k, s in IMU_SLOTS.items()})
    a = np.zeros(len(cols["t"]), IMU_DTYPE)
    for k in IMU_SLOTS:
        a[k] = cols[k]
    return a


def _triggers(r):
    cols = r.table_vector_columns(0, {"t": (0, "<i8", 0), "source": (1, "i1", 0)})
    a = np.zeros(len(cols["t"]), TRIGGER_DTYPE)
    a["t"], a["kind"] = cols["t"], cols["source"]
    return a


def _frame(r):
    fmt = r.scalar(5, "b", 0)
    w, h = r.scalar(6, "h", 0), r.scalar(7, "h", 0)
    if fmt not in FRAME_FORMATS or w <= 0 or h <= 0:
        return None
    ch, dt = FRAME_FORMATS[fmt]
    px = r.bytes(10) or b""
    if len(px) != w * h * ch * np.dtype(dt).itemsize:
        return None
    img = np.frombuffer(px, np.dtype(dt).newbyteorder("<")).astype(dt).reshape((h, w, ch) if ch > 1 else (h, w))
    if ch == 4:
        img = img[:, :, :3]  # keep BGR; the alpha plane carries nothing from a camera
    return Frame(t=r.scalar(0, "q", 0), image=img, t_exposure_start=r.scalar(3, "q", 0),
                 t_exposure_end=r.scalar(4, "q", 0), x0=r.scalar(8, "h", 0), y0=r.scalar(9, "h", 0))


# ---------------------------------------------------------------------- writer

_STREAMS = ((0, "events", "EVTS", "Array of events (polarity ON/OFF)."),
            (1, "frames", "FRME", "Standard frame (8-bit image)."),
            (2, "imu", "IMUS", "Inertial Measurement Unit data samples."),
            (3, "triggers", "TRIG", "External triggers and special signals."))
_STREAM_ID = {s[1]: s[0] for s in _STREAMS}
_IMU_RECORD = np.dtype([("t", "<i8"), ("temp", "<f4"), ("ax", "<f4"), ("ay", "<f4"), ("az", "<f4"),
                        ("gx", "<f4"), ("gy", "<f4"), ("gz", "<f4"), ("mx", "<f4"), ("my", "<f4"), ("mz", "<f4")])
_TRIG_RECORD = np.dtype([("t", "<i8"), ("source", "i1")])
_TABLE_RECORD = np.dtype([("off", "<i8"), ("n", "<i8"), ("t0", "<i8"), ("t1", "<i8"), ("sid", "<i4"),
                          ("size", "<i4")])


def _info_xml(width, height, compression, source):
    comp = COMPRESSION_NAME[compression].upper()
    lines = ['<dv version="2.0">', '    <node name="outInfo" path="/mainloop/Recorder/outInfo/">']
    for sid, name, ident, desc in _STREAMS:
        p = f"/mainloop/Recorder/outInfo/{sid}/"
        lines += [f'        <node name="{sid}" path="{p}">',
                  f'            <attr key="compression" type="string">{comp}</attr>',
                  '            <attr key="originalModuleName" type="string">mahowald</attr>',
                  f'            <attr key="originalOutputName" type="string">{name}</attr>',
                  f'            <attr key="typeDescription" type="string">{escape(desc)}</attr>',
                  f'            <attr key="typeIdentifier" type="string">{ident}</attr>',
                  f'            <node name="info" path="{p}info/">']
        if ident in ("EVTS", "FRME"):
            lines += [f'                <attr key="sizeX" type="int">{int(width)}</attr>',
                      f'                <attr key="sizeY" type="int">{int(height)}</attr>']
        lines += [f'                <attr key="source" type="string">{escape(source)}</attr>',
                  '            </node>', '        </node>']
    lines += ['    </node>', '</dv>', '']
    return "\n".join(lines)


@register_writer
class Aedat4Writer(Writer):
    """Options: ``compression`` ("none", "lz4" (default), "lz4_high", "zstd", "zstd_high"),
    ``packet_events`` (events per EVTS packet, default 32768). Declares four streams (0 events, 1 frames,
    2 imu, 3 triggers), writes a data table at close. Trigger ``value`` has no AEDAT 4 field and is
    dropped; a ``kind`` outside the TriggerSource codes (0..9) is counted in ``unwritten["triggers"]``."""
    name = "aedat4"
    extensions = (".aedat4",)

    def __init__(self, path, width, height, meta=None, **options):
        super().__init__(path, width, height, meta, **options)
        if width is None or height is None:
            raise EventIOError("AEDAT 4.0 needs the sensor width and height", self.path)
        comp = options.get("compression", "lz4")
        if comp not in COMPRESSION:
            raise EventIOError(f"compression must be one of {sorted(COMPRESSION)}, not {comp!r}", self.path)
        self.compression = COMPRESSION[comp]
        self._compress = _compressor(self.compression)
        self.packet_events = int(options.get("packet_events", 32768))
        source = str(self.meta.get("camera") or "mahowald")
        if self.meta.get("serial"):
            source += "_" + str(self.meta["serial"])
        header = fb.build([(0, "i", self.compression), (1, "q", -1),
                           (2, "str", _info_xml(width, height, self.compression, source))], b"IOHE")
        # remember where dataTablePosition sits, to patch it at close (the header keeps its size)
        t = fb.root(header)
        self._dtp_at = len(MAGIC) + 4 + t.pos + t.field_offset(1)
        self._f = self._open()
        self._f.write(MAGIC + struct.pack("<I", len(header)) + header)
        self._table = []

    def _packet(self, sid, fields, ident, n, t0, t1):
        body = self._compress(fb.build(fields, ident, size_prefixed=True))
        pos = self._f.tell()
        self._f.write(struct.pack("<iI", sid, len(body)))
        self._f.write(body)
        self._table.append((pos + 8, n, t0, t1, sid, len(body)))

    def write_events(self, events):
        step = self.packet_events
        for i in range(0, len(events), step):
            e = events[i:i + step]
            s = np.zeros(len(e), FB_EVENT)
            s["t"], s["x"], s["y"], s["on"] = e["t"], e["x"], e["y"], e["p"] != 0
            self._packet(0, [(0, "structs", s)], b"EVTS", len(e), int(e["t"][0]), int(e["t"][-1]))

    def write_imu(self, imu):
        for i in range(0, len(imu), 4096):
            a = imu[i:i + 4096]
            rec = np.zeros(len(a), _IMU_RECORD)
            for k in IMU_SLOTS:
                rec[k] = a[k]
            self._packet(2, [(0, "tables", (rec, IMU_SLOTS))], b"IMUS", len(a), int(a["t"][0]), int(a["t"][-1]))

    def write_triggers(self, triggers):
        for i in range(0, len(triggers), 4096):
            a = triggers[i:i + 4096]
            ok = (a["kind"] >= 0) & (a["kind"] <= 9)
            if not ok.all():  # not a TriggerSource code: AEDAT 4 cannot say what it was
                self.unwritten["triggers"] += int((~ok).sum())
                a = a[ok]
                if not len(a):
                    continue
            rec = np.zeros(len(a), _TRIG_RECORD)
            rec["t"], rec["source"] = a["t"], a["kind"]
            self._packet(3, [(0, "tables", (rec, {"t": 0, "source": 1}))], b"TRIG", len(a),
                         int(a["t"][0]), int(a["t"][-1]))

    def write_frames(self, frames):
        for fr in frames:
            img = np.asarray(fr.image)
            if img.dtype not in (np.uint8, np.uint16) or img.ndim not in (2, 3) or \
                    (img.ndim == 3 and img.shape[2] not in (1, 3, 4)):
                raise EventIOError(f"frames must be HxW or HxWxC uint8/uint16, got {img.dtype} {img.shape}",
                                   self.path)
            ch = 1 if img.ndim == 2 else img.shape[2]
            fmt = {(1, 1): 0, (1, 2): 2, (3, 1): 16, (3, 2): 18, (4, 1): 24, (4, 2): 26}[(ch, img.itemsize)]
            h, w = img.shape[:2]
            ts = int(fr.t)
            es = ts if fr.t_exposure_start is None else int(fr.t_exposure_start)
            ee = ts if fr.t_exposure_end is None else int(fr.t_exposure_end)
            fields = [(0, "q", ts), (1, "q", es), (2, "q", ee), (3, "q", es), (4, "q", ee), (5, "b", fmt),
                      (6, "h", w), (7, "h", h), (8, "h", int(fr.x0)), (9, "h", int(fr.y0)),
                      (10, "bytes", np.ascontiguousarray(img).astype(img.dtype.newbyteorder("<")).tobytes())]
            self._packet(1, fields, b"FRME", 1, ts, ts)

    def _finish(self):
        pos = self._f.tell()
        rec = np.zeros(len(self._table), _TABLE_RECORD)
        if self._table:
            rec[:] = [tuple(r) for r in self._table]
        slots = {"off": 0, "sid": 1, "n": 2, "t0": 3, "t1": 4}  # "size" follows "sid" inside the struct
        self._f.write(self._compress(fb.build([(0, "tables", (rec, slots))], b"FTAB", size_prefixed=True)))
        self._f.seek(self._dtp_at)
        self._f.write(struct.pack("<q", pos))
