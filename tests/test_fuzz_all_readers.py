"""Every registered reader, fed random and mutated bytes, either decodes or raises an encoders error:
no other exception, no hang, no interpreter crash. (Each format's own tests fuzz its codecs more deeply;
this one guards the registry as a whole, so a new format cannot skip it.)"""
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import encoders
from encoders import formats
from encoders.errors import EventIOError

from conftest import DATA

formats._load_all()
READERS = sorted(formats.READERS, key=lambda c: c.name)
SEEDS = {  # a real file per reader, mutated by the second test
    "prophesee_raw": "prophesee/evt3_small.raw", "prophesee_dat": "prophesee/ncars_td.dat",
    "aedat4": "inivation/dvxplorer.aedat4", "aedat2": "dvs128/walking.aedat",
    "ecd": "ecd/excerpt_events.txt", "mcap": "ros/libcaer_cmp_events.mcap", "atis_bin": "nmnist/train/1.bin",
}


def _read(path, name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            rec = encoders.read(path, format=name)
        except EventIOError:
            return None
    assert rec.events.dtype == encoders.EVENT_DTYPE
    # time-ordered, except where a backward step was confirmed by the events after it (kept and reported)
    # (compared, not np.diff: a mutated int64 time near +-2**63 makes the difference wrap)
    t = rec.events["t"]
    assert np.count_nonzero(t[1:] < t[:-1]) == rec.meta.get("time_reset_count", 0)
    return rec


def _ext(cls):
    return next((e for e in cls.extensions if e != "/"), ".bin")


@pytest.mark.parametrize("cls", READERS, ids=lambda c: c.name)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(min_size=0, max_size=3000))
def test_random_bytes(cls, data, tmp_path):
    p = tmp_path / f"fuzz{_ext(cls)}"
    p.write_bytes(data)
    _read(p, cls.name)


@pytest.mark.parametrize("name", sorted(SEEDS))
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.floats(0.0, 1.0), flips=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 255)), max_size=12))
@example(cut=0.9168816279843142, flips=[(0.53125, 222)])    # dvxplorer.aedat4: times near -2**63 (diff wraps)
def test_mutated_real_files(name, cut, flips, tmp_path):
    src = DATA / SEEDS[name]
    if not src.exists():
        pytest.skip("shared data not available")
    raw = bytearray(src.read_bytes()[:60_000])
    raw = raw[:max(1, int(len(raw) * cut))] if cut < 0.98 else raw
    for pos, val in flips:
        raw[min(len(raw) - 1, int(pos * len(raw)))] = val
    p = tmp_path / f"mut{src.suffix}"
    p.write_bytes(bytes(raw))
    _read(p, name)
