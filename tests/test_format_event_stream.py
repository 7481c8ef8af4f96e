"""Event Stream (.es) 2.x, checked against faery (the format's authors' own decoder/encoder)."""
import numpy as np
import pytest

import encoders as E
from encoders.formats.event_stream import EventStreamReader

faery = pytest.importorskip("faery")


def _events(n, seed=0, w=320, h=240, dt=300):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.integers(0, dt, n))
    return E.make_events(t, rng.integers(0, w, n), rng.integers(0, h, n), rng.integers(0, 2, n))


def _faery_array(ev):
    a = np.zeros(len(ev), faery.EVENTS_DTYPE)
    a["t"], a["x"], a["y"], a["on"] = ev["t"], ev["x"], ev["y"], ev["p"] == 1
    return a


@pytest.mark.parametrize("es_type", ["dvs", "atis"])
def test_our_files_read_by_faery(tmp_path, es_type):
    ev = _events(30_000, dt=400)          # gaps up to 0.4 ms: overflow bytes of every kind
    p = tmp_path / f"x_{es_type}.es"
    E.write(p, ev, width=320, height=240, es_type=es_type)
    f = faery.events_stream_from_file(p).to_array()
    assert len(f) == len(ev)
    for k in "txy":
        np.testing.assert_array_equal(f[k], ev[k])
    np.testing.assert_array_equal(f["on"], ev["p"] == 1)
    back = E.read(p)
    np.testing.assert_array_equal(back.events, ev)
    assert back.meta["es_type"] == es_type and (back.width, back.height) == (320, 240)


def test_faery_files_read_by_us(tmp_path):
    ev = _events(20_000, seed=3)
    p = tmp_path / "f.es"
    faery.events_stream_from_array(_faery_array(ev), dimensions=(320, 240)).to_file(p)
    rec = E.read(p)
    assert rec.format == "event_stream"
    want = ev.copy()
    want["t"] -= ev["t"][0]                            # faery writes ES times from the first event (zero_t0)
    np.testing.assert_array_equal(rec.events, want)    # and its bottom-left y is flipped back


def test_color_events_and_epoch_times(tmp_path):
    ev = _events(5000, seed=4)
    rgb = np.random.default_rng(1).integers(0, 256, (len(ev), 3)).astype(np.uint8)
    p = tmp_path / "c.es"
    E.write(p, ev, width=320, height=240, es_type="color", colors=rgb)
    rec = E.read(p)
    np.testing.assert_array_equal(rec.events["t"], ev["t"])
    assert (rec.events["p"] == 1).all() and np.array_equal(rec.meta["colors"], rgb)
    late = ev.copy()
    late["t"] += 1_600_000_000_000_000
    with pytest.warns(UserWarning, match="no time-origin field"):
        E.write(tmp_path / "e.es", late, width=320, height=240)
    back = E.read(tmp_path / "e.es").events
    np.testing.assert_array_equal(back["t"], late["t"] - late["t"][0])
    assert (tmp_path / "e.es").stat().st_size < 6 * len(ev) + 1000   # no overflow bytes for 50 years


def test_generic_events_and_cut_file(tmp_path):
    payloads = [b"", b"abc", bytes(range(200))]
    body = bytearray()
    for dt, pl in zip((3, 300, 7), payloads):
        while dt >= 254:
            body.append(0xFF)
            dt -= 254
        body.append(dt)
        n = len(pl)
        sizes = []
        while True:
            sizes.append(n & 0x7F)
            n >>= 7
            if not n:
                break
        for k, s in enumerate(sizes):
            body.append((s << 1) | (1 if k + 1 < len(sizes) else 0))
        body += pl
    p = tmp_path / "g.es"
    p.write_bytes(b"Event Stream" + bytes([2, 0, 0, 0]) + bytes(body))
    r = EventStreamReader(p)
    t, pls = r.generic_events()
    assert t.tolist() == [3, 303, 310] and pls == payloads
    rec = E.read(p)
    assert len(rec) == 0 and rec.meta["generic_events"] == 3
    ev = _events(100)
    E.write(tmp_path / "d.es", ev, width=320, height=240)
    b = (tmp_path / "d.es").read_bytes()
    (tmp_path / "cut.es").write_bytes(b[:-2])
    cut = E.read(tmp_path / "cut.es")
    np.testing.assert_array_equal(cut.events, ev[:-1])
    assert cut.skipped["truncated_bytes"] > 0
    with pytest.raises(E.TruncatedFileError):
        E.read(tmp_path / "cut.es", strict=True)
