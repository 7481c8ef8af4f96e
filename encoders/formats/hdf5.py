"""HDF5 event files through h5py: the DSEC layout and MVSEC's.

DSEC (``events.h5``, Gehrig et al. 2021): datasets ``events/t`` (uint32, us since ``t_offset``),
``events/x``, ``events/y`` (uint16), ``events/p`` (uint8, 1 = ON), ``t_offset`` (int64 scalar, us) and
``ms_to_idx`` (uint64: index of the first event at or after each millisecond), which makes a seek a lookup.
DSEC's own files compress these with Blosc (an HDF5 filter from ``hdf5plugin``, imported when installed:
``pip install hdf5plugin``); without it such a file is refused with a line that says so. Geometry: the
``width`` / ``height`` attributes when present (or the options), else max + 1 (DSEC's cameras are 640 x 480).

MVSEC (``*_data.hdf5``, Zhu et al. 2018): ``davis/left/events`` (N x 4 float64: x, y, t in seconds, p +-1),
``davis/left/image_raw`` (N x 260 x 346 uint8) with ``image_raw_ts`` (s); ``camera="right"`` reads the right
DAVIS. Times are seconds as float64 (about 0.2 us resolution at 1.5e9 s), rounded to the microsecond.
Frames are read with ``load_frames=True``. MVSEC's ``imu`` arrays are left alone (MVSEC does not document
their column order); their presence is noted in ``meta["mvsec_imu_samples"]``. Geometry: 346 x 260.
"""
from __future__ import annotations

import numpy as np

from ..errors import FormatError
from ..events import EVENT_DTYPE
from ..recording import Frame
from . import register_reader
from .base import Reader

HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
BLOCK = 1 << 20


def _h5():
    import h5py
    try:
        import hdf5plugin  # noqa: F401  (registers Blosc and friends, which DSEC files use)
    except ImportError:
        pass
    return h5py


def _layout(path):
    try:
        h5py = _h5()
        with h5py.File(path, "r") as f:
            if "events" in f and isinstance(f["events"], h5py.Group) and "t" in f["events"]:
                return "dsec"
            if "davis" in f and any(f"davis/{s}/events" in f for s in ("left", "right")):
                return "mvsec"
    except (OSError, ValueError):
        return None
    return None


def _filter_error(reader, e):
    reader.fail(f"cannot read the compressed datasets ({e}); DSEC files use the Blosc filter: "
                "pip install hdf5plugin")


@register_reader
class DsecReader(Reader):
    """Options: ``width`` / ``height``."""
    description = "an HDF5 file in the DSEC layout"
    container_keys = frozenset({"hdf5_layout", "t_offset"})
    name = "dsec_h5"
    extensions = (".h5", ".hdf5")
    needs_signature = True
    seekable = True

    @classmethod
    def sniff(cls, head, path):
        return head.startswith(HDF5_MAGIC) and _layout(path) == "dsec"

    def __init__(self, path, **options):
        super().__init__(path, **options)
        h5py = _h5()
        try:
            self._f = h5py.File(self.path, "r")
        except OSError as e:
            self.fail(f"not a readable HDF5 file ({e})", 0)
        try:
            self._setup(options)
        except BaseException:
            self._f.close()
            raise

    def _setup(self, options):
        f = self._f
        ev = f.get("events")
        if ev is None or not all(k in ev for k in "txyp"):
            self.fail("not the DSEC layout (events/t, events/x, events/y, events/p)", 0)
        self._d = {k: ev[k] for k in "txyp"}
        n = {len(v) for v in self._d.values()}
        if len(n) != 1:
            self.fail(f"events/t, x, y, p differ in length ({sorted(n)})", 0)
        self.n = n.pop()
        self.t_offset = int(np.asarray(f["t_offset"])) if "t_offset" in f else 0
        self._ms = np.asarray(f["ms_to_idx"]) if "ms_to_idx" in f else None
        self.meta.update(hdf5_layout="dsec", t_offset=self.t_offset)
        w = options.get("width") or f.attrs.get("width") or ev.attrs.get("width")
        h = options.get("height") or f.attrs.get("height") or ev.attrs.get("height")
        if w is None or h is None:
            try:
                w = int(self._max("x")) + 1 if self.n else None
                h = int(self._max("y")) + 1 if self.n else None
            except OSError as e:
                _filter_error(self, e)
            self.meta["geometry_source"] = "max+1"
        self.width, self.height = (int(w), int(h)) if w is not None else (None, None)

    def _max(self, k):
        d = self._d[k]
        return max(int(np.max(d[i:i + BLOCK * 4])) for i in range(0, self.n, BLOCK * 4))

    def _start_index(self, start_us):
        rel = int(start_us) - self.t_offset
        if rel <= 0:
            return 0
        if self._ms is not None:
            k = rel // 1000
            if k >= len(self._ms):
                return self.n
            i = int(self._ms[k])
        else:
            i = 0
        t = self._d["t"]
        lo, hi = i, self.n            # bisection on the dataset from the ms index on
        while lo < hi:
            mid = (lo + hi) // 2
            if int(t[mid]) < rel:
                lo = mid + 1
            else:
                hi = mid
        return lo

    def blocks(self, start_us=None):
        i = 0 if start_us is None else self._start_index(start_us)
        d = self._d
        try:
            while i < self.n:
                j = min(self.n, i + BLOCK)
                out = np.empty(j - i, EVENT_DTYPE)
                out["t"] = d["t"][i:j].astype(np.int64) + self.t_offset
                out["x"], out["y"] = d["x"][i:j], d["y"][i:j]
                out["p"] = d["p"][i:j] > 0
                i = j
                yield out
        except OSError as e:
            _filter_error(self, e)

    def close(self):
        self._f.close()


@register_reader
class MvsecReader(Reader):
    """Options: ``camera`` ("left" default, "right"), ``load_frames`` (False)."""
    description = "an HDF5 file in the MVSEC layout"
    container_keys = frozenset({"hdf5_layout", "mvsec_camera", "mvsec_imu_samples", "mvsec_frames"})
    name = "mvsec_h5"
    extensions = (".h5", ".hdf5")
    needs_signature = True

    @classmethod
    def sniff(cls, head, path):
        return head.startswith(HDF5_MAGIC) and _layout(path) == "mvsec"

    def __init__(self, path, camera: str = "left", load_frames: bool = False, **options):
        super().__init__(path, **options)
        h5py = _h5()
        try:
            self._f = h5py.File(self.path, "r")
        except OSError as e:
            self.fail(f"not a readable HDF5 file ({e})", 0)
        g = self._f.get(f"davis/{camera}")
        if g is None or "events" not in g:
            self._f.close()
            self.fail(f"no davis/{camera}/events dataset (not the MVSEC layout)", 0)
        self._ev = g["events"]
        if self._ev.ndim != 2 or self._ev.shape[1] < 4:
            self._f.close()
            self.fail(f"davis/{camera}/events has shape {self._ev.shape}, expected N x 4", 0)
        self._g = g
        self._load_frames = load_frames
        self.width, self.height = options.get("width", 346), options.get("height", 260)
        self.camera = "DAVIS346 (MVSEC)"
        self.meta.update(hdf5_layout="mvsec", mvsec_camera=camera)
        if "imu" in g:
            self.meta["mvsec_imu_samples"] = int(g["imu"].shape[0])
        if "image_raw" in g:
            self.meta["mvsec_frames"] = int(g["image_raw"].shape[0])

    def blocks(self, start_us=None):
        self.reset_extras()
        if self._load_frames and "image_raw" in self._g and "image_raw_ts" in self._g:
            ts = np.round(np.asarray(self._g["image_raw_ts"], np.float64) * 1e6).astype(np.int64)
            imgs = self._g["image_raw"]
            self.frames = [Frame(t=int(t), image=np.asarray(imgs[k])) for k, t in enumerate(ts)]
        n = self._ev.shape[0]
        bad = 0
        for i in range(0, n, BLOCK):
            a = np.asarray(self._ev[i:i + BLOCK], np.float64)
            x, y = a[:, 0], a[:, 1]
            ok = (x >= 0) & (y >= 0) & (x < self.width) & (y < self.height) & np.isfinite(a[:, 2])
            if not ok.all():
                bad += int((~ok).sum())
                a = a[ok]
            out = np.empty(len(a), EVENT_DTYPE)
            out["t"] = np.round(a[:, 2] * 1e6).astype(np.int64)
            out["x"], out["y"] = a[:, 0], a[:, 1]
            out["p"] = a[:, 3] > 0
            if len(out):
                yield out
        if bad:
            self.skipped["out_of_range"] = bad

    def close(self):
        self._f.close()


__all__ = ["DsecReader", "MvsecReader", "FormatError"]
