"""The DVS simulator against analytic expectations: event timing of a moving edge, event counts from
log-intensity changes, determinism, noise rates, refractory period, bus limit."""
import numpy as np
import pytest

from encoders import EVENT_DTYPE, is_time_ordered
from encoders.simulator import PRESETS, PixelArray, get_sensor, simulate, simulate_frames

EPS = 1e-3   # the documented pixel model sees log(I + 1e-3)


def _edge_render(width, height, speed, x0, left, right):
    x = np.arange(width) - 0.5

    def render(t):
        cov = np.clip(x0 + speed * t - x, 0.0, 1.0)
        return np.broadcast_to((right + (left - right) * cov).astype(np.float32), (height, width))
    return render


def _edge_expected(width, speed, x0, left, right, c, duration_s):
    """Analytic event times (us) per pixel column for a bright edge moving right over a dark background.

    Pixel x sees I(t) = right + (left - right) * clip(x0 + v t - (x - 0.5), 0, 1); it starts with its
    reference at log(I(0) + eps) and emits ON events at reference + k C, i.e. at the coverage
    a_k = (exp(L0 + k C) - eps - right) / (left - right), reached at t = (x - 0.5 + a_k - x0) / v."""
    out = {}
    for x in range(width):
        a0 = np.clip(x0 - (x - 0.5), 0, 1)
        l0 = np.log(right + (left - right) * a0 + EPS)
        l1 = np.log(left + EPS)
        k = np.arange(1, int(np.floor((l1 - l0) / c + 1e-9)) + 1)
        a = (np.exp(l0 + k * c) - EPS - right) / (left - right)
        t = (x - 0.5 + a - x0) / speed
        out[x] = t[t <= duration_s] * 1e6
    return out


@pytest.mark.parametrize("v,x0,left,right", [
    (250.0, 2.3, 0.9, 0.1), (100.0, 2.71, 0.9, 0.1), (400.0, 1.05, 0.8, 0.2), (60.0, 3.5, 0.95, 0.05),
    (1000.0, 1.2, 0.9, 0.1),
])
def test_moving_edge_events_at_analytic_times(v, x0, left, right):
    w, h, c = 40, 2, 0.2
    dur = min(0.12, 35 / v)
    ev = simulate(_edge_render(w, h, v, x0, left, right), w, h, int(dur * 1e6), sensor="ideal",
                  max_speed=lambda t: v, c_on=c, c_off=c).read().events
    expected = _edge_expected(w, v, x0, left, right, c, dur)
    assert np.all(ev["p"] == 1)
    errs = []
    for y in range(h):
        for x in range(w):
            got = np.sort(ev["t"][(ev["x"] == x) & (ev["y"] == y)])
            exp = expected[x]
            assert len(got) == len(exp), (x, y)
            errs.append(np.abs(got - exp))
    err = np.concatenate(errs)
    # default max_change 0.25: measured mean error 0.20-0.28 us (the rounding to integer microseconds
    # is 0.25 us on average), max 0.5 us except where a crossing falls in the sample interval in which
    # the edge enters or leaves the pixel (a kink in its intensity): max 3.8 us over these five cases.
    assert err.max() <= 5.0
    assert err.mean() <= 0.5


def test_finer_sampling_gives_finer_timing():
    w, h, v, x0, left, right, c = 20, 1, 250.0, 2.3, 0.9, 0.1, 0.2
    expected = _edge_expected(w, v, x0, left, right, c, 0.05)
    err = []
    for mc in (0.5, 0.05):
        ev = simulate(_edge_render(w, h, v, x0, left, right), w, h, 50_000, max_speed=lambda t: v,
                      max_change=mc).read().events
        e = [np.abs(np.sort(ev["t"][ev["x"] == x]) - expected[x]) for x in range(w)]
        err.append(np.concatenate(e).max())
    assert err[1] <= err[0]
    assert err[1] <= 1.0     # rounding to integer microseconds is 0.5 us


def test_event_count_is_floor_of_log_change_over_threshold():
    rng = np.random.default_rng(3)
    h, w = 30, 40
    i0 = rng.uniform(0.05, 1.0, (h, w)).astype(np.float32)
    i1 = rng.uniform(0.05, 1.0, (h, w)).astype(np.float32)
    c_on, c_off = 0.17, 0.23
    rec = simulate_frames([i0, i1], [0, 10_000], sensor="ideal", c_on=c_on, c_off=c_off).read()
    dl = np.log(i1.astype(np.float64) + EPS) - np.log(i0.astype(np.float64) + EPS)
    n_on = np.where(dl > 0, np.floor(dl / c_on + 1e-9), 0)
    n_off = np.where(dl < 0, np.floor(-dl / c_off + 1e-9), 0)
    ev = rec.events
    assert len(ev) == int(n_on.sum() + n_off.sum())
    got_on = np.zeros((h, w))
    got_off = np.zeros((h, w))
    np.add.at(got_on, (ev["y"][ev["p"] == 1], ev["x"][ev["p"] == 1]), 1)
    np.add.at(got_off, (ev["y"][ev["p"] == 0], ev["x"][ev["p"] == 0]), 1)
    np.testing.assert_array_equal(got_on, n_on)
    np.testing.assert_array_equal(got_off, n_off)
    assert is_time_ordered(ev)


def test_several_crossings_each_get_their_own_time():
    # one pixel: log intensity rises by 1.1 in 1000 us, the intensity linearly in time between the two
    # frames: I + eps = (I0 + eps) (1 + (e^1.1 - 1) t / T), so the k-th crossing of C = 0.2 is at
    # t_k = T (e^(k C) - 1) / (e^1.1 - 1)
    i0 = np.full((1, 1), 0.2, np.float32)
    i1 = np.full((1, 1), np.float32((0.2 + EPS) * np.exp(1.1) - EPS))
    dl = np.log(float(i1[0, 0]) + EPS) - np.log(float(i0[0, 0]) + EPS)
    ev = simulate_frames([i0, i1], [0, 1000], c_on=0.2).read().events
    np.testing.assert_array_equal(ev["t"], np.round(1000 * np.expm1(0.2 * np.arange(1, 6)) / np.expm1(dl)))
    assert list(ev["t"]) == [110, 245, 410, 611, 857]


def test_monotone_change_over_many_frames_counts_like_one_step():
    rng = np.random.default_rng(5)
    a = rng.uniform(0.05, 1, (20, 20))
    b = rng.uniform(0.05, 1, (20, 20))
    ts = np.linspace(0, 50_000, 37)
    frames = [(a + (b - a) * (t / ts[-1])).astype(np.float32) for t in ts]
    ev = simulate_frames(frames, ts, c_on=0.2, c_off=0.2).read().events
    dl = np.abs(np.log(frames[-1].astype(np.float64) + EPS) - np.log(frames[0].astype(np.float64) + EPS))
    assert len(ev) == int(np.floor(dl / 0.2 + 1e-9).sum())


def test_same_seed_same_stream_and_different_seed_different_stream():
    rng = np.random.default_rng(0)
    frames = [rng.uniform(0.1, 1, (24, 32)).astype(np.float32) for _ in range(6)]
    ts = np.arange(6) * 20_000
    sens = get_sensor("davis240").replace(width=None, height=None)
    a = simulate_frames(frames, ts, sensor=sens, seed=7)
    e1 = a.read().events
    e2 = simulate_frames(frames, ts, sensor=sens, seed=7).read().events
    e3 = simulate_frames(frames, ts, sensor=sens, seed=8).read().events
    np.testing.assert_array_equal(e1, e2)
    np.testing.assert_array_equal(e1, a.read().events)    # iterating again reruns the same simulation
    assert len(e3) != len(e1) or not np.array_equal(e1, e3)
    # without mismatch and noise the seed does not matter
    i1 = simulate_frames(frames, ts, seed=1).read().events
    i2 = simulate_frames(frames, ts, seed=2).read().events
    np.testing.assert_array_equal(i1, i2)


def test_threshold_mismatch_has_the_set_spread():
    arr = PixelArray(200, 100, "ideal", seed=1, sigma_c=0.03, c_on=0.25, c_off=0.15)
    assert abs(arr.con.mean() - 0.25) < 0.001 and abs(arr.con.std() - 0.03) < 0.001
    assert abs(arr.coff.mean() - 0.15) < 0.001 and abs(arr.coff.std() - 0.03) < 0.001


def _static(sensor, w=50, h=40, seconds=10.0, seed=0):
    img = np.full((h, w), 0.5, np.float32)
    s = simulate(lambda t: img, w, h, int(seconds * 1e6), sensor=sensor, seed=seed, chunk_us=50_000)
    return s, s.read().events


def test_shot_noise_rate_matches_setting():
    sens = get_sensor("ideal", shot_noise_hz=0.5)
    s, ev = _static(sens)
    expected = 0.5 * 50 * 40 * 10.0              # 10000 events: Poisson sd 100
    assert abs(len(ev) - expected) < 5 * np.sqrt(expected)
    on = int((ev["p"] == 1).sum())
    assert abs(on - len(ev) / 2) < 5 * np.sqrt(len(ev) / 4)
    # uniform over pixels and time
    assert abs(np.median(ev["t"]) - 5e6) < 0.05e6
    assert s.meta["simulator"]["shot_noise"] == len(ev)
    assert is_time_ordered(ev)


def test_hot_pixels_fire_at_their_rate():
    sens = get_sensor("ideal", hot_pixels=5, hot_pixel_hz=100.0)
    _, ev = _static(sens, seconds=5.0)
    pix, counts = np.unique(ev["y"].astype(np.int64) * 50 + ev["x"], return_counts=True)
    assert len(pix) == 5
    assert np.all(np.abs(counts - 500) < 5 * np.sqrt(500))
    for p in pix:        # one polarity per hot pixel
        assert len(np.unique(ev["p"][ev["y"].astype(np.int64) * 50 + ev["x"] == p])) == 1


def test_leak_events_rate_matches_setting():
    sens = get_sensor("ideal", leak_hz=0.2, leak_sigma=0.3)
    _, ev = _static(sens, seconds=10.0)
    expected = 0.2 * 50 * 40 * 10.0               # ~4000 events: deterministic ramp, random phase
    assert abs(len(ev) - expected) < 0.05 * expected
    assert np.all(ev["p"] == 1)


def test_leak_catch_up_of_due_pixels_equals_walking_every_pixel():
    """flush() catches up only the pixels whose leak may fire or that are refractory (kernels.due_pixels);
    walking every pixel instead, as the simulator first did, gives the same events chunk by chunk."""
    from encoders import scenes
    sc = scenes.get("shapes", width=60, height=45, duration=1.0, seed=3)

    def run(walk_all):
        arr = PixelArray(60, 45, get_sensor("ideal", leak_hz=3.0, leak_sigma=0.5, refractory_us=200.0,
                                          sigma_c=0.03), seed=5)
        buf = np.empty((45, 60), np.float32)
        arr.reset(0, sc.render(0.0, out=buf))
        chunks = []
        for k in range(1, 301):
            arr.step(k * 1500, sc.render(k * 1.5e-3, out=buf), sc.dirty)
            if walk_all:
                every = np.arange(60 * 45, dtype=np.int64)
                arr.stats["signal"] += arr._advance(arr.t_us, arr.t_us, every, len(every))
            chunks.append(arr.flush())
        return chunks

    a, b = run(False), run(True)
    assert sum(len(c) for c in a) > 1000 and sum(len(c) for c in a) == sum(len(c) for c in b)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


def test_full_chunk_buffer_resumes_and_look_then_step_equals_step_with_image():
    """kernels.crossings writes a pixel's state only once its events fit: a chunk buffer of 8 events
    (grown many times in mid-pass) gives the same events as the default one; and step(t, image), which
    commits the image in the scan, gives the same as look(image) followed by step(t) (commit apart)."""
    from encoders import scenes
    sc = scenes.get("shapes", width=60, height=45, duration=0.5, seed=4)

    def run(tiny, look_first):
        arr = PixelArray(60, 45, get_sensor("ideal", leak_hz=2.0, refractory_us=100.0, sigma_c=0.03,
                                          shot_noise_hz=0.5), seed=7)
        if tiny:
            arr._grow(8)
        buf = np.empty((45, 60), np.float32)
        arr.reset(0, sc.render(0.0, out=buf))
        chunks = []
        for k in range(1, 151):
            img = sc.render(k * 3e-3, out=buf)
            if look_first:
                arr.look(img, sc.dirty)
                arr.step(k * 3000)
            else:
                arr.step(k * 3000, img, sc.dirty)
            chunks.append(arr.flush())
        return chunks

    ref = run(False, False)
    assert sum(len(c) for c in ref) > 1000 and max(len(c) for c in ref) > 8
    for other in (run(True, False), run(False, True)):
        assert all(np.array_equal(x, y) for x, y in zip(ref, other))


def test_refractory_period_is_honoured():
    rng = np.random.default_rng(2)
    i0 = rng.uniform(0.05, 0.1, (10, 10)).astype(np.float32)
    i1 = rng.uniform(0.8, 1.0, (10, 10)).astype(np.float32)
    ts, frames = [0, 2000, 4000], [i0, i1, i0]
    free = simulate_frames(frames, ts).read().events
    ev = simulate_frames(frames, ts, refractory_us=300).read().events
    assert 0 < len(ev) < len(free)
    key = ev["y"].astype(np.int64) * 10 + ev["x"]
    order = np.lexsort((ev["t"], key))
    k, t = key[order], ev["t"][order]
    same = k[1:] == k[:-1]
    assert np.all(np.diff(t)[same] >= 300)


def test_bus_limit_delays_and_drops_and_counts():
    rng = np.random.default_rng(4)
    i0 = rng.uniform(0.05, 0.1, (20, 20)).astype(np.float32)
    i1 = rng.uniform(0.8, 1.0, (20, 20)).astype(np.float32)
    free = simulate_frames([i0, i1], [0, 1000]).read().events        # ~ 400 px x ~11 events in 1 ms
    s = simulate_frames([i0, i1], [0, 1000], max_rate_eps=1e6, max_delay_us=500)
    ev = s.read().events
    stats = s.meta["simulator"]
    assert stats["bus_dropped"] > 0 and stats["bus_delayed"] > 0
    assert len(ev) + stats["bus_dropped"] == len(free)
    assert s.skipped["bus_dropped"] == stats["bus_dropped"]
    assert np.all(np.diff(ev["t"]) >= 1)            # 1 Meps: at most one event per microsecond
    assert ev["t"].max() <= 1000 + 500 + 1


def test_latency_shifts_every_event():
    i0 = np.full((2, 2), 0.2, np.float32)
    i1 = np.full((2, 2), np.float32((0.2 + EPS) * np.exp(1.1) - EPS))
    ev = simulate_frames([i0, i1], [0, 1000], latency_us=15).read().events
    np.testing.assert_array_equal(np.unique(ev["t"]), np.array([110, 245, 410, 611, 857]) + 15)


def test_stream_is_chunked_and_ordered():
    w, h = 30, 4
    s = simulate(_edge_render(w, h, 300.0, 1.0, 0.9, 0.1), w, h, 80_000, chunk_us=5_000, max_speed=lambda t: 300.0)
    chunks = list(s)
    assert len(chunks) == 16
    last = -1
    for i, c in enumerate(chunks):
        assert c.dtype == EVENT_DTYPE
        if len(c):
            assert c["t"][0] >= last and is_time_ordered(c)
            assert c["t"][0] > i * 5000 and c["t"][-1] <= (i + 1) * 5000
            last = c["t"][-1]
    assert s.width == w and s.height == h


def test_presets_and_errors():
    assert set(PRESETS) >= {"ideal", "dvs128", "davis240", "davis346"}
    assert (PRESETS["davis346"].width, PRESETS["davis346"].height) == (346, 260)
    assert (PRESETS["davis240"].width, PRESETS["davis240"].height) == (240, 180)
    assert (PRESETS["dvs128"].width, PRESETS["dvs128"].height) == (128, 128)
    with pytest.raises(ValueError, match="unknown sensor preset"):
        get_sensor("davis999")
    with pytest.raises(ValueError, match="unknown sensor parameter"):
        get_sensor("ideal", c_onn=0.1)
    with pytest.raises(ValueError, match="240x180"):
        PixelArray(100, 100, "davis240")
    with pytest.raises(ValueError, match="increase"):
        simulate_frames([np.ones((2, 2))] * 2, [5, 5])
    with pytest.raises(ValueError, match="shape"):
        list(simulate_frames([np.ones((2, 2)), np.ones((3, 2))], [0, 1]))


def test_uint8_frames_and_bad_values_do_not_hang():
    f0 = np.full((4, 4), 50, np.uint8)
    f1 = np.full((4, 4), 200, np.uint8)
    ev = simulate_frames([f0, f1], [0, 100]).read().events
    n = np.floor(np.log((200 / 255 + EPS) / (50 / 255 + EPS)) / 0.2 + 1e-9)
    assert len(ev) == 16 * n
    bad = np.array([[np.nan, np.inf], [-1.0, 1e30]], np.float32)
    ev = simulate_frames([np.full((2, 2), 0.5, np.float32), bad], [0, 100]).read().events
    assert len(ev) > 0 and is_time_ordered(ev)
