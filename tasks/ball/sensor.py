"""The stereo DVS of ``BallDodge-v0``: two ``encoders.simulator.PixelArray`` s (DVS128 preset: threshold
mismatch, refractory period, shot noise, leak, hot pixels, 15 us latency, 1 Meps bus) looking at the
ball, each behind its own USB link (``tasks.ball.usb``).

The scene each camera sees: a plain bright background (linear intensity ``background`` = 0.75: a lit wall
far behind) and the ball, a dark disk (``ball_value`` = 0.15: a 5:1 contrast, log contrast 1.61, i.e. about
ten DVS128 thresholds of 0.15), drawn anti-aliased by exact pixel coverage with ``encoders.scenes``'
rasteriser at the projection of its centre with its apparent radius (``StereoRig.ball_image``). The
quadrotor translates without rotating, so only the ball moves in the images (a static background makes
no events, only the sensor's noise does).

Within one control step the world's trajectory is known (the command is held), so ``advance`` samples the
images at ``n`` equal sub-steps, ``n`` chosen so that the ball's outline moves at most
``max_px_per_sample`` px between samples (the pixel model takes intensity linear in time in between; each
threshold crossing gets its own interpolated time). Every emitted event is labelled as the ball's when its
pixel centre lies within the ball's image (radius + ``label_margin`` px) at the time it happened (its
timestamp minus the pixel latency): ground truth for the first ball event, not seen by controllers.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from encoders.scenes.raster import bboxes, draw_polygons, restore
from encoders.simulator import PixelArray, get_sensor

from .rig import CAMERAS, StereoRig
from .usb import UsbLink, UsbParams


MAX_VERTICES = 720


@numba.njit(cache=True)
def draw_ball(img, bg, scratch, box, rects, u, v, r, value, vx, vy):
    """Repaint the ball into ``img`` (float32 (H, W)): restore ``bg`` inside its previous ``box`` (y0, y1,
    x0, x1), draw a disk of radius ``r`` at (u, v) (none when r < 0) as a regular polygon within 0.01 px of
    the circle (``encoders.scenes.raster``, exact pixel coverage), and write the old and new boxes into
    ``rects`` (2, 4): what the pixel array must look at."""
    h, w = img.shape
    rects[0, 0], rects[0, 1], rects[0, 2], rects[0, 3] = box[0], box[1], box[2], box[3]
    restore(img, bg, rects[0:1])
    if r < 0.0:
        box[0] = box[1] = box[2] = box[3] = 0
    else:
        c = 1.0 - 0.01 / max(r, 1e-6)
        n = 12 if c <= 0.0 else int(math.ceil(math.pi / math.acos(c)))
        n = min(max(n, 12), vx.shape[0])
        for k in range(n):
            a = 2.0 * math.pi * k / n
            vx[k] = u + r * math.cos(a)
            vy[k] = v + r * math.sin(a)
        starts = np.array([0, n], np.int64)
        b = np.zeros((1, 4), np.int64)
        bboxes(vx[:n], vy[:n], starts, h, w, b)
        box[0], box[1], box[2], box[3] = b[0, 0], b[0, 1], b[0, 2], b[0, 3]
        values = np.array([value])
        draw_polygons(img, scratch, vx[:n], vy[:n], starts, values)
    rects[1, 0], rects[1, 1], rects[1, 2], rects[1, 3] = box[0], box[1], box[2], box[3]


@numba.njit(cache=True)
def label_events(t, x, y, latency_us, t0, t1, u0, v0, r0, u1, v1, r1, margin, after_us, out):
    """``out[i]`` = event i's pixel centre lies within ``margin`` px of the ball's image when it happened
    (its timestamp minus the latency, not before ``after_us``): the image (u, v, r) taken linear in time
    between (u0, v0, r0) at ``t0`` and (u1, v1, r1) at ``t1`` (us). NaN radii (ball not in front) label
    nothing."""
    span = t1 - t0
    for i in range(t.shape[0]):
        to = t[i] - latency_us
        if to < after_us:
            out[i] = False
            continue
        f = (to - t0) / span
        uu = u0 + f * (u1 - u0)
        vv = v0 + f * (v1 - v0)
        rr = r0 + f * (r1 - r0) + margin
        dx = np.float64(x[i]) - uu
        dy = np.float64(y[i]) - vv
        out[i] = dx * dx + dy * dy <= rr * rr


class StereoDVS:
    """Two simulated DVS128 behind USB links (see the module docstring).

    ``ball(t_s_array) -> (n, 3)`` body-frame ball centres is passed to ``advance``; ``ball_radius`` in m.
    """

    def __init__(self, rig: StereoRig, ball_radius: float, sensor="dvs128", noise: bool = True,
                 latency: float | None = None, usb: UsbParams | None = None, background: float = 0.75,
                 ball_value: float = 0.15, max_px_per_sample: float = 0.5, max_samples: int = 8,
                 label_margin: float = 1.0, sensor_overrides: dict | None = None):
        overrides = dict(sensor_overrides or {})
        if latency is not None:
            if not latency >= 0:
                raise ValueError(f"latency must be >= 0 seconds, got {latency}")
            overrides["latency_us"] = float(latency) * 1e6
        if not noise:
            overrides.update(shot_noise_hz=0.0, leak_hz=0.0, hot_pixels=0, sigma_c=0.0)
        self.sensor = get_sensor(sensor, **overrides)
        if self.sensor.width is not None and (self.sensor.width, self.sensor.height) != (rig.width, rig.height):
            raise ValueError(f"sensor {self.sensor.name} is {self.sensor.width}x{self.sensor.height}, the rig's "
                             f"cameras are {rig.width}x{rig.height}")
        if not (0 < background <= 1 and 0 < ball_value <= 1):
            raise ValueError("background and ball_value are linear intensities in (0, 1]")
        if not max_px_per_sample > 0:
            raise ValueError("max_px_per_sample must be positive")
        self.rig, self.R = rig, float(ball_radius)
        self.usb_params = usb or UsbParams()
        self.max_px_per_sample, self.max_samples = float(max_px_per_sample), int(max_samples)
        self.label_margin = float(label_margin)
        self.background, self.ball_value = float(background), float(ball_value)
        w, h = rig.width, rig.height
        self._bg = np.full((h, w), self.background, np.float32)
        self._img = [self._bg.copy() for _ in CAMERAS]
        self._scratch = np.zeros((h, w + 2), np.float64)
        self._box = [np.zeros(4, np.int64) for _ in CAMERAS]          # the ball's last drawn box per camera
        self._rects = [np.zeros((2, 4), np.int64) for _ in CAMERAS]
        self._vx, self._vy = np.empty(MAX_VERTICES), np.empty(MAX_VERTICES)
        self._no_rects = np.zeros((0, 4), np.int64)
        self.pixels: list[PixelArray] = []
        self.links = [UsbLink(self.usb_params) for _ in CAMERAS]
        self.t_us = 0
        self.samples = 0

    @property
    def latency(self) -> float:
        """Pixel latency (s), the sensor preset's unless overridden."""
        return float(self.sensor.latency_us) * 1e-6

    def _samples(self, ends) -> int:
        """Sub-samples of a step from the images at its ends (nested lists (2 cams, 2, 3) of u, v, r): the
        ball's outline moves at most ``max_px_per_sample`` between two of them; the most while the ball
        enters or leaves the front of a camera (NaN r), one when it is in front of neither. Plain floats:
        a dozen numpy calls on (2, 2, 3) arrays cost more than the rest of the step's bookkeeping."""
        finite = [math.isfinite(e[0][2]) and math.isfinite(e[1][2]) for e in ends]
        if not all(finite):
            return self.max_samples if any(math.isfinite(r) for e in ends for r in (e[0][2], e[1][2])) else 1
        travel = max(math.hypot(e[1][0] - e[0][0], e[1][1] - e[0][1]) + abs(e[1][2] - e[0][2]) for e in ends)
        return int(min(self.max_samples, max(1, math.ceil(travel / self.max_px_per_sample - 1e-9))))

    # -- images ----------------------------------------------------------------------------------------
    def _draw(self, cam: int, u: float, v: float, r: float):
        """The camera's image with the ball at (u, v), radius r (NaN: not in front), and the changed rects."""
        w, h = self.rig.width, self.rig.height
        visible = (r < 4 * w and u + r > -0.5 and u - r < w - 0.5 and v + r > -0.5 and v - r < h - 0.5)
        draw_ball(self._img[cam], self._bg, self._scratch, self._box[cam], self._rects[cam], u, v, r if visible else -1.0,
                  self.ball_value, self._vx, self._vy)
        return self._img[cam], self._rects[cam]

    def reset(self, ball_body, seeds) -> None:
        """New pixel arrays (mismatch and noise from ``seeds``, one int per camera) seeing the ball at
        ``ball_body`` (3,) at t = 0."""
        self.pixels = []
        for cam in range(len(CAMERAS)):
            self._img[cam][:] = self._bg
            self._box[cam][:] = 0
            u, v, r = self.rig.ball_images(np.asarray(ball_body, np.float64), self.R)[cam, 0]
            img, _ = self._draw(cam, float(u), float(v), float(r))
            px = PixelArray(self.rig.width, self.rig.height, self.sensor, seed=int(seeds[cam]))
            px.reset(0.0, img)
            self.pixels.append(px)
        for link in self.links:
            link.reset()
        self.t_us = 0
        self.samples = 0

    def advance(self, t1_us: int, ball_body, moving: bool = True, label_after: float = 0.0):
        """Simulate both cameras over ``(t_prev, t1_us]`` with the ball at ``ball_body(t_seconds_array)``
        (body frame, (n, 3)); returns ``[(events, labels)]`` per camera: what each USB link delivered by
        ``t1_us`` (time-ordered ``EVENT_DTYPE``, labels True for the ball's events). ``moving=False``: the
        ball and the quadrotor are at rest over the step (nothing is rendered; the pixel arrays only run
        their noise). Events that happened before ``label_after`` (s) are never the ball's."""
        t0, t1 = self.t_us, int(t1_us)
        if t1 <= t0:
            raise ValueError(f"step end {t1} us is not after {t0} us")
        rig, R, ncam = self.rig, self.R, len(CAMERAS)
        if moving:
            ends = rig.ball_images(ball_body(np.array([t0, t1]) * 1e-6), R)          # (2 cams, 2, 3)
            # sub-samples: the ball's outline moves at most max_px_per_sample between two of them
            n = self._samples(ends.tolist())
            if n == 1:
                ts, imgs = (float(t1),), ends[:, 1:]
            else:
                ts = t0 + (t1 - t0) * np.arange(1, n + 1) / n
                imgs = rig.ball_images(ball_body(ts * 1e-6), R)
            ts = [float(t) for t in ts]
            for cam, im in enumerate(imgs.tolist()):
                px = self.pixels[cam]
                for k in range(n):
                    img, rects = self._draw(cam, im[k][0], im[k][1], im[k][2])
                    px.step(ts[k], img, rects)
            self.samples += n
        else:
            ends = None
            for cam in range(ncam):
                self.pixels[cam].step(float(t1), self._img[cam], self._no_rects)
            self.samples += 1
        out = []
        lat = float(self.sensor.latency_us)
        for cam in range(ncam):
            ev = self.pixels[cam].flush(float(t1))
            lab = np.zeros(len(ev), np.bool_)
            if len(ev) and ends is not None:
                e = ends[cam]
                label_events(ev["t"], ev["x"], ev["y"], lat, float(t0), float(t1), e[0, 0], e[0, 1], e[0, 2],
                             e[1, 0], e[1, 1], e[1, 2], self.label_margin, float(label_after) * 1e6, lab)
            self.links[cam].push(ev, lab)
            out.append(self.links[cam].deliver(t1))
        self.t_us = t1
        return out

    @property
    def stats(self) -> dict:
        """Per camera: the pixel array's counters, USB packets sent and events still queued."""
        return {name: {**dict(px.stats), "usb_packets": link.packets, "usb_queued": link.queued}
                for name, px, link in zip(CAMERAS, self.pixels, self.links)}


__all__ = ["StereoDVS"]
