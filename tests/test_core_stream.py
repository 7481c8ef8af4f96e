"""The event record, streams (chunking, trimming, time order, seek), slicing helpers and the .npy format."""
import numpy as np
import pytest

import encoders
from encoders import EVENT_DTYPE, EventStream, make_events


def _ev(ts, xs=None):
    n = len(ts)
    xs = np.arange(n) % 50 if xs is None else xs
    return make_events(ts, xs, (np.arange(n) * 7) % 40, np.arange(n) % 2)


def test_dtype_is_the_contract():
    assert EVENT_DTYPE.names == ("t", "x", "y", "p")
    assert [EVENT_DTYPE[f].str for f in EVENT_DTYPE.names] == ["<i8", "<u2", "<u2", "|u1"]


def test_as_events_maps_plus_minus_one_polarity():
    src = np.zeros(3, dtype=[("t", "f8"), ("x", "i4"), ("y", "i4"), ("p", "i1")])
    src["t"] = [1.0, 2.0, 3.0]
    src["p"] = [-1, 1, -1]
    ev = encoders.as_events(src)
    assert ev.dtype == EVENT_DTYPE
    assert ev["p"].tolist() == [0, 1, 0]
    assert ev["t"].tolist() == [1, 2, 3]


def test_chunk_by_count_exact_sizes():
    ev = _ev(np.arange(1000))
    s = EventStream.from_chunks([ev[:333], ev[333:334], ev[334:]], 50, 40, chunk_events=128)
    sizes = [len(c) for c in s]
    assert sizes == [128] * 7 + [1000 - 7 * 128]
    assert np.array_equal(np.concatenate(list(EventStream.from_array(ev, chunk_events=128))), ev)


def test_chunk_by_time_gives_every_window_including_empty_ones():
    ev = _ev([0, 5, 10, 35, 36, 80])
    chunks = list(EventStream.from_array(ev, chunk_us=20))
    # windows [0,20) [20,40) [40,60) [60,80) [80,100)
    assert [c["t"].tolist() for c in chunks] == [[0, 5, 10], [35, 36], [], [], [80]]


def test_time_window_trimming_and_windows_start_at_start_us():
    ev = _ev(np.arange(0, 100, 10))
    s = EventStream.from_array(ev, start_us=25, end_us=71)
    assert s.read().events["t"].tolist() == [30, 40, 50, 60, 70]
    chunks = list(EventStream.from_array(ev, start_us=25, chunk_us=30))
    assert [c["t"].tolist() for c in chunks] == [[30, 40, 50], [60, 70, 80], [90]]


def test_backwards_time_dropped_and_counted_by_default():
    ev = _ev([0, 10, 20, 15, 30, 5, 40])
    with pytest.warns(UserWarning, match="dropped 2 event"):
        rec = EventStream.from_chunks([ev[:4], ev[4:]]).read()
    assert rec.events["t"].tolist() == [0, 10, 20, 30, 40]
    assert rec.skipped["time_glitch"] == 2


def _glitched(n=5000, at=(1234,), delta=10**9, seed=3):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.integers(0, 20, n))
    ev = _ev(t)
    bad = ev.copy()
    for i in at:
        bad["t"][i] += delta
    return ev, bad


@pytest.mark.parametrize("delta", [10**9, 1 << 40, -(10**6), -int(2e5)])
@pytest.mark.parametrize("where", [[1234], [0], [4999], [100, 101], [7, 300, 3000]])
def test_one_glitched_time_costs_that_event_only(delta, where):
    """The issue's case: one event at t + 1e9 (or one going back) used to drop everything after it."""
    ev, bad = _glitched(at=where, delta=delta)
    if (delta > 0 and where == [4999]) or (delta < 0 and where == [0]):
        # the last event going forward / the first going back: no event on that side can deny it, so it
        # stays (and nothing else is lost)
        rec = EventStream.from_array(bad).read()
        np.testing.assert_array_equal(rec.events, bad)
        return
    expect = np.delete(ev, where)
    with pytest.warns(UserWarning, match="time glitch"):
        rec = EventStream.from_array(bad).read()
    np.testing.assert_array_equal(rec.events, expect)
    assert rec.skipped["time_glitch"] == len(where)


@pytest.mark.parametrize("block", [1, 3, 7, 8, 9, 64, 1000, 1233, 1234, 1235])
def test_glitch_policy_is_the_same_in_blocks_and_whole(block):
    ev, bad = _glitched(at=(1234, 2000), delta=10**9)
    whole = EventStream.from_array(bad).read()
    chunks = [bad[i:i + block] for i in range(0, len(bad), block)]
    import warnings as w
    from encoders.stream import _MemoryReader

    class FileLike(_MemoryReader):   # a file reader: its blocks are arbitrary, so the tail may be held back
        hold_tail = True

    with w.catch_warnings():
        w.simplefilter("ignore")
        parts = list(EventStream(FileLike(chunks, None, None)))
    got = np.concatenate(parts)
    np.testing.assert_array_equal(got, whole.events)
    np.testing.assert_array_equal(got, np.delete(ev, [1234, 2000]))
    assert all(len(p) for p in parts) and all(np.all(np.diff(p["t"]) >= 0) for p in parts)


def test_reset_that_later_events_follow_is_kept_and_reported():
    a = np.arange(0, 1000, 10)
    b = np.arange(5, 500, 7)               # the clock restarts and every later event follows it
    ev = _ev(np.concatenate([a, b]))
    with pytest.warns(UserWarning, match="time goes back 1 time"):
        rec = EventStream.from_array(ev).read()
    np.testing.assert_array_equal(rec.events, ev)
    assert rec.meta["time_resets"] == [(990, 5)] and not rec.skipped
    with pytest.warns(UserWarning, match="time goes back"):
        chunks = list(EventStream.from_chunks([ev[:37], ev[37:]]))
    assert [len(c) for c in chunks if len(c)] and np.array_equal(np.concatenate(chunks), ev)
    assert all(np.all(np.diff(c["t"]) >= 0) for c in chunks)      # each chunk is ordered: cut at the reset
    with pytest.warns(UserWarning):
        wins = list(EventStream.from_array(ev, chunk_us=100))
    assert sum(len(w) for w in wins) == len(ev) and all(np.all(np.diff(w["t"]) >= 0) for w in wins)


def test_forward_jump_that_later_events_follow_is_kept():
    t = np.concatenate([np.arange(0, 100), np.arange(10**9, 10**9 + 100)])
    rec = EventStream.from_array(_ev(t)).read()
    assert len(rec) == 200 and not rec.skipped


def test_backwards_time_across_chunk_boundary_raises_when_asked():
    ev = _ev([0, 10, 20, 15])
    with pytest.raises(encoders.TimeOrderError, match="15 us after 20 us"):
        EventStream.from_chunks([ev[:3], ev[3:]], on_disorder="raise").read()


def test_keep_policy_leaves_events_alone():
    ev = _ev([0, 10, 5])
    assert EventStream.from_array(ev, on_disorder="keep").read().events["t"].tolist() == [0, 10, 5]


def test_bad_stream_arguments():
    with pytest.raises(ValueError):
        EventStream.from_array(_ev([0]), chunk_events=0)
    with pytest.raises(ValueError):
        EventStream.from_array(_ev([0]), chunk_events=3, chunk_us=3)
    with pytest.raises(ValueError):
        EventStream.from_array(_ev([0]), on_disorder="ignore")


def test_slicing_helpers():
    ev = _ev(np.arange(0, 100, 10), xs=np.arange(10) * 3)
    assert encoders.time_window(ev, 20, 50)["t"].tolist() == [20, 30, 40]
    c = encoders.crop(ev, 6, 0, 10, 40)
    assert c["x"].tolist() == [0, 3, 6, 9]  # x 6, 9, 12, 15 shifted by 6
    on, off = encoders.split_polarity(ev)
    assert len(on) == 5 and len(off) == 5 and np.all(on["p"] == 1) and np.all(off["p"] == 0)


def test_merge_is_time_ordered_and_stable():
    a = _ev([0, 10, 20, 30])
    b = _ev([5, 10, 25])
    b["x"] = 99
    m = encoders.merge(a, b)
    assert m["t"].tolist() == [0, 5, 10, 10, 20, 25, 30]
    assert m["x"][2] != 99 and m["x"][3] == 99  # tie: a before b


def test_merge_streams_matches_merge_of_everything():
    rng = np.random.default_rng(1)
    arrays = [_ev(np.sort(rng.integers(0, 10_000, n))) for n in (500, 800, 1)]
    streams = [EventStream.from_array(a, chunk_events=37) for a in arrays]
    got = np.concatenate(list(encoders.merge_streams(*streams)))
    assert np.all(np.diff(got["t"]) >= 0)
    assert len(got) == 1301
    assert sorted(got["t"].tolist()) == sorted(np.concatenate(arrays)["t"].tolist())


def test_npy_round_trip_and_seek(tmp_path):
    ev = _ev(np.arange(0, 50_000, 5))
    path = tmp_path / "ev.npy"
    rep = encoders.write(path, ev, width=50, height=40)
    assert rep["events"] == len(ev)
    rec = encoders.read(path)
    assert rec.format == "npy"
    assert np.array_equal(rec.events, ev)
    with encoders.open(path) as s:
        s.reader.block_events = 1000
        got = s.seek(20_003).read().events
    assert got["t"][0] == 20_005 and len(got) == len(ev) - 4001


def test_npy_reader_rejects_wrong_layout(tmp_path):
    p = tmp_path / "plain.npy"
    np.save(p, np.arange(10))
    with pytest.raises(encoders.FormatError, match="fields t, x, y, p"):
        encoders.read(p)
    bad = tmp_path / "garbage.npy"
    bad.write_bytes(b"\x93NUMPY\x01\x00garbage")
    with pytest.raises(encoders.FormatError, match="garbage.npy"):
        encoders.read(bad)


def test_unknown_extension_and_missing_file(tmp_path):
    p = tmp_path / "x.qqq"
    p.write_bytes(b"hello")
    with pytest.raises(encoders.UnknownFormatError, match="x.qqq"):
        encoders.read(p)
    with pytest.raises(FileNotFoundError):
        encoders.read(tmp_path / "nope.npy")
    with pytest.raises(encoders.UnknownFormatError, match="cannot write"):
        encoders.write(tmp_path / "out.qqq", _ev([1]))


def test_summary_figures():
    ev = _ev([100, 200, 1_100_100])
    rec = encoders.Recording(events=ev, width=50, height=40, format="memory")
    s = rec.summary()
    assert (s["events"], s["on"], s["t_first"], s["t_last"]) == (3, 1, 100, 1_100_100)
    assert s["duration_s"] == pytest.approx(1.1)
