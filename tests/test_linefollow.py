"""LineFollow-v0 against analytic truth: the random-curvature line, the painted dashes' distance field, the
camera's floor geometry, the vehicle's kinematics, leaving the lane, and both followers on short lines."""
import math

import gymnasium
import numpy as np
import pytest

import tasks  # noqa: F401
from tasks.envs.linefollow.env import LineFollowEnv
from tasks.envs.linefollow.world import CameraParams, LineParams, Renderer, make_line, paint_field


def test_line_is_seeded_with_bounded_curvature_and_a_straight_start():
    p = LineParams(length_m=10.0)
    a, b, c = make_line(1, p), make_line(1, p), make_line(2, p)
    assert np.array_equal(a.xy, b.xy) and not np.array_equal(a.xy, c.xy)
    assert np.abs(a.kappa).max() <= p.max_curvature + 1e-9
    assert np.abs(a.kappa).max() >= 0.6 * p.max_curvature - 1e-9
    assert np.all(a.kappa[a.xy[:, 0] < p.straight_m - 0.01] == 0)
    assert a.length == pytest.approx(10.0, abs=p.ds_m)
    # the samples are ds apart and the heading is the path's direction
    d = np.diff(a.xy, axis=0)
    assert np.allclose(np.hypot(d[:, 0], d[:, 1]), p.ds_m, rtol=1e-4)
    mid = np.arctan2(d[:, 1], d[:, 0])
    assert np.allclose(np.unwrap(mid), 0.5 * (a.heading[1:] + a.heading[:-1]), atol=1e-6)


def test_paint_field_is_the_signed_distance_to_the_dashes():
    p = LineParams(length_m=3.0, max_curvature=1e-9, width_m=0.03, dash_m=0.15, gap_m=0.10)
    line = make_line(0, p)                          # straight along +x from the origin
    field, near, x0, y0, res = paint_field(line)

    def at(x, y):
        return field[int(round((y - y0) / res)), int(round((x - x0) / res))]
    assert at(1.05, 0.0) == pytest.approx(-0.015, abs=0.003)          # inside a dash (1.00-1.15): -w/2 at centre
    assert at(1.05, 0.015) == pytest.approx(0.0, abs=0.004)           # on its edge
    assert at(1.05, 0.05) == pytest.approx(0.035, abs=0.004)          # beside it
    assert at(1.20, 0.0) == pytest.approx(0.05, abs=0.004)            # in the gap (1.15-1.25): to the dash end
    assert at(1.05, 0.11) == pytest.approx(0.095, abs=0.004)
    assert near.any() and near.sum() < near.size


def test_camera_sees_the_floor_where_the_geometry_says():
    cam = CameraParams()
    r = Renderer(cam)
    gx = r.gx.reshape(cam.height, cam.width)
    gy = r.gy.reshape(cam.height, cam.width)
    # the optical axis (image centre) meets the floor h / tan(tilt) ahead of the lens
    c = (cam.height - 1) / 2
    i0, i1 = int(math.floor(c)), int(math.ceil(c))
    centre = 0.25 * (gx[i0, 63] + gx[i0, 64] + gx[i1, 63] + gx[i1, 64])
    assert centre == pytest.approx(cam.forward_m + cam.height_m / math.tan(math.radians(cam.tilt_deg)), rel=2e-3)
    assert np.allclose(gy[:, :64], -gy[:, ::-1][:, :64])               # symmetric left / right
    assert np.all(gy[:, 0] > 0) and np.all(np.diff(gx[:, 64]) < 0)     # left column is left; lower rows nearer
    assert r.flow_v > 50 and r.flow_w > 50


def test_vehicle_on_a_straight_line_sees_the_paint_in_the_middle_of_the_image():
    env = LineFollowEnv(line={"length_m": 4.0, "max_curvature": 1e-9}, noise=False)
    env.reset(seed=0)
    img = env._render(0.0)
    lp = env.line_params
    row = img[100]                                  # near floor, 0.3 m ahead: a dash starts at 0.25 m
    assert row[60:68].max() > 0.8 * lp.paint and np.median(row) < lp.floor + 3 * lp.texture_sd


def test_vehicle_drives_the_bicycle_model_and_leaves_the_lane_when_it_steers_away():
    env = LineFollowEnv(line={"length_m": 6.0, "max_curvature": 1e-9}, noise=False, steer_tau_s=1e-4)
    env.reset(seed=0)
    steps = 0
    while True:
        *_, term, trunc, info = env.step(np.array([1.0], np.float32))
        steps += 1
        if term or trunc:
            break
    assert info["left_lane"] and not info["finished"] and info["lateral_error"] > env.lane
    # a circle of radius L / tan(delta) from the start: lateral offset of the rear axle after time t
    R = env.wheelbase / math.tan(env.max_steer)
    t = steps * env.dt
    y = R * (1 - math.cos(env.speed * t / R))
    assert env._y == pytest.approx(y, abs=2e-3)


@pytest.mark.parametrize("controller", ["classical", "snn"])
def test_both_followers_finish_a_short_line(controller):
    from tasks.envs.registry import make_controller
    from tasks.envs.runner import run_episode
    env = gymnasium.make("mahowald/LineFollow-v0", line={"length_m": 4.0})
    ctl = make_controller("LineFollow-v0", controller, env)
    rec = run_episode(env, ctl, seed=5)
    assert rec.final_info["finished"] and not rec.final_info["left_lane"]
    assert np.abs(rec.steps["lateral_error"]).max() < 0.05


def test_spiking_follower_exports_to_plain_nir():
    import nir
    from tasks.envs.linefollow.spiking import build_network
    net = build_network()
    g = net.to_nir()
    kinds = {type(n).__name__ for n in g.nodes.values()}
    assert {"SumPool2d", "Flatten", "Linear", "LIF", "LI", "Input", "Output"} <= kinds
    assert isinstance(g, nir.NIRGraph)
