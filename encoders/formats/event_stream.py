"""Event Stream (``.es``) files, version 2.x (neuromorphic-paris/event_stream; read by faery, loris, sepia).

Layout: ``Event Stream`` (12 bytes), version major / minor / patch bytes, a type byte (0 generic, 1 DVS,
2 ATIS, 3 display, 4 colour), then for DVS / ATIS / colour the sensor's width and height (uint16 LE), then
events as byte state machines. Every event starts with a time byte holding the time since the previous event
(us; the stream starts at t = 0); larger gaps are spelt with *overflow* bytes before it; *reset* bytes
(inserted after bit errors) are ignored in the idle state:

==========  ===================================================  ================  ===============
type        first byte                                            overflow          reset
==========  ===================================================  ================  ===============
DVS         ``dt[6:0] << 1 | is_increase``, then x, y (uint16 LE)  ``0xFF`` = +127    ``0xFE``
ATIS        ``dt[5:0] << 2 | polarity << 1 | is_tc``, then x, y   ``0xFC | k``: +63k  ``0xFC``
colour      ``dt`` (8 bits), then x, y, r, g, b                   ``0xFF`` = +254    ``0xFE``
generic     ``dt`` (8 bits), then size bytes (7 bits each, bit 0  ``0xFF`` = +254    ``0xFE``
            = more follow), then that many data bytes
==========  ===================================================  ================  ===============

Conventions, as faery writes and reads them: y counts from the bottom (``y = height - 1 - y_file`` in this
project's top-left frame); x as stored. ATIS threshold crossings (``is_tc`` = 1, half exposure measurements)
are not polarity events: counted in ``skipped["atis_threshold_crossing"]``. Colour events become events with
``p = 1`` and their (r, g, b) in ``meta["colors"]`` (uint8, one row per event, after a full pass). Generic
events carry no pixel: ``meta["generic_events"]`` counts them and ``reader.generic_events()`` returns their
(times, payloads). Display events (type 3) are refused.

The writer writes DVS (default), ATIS (``es_type="atis"``) or colour (``es_type="color"``, with
``colors=`` an (n, 3) uint8 array or grey from the polarity). The format has no time-origin field, so a
recording whose first event is at or after 2**24 us (16.8 s; epoch times) is written relative to its first
event (faery does the same with ``zero_t0``), with a warning naming the offset that is lost; earlier starts
are spelt with overflow bytes and read back exactly.
"""
from __future__ import annotations

import os
import warnings

import numba
import numpy as np

from ..events import EVENT_DTYPE
from . import register_reader, register_writer
from .base import Reader, Writer

MAGIC = b"Event Stream"
TYPES = {0: "generic", 1: "dvs", 2: "atis", 3: "display", 4: "color"}
TYPE_CODE = {v: k for k, v in TYPES.items()}
ORIGIN_LIMIT_US = 1 << 24
READ_BLOCK = 8 << 20

# decoder state slots
_T, _PHASE, _B0, _X, _Y, _R, _G, _NLEFT, _SHIFT, _SIZE = range(10)


@numba.njit(cache=True, nogil=True)
def _decode(buf, kind, state, out, rgb, gen_t, gen_size, counts, width, height):
    """Decode the bytes of ``buf`` (kind 1 DVS, 2 ATIS, 4 colour, 0 generic) into ``out`` (and ``rgb`` for
    colour, ``gen_t`` / ``gen_size`` for generic) until the bytes or the room run out. Returns (events
    written, generic events written, bytes consumed). ``counts``: [out of range, threshold crossings]."""
    n = buf.shape[0]
    cap = out.shape[0]
    gcap = gen_t.shape[0]
    t = state[_T]
    phase = state[_PHASE]
    b0 = state[_B0]
    x = state[_X]
    y = state[_Y]
    r = state[_R]
    g = state[_G]
    nleft = state[_NLEFT]
    shift = state[_SHIFT]
    size = state[_SIZE]
    ne = 0
    ng = 0
    i = 0
    while i < n:
        b = np.int64(buf[i])
        if phase == 0:
            if ne >= cap or ng >= gcap:
                break
            if kind == 2:
                if (b >> 2) == 0x3F:
                    t += 63 * (b & 3)          # b & 3 == 0: reset
                else:
                    t += b >> 2
                    b0 = b
                    phase = 1
            elif b == 0xFF:
                t += 127 if kind == 1 else 254
            elif b == 0xFE:
                pass                            # reset
            else:
                t += (b >> 1) if kind == 1 else b
                b0 = b
                phase = 1
                size = 0
                shift = 0
        elif kind == 0:                         # generic: size bytes, then data bytes
            if phase == 1:
                size |= (b >> 1) << shift
                shift += 7
                if (b & 1) == 0:                # the last size byte: the event is complete but its payload
                    gen_t[ng] = t
                    gen_size[ng] = size
                    ng += 1
                    nleft = size
                    phase = 3 if size > 0 else 0
            else:
                nleft -= 1
                if nleft == 0:
                    phase = 0
        else:
            if phase == 1:
                x = b
            elif phase == 2:
                x |= b << 8
            elif phase == 3:
                y = b
            elif phase == 4:
                y |= b << 8
            elif phase == 5:
                r = b
            elif phase == 6:
                g = b
            last = 4 if kind != 4 else 7
            if phase == last:
                if kind == 4:
                    pol = 1
                    tc = 0
                elif kind == 2:
                    pol = (b0 >> 1) & 1
                    tc = b0 & 1
                else:
                    pol = b0 & 1
                    tc = 0
                if tc:
                    counts[1] += 1
                elif x >= width or y >= height:
                    counts[0] += 1
                else:
                    ev = out[ne]
                    ev.t = t
                    ev.x = x
                    ev.y = height - 1 - y
                    ev.p = pol
                    if kind == 4:
                        rgb[ne, 0] = r
                        rgb[ne, 1] = g
                        rgb[ne, 2] = b
                    ne += 1
                phase = 0
            else:
                phase += 1
        i += 1
    state[_T] = t
    state[_PHASE] = phase
    state[_B0] = b0
    state[_X] = x
    state[_Y] = y
    state[_R] = r
    state[_G] = g
    state[_NLEFT] = nleft
    state[_SHIFT] = shift
    state[_SIZE] = size
    return ne, ng, i


@register_reader
class EventStreamReader(Reader):
    """Options: ``width`` / ``height`` for generic files (which state none)."""
    description = "an Event Stream file"
    magic = (MAGIC,)
    container_keys = frozenset({"es_version", "es_type"})
    name = "event_stream"
    extensions = (".es",)

    def __init__(self, path, **options):
        super().__init__(path, **options)
        self._f = open(self.path, "rb")
        try:
            self._parse()
        except BaseException:
            self._f.close()
            raise

    def _parse(self):
        head = self._f.read(20)
        if not head.startswith(MAGIC):
            self.fail(f"not an Event Stream file (magic {head[:12]!r})", 0)
        if len(head) < 16:
            self.truncated("file ends inside the Event Stream header", len(head))
        major, minor, patch, kind = head[12], head[13], head[14], head[15]
        if major != 2:
            self.fail(f"Event Stream version {major}.{minor}.{patch} (only 2.x is read)", 12)
        if kind not in TYPES or kind == 3:
            self.fail(f"Event Stream type {kind} ({TYPES.get(kind, 'unknown')}) is not read", 15)
        self.kind = kind
        self.meta.update(es_version=f"{major}.{minor}.{patch}", es_type=TYPES[kind])
        self.variant = TYPES[kind]
        if kind == 0:
            self.data_start = 16
            self.width, self.height = self.options.get("width"), self.options.get("height")
        else:
            if len(head) < 20:
                self.truncated("file ends inside the Event Stream header", len(head))
            self.width = int.from_bytes(head[16:18], "little")
            self.height = int.from_bytes(head[18:20], "little")
            self.data_start = 20
        self.camera = {1: "DVS", 2: "ATIS", 4: "colour DVS"}.get(kind)

    def blocks(self, start_us=None):
        self.skipped.clear()
        state = np.zeros(10, np.int64)
        counts = np.zeros(2, np.int64)
        cap = READ_BLOCK // 5 + 16
        w = self.width if self.width else 1 << 16
        h = self.height if self.height else 1 << 16
        colors = []
        n_generic = 0
        self._f.seek(self.data_start)
        buf = np.empty(READ_BLOCK, np.uint8)
        while True:
            got = self._f.readinto(buf)
            if not got:
                break
            data = buf[:got]
            pos = 0
            while pos < got:
                out = np.empty(cap, EVENT_DTYPE)
                rgb = np.empty((cap if self.kind == 4 else 1, 3), np.uint8)
                gt = np.empty(cap if self.kind == 0 else 1, np.int64)
                gs = np.empty_like(gt)
                ne, ng, used = _decode(data[pos:], self.kind, state, out, rgb, gt, gs, counts, w, h)
                pos += used
                n_generic += ng
                if self.kind == 4 and ne:
                    colors.append(rgb[:ne].copy())
                if ne:
                    yield out[:ne]
        if state[_PHASE]:
            self.cut(1 + int(state[_PHASE]), "file ends inside an event", os.path.getsize(self.path))
        if counts[0]:
            self.skipped["out_of_range"] += int(counts[0])
        if counts[1]:
            self.skipped["atis_threshold_crossing"] += int(counts[1])
        if self.kind == 4:
            self.meta["colors"] = np.concatenate(colors) if colors else np.empty((0, 3), np.uint8)
        if self.kind == 0:
            self.meta["generic_events"] = n_generic

    def generic_events(self):
        """(times in us, list of payload bytes) of a generic Event Stream file (read into memory)."""
        if self.kind != 0:
            raise ValueError("not a generic Event Stream file")
        data = np.fromfile(self.path, np.uint8)[self.data_start:]
        state = np.zeros(10, np.int64)
        counts = np.zeros(2, np.int64)
        cap = len(data) + 1
        gt = np.empty(cap, np.int64)
        gs = np.empty(cap, np.int64)
        out = np.empty(1, EVENT_DTYPE)
        rgb = np.empty((1, 3), np.uint8)
        _, ng, _ = _decode(data, 0, state, out, rgb, gt, gs, counts, 1, 1)
        payloads, pos = [], 0   # the framing walked again for the payloads (generic files are small)
        k = 0
        while pos < len(data) and k < ng:
            b = data[pos]
            if b in (0xFE, 0xFF):
                pos += 1
                continue
            pos += 1
            size, shift = 0, 0
            while pos < len(data):
                s = int(data[pos])
                pos += 1
                size |= (s >> 1) << shift
                shift += 7
                if not s & 1:
                    break
            payloads.append(bytes(data[pos:pos + size]))
            pos += size
            k += 1
        return gt[:ng].copy(), payloads

    def close(self):
        self._f.close()


@numba.njit(cache=True, nogil=True)
def _encode(t, x, y, p, rgb, kind, height, prev, out):
    """Event Stream bytes for time-ordered events (kind 1 DVS, 2 ATIS, 4 colour); ``prev`` is the time of the
    previous event (0 at the start of a file). Returns (bytes written, last time)."""
    k = 0
    for i in range(t.shape[0]):
        dt = t[i] - prev
        prev = t[i]
        if kind == 1:
            while dt >= 127:
                out[k] = 0xFF
                k += 1
                dt -= 127
            out[k] = (dt << 1) | (p[i] & 1)
        elif kind == 2:
            while dt >= 63:
                m = min(3, dt // 63)
                out[k] = 0xFC | m
                k += 1
                dt -= 63 * m
            out[k] = (dt << 2) | ((p[i] & 1) << 1)
        else:
            while dt >= 254:
                out[k] = 0xFF
                k += 1
                dt -= 254
            out[k] = dt
        yy = height - 1 - np.int64(y[i])
        xx = np.int64(x[i])
        out[k + 1] = xx & 0xFF
        out[k + 2] = xx >> 8
        out[k + 3] = yy & 0xFF
        out[k + 4] = yy >> 8
        k += 5
        if kind == 4:
            out[k] = rgb[i, 0]
            out[k + 1] = rgb[i, 1]
            out[k + 2] = rgb[i, 2]
            k += 3
    return k, prev


@register_writer
class EventStreamWriter(Writer):
    """Options: ``es_type`` ("dvs" default, "atis", "color"), ``colors`` ((n, 3) uint8 for colour files:
    one row per event written; default grey: 255 for ON, 0 for OFF)."""
    name = "event_stream"
    extensions = (".es",)

    def __init__(self, path, width, height, meta=None, es_type: str = "dvs", colors=None, **options):
        super().__init__(path, width, height, meta, **options)
        if es_type not in ("dvs", "atis", "color"):
            raise ValueError("es_type must be 'dvs', 'atis' or 'color'")
        if not width or not height or not (0 < int(width) <= 65535 and 0 < int(height) <= 65535):
            raise ValueError("Event Stream files need the sensor width and height (1..65535)")
        self.kind = TYPE_CODE[es_type]
        self._colors = None if colors is None else np.asarray(colors, np.uint8).reshape(-1, 3)
        self._done = 0
        self._prev = None
        self._origin = 0
        self._f = self._open()
        self._f.write(MAGIC + bytes([2, 0, 0, self.kind]) + int(width).to_bytes(2, "little")
                      + int(height).to_bytes(2, "little"))

    def write_events(self, events):
        ev = np.asarray(events)
        n = len(ev)
        if not n:
            return
        t = ev["t"].astype(np.int64)
        if self._prev is None:
            if t[0] >= ORIGIN_LIMIT_US:
                self._origin = int(t[0])
                warnings.warn(f"{self.path}: Event Stream has no time-origin field: times written relative to the "
                              f"first event (its {self._origin} us are not stored)", stacklevel=3)
            self._prev = self._origin
        if t[0] < self._prev or (n > 1 and np.any(t[1:] < t[:-1])):
            raise ValueError(f"{self.path}: events must be written in non-decreasing time")
        if int(ev["x"].max()) >= self.width or int(ev["y"].max()) >= self.height:
            raise ValueError(f"{self.path}: coordinates outside the {self.width}x{self.height} sensor")
        if self.kind == 4:
            if self._colors is not None:
                rgb = self._colors[self._done:self._done + n]
                if len(rgb) != n:
                    raise ValueError(f"{self.path}: colors= has fewer rows than events")
            else:
                rgb = np.repeat((ev["p"].astype(np.uint8) * 255)[:, None], 3, axis=1)
        else:
            rgb = np.empty((1, 3), np.uint8)
        d = np.diff(t, prepend=self._prev)
        per = {1: 127, 2: 63, 4: 254}[self.kind]
        room = int(n * (8 if self.kind == 4 else 5) + (d // per).sum() + 16)
        out = np.empty(room, np.uint8)
        k, last = _encode(t - self._origin, ev["x"], ev["y"], ev["p"].astype(np.int64), rgb, self.kind,
                          int(self.height), self._prev - self._origin, out)
        self._prev = int(last) + self._origin
        self._f.write(out[:k].tobytes())
        self._done += n
