"""Gyro ground truth: the rotational-flow formula against projected rotating points, the calibration by
contrast maximisation against a simulated pan with known IMU axes and bias, and the real DAVIS240C
recording with IMU (Rueckauer & Delbruck 2016), including a mirrored x axis."""
import numpy as np
import pytest
from conftest import data_file

import encoders
from encoders import scenes
from encoders.recording import empty_imu
from tasks.flow import evaluate
from tasks.flow import imu as I


def test_rotational_flow_matches_projected_rotating_points():
    rng = np.random.default_rng(0)
    f, cx, cy = 300.0, 120.0, 90.0
    for _ in range(20):
        w = rng.normal(0, 0.5, 3)
        P = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(2, 5)])
        dt = 1e-6
        # the camera turns by w dt: a static point, in camera coordinates, turns by -w dt
        P2 = P - np.cross(w, P) * dt
        x1, y1 = f * P[0] / P[2] + cx, f * P[1] / P[2] + cy
        x2, y2 = f * P2[0] / P2[2] + cx, f * P2[1] / P2[2] + cy
        vx, vy = I.rotational_flow(x1, y1, w, f, cx, cy)
        np.testing.assert_allclose([vx[0], vy[0]], [(x2 - x1) / dt, (y2 - y1) / dt], rtol=1e-4, atol=1e-3)


def _pan(speed=(90.0, -40.0), f=2000.0, signs=(-1, 1, -1), bias=(1.5, -2.0, 0.5), duration=0.4):
    """A translating dead-leaves plane seen as a camera pan: with a long focal length the rotational flow
    is uniform to 0.4 %, so the IMU a camera would carry reads w_y = -vx / f, w_x = vy / f, through the
    given axis signs and bias (deg/s)."""
    v = np.array(speed)
    s = scenes.get("leaves", width=120, height=90, duration=duration, motion="translation", speed=float(np.hypot(*v)),
                   direction=float(np.degrees(np.arctan2(v[1], v[0]))))
    ev = s.events().read().events
    imu = empty_imu(int(duration * 1000) + 1)
    imu["t"] = np.arange(len(imu)) * 1000
    w = np.array([v[1] / f, -v[0] / f, 0.0])                     # camera frame rad/s
    g = np.degrees(w) * np.asarray(signs) + np.asarray(bias)
    imu["gx"], imu["gy"], imu["gz"] = g
    return s, ev, imu, v


def test_fit_finds_the_imu_axes_and_bias_of_a_simulated_pan():
    s, ev, imu, v = _pan()
    model, rep = I.fit_gyro_model(ev, imu, s.width, s.height, f=2000.0)
    assert model.signs[:2] == (-1, 1)
    flow = model.event_flow(ev, imu)
    err = np.hypot(flow[:, 0] - v[0], flow[:, 1] - v[1])
    assert np.median(err) < 0.03 * np.hypot(*v)                   # the fitted bias removes the offset
    assert abs(model.bias_dps[0] - 1.5) < 0.1 and abs(model.bias_dps[1] + 2.0) < 0.1
    mot = I.global_motion(ev, s.width, s.height)
    np.testing.assert_allclose(np.median(mot[:, 1:], 0), v, rtol=0.03, atol=1.0)
    r = I.rotation_report(model, imu, mot)
    assert 95 < r["rotation_share_pct"] < 105 and r["angle_rotation_vs_measured_deg"] < 3


def test_header_focal_length():
    rec = encoders.Recording(meta={"header": ['<entry key="LucasKanadeFlow.lensFocalLengthMm" value="8.5"/>',
                                              '<entry key="ImuFlow.lensFocalLengthMm" value="4.5"/>']})
    assert I.header_focal_length_px(rec) == pytest.approx(4500 / 18.5)
    assert I.header_focal_length_px(encoders.Recording()) is None


@pytest.fixture(scope="module")
def davis():
    rec = encoders.read(data_file("inivation/davis240c_translboxes_imu.aedat"))
    t = rec.events["t"]
    keep = t < t[0] + 1_000_000                                   # the first second (speed)
    rec.events = rec.events[keep]
    rec.imu = rec.imu[rec.imu["t"] < t[0] + 1_000_000]
    return rec


def test_davis_gyro_truth_and_a_mirrored_x_axis(davis):
    rec = davis
    f = I.header_focal_length_px(rec)
    assert f == pytest.approx(243.24, abs=0.01)                   # ImuFlow.lensFocalLengthMm = 4.5 mm
    model, rep = I.fit_gyro_model(rec.events, rec.imu, 240, 180, f)
    # mirror x (as a reader with the other AEDAT x convention would): the pan and roll signs flip, the
    # flow mirrors, nothing else changes
    mir = rec.events.copy()
    mir["x"] = 239 - mir["x"]
    model_m, rep_m = I.fit_gyro_model(mir, rec.imu, 240, 180, f)
    assert model_m.signs[1] == -model.signs[1]
    np.testing.assert_allclose(model_m.bias_dps[:2], model.bias_dps[:2], atol=0.3)
    a, b = model.event_flow(rec.events, rec.imu), model_m.event_flow(mir, rec.imu)
    np.testing.assert_allclose(np.median(b[:, 0]), -np.median(a[:, 0]), rtol=0.1)
    # the camera pans: the image moves horizontally at ~25 px/s (its sign depends on the reader's x
    # orientation), and the pan rate explains it
    mot = I.global_motion(rec.events, 240, 180)
    assert 18 < abs(np.median(mot[:, 1])) < 32 and abs(np.median(mot[:, 2])) < 3
    mot_m = I.global_motion(mir, 240, 180)
    np.testing.assert_allclose(np.median(mot_m[:, 1]), -np.median(mot[:, 1]), atol=1.0)
    r = I.rotation_report(model, rec.imu, mot)
    assert 80 < r["rotation_share_pct"] < 120 and r["angle_rotation_vs_measured_deg"] < 15


def test_davis_flow_eval_rows(davis):
    # the slow pan (~40 ms per pixel) needs the wider relative inlier band (docs/flow.md: real data)
    info = {}
    rows = evaluate(davis, methods=("planefit7", "snn", "lk"), repeats=1, info=info,
                    method_params={"planefit7": {"mu_rel": 0.3}, "snn": {"mu_rel": 0.4, "agree": 0.5}})
    assert info["truth"] == "gyro" and info["rotation_bias_free"]["windows"] >= 3
    for r in rows:
        assert r["density_pct"] > 0.3 and np.isfinite(r["aee"]) and r["angular_error_deg"] < 75
        assert np.isnan(r["lifetime_within_10ms_pct"])             # no lifetime truth on real data
    pf, sn = rows[0], rows[1]
    assert sn["angular_error_deg"] < 1.5 * pf["angular_error_deg"]
