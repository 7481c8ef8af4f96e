"""Flow ground truth of the scenes: the per-event flow, normal flow and lifetime agree with what is
rendered (brightness constancy, finite differences) and with the simulated events' own timing."""
import cv2
import numpy as np
import pytest

from encoders import scenes
from encoders.scenes.base import normal_flow_and_lifetime
from encoders.scenes.truthfile import simulate_to_file


def _edge_pixels(s, t, dt, thresh=0.02):
    """Pixels where the rendered frame changes between t and t + dt (the moving edges), as fake events at
    t + dt / 2, and the two frames."""
    a, b = s.render(t), s.render(t + dt)
    ys, xs = np.nonzero(np.abs(b - a) > thresh)
    ev = np.zeros(len(xs), [("t", "<i8"), ("x", "<u2"), ("y", "<u2"), ("p", "u1")])
    ev["t"], ev["x"], ev["y"] = int(round((t + dt / 2) * 1e6)), xs, ys
    return ev, a, b


@pytest.mark.parametrize("name,params", [
    ("bars", {}),
    ("pinwheel", {"omega": 3.0}),
    ("leaves", {"motion": "translation", "speed": 120.0, "direction": 20.0}),
    ("leaves", {"motion": "rotation", "omega": 1.0}),
    ("leaves", {"motion": "loom", "loom_rate": 0.8}),
    ("shapes", {}),
])
def test_polygon_flow_obeys_brightness_constancy(name, params):
    s = scenes.get(name, width=120, height=90, duration=0.5, **params)
    dt = 4e-3
    ev, a, b = _edge_pixels(s, 0.2, dt)
    truth = s.truth.flow_per_event(ev)
    ok = np.isfinite(truth["flow"][:, 0])
    assert ok.mean() > 0.9                          # changing pixels lie within 1 px of a visible edge
    ys, xs = np.mgrid[0:90, 0:120].astype(np.float32)
    u = np.zeros((90, 120, 2), np.float32)
    u[ev["y"][ok], ev["x"][ok]] = truth["flow"][ok]
    pix = (ev["y"][ok], ev["x"][ok])

    def residual(scale):   # I(p, t) = I(p + u dt, t + dt): the later frame sampled along the (scaled) flow
        w = cv2.remap(b, xs + np.float32(scale * dt) * u[..., 0], ys + np.float32(scale * dt) * u[..., 1],
                      cv2.INTER_CUBIC)
        return np.abs(w - a)[pix].mean()
    change = np.abs(b - a)[pix].mean()
    # measured: 0.21-0.34 of the change remains with the true flow (cubic interpolation across 1-px edges),
    # 0.50-0.60 with half of it, 0.69-0.88 with twice it, ~1.5 reversed
    r1 = residual(1.0)
    assert r1 < 0.4 * change
    assert r1 < 0.75 * residual(0.5) and r1 < 0.6 * residual(2.0)
    assert residual(-1.0) > 1.2 * change


def test_bar_flow_is_its_velocity_and_normal_to_its_long_sides():
    s = scenes.get("bars", width=160, height=120, duration=0.4, n_bars=1, speed=100.0, seed=3)
    shape = s.shapes[0]
    v = np.asarray(shape["velocity"])
    ev = s.events().read().events
    tr = s.truth.flow_per_event(ev)
    ok = np.isfinite(tr["flow"][:, 0])
    assert ok.mean() > 0.97
    np.testing.assert_allclose(tr["flow"][ok], np.broadcast_to(v, (ok.sum(), 2)), atol=1e-3)
    # most events come from the two long sides, whose normal flow is the full flow and lifetime 1 / speed
    long_side = np.isclose(np.hypot(*tr["normal_flow"][ok].T), np.hypot(*v), rtol=1e-3)
    assert long_side.mean() > 0.8
    np.testing.assert_allclose(tr["lifetime"][ok][long_side], 1.0 / np.hypot(*v), rtol=1e-3)


def test_lifetime_truth_matches_the_event_timing_of_a_moving_edge():
    # the first OFF event of each pixel on a bar's leading edge: the times, regressed on the position along
    # the motion, advance by the true lifetime per pixel (independent of the truth code)
    s = scenes.get("bars", width=200, height=120, duration=0.6, n_bars=1, speed=80.0, seed=1, thickness=20)
    ev = s.events().read().events
    tr = s.truth.flow_per_event(ev)
    v = np.asarray(s.shapes[0]["velocity"])
    n = v / np.hypot(*v)
    lead = ev[(ev["p"] == 0) & np.isfinite(tr["lifetime"])]        # dark bar: the leading edge darkens
    key = lead["y"].astype(np.int64) * 1000 + lead["x"]
    _, first = np.unique(key, return_index=True)
    e = lead[first]
    pos = e["x"] * n[0] + e["y"] * n[1]
    slope = np.polyfit(pos, e["t"] * 1e-6, 1)[0]
    np.testing.assert_allclose(slope, 1.0 / np.hypot(*v), rtol=0.03)


def test_leaves_rigid_motion_truth():
    for motion, check in (("translation", lambda p, f, s: np.allclose(f, s.shapes[0]["velocity"], atol=1e-6)),
                          ("rotation", None), ("loom", None)):
        s = scenes.get("leaves", width=100, height=80, duration=0.3, motion=motion, omega=1.2, loom_rate=0.7,
                       direction=45.0)
        ev, _, _ = _edge_pixels(s, 0.1, 2e-3)
        tr = s.truth.flow_per_event(ev)
        ok = np.isfinite(tr["flow"][:, 0])
        f = tr["flow"][ok].astype(np.float64)
        c = np.array([(s.width - 1) / 2, (s.height - 1) / 2])
        if motion == "translation":
            assert check(None, f, s)
        # the point on the edge is within 1 px of the pixel centre: rigid flow at the pixel centre within
        # omega (or loom rate) x 1 px
        d = np.stack([ev["x"][ok], ev["y"][ok]], 1) - c
        if motion == "rotation":
            assert np.abs(f - 1.2 * np.stack([-d[:, 1], d[:, 0]], 1)).max() < 1.2 * 1.01
        if motion == "loom":
            assert np.abs(f - 0.7 * d).max() < 0.7 * 1.01


def test_plane_normal_flow_uses_the_rendered_gradient():
    s = scenes.get("plane", width=80, height=60, duration=0.2, motion="mixed", speed=40.0, omega=0.5)
    t = 0.1
    img = s.render(t).astype(np.float64)
    ys, xs = np.mgrid[3:57, 3:77]
    gx, gy = s.gradient(xs.ravel(), ys.ravel(), np.full(xs.size, t))
    fx = (img[3:57, 4:78] - img[3:57, 2:76]) / 2                      # central differences of the frame
    fy = (img[4:58, 3:77] - img[2:56, 3:77]) / 2
    assert np.corrcoef(gx, fx.ravel())[0, 1] > 0.999 and np.corrcoef(gy, fy.ravel())[0, 1] > 0.999
    ev = s.events().read().events
    tr = s.truth.flow_per_event(ev)
    # the normal flow is the flow's projection on the gradient: parallel to it, no longer than the flow
    g = np.stack(s.gradient(ev["x"], ev["y"], ev["t"] * 1e-6), 1)
    vn = tr["normal_flow"].astype(np.float64)
    cross = vn[:, 0] * g[:, 1] - vn[:, 1] * g[:, 0]
    assert np.abs(cross).max() < 1e-3 * np.abs(g).max() * np.abs(vn).max()
    assert np.all(np.hypot(*vn.T) <= np.hypot(*tr["flow"].T) * (1 + 1e-5) + 1e-6)
    np.testing.assert_allclose(tr["lifetime"], 1.0 / np.hypot(*vn.T), rtol=1e-5)


def test_loom_and_direction_parameters():
    s = scenes.get("plane", width=40, height=30, motion="loom", loom_rate=0.5)
    c = np.array([19.5, 14.5])
    np.testing.assert_allclose(np.stack(s.truth.flow(np.array([0.0, 39.0]), np.array([0.0, 29.0]), 0.3), 1),
                               0.5 * (np.array([[0.0, 0.0], [39.0, 29.0]]) - c), atol=1e-9)
    s = scenes.get("plane", width=40, height=30, motion="translation", speed=10.0, direction=90.0)
    np.testing.assert_allclose(s.truth.flow(5.0, 5.0, 0.0), (0.0, 10.0), atol=1e-9)
    with pytest.raises(ValueError, match="loom"):
        scenes.get("plane", motion="spin")


def test_normal_flow_helper():
    vn, life = normal_flow_and_lifetime(np.array([[3.0, 4.0], [1.0, 0.0], [1.0, 1.0]]),
                                        np.array([[0.0, 2.0], [0.0, 1.0], [0.0, 0.0]]))
    np.testing.assert_allclose(vn[0], (0.0, 4.0))
    assert life[0] == pytest.approx(0.25) and np.isinf(life[1]) and np.isnan(life[2])


def test_disk_normal_flow_is_radial_about_the_dot():
    s = scenes.get("disk", width=80, height=60, duration=0.2, omega=4.0)
    ev = s.events().read().events
    tr = s.truth.flow_per_event(ev)
    dot = s.dot(ev["t"] * 1e-6)
    r = np.stack([ev["x"] - dot[:, 0], ev["y"] - dot[:, 1]], 1)
    vn = tr["normal_flow"]
    assert np.abs(vn[:, 0] * r[:, 1] - vn[:, 1] * r[:, 0]).max() < 1e-2 * np.abs(vn).max() * np.abs(r).max()


def test_truth_file_has_per_event_flow_and_lifetime(tmp_path):
    s = scenes.get("bars", width=64, height=48, duration=0.1, n_bars=2)
    rep = simulate_to_file(s, tmp_path / "b.npy")
    z = np.load(rep["truth"])
    n = rep["events"]
    assert z["event_flow"].shape == (n, 2) and z["event_normal_flow"].shape == (n, 2)
    assert z["event_lifetime"].shape == (n,) and np.isfinite(z["event_lifetime"]).mean() > 0.5
