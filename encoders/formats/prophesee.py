"""Prophesee files: RAW (``%`` text header, then EVT 2.0 / 2.1 / 3.0 words) and DAT (``%`` header, then fixed
8-byte CD records). Readers and writers for both; the word codecs live in ``encoders.codecs``.

RAW header: lines ``% key value`` (every line lands in ``reader.meta``, the raw lines in
``meta["header_lines"]``), ended by ``% end`` or by the first line that is not ``% ``-prefixed text.
The encoding comes from ``% format EVT3;height=720;width=1280`` (options ``height``, ``width``,
``endianness=legacy`` for EVT 2.1) or ``% evt 3.0``; the geometry from ``% geometry WxH``, the ``format``
options or ``% width`` / ``% height``, else from the sensor generation (``% sensor_generation`` /
``% generation`` or the ``plugin_name``): Gen3 640x480, Gen4 / Gen4.1 / IMX636 1280x720, GenX320 320x320.
"""
from __future__ import annotations

import datetime
import functools
import os
import re

import numba
import numpy as np

from ..codecs.evt2 import Evt2Decoder, Evt2Encoder, Evt21Decoder
from ..codecs.evt3 import Evt3Decoder, Evt3Encoder
from ..events import EVENT_DTYPE
from . import register_reader, register_writer
from .base import EVENT_BUFFERS, MAP_FROM_BYTES, Reader, Writer, map_file, scratch_bytes

READ_BLOCK_BYTES = 8 << 20   # bytes of words decoded per step (multiple of 8: whole words of any encoding)
_MAX_HEADER_LINE = 4096

_ENCODINGS = {"evt2": "2.0", "evt2.0": "2.0", "2.0": "2.0", "2": "2.0",
              "evt21": "2.1", "evt2.1": "2.1", "2.1": "2.1",
              "evt3": "3.0", "evt3.0": "3.0", "3.0": "3.0", "3": "3.0"}

# sensor generation -> (width, height), for headers that do not state the geometry
_GENERATION_GEOMETRY = (
    (re.compile(r"genx320|gen_x320|320"), (320, 320)),
    (re.compile(r"imx636|imx646|gen4|gen41|gen4\.1|gen4\.2|evk4|^4(\.\d)?$"), (1280, 720)),
    (re.compile(r"gen3|gen31|gen3\.1|^3(\.\d)?$"), (640, 480)),
)


# a run of header lines: "% " and ASCII text, or a bare "%"; each line up to its newline
_HEADER_RUN = re.compile(rb"(?:%(?: [\x00-\x09\x0b-\x7f]*|\r*)\n)*")


def parse_percent_header(f, path, require_end=False):
    """Read ``% key value`` lines from the start of open binary file ``f``.

    Returns (lines, data offset): ``lines`` without the ``% `` prefix and newline, and the offset of the first
    byte after the header (after ``% end`` when present). ``f`` is left at that offset. The header is parsed
    from one 4 KiB read (longer headers are read in growing pieces)."""
    f.seek(0)
    want = 1 << 12
    buf = f.read(want)
    got = _fast_header(buf, len(buf) < want)
    if got is not None:
        lines, offset, ended = got
        if require_end and not ended:
            raise _header_error(path, offset, "no '% end' line")
        f.seek(offset)
        return lines, offset
    return _slow_header(f, path, require_end, buf, want)


def _fast_header(buf, eof):
    """The header of ``buf`` by one regular-expression match: (lines, offset, ended by '% end'), or None
    where the general loop must decide (a header running past the buffer, an overlong, cut or binary line)."""
    end = _HEADER_RUN.match(buf).end()
    if (end == len(buf) and not eof) or buf.startswith(b"%", end):
        return None
    if not end:
        return [], 0, False
    if end > _MAX_HEADER_LINE:   # a line may be too long: the general loop says so
        return None
    raw = buf[:end].decode("ascii").split("\n")
    raw.pop()                    # after the last newline
    lines = [line[1:].strip() for line in raw]
    if "end" in lines:           # '% end' closes the header: the data start after its line
        k = lines.index("end")
        return lines[:k], sum(map(len, raw[:k + 1])) + k + 1, True
    return lines, end, False


def _slow_header(f, path, require_end, buf, want):
    lines = []
    eof = len(buf) < want
    offset = 0   # of buf[pos] in the file (buf always starts at file offset 0)
    pos = 0
    while True:
        nl = buf.find(b"\n", pos, pos + _MAX_HEADER_LINE)
        while nl < 0 and not eof and len(buf) - pos < _MAX_HEADER_LINE:
            want *= 4
            more = f.read(want)
            eof = len(more) < want
            buf += more
            nl = buf.find(b"\n", pos, pos + _MAX_HEADER_LINE)
        line = buf[pos:nl + 1] if nl >= 0 else buf[pos:pos + _MAX_HEADER_LINE]
        if not (line.startswith(b"% ") or line.rstrip(b"\r\n") == b"%"):
            break
        if nl < 0:
            if len(line) >= _MAX_HEADER_LINE:
                raise _header_error(path, offset, "header line longer than 4096 bytes (corrupted header?)")
            raise _truncated(path, offset + len(line), "file ends inside the '%' header")
        try:
            text = line[1:].decode("ascii").strip()
        except UnicodeDecodeError:  # binary data that happens to start with "% ": the header is over
            break
        pos = nl + 1
        offset = pos
        if text == "end":
            f.seek(offset)
            return lines, offset
        lines.append(text)
    if require_end:
        raise _header_error(path, offset, "no '% end' line")
    f.seek(offset)
    return lines, offset


def _header_error(path, offset, msg):
    from ..errors import FormatError
    return FormatError(msg, path, offset)


def _truncated(path, offset, msg):
    from ..errors import TruncatedFileError
    return TruncatedFileError(msg, path, offset)


def header_dict(lines) -> dict:
    meta = {}
    for text in lines:
        key, _, value = text.partition(" ")
        if key:
            meta[key] = value.strip()
    return meta


_GEOMETRY = re.compile(r"\s*(\d+)\s*[xX]\s*(\d+)\s*")


def geometry_from_header(meta: dict):
    """(width, height, where it came from) from a RAW/DAT header dict; (None, None, None) when unknown."""
    g = meta.get("geometry")
    m = _GEOMETRY.fullmatch(g) if g else None
    if m:
        return int(m.group(1)), int(m.group(2)), "geometry"
    fmt = meta.get("format")
    opts = format_options(fmt)[1] if fmt and ";" in fmt else {}
    if "width" in opts and "height" in opts and opts["width"].isdigit() and opts["height"].isdigit():
        return int(opts["width"]), int(opts["height"]), "format"
    w, h = meta.get("width", meta.get("Width", "")), meta.get("height", meta.get("Height", ""))
    if w.isdigit() and h.isdigit():
        return int(w), int(h), "width/height"
    for key in ("sensor_generation", "generation", "plugin_name"):
        v = meta.get(key)
        wh = _generation_geometry(v) if v else None
        if wh is not None:
            return wh[0], wh[1], key
    return None, None, None


@functools.lru_cache(maxsize=64)
def _generation_geometry(value: str):
    """(width, height) that a sensor generation or plugin name implies, or None (a few names recur)."""
    v = value.lower()
    for pattern, wh in _GENERATION_GEOMETRY:
        if pattern.search(v):
            return wh
    return None


def format_options(value: str):
    """``"EVT3;height=720;width=1280"`` -> ("EVT3", {"height": "720", "width": "1280"})."""
    parts = [s.strip() for s in value.split(";")]
    opts = {}
    for s in parts[1:]:
        k, _, v = s.partition("=")
        if k:
            opts[k.strip().lower()] = v.strip()
    return parts[0], opts


@register_reader
class RawReader(Reader):
    """Prophesee RAW (EVT 2.0, 2.1, 3.0). Triggers -> ``self.triggers`` (``kind`` = channel id, ``value`` =
    edge). Skipped words are counted per reason (``evt3_others``, ``evt2_reserved``, ...), as are the
    bytes of an incomplete last word (``truncated_bytes``). Not seekable (EVT words carry relative state)."""
    description = "a Prophesee RAW file"
    container_keys = frozenset({"header_lines", "geometry_source", "evt", "format", "end", "encoding",
                                "t0"})
    name = "prophesee_raw"
    extensions = (".raw",)
    block_events = 1 << 18   # chunks that stay in cache while the consumer reads them: faster than 1 M

    def __init__(self, path, **options):
        super().__init__(path, **options)
        # unbuffered (reads go straight into numpy buffers), kept for read_all: one open per file
        self._f = f = open(self.path, "rb", buffering=0)
        try:
            lines, self.data_offset = parse_percent_header(f, self.path)
        except BaseException:
            f.close()
            raise
        if not lines:
            f.close()
            self.fail("no '%' header (not a Prophesee RAW file?)", 0)
        self.meta = header_dict(lines)
        self.meta["header_lines"] = lines
        fmt_name, fmt_opts = format_options(self.meta.get("format", ""))
        enc = _ENCODINGS.get(fmt_name.lower()) if fmt_name else None
        if enc is None and "evt" in self.meta:
            enc = _ENCODINGS.get(self.meta["evt"].lower())
            if enc is None:
                self.fail(f"unsupported event encoding '% evt {self.meta['evt']}' (known: 2.0, 2.1, 3.0)", 0)
        if enc is None:
            if fmt_name:
                self.fail(f"unsupported event encoding '% format {self.meta['format']}'", 0)
            self.fail("the header names no event encoding ('% evt' or '% format' line)", 0)
        self.encoding = enc
        self.variant = f"evt{enc}"
        self.meta["encoding"] = self.variant
        self.legacy = fmt_opts.get("endianness", "").lower() == "legacy"
        self.width, self.height, src = geometry_from_header(self.meta)
        self.width = options.get("width", self.width)
        self.height = options.get("height", self.height)
        self.meta["geometry_source"] = src if "width" not in options else "option"
        self.camera = self.meta.get("plugin_name") or self.meta.get("camera_integrator_name")
        self.time_offset = _time_offset(self.meta, self.path)
        self.serial = self.meta.get("serial_number")

    @classmethod
    def claims(cls, head):
        return head.startswith(b"% ") and (b"% evt " in head or b"% format EVT" in head)

    def decoder(self):
        """A fresh word decoder for this file's encoding and geometry."""
        kw = dict(width=self.width, height=self.height, chunk_events=self.block_events,
                  time_base=self.time_offset)
        if self.encoding == "3.0":
            return Evt3Decoder(**kw)
        if self.encoding == "2.1":
            return Evt21Decoder(legacy=self.legacy, **kw)
        return Evt2Decoder(**kw)

    def blocks(self, start_us=None):
        self.skipped.clear()
        dec = self.decoder()
        for ev in dec.iter_decode_stream(self._read_blocks()):
            self._take_extras(dec)
            yield ev
        self._finish(dec)

    def _finish(self, dec):
        n = dec.finish()
        self._take_extras(dec)
        if n and self.strict:
            self.truncated(f"file ends inside a word ({n} trailing bytes)", os.path.getsize(self.path) - n)

    def read_all(self):
        """Every event in one array, decoded straight into it (the ``encoders.read`` path) from the file's
        memory map (``MAP_FROM_BYTES`` and more: no copy of the words; below, the payload is read into one
        reused buffer), into a reusable output array (``EventBuffers``). Returns (events, backward time
        steps)."""
        self.skipped.clear()
        self.reset_extras()
        dec = self.decoder()
        payload = max(0, os.fstat(self._f.fileno()).st_size - self.data_offset)
        per_word = 2 if self.encoding == "3.0" else 4   # bytes per event of typical data
        if payload >= MAP_FROM_BYTES:
            src = (map_file(self._f, self.data_offset, payload),)
        else:   # one read into this thread's reused buffer (the payload as big as the file was a moment ago)
            buf = scratch_bytes(payload)
            self._f.seek(self.data_offset)
            src = (buf[:self._f.readinto(buf)],)
        ev = dec.decode_all(src, payload // per_word + 16, EVENT_BUFFERS.events)
        self._finish(dec)
        return ev, dec.backward_steps

    def close(self):
        self._f.close()

    def _read_blocks(self):
        """The payload in READ_BLOCK_BYTES pieces, read into one buffer of its own (constant memory; not the
        thread's scratch buffer: a suspended ``blocks()`` generator could see it overwritten)."""
        with open(self.path, "rb") as f:   # a handle of its own (several passes may be open)
            yield from self._pieces(f)

    def _pieces(self, f):
        size = os.fstat(f.fileno()).st_size - self.data_offset
        n = max(8, min(READ_BLOCK_BYTES, size))
        buf = np.empty(n, np.uint8)
        f.seek(self.data_offset)
        while True:
            n = f.readinto(buf)
            if not n:
                break
            yield buf[:n]

    def _take_extras(self, dec):
        if dec.triggers:
            self.triggers.extend(dec.triggers)
            dec.triggers.clear()
        if dec.skipped:
            self.skipped.update(dec.skipped)
            dec.skipped.clear()


# header line of a time origin: add it to every decoded time. faery writes ``% t0`` in RAW and ``% T0`` in DAT
# headers (zero_t0); so does this project's writer, so the two read each other's files with absolute times
TIME_OFFSET_KEY = "t0"
DAT_TIME_OFFSET_KEY = "T0"


def _time_offset(meta, path) -> int:
    v = meta.get(TIME_OFFSET_KEY, meta.get(DAT_TIME_OFFSET_KEY))
    if v is None:
        return 0
    try:
        return int(v)
    except ValueError:
        from ..errors import FormatError
        raise FormatError(f"'% {TIME_OFFSET_KEY} {v}' is not an integer", path, 0) from None


def _header_lines(kind_line, width, height, meta, extra):
    now = datetime.datetime.now().strftime("%Y-%m-%d %H:%M:%S")
    own = {"date": now, "integrator_name": (meta or {}).get("integrator_name", "mahowald")}
    own.update(extra)
    if width and height:
        own["geometry"] = f"{int(width)}x{int(height)}"
    taken = {k.lower() for k in own} | {"header_lines", "geometry_source", "evt", "format", "end", "version",
                                        "width", "height", "geometry", "encoding", TIME_OFFSET_KEY,
                                        DAT_TIME_OFFSET_KEY.lower()}
    for k, v in (meta or {}).items():
        if k.lower() in taken or not isinstance(v, (str, int, float)):
            continue
        v = str(v)
        if "\n" in v or not k.replace("_", "").isalnum():
            continue
        own[k] = v
    lines = ([kind_line] if kind_line else []) + [f"% {k} {v}" for k, v in own.items()]
    return ("\n".join(lines) + "\n").encode("ascii", "replace")


OFFSET_FROM_US = 1 << 32   # a first event at or after this (71.6 min: epoch times, not a sensor clock) is written
                           # relative to itself, the offset going into the header (``% t0``, ``% T0`` in DAT)


def _offset_for(t0: int) -> int:
    return int(t0) if t0 >= OFFSET_FROM_US else 0


@register_writer
class RawWriter(Writer):
    """Prophesee RAW writer, EVT 3.0 by default (option ``evt="2.0"`` / ``"2.1"`` for the others), streaming
    chunk by chunk. Header: ``% evt``, ``% format EVTn;height=H;width=W``, ``% geometry WxH``, the scalar
    items of ``meta`` (``encoders.write`` passes recording facts only, never the source container's layout),
    then ``% end``. Times from a sensor clock are written as they are; a recording whose first event is at
    or after 2**32 us (epoch times, as DV / AEDAT 4 and ROS give) is written relative to its first event,
    with ``% t0 <first event>`` in the header (faery's key), which the reader adds back (without it, walking
    the EVT 3.0 time base up from 0 to 1.6e15 us takes ~190 M TIME_HIGH words). Triggers are not written
    (counted in ``unwritten``)."""
    name = "prophesee_raw"
    extensions = (".raw",)

    def __init__(self, path, width, height, meta=None, evt: str = "3.0", **options):
        super().__init__(path, width, height, meta, **options)
        evt = _ENCODINGS.get(str(evt).lower())
        if evt is None:
            raise ValueError("evt must be '2.0', '2.1' or '3.0'")
        for v in (width, height):
            if v is not None and not 0 < int(v) <= 2048:
                raise ValueError("Prophesee EVT encodings hold sensors up to 2048x2048")
        self.evt = evt
        fmt = {"3.0": "EVT3", "2.0": "EVT2", "2.1": "EVT21"}[evt]
        self._extra = {"evt": evt}
        if width and height:
            self._extra["format"] = f"{fmt};height={int(height)};width={int(width)}"
        else:
            self._extra["format"] = fmt
        self._enc = None
        self._f = self._open()   # the header follows once the first time (hence the offset) is known

    def _start(self, t0):
        offset = _offset_for(t0)
        extra = dict(self._extra)
        if offset:
            extra[TIME_OFFSET_KEY] = str(offset)
        self._f.write(_header_lines(None, self.width, self.height, self.meta, extra) + b"% end\n")
        self._enc = Evt3Encoder(time_base=offset) if self.evt == "3.0" else Evt2Encoder(self.evt, time_base=offset)

    def write_events(self, events):
        if len(events):
            if self._enc is None:
                self._start(int(events["t"][0]))
            self._f.write(self._enc.encode(events))

    def _finish(self):
        if self._enc is None:
            self._start(0)


# --- DAT ---------------------------------------------------------------------------------------------------

_DAT_CD_TYPES = (0x00, 0x0C)   # Event2D ("TD") and EventCD records
_DAT_RECORD = np.dtype([("t", "<u4"), ("d", "<u4")])


@numba.njit(cache=True, nogil=True)
def _unpack_dat(rec_t, rec_d, out, xmask, yshift, ymask, pshift, t_offset, state, want_max):
    """Records -> events, with the time-order check (and, with ``want_max``, the largest x / y: the geometry
    of a header without one) fused in: one pass. ``state`` = [previous time, backward steps, max x, max y],
    carried from call to call."""
    n = min(rec_t.shape[0], out.shape[0])
    tprev = state[0]
    back = state[1]
    mx = state[2]
    my = state[3]
    for i in range(n):
        d = np.int64(rec_d[i])
        t = np.int64(rec_t[i]) + t_offset
        x = d & xmask
        y = (d >> yshift) & ymask
        r = out[i]
        r.t = t
        r.x = x
        r.y = y
        r.p = (d >> pshift) & 1
        back += t < tprev
        tprev = t
        if want_max:
            mx = max(mx, x)
            my = max(my, y)
    state[0] = tprev
    state[1] = back
    state[2] = mx
    state[3] = my
    return n


@register_reader
class DatReader(Reader):
    """Prophesee DAT: ``%`` header lines, then two bytes (event type, event size = 8), then records of
    32-bit time (us) and 32-bit packed address. ``% Version 2`` and later pack x in bits 0..13, y in
    14..27, polarity in bit 28; older versions (no ``Version`` line, or < 2) x in 0..8, y in 9..16,
    polarity in bit 17 (the ATIS loaders' convention). Times are 32-bit (71.6 minutes), not unwrapped;
    ``% T0`` (written by faery and by this project's writer for times beyond 32 bits, e.g. epoch times) is
    added to every time. Geometry from ``% Width`` / ``% Height`` (or ``% geometry``), else max + 1 over the
    file (found while decoding by ``encoders.read``, or by a scan when asked first). Seekable by bisection
    on the record times. A trailing partial record is counted in ``skipped["truncated_bytes"]``."""
    description = "a Prophesee DAT file"
    magic = (b"% Data file containing",)
    container_keys = frozenset({"header_lines", "geometry_source", "event_type", "Version", "Width", "Height",
                                "T0"})
    name = "prophesee_dat"
    extensions = (".dat",)
    seekable = True
    block_events = 1 << 18

    def __init__(self, path, **options):
        super().__init__(path, **options)
        self._f = f = open(self.path, "rb", buffering=0)   # kept open for read_all; closed by close()
        try:
            self._parse(f, options)
        except BaseException:
            f.close()
            raise

    def _parse(self, f, options):
        size = os.fstat(f.fileno()).st_size
        lines, off = parse_percent_header(f, self.path)
        if not lines:
            self.fail("no '%' header (not a Prophesee DAT file?)", 0)
        two = f.read(2)
        if len(two) < 2:
            self.truncated("file ends before the event type / size bytes", off)
        ev_type, ev_size = two[0], two[1]
        if ev_type not in _DAT_CD_TYPES:
            self.fail(f"unsupported DAT event type {ev_type} (only CD / Event2D records are read)", off)
        if ev_size != 8:
            self.fail(f"DAT event size {ev_size}, expected 8", off + 1)
        self.meta = header_dict(lines)
        self.meta["header_lines"] = lines
        self.meta["event_type"] = ev_type
        v = self.meta.get("Version", "0")
        if v.isdigit():
            self.version = int(v)
        else:
            m = re.search(r"\d+", v)
            self.version = int(m.group()) if m else 0
        if self.version >= 2:
            self._layout = (0x3FFF, 14, 0x3FFF, 28)
        else:
            self._layout = (0x1FF, 9, 0xFF, 17)
        self.data_offset = off + 2
        self.n_records = (size - self.data_offset) // 8
        self._tail = (size - self.data_offset) % 8
        self._mm = None
        self.time_offset = _time_offset(self.meta, self.path)
        w, h, src = geometry_from_header({k.lower(): v for k, v in self.meta.items() if isinstance(v, str)})
        self._geometry = None if w is None and self.n_records else (w, h)
        self._geometry_option = (options.get("width"), options.get("height"))
        self.meta["geometry_source"] = src if w is not None else "max+1"
        self.camera = "Prophesee/ATIS (DAT)"

    # geometry without a header line is max + 1 over the file: found lazily (decoding finds it for free)
    @property
    def width(self):
        return self._geometry_option[0] or self._geo()[0]

    @width.setter
    def width(self, v):
        pass   # set by the base class before the header is read; geometry lives in _geometry

    @property
    def height(self):
        return self._geometry_option[1] or self._geo()[1]

    @height.setter
    def height(self, v):
        pass

    def _geo(self):
        if self._geometry is None:
            self._geometry = self._max_geometry()
        return self._geometry

    def _records(self):
        if self._mm is None:
            self._mm = np.memmap(self.path, dtype=_DAT_RECORD, mode="r", offset=self.data_offset,
                                 shape=(self.n_records,)) if self.n_records else np.empty(0, _DAT_RECORD)
        return self._mm

    def _max_geometry(self):
        xmask, yshift, ymask, _ = self._layout
        mx = my = 0
        step = 1 << 22
        rec = self._records()
        for i in range(0, self.n_records, step):
            d = np.asarray(rec["d"][i:i + step])
            mx = max(mx, int((d & xmask).max()))
            my = max(my, int(((d >> yshift) & ymask).max()))
        return mx + 1, my + 1

    def _decode(self, rec, out, state):
        xmask, yshift, ymask, pshift = self._layout
        return _unpack_dat(rec["t"], rec["d"], out, xmask, yshift, ymask, pshift, self.time_offset, state,
                           self._geometry is None)

    def read_all(self):
        """All records decoded into one (reusable: ``EventBuffers``) array straight from the file's memory map
        (no copy of the records), time order and geometry found on the way by the decoding kernel. Files below
        ``MAP_FROM_BYTES`` are read instead (a map costs more than the copy)."""
        self.skipped.clear()
        n = self.n_records
        ev = EVENT_BUFFERS.events(n)
        state = np.array([-(1 << 62), 0, 0, 0], np.int64)
        if n * 8 >= MAP_FROM_BYTES:
            raw = map_file(self._f, self.data_offset, n * 8)
            rec = raw[:raw.shape[0] // 8 * 8].view(_DAT_RECORD)
            if rec.shape[0] < n:   # the file shrank since it was opened
                ev = ev[:rec.shape[0]]
        else:
            rec = scratch_bytes(max(n, 1) * 8).view(_DAT_RECORD)[:n]
            self._f.seek(self.data_offset)
            k = self._f.readinto(rec) // 8 if n else 0
            if k < n:   # the file shrank while being read
                rec, ev = rec[:k], ev[:k]
        self._decode(rec, ev, state)
        if self._geometry is None and len(ev):
            self._geometry = (int(state[2]) + 1, int(state[3]) + 1)
        if self._tail:
            self.cut(self._tail, "file ends inside an 8-byte record", self.data_offset + 8 * self.n_records)
        return ev, int(state[1])

    def blocks(self, start_us=None):
        self.skipped.clear()
        i = 0
        rec_all = self._records()
        if start_us is not None and self.n_records:
            s = int(start_us) - self.time_offset
            i = int(np.searchsorted(rec_all["t"], max(s, 0), "left")) if s <= 0xFFFFFFFF else self.n_records
        n = self.block_events
        state = np.array([-(1 << 62), 0, 0, 0], np.int64)
        while i < self.n_records:
            rec = rec_all[i:i + n]
            ev = np.empty(rec.shape[0], EVENT_DTYPE)
            self._decode(rec, ev, state)
            i += rec.shape[0]
            yield ev
        if self._tail:
            self.cut(self._tail, "file ends inside an 8-byte record", self.data_offset + 8 * self.n_records)

    def close(self):
        self._mm = None
        self._f.close()


@register_writer
class DatWriter(Writer):
    """Prophesee DAT writer (Version 2 CD records, ``% Width`` / ``% Height`` in the header). Times must fit
    32 bits, x and y 14 bits."""
    name = "prophesee_dat"
    extensions = (".dat",)

    def __init__(self, path, width, height, meta=None, **options):
        super().__init__(path, width, height, meta, **options)
        self._offset = None
        self._f = self._open()   # the header follows once the first time (hence the offset) is known

    def _start(self, t0):
        self._offset = _offset_for(t0)
        extra = {"Version": "2"}
        if self.width and self.height:
            extra.update(Width=str(int(self.width)), Height=str(int(self.height)))
        if self._offset:
            extra[DAT_TIME_OFFSET_KEY] = str(self._offset)
        self._f.write(_header_lines("% Data file containing Event2D events.", None, None, self.meta, extra))
        self._f.write(bytes([0x00, 0x08]))

    def _finish(self):
        if self._offset is None:
            self._start(0)

    def write_events(self, events):
        ev = np.asarray(events)
        if not len(ev):
            return
        if self._offset is None:
            self._start(int(ev["t"][0]))
        t = ev["t"].astype(np.int64) - self._offset
        x = ev["x"].astype(np.int64)
        y = ev["y"].astype(np.int64)
        if t.min() < 0 or t.max() > 0xFFFFFFFF:
            raise ValueError("DAT times must lie in 0..2**32-1 us (after the first event's offset: "
                             f"{self._offset} us)")
        if x.min() < 0 or y.min() < 0 or x.max() > 0x3FFF or y.max() > 0x3FFF:
            raise ValueError("DAT coordinates must lie in 0..16383")
        rec = np.empty(len(ev), _DAT_RECORD)
        rec["t"] = t
        rec["d"] = x | (y << 14) | ((ev["p"].astype(np.int64) & 1) << 28)
        self._f.write(rec.tobytes())
