"""The stereo pair: two forward-facing DVS128 cameras on the quadrotor, their intrinsics and baseline,
projection of points and of the ball, and triangulation.

Frames (metres): the *body* frame is the rig's, centred between the two cameras: x right, y down, z
forward (the cameras' optical axes), as ``encoders.scenes.ball``. The *world* frame has the same axes and
its origin at the quadrotor's hover position; the point-mass quadrotor translates but never rotates, so a
body point is a world point minus the quadrotor's position. Image coordinates follow ``encoders.scenes``:
the centre of pixel column ``u`` is at ``u``, y pointing down.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numba
import numpy as np

#: camera index -> name (``obs["left"]``, ``obs["right"]``)
CAMERAS = ("left", "right")


@dataclass(frozen=True)
class StereoRig:
    """Two rectified pinhole DVS128 cameras with parallel optical axes.

    focal_px: focal length in pixels: a 4.5 mm lens on the DVS128's 40 um pixels (112.5 px; 59.3 deg
        field of view across the 128 px).
    baseline: distance between the two optical centres (m); the left camera sits at x = -baseline/2 of the
        body origin, the right one at +baseline/2.
    cx, cy: principal point (px): the sensor's centre.
    width, height: the DVS128's 128 x 128 pixels.
    """

    focal_px: float = 112.5
    baseline: float = 0.15
    cx: float = 63.5
    cy: float = 63.5
    width: int = 128
    height: int = 128

    def __post_init__(self):
        if not (self.focal_px > 0 and self.baseline > 0 and self.width > 1 and self.height > 1):
            raise ValueError(f"bad stereo rig {self}")

    def as_dict(self) -> dict:
        return asdict(self)

    @property
    def fov_deg(self) -> float:
        """Horizontal field of view (degrees)."""
        return float(np.degrees(2 * np.arctan(self.width / 2 / self.focal_px)))

    def offset(self, cam: int) -> np.ndarray:
        """Optical centre of camera ``cam`` (0 left, 1 right) in the body frame (m)."""
        return np.array([(cam - 0.5) * self.baseline, 0.0, 0.0])

    def project(self, p_body, cam: int):
        """(u, v, z) of body-frame points ``p_body`` (..., 3) in camera ``cam``: image coordinates (px) and
        depth along the optical axis (m; the point is in front of the camera only where z > 0)."""
        p = np.asarray(p_body, np.float64)
        x = p[..., 0] - (cam - 0.5) * self.baseline
        z = p[..., 2]
        zs = np.where(np.abs(z) > 1e-12, z, 1e-12)
        return self.cx + self.focal_px * x / zs, self.cy + self.focal_px * p[..., 1] / zs, z

    def ball_image(self, p_body, radius: float, cam: int):
        """(u, v, r) of a ball of ``radius`` m centred at ``p_body``: the projected centre and the apparent
        radius ``f R / sqrt(Z^2 - R^2)`` (px; exact on the optical axis, as ``encoders.scenes.ball``). r is
        NaN where the ball is not wholly in front of the camera (Z <= R)."""
        u, v, z = self.project(p_body, cam)
        with np.errstate(invalid="ignore"):
            r = np.where(z > radius, self.focal_px * radius / np.sqrt(np.maximum(z * z - radius * radius, 1e-24)),
                         np.nan)
        return u, v, r

    def ball_images(self, p_body, radius: float) -> np.ndarray:
        """(2, n, 3): (u, v, r) of the ball in both cameras for body-frame centres ``p_body`` (n, 3), as
        ``ball_image`` (one numba call; NaN r where the ball is not wholly in front)."""
        p = np.ascontiguousarray(p_body, np.float64).reshape(-1, 3)
        out = np.empty((2, p.shape[0], 3))
        _ball_images(p, float(radius), float(self.focal_px), float(self.cx), float(self.cy), float(self.baseline),
                     out)
        return out

    def triangulate(self, u_left, v_left, u_right, v_right):
        """Body-frame points (..., 3) from matched image points of the rectified pair (v averaged). The
        disparity ``u_left - u_right`` must be positive (a point in front); others give NaN."""
        ul, ur = np.asarray(u_left, np.float64), np.asarray(u_right, np.float64)
        d = ul - ur
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(d > 0, self.focal_px * self.baseline / d, np.nan)
        v = 0.5 * (np.asarray(v_left, np.float64) + np.asarray(v_right, np.float64))
        x = (0.5 * (ul + ur) - self.cx) * z / self.focal_px
        y = (v - self.cy) * z / self.focal_px
        return np.stack([x, y, z], -1)

    def in_view(self, u, v, r=0.0):
        """True where a disk at (u, v) with radius r overlaps the sensor."""
        return (u + r > -0.5) & (u - r < self.width - 0.5) & (v + r > -0.5) & (v - r < self.height - 0.5)


@numba.njit(cache=True)
def _ball_images(p, radius, f, cx, cy, baseline, out):
    for cam in range(2):
        off = (cam - 0.5) * baseline
        for i in range(p.shape[0]):
            z = p[i, 2]
            zs = z if abs(z) > 1e-12 else 1e-12
            out[cam, i, 0] = cx + f * (p[i, 0] - off) / zs
            out[cam, i, 1] = cy + f * p[i, 1] / zs
            out[cam, i, 2] = f * radius / math.sqrt(z * z - radius * radius) if z > radius else np.nan


__all__ = ["StereoRig", "CAMERAS"]
