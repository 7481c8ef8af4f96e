"""The fast paths of ``encoders.read`` against the general code they replace: the one-match RAW/DAT header
parser against the line-by-line loop, decoding from a memory map against the block decoder, and the
reusable output arrays (``EventBuffers``), which must never hand out memory a recording still uses."""
import io
import random

import numpy as np
import pytest

import encoders
from encoders.errors import FormatError, TruncatedFileError
from encoders.events import EVENT_DTYPE, make_events
from encoders.formats import prophesee as P
from encoders.formats.base import MAP_FROM_BYTES, EventBuffers
from encoders.formats.prophesee import DatWriter, RawReader, RawWriter
from encoders.stream import EventStream

from conftest import data_file


def _slow(b, require_end):
    f = io.BytesIO(b)
    buf = f.read(4096)
    try:
        return P._slow_header(f, "x", require_end, buf, 4096), f.tell()
    except (FormatError, TruncatedFileError) as e:
        return type(e).__name__, str(e)


def _fast(b, require_end):
    f = io.BytesIO(b)
    try:
        return P.parse_percent_header(f, "x", require_end), f.tell()
    except (FormatError, TruncatedFileError) as e:
        return type(e).__name__, str(e)


PIECES = [b"% evt 3.0\n", b"% end\n", b"%\n", b"%\r\n", b"% a b c\r\n", b"%end\n", b"% \xff\n", b"% x", b"%",
          b"\x25\x00\x01", b"% " + b"a" * 5000 + b"\n", b"% " + b"b" * 4093 + b"\n", b"% " + b"b" * 4094 + b"\n",
          b"\x00\x80\x25", b"% date 2020\n", b"  % x\n", b"% \tk v \n"]


def test_header_fast_path_equals_the_line_loop():
    """Lines, data offset, file position and errors agree on 6,000 headers built from awkward pieces (cut,
    binary tails, overlong lines, bare '%', CRLF, non-ASCII, '% end' anywhere)."""
    rng = random.Random(0)
    for _ in range(3000):
        b = b"".join(rng.choice(PIECES) for _ in range(rng.randint(0, 12)))
        if rng.random() < 0.3:
            b = b[:rng.randint(0, len(b))]
        if rng.random() < 0.2:
            b += bytes(rng.randrange(256) for _ in range(rng.randint(0, 50)))
        for require_end in (False, True):
            assert _fast(b, require_end) == _slow(b, require_end), b[:120]
    long = b"".join(b"%% key%d value %d\n" % (j, j) for j in range(300)) + b"% end\n\x01\x02"   # > 4 KiB
    assert _fast(long, False) == _slow(long, False)
    assert len(_fast(long, False)[0][0]) == 300


def test_event_buffers_never_reuse_memory_in_use():
    pool = EventBuffers(keep=2, min_bytes=1 << 16, max_bytes=1 << 24)
    a = pool.events(100_000)
    assert a.dtype == EVENT_DTYPE and a.shape == (100_000,)
    b = pool.events(100_000)
    assert not np.shares_memory(a, b)
    t = a["t"]                  # a field view keeps a's block in use
    del a
    c = pool.events(100_000)
    assert not np.shares_memory(c, t) and not np.shares_memory(c, b)
    block_of_c = id(c.base)
    del c
    d = pool.events(95_000)     # a free block with at most ~1/8 left over is taken again
    assert id(d.base) == block_of_c
    assert len(pool._blocks) <= 2
    t[:] = 7                    # memory the pool forgot stays valid for its holder
    assert (t == 7).all()
    small, big = pool.events(10), pool.events(2_000_000)   # outside min_bytes .. max_bytes: plain arrays
    assert small.flags.owndata and big.flags.owndata
    pool.configure(keep=0)
    assert pool.events(100_000).flags.owndata and not pool._blocks


def _events(n, seed=0):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.integers(0, 3, n))
    return make_events(t, rng.integers(0, 640, n), rng.integers(0, 480, n), rng.integers(0, 2, n))


@pytest.mark.parametrize("kind", ["evt3", "evt2", "dat"])
def test_mapped_whole_file_read_equals_the_block_decoder(tmp_path, kind):
    """Above MAP_FROM_BYTES encoders.read decodes from a memory map into a reused array: the same events as
    the block decoder (chunked stream), and a recording still held is not overwritten by later reads."""
    ev = _events(400_000)
    path = tmp_path / ("a.dat" if kind == "dat" else "a.raw")
    if kind == "dat":
        with DatWriter(path, 640, 480) as w:
            w.write_events(ev)
    else:
        with RawWriter(path, 640, 480, evt="3.0" if kind == "evt3" else "2.0") as w:
            w.write_events(ev)
    assert path.stat().st_size >= MAP_FROM_BYTES
    first = encoders.read(path)
    kept = first.events.copy()
    for _ in range(3):
        again = encoders.read(path)
        assert not np.shares_memory(again.events, first.events)
    assert first.events.tobytes() == kept.tobytes() == ev.tobytes()
    blocks = np.concatenate(list(EventStream(encoders.open(path).reader, chunk_events=65_536)))
    assert blocks.tobytes() == ev.tobytes()


def test_mapped_raw_cut_inside_a_word_is_counted(tmp_path):
    ev = _events(400_000, seed=1)
    path = tmp_path / "a.raw"
    with RawWriter(path, 640, 480, evt="2.0") as w:
        w.write_events(ev)
    data = path.read_bytes()
    (tmp_path / "cut.raw").write_bytes(data[:-3])
    rec = encoders.read(tmp_path / "cut.raw")
    assert rec.skipped["truncated_bytes"] == 1
    assert rec.events.tobytes() == ev[:-1].tobytes()
    with pytest.raises(TruncatedFileError):
        encoders.read(tmp_path / "cut.raw", strict=True)


def test_shared_files_read_alike_through_both_paths():
    for name in ("evt2_gen3.raw", "evt3_gen41.raw"):
        path = data_file("prophesee/" + name)
        whole = encoders.read(path).events
        chunks = np.concatenate(list(EventStream(RawReader(path), chunk_events=100_000)))
        assert whole.tobytes() == chunks.tobytes()
