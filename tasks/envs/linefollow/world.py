"""The LineFollow world: a dashed line painted on a textured floor, a vehicle, and a forward-looking,
tilted DVS128 on it.

Line: a path of random curvature from a seed (``make_line``): the curvature is a sum of four sinusoids
of random wavelength (2-8 m) and phase along the path, scaled so that its largest magnitude is
``max_curvature`` times U(0.6, 1); the first ``straight_m`` are straight (the vehicle starts there,
on the line, heading along it). The line is painted as dashes (``dash_m`` on, ``gap_m`` off, ``width_m``
wide) of intensity ``paint`` on a floor whose texture is a periodic tile of smoothed noise (``texture_sd``
around ``floor``; blobs of about ``texture_scale_m``).

Rendering (``Renderer``): the camera is fixed on the vehicle, so every pixel's ray meets the floor at a
fixed point of the vehicle's frame (``x`` ahead of the camera, ``y`` to the left), computed once with the
pixel's footprint (its size on the floor). A frame is then, per pixel, that point moved into the world by
the vehicle's pose, the floor's texture looked up at the mip level of the footprint (bilinear), and the
paint's coverage from a signed distance field of the dashes (a grid of ``sdf_res_m`` over the line's
neighbourhood, negative inside the paint), ``clip(0.5 - d / footprint, 0, 1)`` (a box filter of the
footprint's width across the paint's edge). One numba pass of 16 k pixels.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np


@dataclass(frozen=True)
class LineParams:
    length_m: float = 15.0
    straight_m: float = 1.0
    max_curvature: float = 1.0 / 0.8     # 1/m
    width_m: float = 0.03
    dash_m: float = 0.15
    gap_m: float = 0.10
    paint: float = 0.90
    floor: float = 0.35
    texture_sd: float = 0.025
    texture_scale_m: float = 0.02
    ds_m: float = 0.005                  # sampling of the path


@dataclass(frozen=True)
class CameraParams:
    """A DVS128 (128 x 128) looking forward and down."""
    width: int = 128
    height: int = 128
    hfov_deg: float = 60.0
    height_m: float = 0.25               # lens above the floor
    tilt_deg: float = 40.0               # optical axis below the horizon
    forward_m: float = 0.10              # lens ahead of the rear axle


class Line:
    """A line path: ``xy`` (M, 2) m every ``ds_m``, ``heading`` (M,), ``kappa`` (M,) 1/m."""

    def __init__(self, xy, heading, kappa, params: LineParams, seed=None):
        self.xy, self.heading, self.kappa = xy, heading, kappa
        self.params = params
        self.seed = seed
        self.ds = params.ds_m
        self.length = (len(xy) - 1) * params.ds_m

    def nearest(self, x: float, y: float, hint: int, window: int = 200) -> tuple[int, float]:
        """(sample index, signed lateral offset m, positive to the left of the line) near index ``hint``."""
        return _nearest(self.xy, self.heading, float(x), float(y), int(hint), int(window))


def make_line(seed: int, params: LineParams | None = None) -> Line:
    """A random line (see the module docstring), deterministic for ``seed``."""
    p = params or LineParams()
    rng = np.random.default_rng(seed)
    n = int(round(p.length_m / p.ds_m)) + 1
    s = np.arange(n) * p.ds_m
    lam = rng.uniform(2.0, 8.0, 4)
    ph = rng.uniform(0, 2 * np.pi, 4)
    amp = rng.uniform(0.5, 1.0, 4) * rng.choice([-1, 1], 4)
    k = (amp[None, :] * np.sin(2 * np.pi * s[:, None] / lam[None, :] + ph[None, :])).sum(1)
    k *= p.max_curvature * rng.uniform(0.6, 1.0) / max(np.abs(k).max(), 1e-9)
    ramp = np.clip((s - p.straight_m) / 0.5, 0.0, 1.0)      # straight start, curvature fades in
    k *= ramp
    heading = np.concatenate([[0.0], np.cumsum(0.5 * (k[1:] + k[:-1]) * p.ds_m)])
    xy = np.zeros((n, 2))
    mid = heading[:-1] + 0.5 * np.diff(heading)
    xy[1:, 0] = np.cumsum(np.cos(mid) * p.ds_m)
    xy[1:, 1] = np.cumsum(np.sin(mid) * p.ds_m)
    return Line(xy, heading, k, p, seed)


@numba.njit(cache=True)
def _nearest(xy, heading, x, y, hint, window):
    best, bi = 1e300, hint
    for i in range(max(0, hint - window), min(xy.shape[0], hint + window + 1)):
        d = (xy[i, 0] - x) ** 2 + (xy[i, 1] - y) ** 2
        if d < best:
            best, bi = d, i
    dx, dy = x - xy[bi, 0], y - xy[bi, 1]
    c, s = math.cos(heading[bi]), math.sin(heading[bi])
    return bi, -s * dx + c * dy


# -- the floor's texture and the paint ---------------------------------------------------------------------
def make_texture(seed: int, params: LineParams, size: int = 256, tile_m: float = 1.0):
    """Mip chain of a periodic floor texture: (flat float32 buffer, offsets, sizes, texel size m of level 0)."""
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((size, size))
    f = np.fft.fftfreq(size, d=tile_m / size)
    fx, fy = np.meshgrid(f, f)
    sigma = params.texture_scale_m
    filt = np.exp(-2 * (np.pi * sigma) ** 2 * (fx ** 2 + fy ** 2))       # Gaussian blur (periodic)
    tex = np.real(np.fft.ifft2(np.fft.fft2(noise) * filt))
    tex = params.floor + params.texture_sd * tex / max(tex.std(), 1e-12)
    tex = np.clip(tex, 0.02, 1.0).astype(np.float32)
    levels = [tex]
    while levels[-1].shape[0] > 4:
        a = levels[-1]
        levels.append(0.25 * (a[0::2, 0::2] + a[1::2, 0::2] + a[0::2, 1::2] + a[1::2, 1::2]))
    sizes = np.array([lv.shape[0] for lv in levels], np.int64)
    offsets = np.concatenate([[0], np.cumsum(sizes ** 2)[:-1]]).astype(np.int64)
    flat = np.concatenate([lv.ravel() for lv in levels]).astype(np.float32)
    return flat, offsets, sizes, tile_m / size


NEAR_BLOCK = 16          # field cells per block of the "near the paint" mask
NEAR_SHIFT = 4           # log2(NEAR_BLOCK)


def paint_field(line: Line, res: float = 0.005, band: float = 0.12):
    """Signed distance (m) to the painted dashes on a grid: (field float32 (H, W), near uint8 mask of
    ``NEAR_BLOCK``-cell blocks that the paint comes within ``band`` of, x0, y0, res). Negative inside the
    paint; ``band`` beyond the line (and outside the grid) it is ``band``."""
    p = line.params
    x0, y0 = line.xy.min(0) - band - 0.02
    x1, y1 = line.xy.max(0) + band + 0.02
    w = int(math.ceil((x1 - x0) / res)) + 1
    h = int(math.ceil((y1 - y0) / res)) + 1
    field = np.full((h, w), band, np.float32)
    best = np.full((h, w), np.inf, np.float32)
    _fill_field(line.xy, line.heading, p.ds_m, p.dash_m, p.gap_m, p.width_m * 0.5, 0.0,
                float(x0), float(y0), res, band, field, best)
    b = NEAR_BLOCK
    hb, wb = -(-h // b), -(-w // b)
    pad = np.full((hb * b, wb * b), band, np.float32)
    pad[:h, :w] = field
    near = (pad.reshape(hb, b, wb, b).min(axis=(1, 3)) < band).astype(np.uint8)
    # a block next to one with paint may hold pixels whose bilinear footprint reaches it: grow by one
    grown = near.copy()
    grown[1:] |= near[:-1]
    grown[:-1] |= near[1:]
    grown[:, 1:] |= grown[:, :-1].copy()
    grown[:, :-1] |= grown[:, 1:].copy()
    return field, grown, float(x0), float(y0), float(res)


@numba.njit(cache=True)
def _fill_field(xy, heading, ds, dash, gap, half_w, dash0, x0, y0, res, band, field, best):
    h, w = field.shape
    period = dash + gap
    r = int(math.ceil(band / res)) + 1
    for i in range(xy.shape[0]):
        px, py = xy[i, 0], xy[i, 1]
        c, s = math.cos(heading[i]), math.sin(heading[i])
        gx, gy = int((px - x0) / res), int((py - y0) / res)
        for yy in range(max(0, gy - r), min(h, gy + r + 1)):
            for xx in range(max(0, gx - r), min(w, gx + r + 1)):
                qx, qy = x0 + xx * res - px, y0 + yy * res - py
                along = c * qx + s * qy
                lat = -s * qx + c * qy
                d2 = qx * qx + qy * qy
                if d2 >= best[yy, xx] or abs(along) > 0.6 * ds:
                    continue
                best[yy, xx] = d2
                sa = i * ds + along - dash0                 # arc length from the first dash's start
                ph = sa - period * math.floor(sa / period)  # position within the dash period
                if sa < 0:                                  # no paint before the first dash
                    dx = -sa
                elif ph <= dash:
                    dx = -min(ph, dash - ph)
                else:
                    dx = min(ph - dash, period - ph)
                dy = abs(lat) - half_w
                if dx <= 0 and dy <= 0:
                    v = max(dx, dy)
                else:
                    v = math.sqrt(max(dx, 0.0) ** 2 + max(dy, 0.0) ** 2)
                field[yy, xx] = min(v, band)


class Renderer:
    """Per-pixel floor points of the camera and the frame at a vehicle pose (see the module docstring)."""

    def __init__(self, cam: CameraParams):
        self.cam = cam
        w, h = cam.width, cam.height
        f = (w / 2) / math.tan(math.radians(cam.hfov_deg) / 2)
        self.focal = f
        u = np.arange(w) - (w - 1) / 2
        v = np.arange(h) - (h - 1) / 2
        uu, vv = np.meshgrid(u, v)
        # camera frame: z forward (optical axis), x right, y down; tilted down by tilt about x
        t = math.radians(cam.tilt_deg)
        dz = np.ones_like(uu)
        dx, dy = uu / f, vv / f
        fwd = dz * math.cos(t) - dy * math.sin(t)      # vehicle frame: forward component
        down = dz * math.sin(t) + dy * math.cos(t)      # downward component
        if np.any(down <= 1e-3):
            raise ValueError("some pixels see the horizon: tilt the camera further down")
        lam = cam.height_m / down
        self.gx = (fwd * lam + cam.forward_m).astype(np.float64).ravel()   # ahead of the rear axle
        self.gy = (-dx * lam).astype(np.float64).ravel()                    # to the left
        dist = lam * np.sqrt(dx ** 2 + dy ** 2 + 1)
        # footprint: the pixel's angular size times the range, stretched by the grazing angle
        ang = 1.0 / f
        stretch = 1.0 / np.maximum(down / np.sqrt(dx ** 2 + dy ** 2 + 1), 1e-3)
        self.footprint = (ang * dist * np.sqrt(stretch)).astype(np.float64).ravel()
        self.inv_footprint = 1.0 / self.footprint
        # image motion per unit forward speed and per unit yaw rate (px/s), for the sampling bound
        eps = 1e-4
        self.flow_v, self.flow_w = self._flow_bounds(f, eps)

    def _flow_bounds(self, f, eps):
        """Largest image speed (px/s) for forward speed 1 m/s and for yaw rate 1 rad/s."""
        gx, gy = self.gx - self.cam.forward_m, self.gy
        def project(X, Y):
            t = math.radians(self.cam.tilt_deg)
            h = self.cam.height_m
            zc = X * math.cos(t) + h * math.sin(t)
            yc = -X * math.sin(t) + h * math.cos(t)
            return f * (-Y) / zc, f * yc / zc
        u0, v0 = project(gx, gy)
        u1, v1 = project(gx - eps, gy)                       # the floor moves back as the vehicle moves on
        fv = np.hypot(u1 - u0, v1 - v0) / eps
        X, Y = self.gx, self.gy                              # rotation about the rear axle
        Xr, Yr = X + eps * Y, Y - eps * X
        u2, v2 = project(Xr - self.cam.forward_m, Yr)
        fw = np.hypot(u2 - u0, v2 - v0) / eps
        return float(fv.max()), float(fw.max())

    def levels(self, texel_m: float, n_levels: int) -> np.ndarray:
        """Mip level per pixel: the footprint in texels, log2."""
        lv = np.floor(np.log2(np.maximum(self.footprint / texel_m, 1.0))).astype(np.int64)
        return np.clip(lv, 0, n_levels - 1)


@numba.njit(cache=True, fastmath=True)
def render_floor(out, gx, gy, inv_fp, level, pose_x, pose_y, pose_c, pose_s, tex, tex_off, tex_size, inv_texel,
                 field, near, fx0, fy0, fres, paint):
    """The camera's frame (flat float32, row-major) with the vehicle at (pose_x, pose_y), heading
    (cos, sin) = (pose_c, pose_s); ``inv_fp``: 1 / each pixel's footprint (m), ``inv_texel``: 1 / the texel
    size (m) of each mip level. Texture sizes are powers of two (wrap by masking); ``near`` marks the
    blocks of ``NEAR_BLOCK`` x ``NEAR_BLOCK`` field cells that hold paint within the band (the field is
    read only there: it is large, and most of the floor is far from the line). ``fastmath``: the
    environment renders ~2.7 frames per 10 ms step, 40 % of its time (``benchmarks/bench_tasks.py
    --only line``); it is 1.15x faster so."""
    fh, fw = field.shape
    inv_fres = 1.0 / fres
    for i in range(out.shape[0]):
        wx = pose_x + pose_c * gx[i] - pose_s * gy[i]
        wy = pose_y + pose_s * gx[i] + pose_c * gy[i]
        lv = level[i]
        n = tex_size[lv]
        mask = n - 1
        inv = inv_texel[lv]
        u = wx * inv - 0.5
        v = wy * inv - 0.5
        fu = math.floor(u)
        fv = math.floor(v)
        au = u - fu
        av = v - fv
        iu = np.int64(fu) & mask
        iv = np.int64(fv) & mask
        ju = (iu + 1) & mask
        jv = (iv + 1) & mask
        base = tex_off[lv]
        r0 = base + iv * n
        r1 = base + jv * n
        t = (1.0 - av) * ((1.0 - au) * tex[r0 + iu] + au * tex[r0 + ju]) + av * ((1.0 - au) * tex[r1 + iu]
                                                                              + au * tex[r1 + ju])
        gxf = (wx - fx0) * inv_fres
        gyf = (wy - fy0) * inv_fres
        if gxf >= 0.0 and gyf >= 0.0 and gxf < fw - 1 and gyf < fh - 1:
            cx = np.int64(gxf)
            cy = np.int64(gyf)
            if near[cy >> NEAR_SHIFT, cx >> NEAR_SHIFT] != 0:      # cx, cy >= 0
                bx = gxf - cx
                by = gyf - cy
                d = ((1.0 - by) * ((1.0 - bx) * field[cy, cx] + bx * field[cy, cx + 1])
                     + by * ((1.0 - bx) * field[cy + 1, cx] + bx * field[cy + 1, cx + 1]))
                cov = min(1.0, max(0.0, 0.5 - d * inv_fp[i]))
                t = t + (paint - t) * cov
        out[i] = t


__all__ = ["LineParams", "CameraParams", "Line", "make_line", "make_texture", "paint_field", "Renderer",
           "render_floor"]
