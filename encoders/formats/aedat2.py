"""jAER AEDAT 2.0 (and 1.0) files: DVS128 and DAVIS240/346 recordings.

Layout: ASCII header lines starting with ``#`` (the first is ``#!AER-DAT2.0``; AEDAT 1.0 has no
version line), then big-endian records: int32 address + int32 timestamp (1 us ticks). AEDAT 1.0 uses a
16-bit address (6-byte records).

Address decoding follows jAER's extractors (conventions verified against the sources, see the docs page
docs/formats-inivation.md):

* DVS128 (``ch.unizh.ini.jaer.chip.retina.DVS128.Extractor``): bit 0 = polarity with **0 = ON**
  (``type = (1 - addr) & 1``), bits 1-7 = x, bits 8-14 = y, bit 15 = external sync special event.
  jAER mirrors x (``x = 127 - raw x``) and keeps y with its bottom-left origin, so in top-left
  coordinates both axes are inverted: ``x = 127 - raw_x``, ``y = 127 - raw_y``.
* DAVIS (``DavisChip`` masks): bit 31 = 0 for DVS, 1 for APS / IMU. DVS: y bits 22-30, x bits 12-21,
  polarity bit 11 (1 = ON), bit 10 = external-input special event. APS: bits 10-11 readout (0 reset,
  1 signal), ADC value bits 0-9, x/y as DVS. IMU (``IMUSample``): ``addr & 0x80000C00 == 0x80000C00``,
  code bits 28-30 (0..6 = ax, ay, az, temp, gx, gy, gz), int16 sample bits 12-27, seven words per sample.
  Orientation as jAER's ``DavisBaseCamera.DavisEventExtractor`` (which wrote these files) has it: a DVS
  event is at ``x = sizeX - 1 - raw_x``, an APS sample at ``x = raw_x`` (the two column counters run in
  opposite directions; jAER draws both into one picture), and y counts from the bottom in both. In the
  top-left frame: DVS ``x = width - 1 - raw_x``, APS ``x = raw_x``, ``y = height - 1 - raw_y``. tonic's
  ``read_davis_346`` agrees. The evidence is in docs/formats-inivation.md.

IMU scaling is jAER's ``IMUSample`` with its camera-frame signs (ax, gx and gz negated), temperature
raw/340 + 35 C. The full-scale ranges come from the header's ``ImuAccelScale`` / ``ImuGyroScale``
preference entries (jAER's ImuControl sets the scale factors from them; the DAVIS240C sample file says
G8 and 1000 deg/s, and only then does gravity read 1 g), else the MPU-6150 defaults jAER assumes
(4 g -> 8192 LSB/g, 500 deg/s -> 65.5 LSB/(deg/s)).

Timestamps are 32-bit: read as unsigned and unwrapped (+2**32) when they jump back by more than
2**31; smaller backward steps (jAER timestamp resets, IMU/APS words stamped out of order) are kept
as they are and counted in ``meta["time_backsteps"]``.
"""
from __future__ import annotations

import os
import re

import numpy as np

from ..codecs.jaer import decode_kernel as _decode_kernel
from ..events import EVENT_DTYPE
from ..recording import IMU_DTYPE, TRIGGER_DTYPE, Frame
from . import register_reader
from .base import Reader


# (match in the AEChip / HardwareInterface header lines, camera name, width, height, address family)
CAMERAS = (
    ("DAVIS346", "DAVIS346", 346, 260, "davis"),
    ("DAVIS240", "DAVIS240", 240, 180, "davis"),
    ("DAVIS640", "DAVIS640", 640, 480, "davis"),
    ("DAVIS128", "DAVIS128", 128, 128, "davis"),
    ("DAVIS", "DAVIS240", 240, 180, "davis"),
    ("DVS128", "DVS128", 128, 128, "dvs128"),
    ("Tmpdiff128", "DVS128", 128, 128, "dvs128"),
)

IMU_WORD = 0x80000C00
ACCEL_LSB_PER_G = {"2": 16384.0, "4": 8192.0, "8": 4096.0, "16": 2048.0}       # MPU-6150 datasheet
GYRO_LSB_PER_DPS = {"250": 131.0, "500": 65.5, "1000": 32.8, "2000": 16.4}
DEFAULT_ACCEL_FS, DEFAULT_GYRO_FS = "4", "500"
TEMP_C_PER_LSB, TEMP_OFFSET_C = 1.0 / 340, 35.0
TRIGGER_EXTERNAL = 0  # TRIGGER_DTYPE.kind for a jAER external input / sync special event (value: raw address)


_HEADER_RE = re.compile(rb"(?:#[^\n]*\n)*")


def read_header(f, path):
    """Header lines (without '#' and line ends) and the byte offset where records start. Like jAER,
    every line that starts with '#' is header."""
    buf = b""
    chunk = 1 << 18
    while True:
        more = f.read(chunk)
        buf += more
        end = _HEADER_RE.match(buf).end()
        if end < len(buf) or not more:
            break  # the header ended inside what was read (or the file did)
        chunk *= 2
    if buf[end:end + 1] == b"#":
        from ..errors import TruncatedFileError
        raise TruncatedFileError("header line without an end (file cut inside its header?)", path, end)
    lines = [l[1:].rstrip(b"\r").decode("latin-1") for l in buf[:end].split(b"\n")[:-1]]
    return lines, end


def detect_camera(lines):
    text = "\n".join(l for l in lines if ("AEChip" in l or "HardwareInterface" in l)
                     and re.match(r"\s*(AEChip|HardwareInterface)\s*:", l))
    for key, name, w, h, family in CAMERAS:
        if key.lower() in text.lower():
            return name, w, h, family
    return None


@register_reader
class Aedat2Reader(Reader):
    """Options: ``camera`` ("DVS128", "DAVIS240", "DAVIS346", ...) overrides detection from the header
    (without a usable header line, addresses above 16 bits mean DAVIS240 geometry, else DVS128)."""
    description = "a jAER AEDAT 2.0 file"
    magic = (b"#!AER-DAT2", b"#!AER-DAT1")
    needs_signature = True
    container_keys = frozenset({"aedat_version", "header", "time_backsteps", "time_wraps", "imu_full_scale"})
    name = "aedat2"
    extensions = (".aedat", ".aedat2")
    block_events = 1 << 20

    def __init__(self, path, **options):
        super().__init__(path, **options)
        self._f = open(self.path, "rb")
        self._size = os.fstat(self._f.fileno()).st_size
        lines, self.data_start = read_header(self._f, self.path)
        first = lines[0] if lines else ""
        m = re.match(r"!AER-DAT(\d+)\.(\d+)", first)
        if m:
            self.version = f"{m.group(1)}.{m.group(2)}"
            if self.version not in ("1.0", "2.0"):
                self.fail(f"AEDAT {self.version} is not read by the AEDAT 2 reader", 0)
        elif first.startswith("!"):
            self.fail(f"unknown AEDAT version line {first[:40]!r}", 0)
        else:
            self.version = "1.0"
        self.record = 8 if self.version == "2.0" else 6
        self.meta.update({"aedat_version": self.version, "header": lines})
        forced = options.get("camera")
        cam = detect_camera([f"AEChip: {forced}"] if forced else lines)
        if forced and cam is None:
            self.fail(f"unknown camera {forced!r}")
        if cam is None:
            cam = self._guess_camera()
        self.camera, self.width, self.height, self.family = cam
        if self.version == "1.0" and self.family == "davis":
            self.fail("AEDAT 1.0 has 16-bit addresses: DAVIS words cannot be stored in it", 0)
        self.meta["time_backsteps"] = 0
        self.meta["time_wraps"] = 0
        head = "\n".join(lines)
        acc = re.search(r'key="ImuAccelScale" value="ImuAccelScaleG(\d+)"', head)
        gyr = re.search(r'key="ImuGyroScale" value="GyroFullScaleDegPerSec(\d+)"', head)
        acc = acc.group(1) if acc and acc.group(1) in ACCEL_LSB_PER_G else DEFAULT_ACCEL_FS
        gyr = gyr.group(1) if gyr and gyr.group(1) in GYRO_LSB_PER_DPS else DEFAULT_GYRO_FS
        self.meta["imu_full_scale"] = {"accel_g": int(acc), "gyro_dps": int(gyr)}
        self._accel_scale = 1.0 / ACCEL_LSB_PER_G[acc]
        self._gyro_scale = 1.0 / GYRO_LSB_PER_DPS[gyr]

    @classmethod
    def sniff(cls, head, path):   # also old jAER files whose header has no version line
        return cls.claims(head) or (head.startswith(b"#") and not head.startswith(b"#!AER-DAT"))

    def _guess_camera(self):
        self._f.seek(self.data_start)
        n = (min(self._size - self.data_start, 8 * 65536) // self.record) * self.record
        a = self._raw_words(self._f.read(n))[0::2].byteswap()
        if len(a) and int(a.max()) >= 1 << 16:
            return "DAVIS240", 240, 180, "davis"
        return "DVS128", 128, 128, "dvs128"

    # ------------------------------------------------------------------ decoding

    def blocks(self, start_us=None):
        self.reset_extras()
        self.meta["time_backsteps"] = self.meta["time_wraps"] = 0
        state = np.zeros(3, np.int64)    # last raw timestamp, wrap offset, have-last flag
        counts = np.zeros(3, np.int64)   # out of range, backward steps, wraps
        self._imu_tail = (np.empty(0, np.int64), np.empty(0, np.int64))
        self._aps = []
        self._f.seek(self.data_start)
        step = self.block_events * self.record
        family = 0 if self.family == "dvs128" else 1
        while True:
            buf = self._f.read(step)
            whole = len(buf) // self.record * self.record
            if whole < len(buf):
                self.cut(len(buf) - whole, f"file ends inside a {self.record}-byte record",
                         self._f.tell() - (len(buf) - whole))
                buf = buf[:whole]
            if not buf:
                break
            words = self._raw_words(buf)
            n = len(words) // 2
            ev = np.empty(n, EVENT_DTYPE)
            other_a = np.empty(n, np.int64)
            other_t = np.empty(n, np.int64)
            ne, no = _decode_kernel(words, family, self.width, self.height, ev, other_a, other_t, state, counts)
            if no:
                self._decode_other(other_a[:no], other_t[:no])
            if counts[0]:
                self.skipped["out_of_range"] += int(counts[0])
            self.meta["time_backsteps"] += int(counts[1])
            self.meta["time_wraps"] += int(counts[2])
            counts[:] = 0
            if ne:
                yield ev[:ne]
            if whole < step:
                break
        if len(self._imu_tail[0]):
            self.skipped["imu_partial_sample"] += 1
        self._flush_frame(final=True)

    def _raw_words(self, buf):
        """The records as native uint32 pairs still holding big-endian bytes (the kernel swaps them)."""
        if self.record == 8:
            return np.frombuffer(buf, "<u4")
        w = np.frombuffer(buf, np.dtype([("a", ">u2"), ("t", ">u4")]))
        pairs = np.empty((len(w), 2), ">u4")
        pairs[:, 0], pairs[:, 1] = w["a"], w["t"]
        return pairs.view("<u4").ravel()

    def _trigger(self, t, a):
        if len(t):
            tr = np.zeros(len(t), TRIGGER_DTYPE)
            tr["t"], tr["kind"], tr["value"] = t, TRIGGER_EXTERNAL, a
            self.triggers.append(tr)

    def _decode_other(self, a, t):
        """Words that are not polarity events: special events, and for DAVIS the IMU and APS words."""
        if self.family == "dvs128":
            self._trigger(t, a)
            return
        dvs = (a >> 31) == 0
        self._trigger(t[dvs], a[dvs])     # the kernel passes on DVS words only when bit 10 (special) is set
        imu = (a & IMU_WORD) == IMU_WORD
        if imu.any() or len(self._imu_tail[0]):
            self._decode_imu(a[imu], t[imu])
        aps = ~dvs & ~imu
        if aps.any():
            self._collect_aps(a[aps], t[aps])

    def _decode_imu(self, a, t):
        """Assemble 7-word IMU samples (codes 0..6 in order); a sample cut by a block boundary is
        carried to the next block, words that fit no sample are counted."""
        ta, tt = self._imu_tail
        a = np.concatenate([ta, a])
        t = np.concatenate([tt, t])
        code = (a >> 28) & 7
        n = len(a)
        ok = np.zeros(n, bool)
        if n >= 7:
            win = np.lib.stride_tricks.sliding_window_view(code, 7)
            ok[:n - 6] = (win == np.arange(7)).all(axis=1)
        starts = np.flatnonzero(ok)
        # keep non-overlapping starts (a valid window cannot overlap another valid one: codes differ)
        used = np.zeros(n, bool)
        for k in range(7):
            used[starts + k] = True
        # a tail that is a prefix 0,1,..,j of a sample may complete in the next block
        tail_start = n
        for j in range(min(6, n), 0, -1):
            if (code[n - j:] == np.arange(j)).all() and not used[n - j:].any():
                tail_start = n - j
                break
        unused = ~used
        unused[tail_start:] = False
        if unused.any():
            self.skipped["imu_bad_word"] += int(unused.sum())
        self._imu_tail = (a[tail_start:], t[tail_start:])
        if not len(starts):
            return
        raw = ((a >> 12) & 0xFFFF).astype(np.uint16).view(np.int16).astype(np.float32)
        s = IMU_DTYPE
        out = np.zeros(len(starts), s)
        out["t"] = t[starts]
        out["ax"] = -raw[starts] * self._accel_scale
        out["ay"] = raw[starts + 1] * self._accel_scale
        out["az"] = raw[starts + 2] * self._accel_scale
        out["temp"] = raw[starts + 3] * TEMP_C_PER_LSB + TEMP_OFFSET_C
        out["gx"] = -raw[starts + 4] * self._gyro_scale
        out["gy"] = raw[starts + 5] * self._gyro_scale
        out["gz"] = -raw[starts + 6] * self._gyro_scale
        for f in ("mx", "my", "mz"):
            out[f] = np.nan
        self.imu.append(out)

    # APS: a frame is a run of reset reads followed by signal reads; the image is reset - signal
    # (jAER's convention: brighter pixels discharge further), with top-left origin.
    def _collect_aps(self, a, t):
        rt = (a >> 10) & 3
        bad = rt > 1
        if bad.any():
            self.skipped["aps_other_readout"] += int(bad.sum())
            a, t, rt = a[~bad], t[~bad], rt[~bad]
        if not len(a):
            return
        # a new frame starts at a reset read that follows a signal read
        prev = np.concatenate([[self._aps[-1][2][-1] if self._aps else 0], rt[:-1]])
        cuts = np.flatnonzero((rt == 0) & (prev == 1))
        for piece_a, piece_t, piece_rt, i in zip(np.split(a, cuts), np.split(t, cuts), np.split(rt, cuts),
                                                 range(len(cuts) + 1)):
            if i > 0:
                self._flush_frame()
            if len(piece_a):
                self._aps.append((piece_a, piece_t, piece_rt))

    def _flush_frame(self, final=False):
        if not self._aps:
            return
        a = np.concatenate([p[0] for p in self._aps])
        t = np.concatenate([p[1] for p in self._aps])
        rt = np.concatenate([p[2] for p in self._aps])
        self._aps = []
        w, h = self.width, self.height
        x = (a >> 12) & 0x3FF
        y = h - 1 - ((a >> 22) & 0x1FF)
        ok = (x < w) & (y >= 0)
        reset = np.full((h, w), -1, np.int64)
        signal = np.full((h, w), -1, np.int64)
        r, s = ok & (rt == 0), ok & (rt == 1)
        reset[y[r], x[r]] = a[r] & 0x3FF
        signal[y[s], x[s]] = a[s] & 0x3FF
        if (reset < 0).any() or (signal < 0).any():
            self.skipped["aps_incomplete_frame"] += 1
            return
        img = np.clip(reset - signal, 0, 1023).astype(np.uint16)
        t_reset_end = int(t[r].max())
        t_signal_start = int(t[s].min())
        self.frames.append(Frame(t=int(t.min()), image=img, t_exposure_start=t_reset_end,
                                 t_exposure_end=t_signal_start))

    def close(self):
        self._f.close()
