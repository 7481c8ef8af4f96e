"""Event Camera Dataset (Mueggler et al. 2017) text: ``events.txt`` with one ``t x y p`` line per event,
``t`` in seconds (the dataset writes 9 decimals), ``p`` 1 = ON, 0 = OFF (``-1`` is read as OFF too).

Parsing is a numba kernel over 8 MiB blocks (constant memory for any file size). Numbers are parsed as
decimal integers, never through floats, so ``t`` is exact: seconds are rounded to the nearest
microsecond (half up), which makes the dataset's ns-resolution stamps (``0.000648999``) land on the
microsecond a float ``round(t * 1e6)`` gives. Separators are spaces, tabs or commas; ``#`` lines and
blank lines are ignored; exponents (``4.94e-04``, as ``np.savetxt`` writes) are accepted. A malformed
line is skipped and counted in ``skipped["bad_line"]`` (a warning gives the first one's byte offset);
binary data (NUL or other control bytes) at the start of the file, or no valid line in its first 64 KiB,
raises ``FormatError``.

Seeking bisects the byte range on the time column (the dataset's events are sorted), so ``seekable``.

Sibling files in the same folder, read when present and the events file is named ``events.txt`` (the
path may also be the folder itself):
``calib.txt`` (fx fy cx cy k1 k2 p1 p2 k3) -> ``meta["calibration"]``; ``groundtruth.txt``
(t px py pz qx qy qz qw) -> ``meta["groundtruth"]`` (structured array, t in us); ``imu.txt``
(t ax ay az gx gy gz, in m/s^2 and rad/s) -> IMU samples converted to the record's units (g = 9.80665
m/s^2, deg/s); ``images.txt`` (t path) -> ``meta["images"]`` (t in us, path relative to the folder), and
frames when ``load_frames=True``. Geometry: the size of the first image when it can be read, else the
DAVIS240's 240 x 180 of the dataset (``width=`` / ``height=`` override).

The writer writes ``t`` as ``seconds.microseconds000`` (9 decimals), which reads back bit-exactly.
"""
from __future__ import annotations

import os
import warnings

import numba
import numpy as np

from ..events import EVENT_DTYPE
from ..recording import IMU_DTYPE, Frame
from . import register_reader, register_writer
from .base import Reader, Writer

G = 9.80665
DEFAULT_GEOMETRY = (240, 180)
BLOCK_BYTES = 8 << 20
SNIFF_BYTES = 64 << 10
_POW10 = np.array([10 ** k for k in range(19)], dtype=np.int64)


# ------------------------------------------------------------------------------------------ kernels
@numba.njit(cache=True)
def _number(b, i, end):
    """Parse a decimal number at b[i:end]. Returns (ok, negative, mantissa, exponent10, next index);
    at most 18 significant digits are kept, the first dropped digit rounds half up."""
    neg = False
    if i < end and (b[i] == 45 or b[i] == 43):
        neg = b[i] == 45
        i += 1
    mant = np.int64(0)
    nd = 0
    exp = 0
    dropped = -1
    seen = False
    while i < end and 48 <= b[i] <= 57:
        seen = True
        d = np.int64(b[i] - 48)
        if nd < 18:
            mant = mant * 10 + d
            if mant > 0:
                nd += 1
        else:
            exp += 1
            if dropped < 0:
                dropped = d
        i += 1
    if i < end and b[i] == 46:
        i += 1
        while i < end and 48 <= b[i] <= 57:
            seen = True
            d = np.int64(b[i] - 48)
            if nd < 18:
                mant = mant * 10 + d
                exp -= 1
                if mant > 0:
                    nd += 1
            elif dropped < 0:
                dropped = d
            i += 1
    if not seen:
        return False, neg, mant, exp, i
    if i < end and (b[i] == 101 or b[i] == 69):
        i += 1
        eneg = False
        if i < end and (b[i] == 45 or b[i] == 43):
            eneg = b[i] == 45
            i += 1
        e = 0
        got = False
        while i < end and 48 <= b[i] <= 57:
            got = True
            if e < 1000:
                e = e * 10 + (b[i] - 48)
            i += 1
        if not got:
            return False, neg, mant, exp, i
        exp += -e if eneg else e
    if dropped >= 5:
        mant += 1
    return True, neg, mant, exp, i


@numba.njit(cache=True)
def _scaled(mant, exp, scale, pow10, exact):
    """mant * 10**(exp + scale) as int64, rounded half up (or required integral when ``exact``).
    Returns (ok, value)."""
    k = exp + scale
    if mant == 0:
        return True, np.int64(0)
    if k >= 0:
        if k > 18:
            return False, np.int64(0)
        p = pow10[k]
        if mant > np.int64(9223372036854775807) // p:
            return False, np.int64(0)
        return True, mant * p
    k = -k
    if k > 18:
        return (not exact), np.int64(0)
    p = pow10[k]
    q = mant // p
    r = mant - q * p
    if exact and r != 0:
        return False, q
    if 2 * r >= p:
        q += 1
    return True, q


@numba.njit(cache=True)
def _is_sep(c):
    return c == 32 or c == 9 or c == 44 or c == 13


@numba.njit(cache=True, inline="always")
def _nine_digits(b, i):
    """b[i:i + 9] are digits and b[i + 9] is not (the caller checks i + 9 < len)."""
    for j in range(9):
        if np.uint64(b[i + j]) - np.uint64(48) > 9:
            return False
    return np.uint64(b[i + 9]) - np.uint64(48) > 9


@numba.njit(cache=True)
def _parse_lines(b, start, end, out, pow10, base):
    """Parse the lines of b[start:end] into ``out``. Returns (events, bad lines, offset of the first bad line
    (``base`` + index, -1 if none), index where parsing stopped (``out`` full) )."""
    cap = out.shape[0]
    k = 0
    bad = 0
    first_bad = np.int64(-1)
    vals = np.zeros(4, np.int64)
    i = start
    while i < end:
        if k >= cap:
            return k, bad, first_bad, i
        line_start = i
        # fast path, hand-inlined (tuple-returning helpers cost 2x here): "S.FFFFFFFFF X Y P\n". Digits are
        # tested with one unsigned compare (b - 48 wraps above 9 for every other byte)
        ok = True
        neg = False
        if b[i] == 45:
            neg = True
            i += 1
        sec = np.int64(0)
        nd = 0
        while i < end:
            c = np.uint64(b[i]) - np.uint64(48)
            if c > 9:
                break
            sec = sec * 10 + np.int64(c)
            nd += 1
            i += 1
        us = np.int64(0)
        if nd == 0 or nd > 12:
            ok = False
        elif i + 10 < end and b[i] == 46 and _nine_digits(b, i + 1):
            # the datasets' (and our writer's) 9 decimals, as straight-line code
            us = ((((np.int64(b[i + 1]) * 10 + np.int64(b[i + 2])) * 10 + np.int64(b[i + 3])) * 10
                   + np.int64(b[i + 4])) * 10 + np.int64(b[i + 5])) * 10 + np.int64(b[i + 6]) - 5333328
            if b[i + 7] >= 53:
                us += 1  # round half up on the first dropped digit
            i += 10
        elif i < end and b[i] == 46:
            i += 1
            kk = 0
            while i < end:
                c = np.uint64(b[i]) - np.uint64(48)
                if c > 9:
                    break
                if kk < 6:
                    us = us * 10 + np.int64(c)
                elif kk == 6 and c >= 5:
                    us += 1  # round half up on the first dropped digit
                kk += 1
                i += 1
            while kk < 6:
                us *= 10
                kk += 1
        x = np.int64(0)
        y = np.int64(0)
        pol = np.int64(0)
        for f in range(3):
            if not ok:
                break
            if i >= end or (b[i] != 32 and b[i] != 9):
                ok = False
                break
            while i < end and (b[i] == 32 or b[i] == 9):
                i += 1
            v = np.int64(0)
            nd = 0
            while i < end:
                c = np.uint64(b[i]) - np.uint64(48)
                if c > 9:
                    break
                v = v * 10 + np.int64(c)
                nd += 1
                i += 1
            if nd == 0 or nd > 5:
                ok = False
            if f == 0:
                x = v
            elif f == 1:
                y = v
            else:
                pol = v
        if ok:
            while i < end and (b[i] == 32 or b[i] == 9 or b[i] == 13):
                i += 1
            if (i < end and b[i] != 10) or x > 65535 or y > 65535 or pol > 1:
                ok = False
        if ok:
            t = sec * 1000000 + us
            out[k]["t"] = -t if neg else t
            out[k]["x"] = x
            out[k]["y"] = y
            out[k]["p"] = pol
            k += 1
            i += 1
            continue
        # general path: signs, exponents, commas, comments, bad lines
        i = line_start
        j = i
        while j < end and b[j] != 10:
            j += 1
        while i < j and _is_sep(b[i]):
            i += 1
        if i == j or b[i] == 35:  # blank line or comment
            i = j + 1
            continue
        ok = True
        for f in range(4):
            if f > 0:
                if i >= j or not _is_sep(b[i]):
                    ok = False
                    break
                while i < j and _is_sep(b[i]):
                    i += 1
            good, neg, mant, exp, i = _number(b, i, j)
            if not good:
                ok = False
                break
            good, v = _scaled(mant, exp, 6 if f == 0 else 0, pow10, f != 0)
            if not good:
                ok = False
                break
            vals[f] = -v if neg else v
        if ok:
            while i < j and _is_sep(b[i]):
                i += 1
            ok = i == j
        if ok and (vals[1] < 0 or vals[1] > 65535 or vals[2] < 0 or vals[2] > 65535
                   or vals[3] < -1 or vals[3] > 1):
            ok = False
        if ok:
            out[k]["t"] = vals[0]
            out[k]["x"] = vals[1]
            out[k]["y"] = vals[2]
            out[k]["p"] = 1 if vals[3] > 0 else 0
            k += 1
        else:
            bad += 1
            if first_bad < 0:
                first_bad = base + line_start
        i = j + 1
    return k, bad, first_bad, end


@numba.njit(cache=True, inline="always")
def _put_uint(buf, k, v, tmp):
    """Write the decimal digits of ``v >= 0`` at ``buf[k]``; returns the new end."""
    n = 0
    while True:
        tmp[n] = 48 + v % 10
        n += 1
        v //= 10
        if v == 0:
            break
    for m in range(n - 1, -1, -1):
        buf[k] = tmp[m]
        k += 1
    return k


@numba.njit(cache=True)
def _format_lines(ev, buf):
    """Write ``t x y p`` lines (t as seconds with 9 decimals) into ``buf``; returns the bytes used."""
    k = 0
    tmp = np.empty(24, np.uint8)
    for i in range(ev.shape[0]):
        t = np.int64(ev[i]["t"])
        if t < 0:
            buf[k] = 45
            k += 1
            t = -t
        sec = t // 1000000
        us = t - sec * 1000000
        k = _put_uint(buf, k, sec, tmp)
        buf[k] = 46
        k += 1
        div = 100000
        for m in range(6):
            buf[k] = 48 + (us // div) % 10
            k += 1
            div //= 10
        for m in range(3):
            buf[k] = 48
            k += 1
        buf[k] = 32
        k = _put_uint(buf, k + 1, np.int64(ev[i]["x"]), tmp)
        buf[k] = 32
        k = _put_uint(buf, k + 1, np.int64(ev[i]["y"]), tmp)
        buf[k] = 32
        buf[k + 1] = 49 if ev[i]["p"] else 48
        buf[k + 2] = 10
        k += 3
    return k


def parse_text(data: bytes, base: int = 0, end: int | None = None):
    """Events of the ``t x y p`` lines in ``data[:end]``: (events, bad lines, first bad line offset or -1);
    ``base`` is the file offset of ``data[0]``."""
    b = np.frombuffer(data, np.uint8)
    end = b.shape[0] if end is None else end
    out = np.empty(end // 8 + 2, EVENT_DTYPE)
    k, bad, first_bad, _ = _parse_lines(b, 0, end, out, _POW10, base)
    return out[:k], int(bad), int(first_bad)


def format_text(events: np.ndarray) -> bytes:
    ev = np.ascontiguousarray(events, EVENT_DTYPE)
    buf = np.empty(len(ev) * 48 + 1, np.uint8)
    return buf[:_format_lines(ev, buf)].tobytes()


# ------------------------------------------------------------------------------------------ reader
def _events_path(path):
    if os.path.isdir(path):
        return os.path.join(path, "events.txt")
    return path


def _seconds_to_us(t):
    return np.rint(np.asarray(t, np.float64) * 1e6).astype(np.int64)


def _load_table(path, ncols):
    """Rows of a small whitespace-separated numeric file (comments "#"): None when absent, False when it is
    not a table of at least ``ncols`` numbers."""
    if not os.path.exists(path):
        return None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            a = np.loadtxt(path, dtype=np.float64, comments="#", ndmin=2)
    except ValueError:
        return False
    if a.size and a.shape[1] < ncols:
        return False
    return a


@register_reader
class EcdTextReader(Reader):
    """Options: ``width`` / ``height`` (override the geometry), ``load_frames`` (read images.txt's PNGs)."""
    description = "an Event Camera Dataset text file"
    container_keys = frozenset({"geometry_source"})
    name = "ecd"
    extensions = (".txt", "/")
    seekable = True

    def __init__(self, path, width: int | None = None, height: int | None = None, load_frames: bool = False,
                 **options):
        super().__init__(path, **options)
        self.folder = self.path if os.path.isdir(self.path) else os.path.dirname(os.path.abspath(self.path))
        self._events = _events_path(self.path)
        if not os.path.exists(self._events):
            self.fail(f"no events.txt in folder {self.path}")
        self._f = open(self._events, "rb")
        self._size = os.fstat(self._f.fileno()).st_size
        self._load_frames = load_frames
        try:  # close the file on any refusal
            self._check_text()
            self._read_siblings()
        except BaseException:
            self._f.close()
            raise
        if width is not None or height is not None:
            self.width, self.height = width, height
        elif self.width is None:
            self.width, self.height = DEFAULT_GEOMETRY
            self.meta["geometry_source"] = "default (DAVIS240)"

    def _check_text(self):
        head = self._f.read(SNIFF_BYTES)
        ctrl = np.frombuffer(head, np.uint8)
        binary = np.flatnonzero((ctrl < 9) | ((ctrl > 13) & (ctrl < 32)) | (ctrl == 127))
        if binary.size:
            self.fail(f"binary data (byte 0x{ctrl[binary[0]]:02x}), not Event Camera Dataset text",
                      int(binary[0]))
        if not head:
            return
        cut = head.rfind(b"\n") + 1 if len(head) == SNIFF_BYTES else len(head)
        ev, bad, first_bad = parse_text(head[:cut or len(head)])
        if not len(ev) and bad:
            self.fail("no line of the form 't x y p' (seconds, x, y, polarity)", first_bad)

    def _read_siblings(self):
        self._imu, self._images = None, []
        if os.path.basename(self._events) != "events.txt":
            return  # a file under another name is not a dataset folder: its neighbours are not its own
        d = self.folder
        calib = _load_table(os.path.join(d, "calib.txt"), 4)
        if calib is not None and calib is not False and calib.size:
            names = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
            self.meta["calibration"] = {n: float(v) for n, v in zip(names, calib[0])}
        elif calib is False:
            self.skipped["bad_calib_file"] += 1
        gt = _load_table(os.path.join(d, "groundtruth.txt"), 8)
        if gt is not None and gt is not False:
            a = np.empty(len(gt), [("t", "<i8"), ("px", "<f8"), ("py", "<f8"), ("pz", "<f8"), ("qx", "<f8"),
                                   ("qy", "<f8"), ("qz", "<f8"), ("qw", "<f8")])
            if len(gt):
                a["t"] = _seconds_to_us(gt[:, 0])
                for i, n in enumerate(a.dtype.names[1:]):
                    a[n] = gt[:, i + 1]
            self.meta["groundtruth"] = a
        elif gt is False:
            self.skipped["bad_groundtruth_file"] += 1
        imu = _load_table(os.path.join(d, "imu.txt"), 7)
        if imu is not None and imu is not False:
            a = np.zeros(len(imu), IMU_DTYPE)
            for f in ("temp", "mx", "my", "mz"):
                a[f] = np.nan
            if len(imu):
                a["t"] = _seconds_to_us(imu[:, 0])
                for i, f in enumerate(("ax", "ay", "az")):
                    a[f] = imu[:, 1 + i] / G
                for i, f in enumerate(("gx", "gy", "gz")):
                    a[f] = np.degrees(imu[:, 4 + i])
            self._imu = a
        elif imu is False:
            self.skipped["bad_imu_file"] += 1
        ip = os.path.join(d, "images.txt")
        if os.path.exists(ip):
            with open(ip, "r", errors="replace") as f:
                for line in f:
                    parts = line.split()
                    if len(parts) != 2 or line.startswith("#"):
                        continue
                    try:
                        self._images.append((int(round(float(parts[0]) * 1e6)), parts[1]))
                    except ValueError:
                        self.skipped["bad_image_line"] += 1
            self.meta["images"] = list(self._images)
            for _, rel in self._images[:1]:
                img = self._read_image(rel)
                if img is not None:
                    self.height, self.width = int(img.shape[0]), int(img.shape[1])
                    self.meta["geometry_source"] = "images"

    def _read_image(self, rel):
        p = os.path.join(self.folder, rel)
        if not os.path.exists(p):
            return None
        import cv2
        return cv2.imread(p, cv2.IMREAD_UNCHANGED)

    @classmethod
    def sniff(cls, head, path):
        if os.path.isdir(path):
            return os.path.exists(os.path.join(path, "events.txt"))
        line = head.split(b"\n", 1)[0]
        ev, bad, _ = parse_text(line)
        return len(ev) == 1

    # -- seeking -------------------------------------------------------------------------------------
    def _first_line_at(self, off):
        """(offset, t) of the first valid event line starting at or after byte ``off``; (size, None) at EOF."""
        while off < self._size:
            self._f.seek(off)
            data = self._f.read(4096)
            skip = 0
            if off > 0:
                self._f.seek(off - 1)
                if self._f.read(1) != b"\n":
                    nl = data.find(b"\n")
                    if nl < 0:
                        off += len(data)
                        continue
                    skip = nl + 1
            end = data.rfind(b"\n") + 1 if off + len(data) < self._size else len(data)
            if end <= skip:
                off += len(data)
                continue
            pos = skip
            while pos < end:
                nl = data.find(b"\n", pos, end)
                stop = end if nl < 0 else nl + 1
                ev, _, _ = parse_text(data[pos:stop])
                if len(ev):
                    return off + pos, int(ev["t"][0])
                pos = stop
            off += end
        return self._size, None

    def _seek_offset(self, start_us):
        lo, hi = 0, self._size
        while hi - lo > 65536:
            mid = (lo + hi) // 2
            off, t = self._first_line_at(mid)
            if t is not None and t < start_us:
                lo = off
            else:
                hi = mid
        return self._first_line_at(lo)[0] if lo else 0

    # -- reading -------------------------------------------------------------------------------------
    def blocks(self, start_us=None):
        for k in ("bad_line",):
            self.skipped.pop(k, None)
        if self._imu is not None:
            self.imu = [self._imu]
        if self._load_frames:
            self.frames = [Frame(t=t, image=img) for t, rel in self._images
                           if (img := self._read_image(rel)) is not None]
        off = self._seek_offset(start_us) if start_us is not None else 0
        self._f.seek(off)
        # one buffer for the whole pass: the carried partial line, then the next block read in after it
        # (no per-block allocation or copy); ``ev`` arrays are new, so nothing yielded points into it
        buf = bytearray(2 * BLOCK_BYTES)
        arr = np.frombuffer(buf, np.uint8)
        view = memoryview(buf)
        have = 0  # carried bytes at buf[:have]
        first_bad = -1
        skipping = False  # inside an over-long line (no newline within a block): drop it up to its end
        while True:
            n = self._f.readinto(view[have:have + BLOCK_BYTES])
            final = not n
            base, total = off - have, have + n
            off += n
            start = 0
            if skipping:
                nl = buf.find(b"\n", 0, total)
                if nl < 0:
                    have = 0
                    if final:
                        break
                    continue
                start, skipping = nl + 1, False
            cut = total if final else buf.rfind(b"\n", start, total) + 1
            if cut <= start:
                if final:
                    break
                if total - start > BLOCK_BYTES:  # a line longer than a block: one bad line
                    self.skipped["bad_line"] += 1
                    first_bad = base + start if first_bad < 0 else first_bad
                    have, skipping = 0, True
                else:
                    have = total - start
                    buf[:have] = buf[start:total]
                continue
            ev, bad, fb = parse_text(arr[start:cut], base + start)
            if bad:
                self.skipped["bad_line"] += bad
                if first_bad < 0:
                    first_bad = fb
            have = total - cut
            if have > BLOCK_BYTES:  # the last line alone is longer than a block
                self.skipped["bad_line"] += 1
                first_bad = base + cut if first_bad < 0 else first_bad
                have, skipping = 0, True
            elif have:
                buf[:have] = buf[cut:total]
            if len(ev):
                yield ev
            if final:
                break
        if self.skipped.get("bad_line"):
            warnings.warn(f"{self._events}: skipped {self.skipped['bad_line']} malformed line(s); the first at "
                          f"byte {first_bad}", stacklevel=3)

    def close(self):
        self._f.close()


@register_writer
class EcdTextWriter(Writer):
    """``t x y p`` lines, t in seconds with 9 decimals. IMU samples go to ``imu.txt`` beside the file (in
    m/s^2 and rad/s, as the dataset stores them) when the file is named ``events.txt``."""
    name = "ecd"
    extensions = (".txt",)

    def __init__(self, path, width, height, meta=None, **options):
        super().__init__(path, width, height, meta, **options)
        if os.path.isdir(self.path) or self.path.endswith(os.sep):   # a dataset folder: <folder>/events.txt
            if not os.path.isdir(self.path) and os.path.isdir(os.path.dirname(os.path.abspath(self.path))):
                os.mkdir(self.path)   # the folder itself, never missing parents
            self.path = os.path.join(self.path, "events.txt")
        self._f = self._open()

    def write_events(self, events):
        ev = np.ascontiguousarray(events, EVENT_DTYPE)
        step = 1 << 20
        for i in range(0, len(ev), step):  # bounded buffer for any chunk size
            self._f.write(format_text(ev[i:i + step]))

    def write_imu(self, imu):
        if not len(imu):
            return
        if os.path.basename(self.path) != "events.txt":
            self.unwritten["imu"] += len(imu)
            return
        a = np.asarray(imu)
        cols = np.column_stack([a["t"] / 1e6, a["ax"] * G, a["ay"] * G, a["az"] * G,
                                np.radians(a["gx"]), np.radians(a["gy"]), np.radians(a["gz"])])
        f = self._open(os.path.join(os.path.dirname(os.path.abspath(self.path)), "imu.txt"))
        np.savetxt(f, cols, fmt=["%.9f"] + ["%.9g"] * 6)
