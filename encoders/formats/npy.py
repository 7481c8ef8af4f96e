"""numpy ``.npy`` files holding a structured array with fields t, x, y, p (any integer/float types;
polarity as 0/1, -1/+1 or bool). Memory-mapped, so streaming a large file stays in bounded memory, and
seekable by bisection on ``t``.

The header is parsed here (numpy's own parser turns a damaged header into a ``TokenError`` or
``SyntaxError`` traceback): a bad magic, version or header dict is a ``FormatError`` naming the byte offset.
A payload cut short (a copy interrupted, a disk full) keeps the whole records before the cut and counts
the bytes of the partial one and of the missing ones in ``skipped["truncated_bytes"]``; ``strict=True``
raises ``TruncatedFileError`` instead.

The writer writes the header first, with room for any event count, streams the records after it and
patches the count in at close: one pass, bounded memory, no second copy."""
from __future__ import annotations

import ast
import struct

import numpy as np

from ..events import EVENT_DTYPE, as_events
from . import register_reader, register_writer
from .base import Reader, Writer

MAGIC = b"\x93NUMPY"
_COUNT_WIDTH = 20   # digits reserved for the event count in the writer's header


@register_reader
class NpyReader(Reader):
    description = "a numpy .npy file"
    magic = (MAGIC,)
    name = "npy"
    extensions = (".npy",)
    seekable = True

    def __init__(self, path, **options):
        super().__init__(path, **options)
        with open(self.path, "rb") as f:
            dtype, shape, offset, size = self._header(f)
        if dtype.names is None or not {"t", "x", "y", "p"} <= set(dtype.names) or len(shape) != 1:
            self.fail(f"expected a 1-D structured array with fields t, x, y, p; found dtype {dtype}, "
                      f"shape {shape}", 0)
        n = shape[0]
        have = (size - offset) // dtype.itemsize if dtype.itemsize else n
        if have < n:
            cut = n * dtype.itemsize - (size - offset)
            if self.strict:
                self.truncated(f"file ends inside record {have} of {n} ({cut} bytes missing)",
                               offset + have * dtype.itemsize)
            self.skipped["truncated_bytes"] = int(cut)
            self._cut = int(cut)
            n = have
        else:
            self._cut = 0
        self._arr = np.memmap(self.path, dtype=dtype, mode="r", offset=offset, shape=(n,)) if n else \
            np.empty(0, dtype)
        a = self._arr
        if len(a):
            self.width = int(a["x"].max()) + 1
            self.height = int(a["y"].max()) + 1

    def _header(self, f):
        head = f.read(10)
        size = f.seek(0, 2)
        if not head.startswith(MAGIC):
            self.fail(f"not a .npy file (magic {head[:6]!r})", 0)
        if len(head) < 10:
            self.truncated("file ends inside the .npy header", len(head))
        major = head[6]
        if major == 1:
            (hlen,), start = struct.unpack("<H", head[8:10]), 10
        elif major in (2, 3):
            f.seek(8)
            four = f.read(4)
            if len(four) < 4:
                self.truncated("file ends inside the .npy header", 8 + len(four))
            (hlen,), start = struct.unpack("<I", four), 12
        else:
            self.fail(f"unsupported .npy version {major}.{head[7]}", 6)
        f.seek(start)
        raw = f.read(hlen)
        if len(raw) < hlen:
            self.truncated(f"file ends inside the .npy header ({len(raw)} of {hlen} bytes)", start + len(raw))
        try:
            text = raw.decode("utf8" if major == 3 else "latin1")
            d = ast.literal_eval(text)
            if not isinstance(d, dict) or not {"descr", "fortran_order", "shape"} <= set(d):
                raise ValueError("the header is not a dict with descr, fortran_order and shape")
            dtype = np.lib.format.descr_to_dtype(d["descr"])
            shape = tuple(int(v) for v in d["shape"])
        except Exception as e:  # noqa: BLE001 - any failure to parse a damaged header is a format error
            msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            self.fail(f"damaged .npy header ({type(e).__name__}: {msg})", start)
        if dtype.hasobject:
            self.fail("the array holds Python objects (pickles are not read)", start)
        if any(v < 0 for v in shape):
            self.fail(f"negative shape {shape} in the .npy header", start)
        return dtype, shape, start + hlen, size

    def read_all(self):
        """The whole array, converted and checked for time order in one go."""
        a = self._arr
        ev = as_events(np.asarray(a)) if a.dtype != EVENT_DTYPE else np.array(a)
        if self._cut:
            self.skipped["truncated_bytes"] = self._cut
        return ev, None

    def blocks(self, start_us=None):
        a = self._arr
        i = 0
        if start_us is not None:
            i = int(np.searchsorted(a["t"], start_us, "left"))
        n = self.block_events
        while i < len(a):
            yield as_events(np.asarray(a[i:i + n]))
            i += n
        if self._cut:
            self.skipped["truncated_bytes"] = self._cut

    def close(self):
        self._arr = None


def _header_bytes(n: int) -> bytes:
    """A version 1.0 header for ``n`` events of EVENT_DTYPE, the count right-aligned in a fixed-width field
    (so that it can be patched in place) and padded to a multiple of 64 bytes as numpy does."""
    d = f"{{'descr': {np.lib.format.dtype_to_descr(EVENT_DTYPE)!r}, 'fortran_order': False, " \
        f"'shape': ({n:>{_COUNT_WIDTH}d},), }}"
    total = len(MAGIC) + 4 + len(d) + 1
    pad = (-total) % 64
    body = (d + " " * pad + "\n").encode("latin1")
    return MAGIC + b"\x01\x00" + struct.pack("<H", len(body)) + body


@register_writer
class NpyWriter(Writer):
    """Writes the project's event dtype, streaming: header (count patched at close), then the records."""
    name = "npy"
    extensions = (".npy",)

    def __init__(self, path, width, height, meta=None, **options):
        super().__init__(path, width, height, meta, **options)
        self._f = self._open()
        self._f.write(_header_bytes(0))
        self._n = 0

    def write_events(self, events):
        events = np.ascontiguousarray(events, dtype=EVENT_DTYPE)
        self._f.write(events.data)
        self._n += len(events)

    def _finish(self):
        self._f.seek(0)
        self._f.write(_header_bytes(self._n))
