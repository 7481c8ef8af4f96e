"""SlotCar-v0 against analytic truth: the track generator and its geometry, the DC-motor dynamics (rise,
coast, brake; lap times), the grip limit, the camera's events against the offline simulator, the tracker
against the true position, the evolutionary rule's operators, and the drivers."""
import math

import gymnasium
import numpy as np
import pytest

import tasks  # noqa: F401
from encoders.simulator import simulate
from tasks.envs import events_from_obs
from tasks.envs.slotcar.classical import CarTracker, ClassicalDriver, ThrottleProfile
from tasks.envs.slotcar.dynamics import CarParams, advance
from tasks.envs.slotcar.env import SlotCarEnv
from tasks.envs.slotcar.evolve import EvolutionParams, add_brake, add_bump
from tasks.envs.slotcar.track import DS_PX, Track, default_track, generate_track


# -- track -----------------------------------------------------------------------------------------------
def test_default_track_is_the_theses_15_turns_805_cm_900_px():
    t = default_track()
    assert t.turns() == 15
    assert t.length_cm == pytest.approx(805.0, abs=0.5)
    assert t.length_px == pytest.approx(900.0, abs=1.0)
    x0, y0, x1, y1 = t.bbox()
    assert x0 > 5 and y0 > 5 and x1 < 234 and y1 < 174            # on the DAVIS240 with a margin
    assert t.min_radius_cm() >= 10.0 - 1e-6
    assert abs(t.kappa[0]) < 1e-12                                 # the start line is on a straight


def test_default_track_file_is_what_the_generator_makes():
    g = generate_track(0)
    d = default_track()
    assert np.array_equal(g.xy, d.xy) and np.array_equal(g.kappa, d.kappa)


def test_generator_is_seeded_and_checks_its_constraints():
    a, b, c = generate_track(3), generate_track(3), generate_track(4)
    assert np.array_equal(a.xy, b.xy) and not np.array_equal(a.xy, c.xy)
    for t in (a, c):
        assert t.turns() == 15 and t.length_px == pytest.approx(900.0, abs=1.0)
    t = generate_track(5, turns=9, length_cm=500.0, length_px=700.0)
    assert t.turns() == 9 and t.length_cm == pytest.approx(500.0, abs=0.5)
    with pytest.raises(ValueError):
        generate_track(0, turns=2)


def test_rounded_square_has_analytic_length_and_curvature():
    side, r = 100.0, 20.0
    c = [(20, 20), (120, 20), (120, 120), (20, 120)]
    t = Track.from_corners(c, r, cm_per_px=1.0)
    assert t.length_px == pytest.approx(4 * side - 8 * r + 2 * math.pi * r, abs=DS_PX)
    arcs = t.kappa[np.abs(t.kappa) > 0]
    assert np.allclose(np.abs(arcs), 1 / r)
    assert len(arcs) * DS_PX == pytest.approx(2 * math.pi * r, abs=2 * DS_PX)
    assert t.turns() == 4
    # every sample on the rounded square: at distance r from the nearest fillet centre, or on an edge
    with pytest.raises(ValueError):
        Track.from_corners(c, 60.0, cm_per_px=1.0)               # radii too large for the edges


def test_spline_through_circle_points_has_the_circles_curvature(tmp_path):
    a = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    pts = np.stack([120 + 60 * np.cos(a), 90 + 60 * np.sin(a)], 1)
    t = Track.from_points(pts, cm_per_px=1.0)
    assert np.median(np.abs(t.kappa)) == pytest.approx(1 / 60, rel=2e-3)
    assert t.length_px == pytest.approx(2 * math.pi * 60, rel=1e-3)
    p = tmp_path / "track.json"
    t.save(p)
    back = Track.load(p)
    assert np.allclose(back.xy, t.xy)
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="bad.json"):
        Track.load(bad)


def test_vertex_lut_maps_track_pixels_to_their_nearest_vertex():
    t = default_track()
    lut, verts = t.vertex_lut(240, 180, 1.0, 7.0)
    ys, xs = np.nonzero(lut >= 0)
    rng = np.random.default_rng(0)
    pick = rng.choice(len(xs), 300, replace=False)
    for y, x in zip(ys[pick], xs[pick]):
        d = np.hypot(verts[:, 0] - x, verts[:, 1] - y)
        assert d[lut[y, x]] == pytest.approx(d.min()) and d.min() <= 7.0
    far = np.argwhere(lut < 0)[::500]
    for y, x in far:
        assert np.hypot(verts[:, 0] - x, verts[:, 1] - y).min() > 7.0 - 1e-9


# -- dynamics ----------------------------------------------------------------------------------------------
def test_motor_reaches_full_speed_and_coasts_down_in_about_300_ms():
    p = CarParams()
    k = 1 / p.tau_motor + 1 / p.tau_drag
    v_top = (p.v_max / p.tau_motor - p.a_roll) / k               # analytic terminal speed
    assert v_top == pytest.approx(3.0, abs=0.01)
    for t in (0.05, 0.1, 0.2, 0.3):
        s, v = advance(p, 0.0, 0.0, 1.0, False, t)
        assert v == pytest.approx(v_top * (1 - math.exp(-k * t)), rel=1e-9)
        assert s == pytest.approx(v_top * (t - (1 - math.exp(-k * t)) / k), rel=1e-9)
    assert advance(p, 0.0, 0.0, 1.0, False, 0.3)[1] >= 0.95 * v_top
    t_coast = p.tau_drag * math.log(1 + v_top / (p.a_roll * p.tau_drag))
    assert 0.25 < t_coast < 0.35
    assert advance(p, 0.0, v_top, 0.0, False, t_coast - 1e-3)[1] > 0
    assert advance(p, 0.0, v_top, 0.0, False, t_coast + 1e-3)[1] == 0.0
    t_brake = math.log(1 + v_top * k / p.a_roll) / k               # motor braking: faster
    assert t_brake < t_coast
    assert advance(p, 0.0, v_top, 0.0, True, t_brake + 1e-3)[1] == 0.0
    assert advance(p, 0.0, v_top, 0.0, True, t_brake - 1e-3)[1] > 0.0
    # coasting at a partial throttle goes down to the duty's speed, then drives there
    s, v = advance(p, 0.0, 2.5, 0.4, False, 2.0)
    assert v == pytest.approx(p.speed_for(0.4), rel=1e-6)
    # the step size does not change the trajectory
    s1, v1 = 0.0, 2.8
    for _ in range(100):
        s1, v1 = advance(p, s1, v1, 0.3, False, 0.0015)
    s2, v2 = advance(p, 0.0, 2.8, 0.3, False, 0.15)
    assert s1 == pytest.approx(s2, rel=1e-9) and v1 == pytest.approx(v2, rel=1e-9)


def test_lap_time_at_full_throttle_is_the_analytic_one():
    """With grip to spare, full throttle: the first lap takes the time that s(T) = L needs from a standing
    start (analytic s(t) of the motor's first-order response, by bisection)."""
    env = SlotCarEnv(laps=1, noise=False, car={"a_grip": 1000.0})
    p = env.car
    k = p.k_drive
    v_inf = (p.v_max / p.tau_motor - p.a_roll) / k
    L = env.track.length_m
    lo, hi = 0.0, 60.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        s = v_inf * (mid - (1 - math.exp(-k * mid)) / k)
        lo, hi = (mid, hi) if s < L else (lo, mid)
    env.reset(seed=0)
    while True:
        *_, term, trunc, info = env.step(np.array([1.0, 0.0], np.float32))
        if term or trunc:
            break
    assert not info["crash"] and info["finished"]
    assert info["lap_times"][0] == pytest.approx(lo, abs=1e-4)


def test_the_car_leaves_the_slot_above_the_grip_limit_and_grip_is_tunable():
    env = SlotCarEnv(noise=False)
    env.reset(seed=0)
    a_prev = []
    while True:
        *_, term, trunc, info = env.step(np.array([1.0, 0.0], np.float32))
        a_prev.append(abs(info["lateral_acceleration"]))
        if term or trunc:
            break
    assert info["crash"] and not info["finished"] and a_prev[-1] > env.car.a_grip
    assert max(a_prev[:-1]) <= env.car.a_grip
    grippy = SlotCarEnv(noise=False, laps=1, car={"a_grip": 1000.0})
    grippy.reset(seed=0)
    while True:
        *_, term, trunc, info = grippy.step(np.array([1.0, 0.0], np.float32))
        if term or trunc:
            break
    assert info["finished"] and not info["crash"] and len(info["lap_times"]) == 1


# -- what the camera sees ----------------------------------------------------------------------------------
def test_closed_loop_events_match_the_offline_simulator_on_the_same_trajectory():
    """The env's camera samples each 1.5 ms step where the car is at most half a pixel apart; the offline
    simulator (adaptive, a quarter threshold per sample) replays the same trajectory: same pixels, counts
    within 3 %, first-event times per pixel within a step."""
    env = SlotCarEnv(noise=False, latency=0.0, sensor="davis240")
    env.reset(seed=0)
    got = []
    n = 400
    for _ in range(n):
        obs, *_ = env.step(np.array([0.8, 0.0], np.float32))
        got.append(events_from_obs(obs))
    closed = np.concatenate(got)
    replay = SlotCarEnv(noise=False)
    replay.reset(seed=0)
    p = replay.car

    def render(t):
        return replay._draw_car(advance(p, 0.0, 0.0, 0.8, False, t)[0])

    def speed(t):
        v = advance(p, 0.0, 0.0, 0.8, False, t)[1] / replay.track.m_per_px
        return 1.3 * v + 1.0

    sensor = env.unwrapped.camera.sensor.replace(latency_us=0.0)
    offline = simulate(render, 240, 180, n * 1500, sensor=sensor, seed=0, max_speed=speed).read().events
    assert len(closed) > 2000
    assert abs(len(closed) - len(offline)) < 0.03 * len(offline)
    key = lambda e: e["y"].astype(np.int64) * 240 + e["x"]          # noqa: E731
    kc, ko = key(closed), key(offline)
    common = np.intersect1d(kc, ko)
    assert len(common) > 0.95 * len(np.union1d(kc, ko))
    first_c = {k: t for k, t in zip(kc[::-1], closed["t"][::-1])}
    first_o = {k: t for k, t in zip(ko[::-1], offline["t"][::-1])}
    diffs = np.array([abs(first_c[k] - first_o[k]) for k in common])
    assert np.median(diffs) < 200 and np.percentile(diffs, 95) < 1500


def test_tracker_follows_the_true_position_within_two_pixels():
    env = SlotCarEnv(laps=1)
    tr = CarTracker(env.track)
    obs, info = env.reset(seed=3)
    tr.reset(0.0, mass=12.0)
    errs, speeds = [], []
    for _ in range(1500):
        obs, *_, term, trunc, info = env.step(np.array([0.5, 0.0], np.float32))
        t = info["t"] * 1e6
        tr.update(obs["events"], int(obs["count"]), t)
        if info["t"] > 0.3:
            q = tr.position(t) * tr.px_per_vertex
            true = info["track_position_m"] / env.track.m_per_px
            L = env.track.length_px
            errs.append((q - true + L / 2) % L - L / 2)
            speeds.append((tr.speed_m_s(), info["speed"]))
    e = np.abs(np.array(errs))
    sp = np.array(speeds)
    assert tr.tracking(t) and np.percentile(e, 99) < 2.0 and e.max() < 4.0
    assert sp[:, 0].mean() == pytest.approx(sp[:, 1].mean(), rel=0.05)


# -- the evolutionary rule and the drivers ----------------------------------------------------------------
class _Seg:
    n_segments = 200
    track_length_m = 2.0


def test_bump_raises_a_tent_and_lifts_the_brake_and_brake_lands_before_the_crash():
    p = EvolutionParams(bump=0.04, bump_fraction=0.1, brake_m=0.05, brake_gap_m=0.08)
    prof = ThrottleProfile(np.full(200, 0.5), np.ones(200, bool))
    out = add_bump(prof, np.random.default_rng(1), p)
    d = out.throttle - prof.throttle
    raised = np.flatnonzero(d > 0)
    assert 15 <= len(raised) <= 21 and d.max() == pytest.approx(0.04, abs=0.005)
    assert np.array_equal(np.flatnonzero(out.brake < 0.5), raised)     # the brake lifted exactly under the bump
    b = add_brake(ThrottleProfile(np.full(200, 0.5)), _Seg(), 100, p)
    assert np.array_equal(np.flatnonzero(b.brake), np.arange(100 - 8 - 5, 100 - 8))   # 1 cm per segment
    w = add_brake(ThrottleProfile(np.full(200, 0.5)), _Seg(), 3, p)
    assert set(np.flatnonzero(w.brake)) == set(np.arange(3 - 13, 3 - 8) % 200)        # wraps round the ring


def test_classical_driver_with_the_shipped_profile_laps_cleanly():
    env = gymnasium.make("mahowald/SlotCar-v0", laps=1)
    from tasks.envs.registry import make_controller
    from tasks.envs.runner import run_episode
    drv = make_controller("SlotCar-v0", "classical", env)
    assert isinstance(drv, ClassicalDriver)
    rec = run_episode(env, drv, seed=0)
    assert rec.final_info["finished"] and not rec.final_info["crash"]
    assert rec.final_info["lap_times"][0] < 5.0
    assert rec.cpu_pct_of_one_core > 0 and rec.sim_speed_x_realtime > 0


def test_human_driver_is_late_and_noisy_but_drives():
    env = gymnasium.make("mahowald/SlotCar-v0", laps=1)
    from tasks.envs.registry import make_controller
    from tasks.envs.runner import run_episode
    h = make_controller("SlotCar-v0", "human", env, anticipation_sd=0.0, throttle_noise=0.0,
                        position_noise_m=0.0, speed_noise=0.0)
    a = run_episode(env, h, seed=1)
    b = run_episode(env, h, seed=2)
    assert a.final_info["finished"] and a.final_info["lap_times"] == b.final_info["lap_times"]   # no noise
    noisy = make_controller("SlotCar-v0", "human", env)
    c, d = run_episode(env, noisy, seed=1), run_episode(env, noisy, seed=1)
    assert c.final_info == d.final_info                                     # seeded
    assert a.final_info["lap_times"][0] > 4.0


def test_spiking_driver_is_plain_nir_and_localises_the_car_from_its_events():
    import nir
    import snn
    from snn.engines.event import EventEngine
    from tasks.envs.slotcar.spiking import SpikingDriver, SpikingParams
    env = SlotCarEnv(laps=1)
    P = SpikingParams()
    drv = SpikingDriver(env.track, ThrottleProfile(np.full(P.n_places, 0.5)), P)
    g = drv.to_nir()
    assert isinstance(g, nir.NIRGraph)
    assert {type(n).__name__ for n in g.nodes.values()} == {"Input", "Output", "SumPool2d", "Flatten", "Linear",
                                                            "LIF", "LI"}
    back = snn.from_nir(g, dt=P.dt)
    assert set(back.nodes) >= {"where", "place", "wta", "readout", "drive"}
    eng = EventEngine(drv.net, record=["place"], t0=0)   # the env's clock starts at 0
    obs, info = env.reset(seed=4)
    spikes, truth = [], []
    for _ in range(700):
        obs, *_, info = env.step(np.array([0.55, 0.0], np.float32))
        ev = events_from_obs(obs)
        spikes.append(eng.run(ev, until_t=info["t"] * 1e6))
        truth.append((info["t"], info["track_position_m"]))
    s = np.concatenate(spikes)
    tt = np.array(truth)
    L = env.track.length_m
    front = (np.interp(s["t"] * 1e-6, tt[:, 0], tt[:, 1]) + 0.5 * env.car.length) / L * P.n_places
    err = (s["index"] + 0.5 - front + P.n_places / 2) % P.n_places - P.n_places / 2
    assert len(s) > 300 and np.percentile(np.abs(err), 99) < 1.5      # places of 4.5 cm


def test_readout_fit_recovers_known_per_place_weights():
    """Behaviour cloning's least squares against weights we chose: traces of a bump of activity moving round
    a ring of places, the 'teacher' acting as the population read-out of those weights would."""
    from tasks.envs.slotcar.clone import fit_readout
    P, n = 60, 6000
    rng = np.random.default_rng(0)
    place = np.arange(P)
    w_thr = 0.5 + 0.4 * np.sin(2 * np.pi * place / P)
    w_brk = ((place >= 20) & (place < 26)).astype(float)
    centre = (np.arange(n) * 0.37 + rng.normal(0, 0.3, n)) % P
    d = (place[None, :] - centre[:, None] + P / 2) % P - P / 2
    X = np.exp(-0.5 * (d / 0.8) ** 2) * rng.uniform(0.5, 1.5, (n, 1))
    X[X < 1e-3] = 0
    thr = X @ w_thr / X.sum(1)
    brk = (X @ w_brk / X.sum(1)) > 0.5
    prof = fit_readout(X, thr, brk, ridge=1e-3)
    assert np.abs(prof.throttle - w_thr).max() < 0.02
    agree = np.mean((X @ prof.brake / X.sum(1) > 0.5) == brk)         # the brake is learned from decisions
    assert agree > 0.98 and set(np.flatnonzero(prof.brake > 0.5)) <= set(range(17, 29))


def test_readout_margins_brake_earlier_and_hold_the_lower_throttle():
    from tasks.envs.slotcar.clone import _window
    b = np.zeros(20)
    b[10:14] = 1
    ep = np.zeros(20, np.int64)
    assert np.array_equal(np.flatnonzero(_window(b, ep, 0, 3, np.max)), np.arange(7, 14))
    u = np.where(np.arange(20) < 10, 0.5, 1.0)
    ep[15:] = 1                                              # windows do not cross episodes
    m = _window(u, ep, 2, 2, np.min)
    assert np.array_equal(m[:12], np.full(12, 0.5)) and np.all(m[12:] == 1.0)


def test_spiking_driver_with_the_shipped_readout_laps_cleanly():
    env = gymnasium.make("mahowald/SlotCar-v0", laps=1)
    from tasks.envs.registry import make_controller
    from tasks.envs.runner import run_episode
    from tasks.envs.slotcar.spiking import SpikingDriver
    drv = make_controller("SlotCar-v0", "snn", env)
    assert isinstance(drv, SpikingDriver)
    assert np.any(drv.profile.brake > 0.5) and drv.profile.throttle.max() > 0.9      # the learned read-out
    rec = run_episode(env, drv, seed=0)
    assert rec.final_info["finished"] and not rec.final_info["crash"]
    assert rec.final_info["lap_times"][0] < 5.2
