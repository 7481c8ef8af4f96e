"""iniVation AEDAT 3.1 (cAER) files: an ASCII header, then libcaer event packets back to back.

Header: lines starting with ``#`` ending in ``\\r\\n``; the first is ``#!AER-DAT3.1``, the last
``#!END-HEADER``. ``#Source <id>: <name>`` lines name the cameras. Packets are decoded by
``encoders.codecs.libcaer`` (polarity -> events, IMU6/IMU9 -> ``imu``, special -> ``triggers``,
frames -> ``frames``); other packet types are skipped and counted. Coordinates are top-left already.

Geometry: the ``width`` / ``height`` options, else the camera named in the header, else the largest
x / y of the first polarity packets + 1.
"""
from __future__ import annotations

import os
import re

from ..codecs import libcaer as lc
from . import register_reader
from .base import Reader

MAX_HEADER = 1 << 24
SIZES = (("DAVIS346", 346, 260), ("DAVIS240", 240, 180), ("DAVIS640", 640, 480), ("DAVIS128", 128, 128),
         ("DVXPLORER_LITE", 320, 240), ("DVXPLORER", 640, 480), ("DVS128", 128, 128))


@register_reader
class Aedat3Reader(Reader):
    description = "an AEDAT 3.1 file"
    magic = (b"#!AER-DAT3",)
    needs_signature = True
    container_keys = frozenset({"aedat_version", "header", "sources"})
    name = "aedat3"
    extensions = (".aedat", ".aedat3")

    def __init__(self, path, **options):
        super().__init__(path, **options)
        self._f = open(self.path, "rb")
        self._size = os.fstat(self._f.fileno()).st_size
        first = self._f.readline(64)
        m = re.match(rb"#!AER-DAT(3)\.(\d)\r?\n", first)
        if not m:
            if first.startswith(b"#!AER-DAT"):
                self.fail(f"{first.strip()[2:].decode('latin-1')} is not AEDAT 3.x", 0)
            self.fail("not an AEDAT 3.x file (no #!AER-DAT3 line)", 0)
        lines, pos = [first.rstrip(b"\r\n").decode("latin-1")], len(first)
        while True:
            line = self._f.readline(MAX_HEADER)
            if not line.endswith(b"\n"):
                self.truncated("file ends inside the header (no #!END-HEADER line)", pos)
            if not line.startswith(b"#"):
                self.fail("header line does not start with '#'", pos)
            pos += len(line)
            text = line.rstrip(b"\r\n").decode("latin-1")
            lines.append(text)
            if text == "#!END-HEADER":
                break
        self.data_start = pos
        self.meta.update({"aedat_version": f"3.{m.group(2).decode()}", "header": lines})
        sources = {}
        for l in lines:
            s = re.match(r"#Source (-?\d+): (.+)", l)
            if s:
                sources[int(s.group(1))] = s.group(2).strip()
        self.meta["sources"] = sources
        if sources:
            self.camera = next(iter(sources.values()))
        self.width, self.height = options.get("width"), options.get("height")
        if self.width is None and self.camera:
            key = self.camera.upper().replace(" ", "_")
            for name, w, h in SIZES:
                if name in key:
                    self.width, self.height = w, h
                    break
        if self.width is None:
            self._geometry_from_events()

    def _geometry_from_events(self, budget=1 << 22):
        xmax = ymax = -1
        for h, body, _ in self._packets(limit=budget):
            if int(h["type"]) == lc.POLARITY:
                ev, _ = lc.decode_polarity(body, int(h["number"]), int(h["ts_overflow"]))
                if len(ev):
                    xmax, ymax = max(xmax, int(ev["x"].max())), max(ymax, int(ev["y"].max()))
        self.skipped.clear()
        if xmax >= 0:
            self.width, self.height = xmax + 1, ymax + 1

    def _packets(self, limit=None):
        """(header, body bytes, offset) for each packet; a header that does not parse ends the file
        with a FormatError (there is no resynchronisation marker in AEDAT 3)."""
        pos = self.data_start
        self._f.seek(pos)
        while pos < self._size and (limit is None or pos - self.data_start < limit):
            head = self._f.read(lc.HEADER_SIZE)
            if len(head) < lc.HEADER_SIZE:
                self.cut(self._size - pos, "file ends inside a packet header", pos)
                return
            try:
                h = lc.parse_header(head)
            except lc.LibcaerError as e:
                self.fail(str(e), pos)
            n = lc.packet_length(h) - lc.HEADER_SIZE
            if pos + lc.HEADER_SIZE + n > self._size:
                self.cut(self._size - pos, f"packet of {n} bytes (type {int(h['type'])}) runs past the end of "
                         "the file", pos)
                return
            body = self._f.read(n)
            yield h, body, pos
            pos += lc.HEADER_SIZE + n

    def blocks(self, start_us=None):
        self.reset_extras()
        for h, body, pos in self._packets():
            typ, n, ovf, size = int(h["type"]), int(h["number"]), int(h["ts_overflow"]), int(h["size"])
            try:
                if typ == lc.POLARITY:
                    ev, bad = lc.decode_polarity(body, n, ovf)
                    if self.width:
                        ok = (ev["x"] < self.width) & (ev["y"] < self.height)
                        if not ok.all():
                            self.skipped["out_of_range"] += int((~ok).sum())
                            ev = ev[ok]
                    if bad:
                        self.skipped["invalid_event"] += bad
                    if len(ev):
                        yield ev
                    continue
                if typ == lc.SPECIAL:
                    out, bad = lc.decode_special(body, n, ovf)
                    self.triggers.append(out)
                elif typ in (lc.IMU6, lc.IMU9):
                    out, bad = lc.decode_imu(body, n, size, ovf)
                    self.imu.append(out)
                elif typ == lc.FRAME:
                    out, bad = lc.decode_frames(body, n, size, ovf)
                    self.frames.extend(out)
                else:
                    self.skipped[f"packet_type_{typ}"] += 1
                    continue
                if bad:
                    self.skipped["invalid_event"] += bad
            except lc.LibcaerError:
                self.skipped["bad_packet"] += 1

    def close(self):
        self._f.close()
