"""Moving and rotating polygons on a plain background (like the Event Camera Dataset's shapes_*), with
the exact position of every corner at every time."""
from __future__ import annotations

import math

import numba
import numpy as np

from .base import FLOW_PER_EVENT, Scene, Truth, normal_flow_and_lifetime
from .raster import PolygonCanvas, bboxes, draw_polygons, restore
from .registry import register

_TWO_PI = 2.0 * np.pi


# pose parameters per polygon, one row each: c0x c0y ampx ampy fx fy phx phy theta0 omega rot_amp rot_freq vx vy
# loom (scale exp(loom t))
_POSE_COLUMNS = 15


@numba.njit(cache=True)
def _vertices_at(ts, pose, owner, lvx, lvy, out):
    """``out[a, j]`` = vertex ``j`` (local ``lvx, lvy`` of polygon ``owner[j]``) at time ``ts[a]``."""
    tp = 2.0 * math.pi
    for a in range(ts.shape[0]):
        t = ts[a]
        for j in range(owner.shape[0]):
            p = pose[owner[j]]
            cx = p[0] + p[12] * t + p[2] * math.sin(tp * p[4] * t + p[6])
            cy = p[1] + p[13] * t + p[3] * math.sin(tp * p[5] * t + p[7])
            th = p[8] + p[9] * t + p[10] * math.sin(tp * p[11] * t)
            sc = math.exp(p[14] * t)
            c, s = sc * math.cos(th), sc * math.sin(th)
            out[a, j, 0] = cx + c * lvx[j] - s * lvy[j]
            out[a, j, 1] = cy + s * lvx[j] + c * lvy[j]


@numba.njit(cache=True)
def _speed_bound(t, pose, rmax, horizon):
    """Largest image speed (px/s) of any vertex at ``t``, plus the largest acceleration x ``horizon`` s."""
    tp = 2.0 * math.pi
    best = 0.0
    for k in range(pose.shape[0]):
        p = pose[k]
        vx = p[12] + p[2] * tp * p[4] * math.cos(tp * p[4] * t + p[6])
        vy = p[13] + p[3] * tp * p[5] * math.cos(tp * p[5] * t + p[7])
        w = p[9] + p[10] * tp * p[11] * math.cos(tp * p[11] * t)
        r = rmax[k] * math.exp(p[14] * (t + horizon))
        acc = math.hypot(p[2] * (tp * p[4]) ** 2, p[3] * (tp * p[5]) ** 2) + abs(p[10]) * (tp * p[11]) ** 2 * r
        best = max(best, math.hypot(vx, vy) + (abs(w) + abs(p[14])) * r + acc * horizon)
    return best


@numba.njit(cache=True)
def _render_frame(out, bg, t, pose, owner, lvx, lvy, starts, vals, scratch, vbuf, last, dirty, partial):
    """One frame in one call: vertices at ``t``, their boxes; with ``partial`` (``out`` holds the previous
    frame, whose boxes are ``last``) repaint the background only in ``last`` and write the union of old
    and new boxes to ``dirty``; draw; ``last`` becomes the new boxes."""
    ts = np.empty(1)
    ts[0] = t
    _vertices_at(ts, pose, owner, lvx, lvy, vbuf)
    vx = vbuf[0, :, 0]
    vy = vbuf[0, :, 1]
    h, w = out.shape
    new = np.empty_like(last)
    bboxes(vx, vy, starts, h, w, new)
    if partial:
        restore(out, bg, last)
        for k in range(new.shape[0]):
            dirty[k, 0] = min(last[k, 0], new[k, 0])
            dirty[k, 1] = max(last[k, 1], new[k, 1])
            dirty[k, 2] = min(last[k, 2], new[k, 2])
            dirty[k, 3] = max(last[k, 3], new[k, 3])
    draw_polygons(out, scratch, vx, vy, starts, vals)
    last[:] = new


@numba.njit(cache=True)
def _inside_poly(px, py, vx, vy, a, b):
    """Even-odd test of point (px, py) against the polygon with vertices ``vx/vy[a:b]``."""
    ins = False
    j = b - 1
    for i in range(a, b):
        if (vy[i] > py) != (vy[j] > py):
            xc = (vx[j] - vx[i]) * (py - vy[i]) / (vy[j] - vy[i]) + vx[i]
            if px < xc:
                ins = not ins
        j = i
    return ins


@numba.njit(cache=True)
def _polygon_vertices(t, pose, k, lvx, lvy, a, b, vx, vy):
    """Vertices ``a:b`` (polygon ``k``) at time ``t`` into ``vx, vy``; returns (centre x, centre y)."""
    tp = 2.0 * math.pi
    p = pose[k]
    cx = p[0] + p[12] * t + p[2] * math.sin(tp * p[4] * t + p[6])
    cy = p[1] + p[13] * t + p[3] * math.sin(tp * p[5] * t + p[7])
    th = p[8] + p[9] * t + p[10] * math.sin(tp * p[11] * t)
    sc = math.exp(p[14] * t)
    c, s = sc * math.cos(th), sc * math.sin(th)
    for j in range(a, b):
        vx[j] = cx + c * lvx[j] - s * lvy[j]
        vy[j] = cy + s * lvx[j] + c * lvy[j]
    return cx, cy


@numba.njit(cache=True)
def _edge_truth(et, ex, ey, pose, lvx, lvy, starts, max_dist, bucket, reach, flow, normal, dist):
    """Per event (time ``et`` s, time-ordered; pixel centre ``ex, ey``): the nearest polygon edge within
    ``max_dist`` px whose nearest point is not covered by a polygon drawn later; ``flow`` = that polygon's
    rigid motion at that point, ``normal`` = the edge's unit normal, ``dist`` = the distance (NaN / inf when
    none). Events are taken in time buckets of ``bucket`` s: polygons whose box at the bucket's middle,
    grown by ``reach`` px (how far a vertex moves in half a bucket, plus ``max_dist``), misses the event
    are skipped; the others are placed exactly at the event's time."""
    tp = 2.0 * math.pi
    n_poly = starts.shape[0] - 1
    nv = lvx.shape[0]
    vx = np.empty(nv)
    vy = np.empty(nv)
    box = np.empty((n_poly, 4))
    cand = np.empty(n_poly, np.int64)
    placed = np.empty(n_poly, np.float64)     # time at which vx/vy hold polygon k (NaN: not placed)
    n = et.shape[0]
    e0 = 0
    while e0 < n:
        tb = et[e0] + 0.5 * bucket
        e1 = e0
        while e1 < n and et[e1] < et[e0] + bucket:
            e1 += 1
        for k in range(n_poly):
            _polygon_vertices(tb, pose, k, lvx, lvy, starts[k], starts[k + 1], vx, vy)
            x0 = y0 = np.inf
            x1 = y1 = -np.inf
            for j in range(starts[k], starts[k + 1]):
                x0, x1 = min(x0, vx[j]), max(x1, vx[j])
                y0, y1 = min(y0, vy[j]), max(y1, vy[j])
            box[k, 0], box[k, 1], box[k, 2], box[k, 3] = x0 - reach, y0 - reach, x1 + reach, y1 + reach
            placed[k] = np.nan
        for e in range(e0, e1):
            t = et[e]
            px, py = ex[e], ey[e]
            nc = 0
            for k in range(n_poly):
                if box[k, 0] <= px <= box[k, 2] and box[k, 1] <= py <= box[k, 3]:
                    cand[nc] = k
                    nc += 1
                    if placed[k] != t:
                        _polygon_vertices(t, pose, k, lvx, lvy, starts[k], starts[k + 1], vx, vy)
                        placed[k] = t
            best = np.inf
            bk = -1
            bqx = bqy = bnx = bny = 0.0
            for ci in range(nc):
                k = cand[ci]
                a, b = starts[k], starts[k + 1]
                dk = np.inf
                qx = qy = nx = ny = 0.0
                for j in range(a, b):
                    jn = j + 1 if j + 1 < b else a
                    sx, sy = vx[jn] - vx[j], vy[jn] - vy[j]
                    ll = sx * sx + sy * sy
                    if ll <= 0.0:
                        continue
                    u = ((px - vx[j]) * sx + (py - vy[j]) * sy) / ll
                    u = min(max(u, 0.0), 1.0)
                    cx, cy = vx[j] + u * sx, vy[j] + u * sy
                    d = math.hypot(px - cx, py - cy)
                    if d < dk:
                        dk, qx, qy = d, cx, cy
                        inv = 1.0 / math.sqrt(ll)
                        nx, ny = -sy * inv, sx * inv
                if dk > max_dist or dk >= best:
                    continue
                covered = False
                for cj in range(ci + 1, nc):          # candidates are in painting order
                    m = cand[cj]
                    if box[m, 0] <= qx <= box[m, 2] and box[m, 1] <= qy <= box[m, 3] and \
                            _inside_poly(qx, qy, vx, vy, starts[m], starts[m + 1]):
                        covered = True
                        break
                if not covered:
                    best, bk, bqx, bqy, bnx, bny = dk, k, qx, qy, nx, ny
            if bk < 0:
                flow[e, 0] = flow[e, 1] = np.nan
                normal[e, 0] = normal[e, 1] = np.nan
                dist[e] = np.inf
                continue
            p = pose[bk]
            ccx = p[0] + p[12] * t + p[2] * math.sin(tp * p[4] * t + p[6])
            ccy = p[1] + p[13] * t + p[3] * math.sin(tp * p[5] * t + p[7])
            dcx = p[12] + p[2] * tp * p[4] * math.cos(tp * p[4] * t + p[6])
            dcy = p[13] + p[3] * tp * p[5] * math.cos(tp * p[5] * t + p[7])
            w = p[9] + p[10] * tp * p[11] * math.cos(tp * p[11] * t)
            flow[e, 0] = dcx - w * (bqy - ccy) + p[14] * (bqx - ccx)
            flow[e, 1] = dcy + w * (bqx - ccx) + p[14] * (bqy - ccy)
            normal[e, 0], normal[e, 1] = bnx, bny
            dist[e] = best
        e0 = e1


def _shape_library(rng, radius):
    """Local vertex lists (counter-clockwise in a y-down image: order does not matter for rendering)."""
    kind = rng.integers(0, 6)
    if kind == 0:      # triangle
        a = rng.uniform(0, _TWO_PI) + _TWO_PI * np.arange(3) / 3
        v = np.stack([np.cos(a), np.sin(a)], 1) * radius
    elif kind == 1:    # rectangle
        r = rng.uniform(0.55, 1.0)
        v = np.array([[-1, -r], [1, -r], [1, r], [-1, r]]) * radius / np.hypot(1, r)
    elif kind == 2:    # pentagon
        a = _TWO_PI * np.arange(5) / 5
        v = np.stack([np.cos(a), np.sin(a)], 1) * radius
    elif kind == 3:    # hexagon
        a = _TWO_PI * np.arange(6) / 6
        v = np.stack([np.cos(a), np.sin(a)], 1) * radius
    elif kind == 4:    # five-pointed star (non-convex: reflex corners too)
        a = _TWO_PI * np.arange(10) / 10 - np.pi / 2
        rr = np.where(np.arange(10) % 2 == 0, 1.0, 0.45) * radius
        v = np.stack([rr * np.cos(a), rr * np.sin(a)], 1)
    else:              # L shape
        v = np.array([[0, 0], [2, 0], [2, 0.8], [0.8, 0.8], [0.8, 2], [0, 2]], float)
        v = (v - v.mean(0)) * radius / 1.3
    return v


def _interior_angles(v):
    """Interior angle (deg) at each vertex of a simple polygon (reflex > 180)."""
    prev, nxt = np.roll(v, 1, 0) - v, np.roll(v, -1, 0) - v
    ang = np.degrees(np.arctan2(prev[:, 0] * nxt[:, 1] - prev[:, 1] * nxt[:, 0],
                                (prev * nxt).sum(1)))            # signed angle from prev to next
    area2 = np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
    a = np.where(ang < 0, ang + 360.0, ang)
    return a if area2 < 0 else 360.0 - a   # orientation decides which side is inside


def _inside(px, py, poly):
    """Even-odd point-in-polygon for arrays of points against one polygon (k, 2)."""
    ins = np.zeros(np.shape(px), bool)
    n = len(poly)
    for i in range(n):
        x1, y1 = poly[i]
        x2, y2 = poly[(i + 1) % n]
        with np.errstate(divide="ignore", invalid="ignore"):
            cross = ((y1 > py) != (y2 > py)) & (px < (x2 - x1) * (py - y1) / (y2 - y1) + x1)
        ins ^= cross
    return ins


class PolygonScene(Scene):
    """Polygons with poses ``c_k(t) = c0 + u t + A * sin(2 pi f t + phi)``, ``theta_k(t) = theta0 +
    omega t + B sin(2 pi f_r t)`` and scale ``s_k(t) = exp(loom t)`` (vertex ``q`` local -> ``c_k + s_k R(theta_k)
    q``), painted in index order (later ones cover earlier ones) on a uniform background. A point ``p`` of
    polygon ``k`` moves at ``c_k'(t) + theta_k'(t) J (p - c_k(t)) + loom (p - c_k(t))``, ``J (dx, dy) =
    (-dy, dx)`` (the flow truth, ``PolygonTruth.event_flow``).

    ``shapes``: list of dicts with ``vertices`` (n, 2) local coordinates, ``value`` (intensity),
    ``c0`` (2,), ``velocity`` (2,) px/s (``u``, default 0), ``amp`` (2,), ``freq`` (2,) Hz, ``phase`` (2,),
    ``theta0``, ``omega`` rad/s, ``rot_amp`` rad, ``rot_freq`` Hz, ``loom`` 1/s (default 0).
    """

    name = "shapes"

    def __init__(self, shapes, width=240, height=180, duration=2.0, seed=0, background=0.8, name=None,
                 params=None):
        super().__init__(width, height, duration, seed, params or {})
        if name:
            self.name = name
        self.background = float(background)
        self.params["background"] = self.background
        keys = ("c0", "amp", "freq", "phase", "velocity")
        self._v = [np.asarray(s["vertices"], float) for s in shapes]
        self._val = np.array([s["value"] for s in shapes], float)
        self._pose = {k: np.array([np.asarray(s.get(k, (0.0, 0.0)), float) for s in shapes]).reshape(-1, 2)
                      for k in keys}
        for k in ("theta0", "omega", "rot_amp", "rot_freq", "loom"):
            self._pose[k] = np.array([float(s.get(k, 0.0)) for s in shapes])
        self._owner = np.concatenate([np.full(len(v), k) for k, v in enumerate(self._v)]).astype(np.int64)
        allv = np.concatenate(self._v)
        self._vx, self._vy = allv[:, 0].copy(), allv[:, 1].copy()
        self._starts = np.concatenate([[0], np.cumsum([len(v) for v in self._v])]).astype(np.int64)
        self._rmax = np.array([np.hypot(v[:, 0], v[:, 1]).max() for v in self._v])
        self._canvas = PolygonCanvas(self.width, self.height)
        self._bg = np.full((self.height, self.width), self.background, np.float32)
        self.shapes = shapes
        self._posearr = np.column_stack([self._pose["c0"], self._pose["amp"], self._pose["freq"],
                                           self._pose["phase"], self._pose["theta0"], self._pose["omega"],
                                           self._pose["rot_amp"], self._pose["rot_freq"],
                                           self._pose["velocity"], self._pose["loom"]]).reshape(-1, _POSE_COLUMNS)
        self._vbuf = np.empty((1, len(self._owner), 2))
        self._rects = np.zeros((len(self._v), 4), np.int64)     # boxes of the last frame drawn
        self._dirty = np.zeros((len(self._v), 4), np.int64)
        self._last_out = None
        self.truth = PolygonTruth(self)

    # -- motion ------------------------------------------------------------------------------------------
    def poses(self, t):
        """(centres (..., K, 2), angles (..., K)) at time(s) ``t``."""
        p = self._pose
        t = np.asarray(t, float)[..., None]
        c = p["c0"] + p["velocity"] * t[..., None] + p["amp"] * np.sin(_TWO_PI * p["freq"] * t[..., None] + p["phase"])
        th = p["theta0"] + p["omega"] * t + p["rot_amp"] * np.sin(_TWO_PI * p["rot_freq"] * t)
        return c, th

    def pose_rates(self, t):
        """(centre velocities (..., K, 2) px/s, angular velocities (..., K) rad/s) at time(s) ``t``."""
        p = self._pose
        t = np.asarray(t, float)[..., None]
        w = _TWO_PI * p["freq"]
        dc = p["velocity"] + p["amp"] * w * np.cos(w * t[..., None] + p["phase"])
        wr = _TWO_PI * p["rot_freq"]
        dth = p["omega"] + p["rot_amp"] * wr * np.cos(wr * t)
        return dc, dth

    def vertices(self, t):
        """All vertices (N, 2) at time ``t`` (or (len(t), N, 2)), polygon after polygon (= corner ids)."""
        tt = np.asarray(t, float)
        ts = np.ascontiguousarray(tt.reshape(-1))
        out = np.empty((len(ts), len(self._owner), 2))
        _vertices_at(ts, self._posearr, self._owner, self._vx, self._vy, out)
        return out[0] if tt.ndim == 0 else out.reshape(tt.shape + out.shape[1:])

    def polygons(self, t: float) -> list:
        """The polygons at time ``t`` as a list of (n_k, 2) arrays."""
        v = self.vertices(float(t))
        return [v[a:b] for a, b in zip(self._starts[:-1], self._starts[1:])]

    def render(self, t, out=None):
        """Render at ``t``. Rendering again into the same ``out`` only repaints around the polygons (and
        sets ``dirty`` to the rectangles that may have changed)."""
        if out is None:
            out = np.empty((self.height, self.width), np.float32)
        partial = out is self._last_out
        if not partial:
            np.copyto(out, self._bg)
        _render_frame(out, self._bg, float(t), self._posearr, self._owner, self._vx, self._vy, self._starts,
                      self._val, self._canvas.scratch, self._vbuf, self._rects, self._dirty, partial)
        self.dirty = self._dirty if partial else None
        if partial and len(self._dirty) > 8:   # many boxes (a texture of polygons): the whole image is cheaper
            d = self._dirty
            if int(((d[:, 1] - d[:, 0]) * (d[:, 3] - d[:, 2])).sum()) >= self.width * self.height:
                self.dirty = None
        self._last_out = out
        return out

    def max_speed(self, t):
        # a bound over the next 2 ms as well (the largest acceleration x 2 ms)
        return float(_speed_bound(float(t), self._posearr, self._rmax, 2e-3))


class PolygonTruth(Truth):
    FIELDS = {
        "t": "sample times (s), shape (T,)",
        "corners": "corner positions (px, pixel-centre coordinates), shape (T, N, 2); corner id = index",
        "visible": "corner inside the image by >= 1 px and not covered by a later polygon, shape (T, N)",
        "corner_polygon": "index of the polygon each corner belongs to, shape (N,)",
        "angle": "interior angle of each corner in degrees (> 180: reflex), shape (N,)",
    }
    PER_EVENT = {"corner_dist": "distance (px) from each event's pixel centre to the nearest visible "
                                "corner at the event's time (inf when none)",
                 "corner_id": "id of that corner (-1 when none)",
                 **FLOW_PER_EVENT, "edge_dist": "distance (px) from the pixel centre to the edge that gives the "
                                                "flow (inf when no visible edge is within 1 px)"}
    #: events farther than this from every visible edge get no flow truth (NaN): a pixel changes while an
    #: edge crosses its square, whose centre is at most 0.71 px from it
    EDGE_MAX_DIST = 1.0

    def __init__(self, scene: PolygonScene):
        self.scene = scene
        self.duration_s = scene.duration
        self.corner_polygon = np.concatenate([np.full(len(v), k) for k, v in enumerate(scene._v)]).astype(np.int32)
        self.angle = np.concatenate([_interior_angles(v) for v in scene._v])

    def corners(self, t):
        """(N, 2) corner positions at time ``t`` (or (len(t), N, 2) for an array)."""
        return self.scene.vertices(t)

    def visible(self, t):
        """(N,) (or (len(t), N)) bool: in the image by >= 1 px and not under a later polygon."""
        s = self.scene
        xy = self.corners(t)
        x, y = xy[..., 0], xy[..., 1]
        vis = (x >= 1) & (x <= s.width - 2) & (y >= 1) & (y <= s.height - 2)
        tt = np.asarray(t, float)
        scalar = tt.ndim == 0
        ts = np.atleast_1d(tt)
        x2, y2, vis2 = np.atleast_2d(x), np.atleast_2d(y), np.atleast_2d(vis).copy()
        for i, ti in enumerate(ts):
            polys = s.polygons(float(ti))
            for k in range(1, len(polys)):
                earlier = self.corner_polygon < k
                vis2[i, earlier] &= ~_inside(x2[i, earlier], y2[i, earlier], polys[k])
        return vis2[0] if scalar else vis2

    def corner_tracks(self, rate_hz: float = 1000.0) -> np.ndarray:
        """Structured array (t, id, x, y, visible), one row per corner per sample."""
        ts = self._times(rate_hz)
        xy, vis = self.corners(ts), self.visible(ts)
        n = xy.shape[1]
        out = np.empty(len(ts) * n, [("t", "f8"), ("id", "i4"), ("x", "f8"), ("y", "f8"), ("visible", "?")])
        out["t"] = np.repeat(ts, n)
        out["id"] = np.tile(np.arange(n), len(ts))
        out["x"], out["y"], out["visible"] = xy[..., 0].ravel(), xy[..., 1].ravel(), vis.ravel()
        return out

    def arrays(self, rate_hz: float = 1000.0) -> dict:
        ts = self._times(rate_hz)
        return {"t": ts, "corners": self.corners(ts), "visible": self.visible(ts),
                "corner_polygon": self.corner_polygon, "angle": self.angle}

    def nearest_corner(self, events, batch: int = 20000, visibility_step_us: int = 1000):
        """Per event: (distance px, corner id) to the nearest visible corner at the event's time.
        Visibility is evaluated on a ``visibility_step_us`` grid (occlusion changes slowly)."""
        t = events["t"].astype(np.float64) * 1e-6
        ex, ey = events["x"].astype(np.float64), events["y"].astype(np.float64)
        dist = np.full(len(t), np.inf)
        ids = np.full(len(t), -1, np.int32)
        if not len(t):
            return dist, ids
        step = visibility_step_us * 1e-6
        grid = np.arange(np.floor(t.min() / step), np.floor(t.max() / step) + 1) * step
        vis_grid = self.visible(grid)
        gi = np.clip(np.floor(t / step).astype(np.int64) - int(np.floor(t.min() / step)), 0, len(grid) - 1)
        for a in range(0, len(t), batch):
            b = min(len(t), a + batch)
            xy = self.corners(t[a:b])                                  # (B, N, 2)
            d = np.hypot(xy[..., 0] - ex[a:b, None], xy[..., 1] - ey[a:b, None])
            d[~vis_grid[gi[a:b]]] = np.inf
            j = np.argmin(d, axis=1)
            dj = d[np.arange(b - a), j]
            dist[a:b] = dj
            ids[a:b] = np.where(np.isfinite(dj), j, -1)
        return dist, ids

    def edge_flow(self, events, max_dist: float | None = None):
        """Per event: ``(flow (M, 2), unit edge normal (M, 2), distance (M,))`` of the nearest visible polygon
        edge within ``max_dist`` px (default ``EDGE_MAX_DIST``) of the pixel centre at the event's time;
        flow is the edge's polygon's rigid motion ``c' + theta' J (q - c)`` at the edge point ``q`` nearest
        to the pixel centre (NaN where no edge is near)."""
        s = self.scene
        n = len(events)
        flow, normal, dist = np.empty((n, 2)), np.empty((n, 2)), np.empty(n)
        if n:
            t = events["t"].astype(np.float64) * 1e-6
            if np.any(t[1:] < t[:-1]):
                raise ValueError("edge_flow needs time-ordered events")
            md = float(self.EDGE_MAX_DIST if max_dist is None else max_dist)
            bucket = 1e-3
            reach = md + 1.0 + 0.5 * bucket * max(s.max_speed(float(a)) for a in np.linspace(t[0], t[-1], 9))
            _edge_truth(t, events["x"].astype(np.float64), events["y"].astype(np.float64), s._posearr, s._vx, s._vy,
                        s._starts, md, bucket, reach, flow, normal, dist)
        return flow, normal, dist

    def event_flow(self, events) -> np.ndarray:
        """(M, 2) float32 true flow per event (NaN away from edges), see ``edge_flow``."""
        return self.edge_flow(events)[0].astype(np.float32)

    def flow_per_event(self, events) -> dict:
        """{"flow", "normal_flow", "lifetime", "edge_dist"} per event (see ``PER_EVENT``)."""
        flow, normal, dist = self.edge_flow(events)
        vn, life = normal_flow_and_lifetime(flow, normal)
        return {"flow": flow.astype(np.float32), "normal_flow": vn, "lifetime": life,
                "edge_dist": dist.astype(np.float32)}

    def per_event(self, events) -> dict:
        d, i = self.nearest_corner(events)
        return {"corner_dist": d.astype(np.float32), "corner_id": i, **self.flow_per_event(events)}


def _random_shapes(rng, width, height, n, speed, rotation, motion):
    size = min(width, height)
    shapes = []
    for _ in range(n):
        radius = rng.uniform(0.07, 0.13) * size
        v = _shape_library(rng, radius)
        margin = radius + 2
        c0 = np.array([rng.uniform(margin, width - 1 - margin), rng.uniform(margin, height - 1 - margin)])
        freq = rng.uniform(0.3, 0.8, 2)
        amp = np.zeros(2)
        if motion in ("translation", "mixed"):
            # peak speed per axis ~ speed / sqrt(2); amplitude limited to keep the shape mostly in view
            amp = np.minimum(speed / np.sqrt(2) / (_TWO_PI * freq), 0.3 * np.array([width, height]))
        omega = rot_amp = 0.0
        if motion in ("rotation", "mixed"):
            omega = rng.choice([-1, 1]) * rotation * rng.uniform(0.5, 1.0)
            rot_amp = 0.3 * rotation / (_TWO_PI * 0.5)
        shapes.append(dict(vertices=v, value=float(rng.uniform(0.05, 0.35)), c0=c0, amp=amp, freq=freq,
                           phase=rng.uniform(0, _TWO_PI, 2), theta0=float(rng.uniform(0, _TWO_PI)),
                           omega=float(omega), rot_amp=float(rot_amp), rot_freq=0.5))
    return shapes


def _shapes_factory(motion, name):
    def make(width=240, height=180, duration=2.0, seed=0, n_shapes=6, speed=80.0, rotation=1.0,
             background=0.8):
        """``n_shapes`` random polygons (triangles, rectangles, pentagons, hexagons, stars, L shapes),
        ``speed``: peak translation speed (px/s), ``rotation``: rotation rate (rad/s)."""
        rng = np.random.default_rng(seed)
        shapes = _random_shapes(rng, width, height, int(n_shapes), float(speed), float(rotation), motion)
        return PolygonScene(shapes, width, height, duration, seed, background, name=name,
                            params={"n_shapes": int(n_shapes), "speed": float(speed), "rotation": float(rotation),
                                    "motion": motion})
    return make


register("shapes", "random polygons translating and rotating on a plain background; exact corners")(
    _shapes_factory("mixed", "shapes"))
register("shapes_translation", "random polygons translating (no rotation); exact corners")(
    _shapes_factory("translation", "shapes_translation"))
register("shapes_rotation", "random polygons rotating in place; exact corners")(
    _shapes_factory("rotation", "shapes_rotation"))


@register("square", "one dark square translating and rotating slowly; four exact corners")
def square(width=240, height=180, duration=2.0, seed=0, side=None, speed=60.0, rotation=0.5, background=0.8,
           value=0.2):
    """One square of side ``side`` px (default 0.3 x the smaller image side) whose centre moves on an
    ellipse of peak speed ``speed`` px/s while it turns at ``rotation`` rad/s."""
    side = float(side or 0.3 * min(width, height))
    h = side / 2
    amp = np.array([0.2 * width, 0.15 * height])
    freq = np.full(2, speed / (_TWO_PI * float(np.hypot(*amp)))) if speed else np.zeros(2)
    shape = dict(vertices=np.array([[-h, -h], [h, -h], [h, h], [-h, h]]), value=value,
                 c0=np.array([(width - 1) / 2, (height - 1) / 2]), amp=amp, freq=freq,
                 phase=np.array([0.0, np.pi / 2]), theta0=0.1, omega=rotation)
    return PolygonScene([shape], width, height, duration, seed, background, name="square",
                        params={"side": side, "speed": float(speed), "rotation": float(rotation), "value": value})


@register("bars", "bars translating at constant, known velocities (normal to their long sides); exact flow")
def bars(width=240, height=180, duration=1.0, seed=0, n_bars=4, speed=150.0, speed_spread=0.5, length=None,
         thickness=None, oblique=0.0, background=0.8):
    """``n_bars`` bars (rectangles ``length`` x ``thickness`` px; default 0.45 and 0.06 x the smaller image
    side) at random orientations, each translating at a constant velocity of ``speed * U(1 - speed_spread,
    1 + speed_spread)`` px/s, at ``oblique`` degrees from the normal of its long sides (0: the long edges'
    normal flow is the full flow). Each bar crosses the image centre region at mid-time, so it stays in view."""
    rng = np.random.default_rng(seed)
    size = min(width, height)
    length = float(length or 0.45 * size)
    thickness = float(thickness or 0.06 * size)
    shapes = []
    for _ in range(int(n_bars)):
        theta = float(rng.uniform(0, np.pi))                      # long axis direction
        sp = float(speed) * float(rng.uniform(1 - speed_spread, 1 + speed_spread))
        sign = 1.0 if rng.uniform() < 0.5 else -1.0
        a = theta + sign * np.pi / 2 + np.radians(float(oblique))  # motion direction
        v = sp * np.array([np.cos(a), np.sin(a)])
        mid = np.array([rng.uniform(0.3, 0.7) * (width - 1), rng.uniform(0.3, 0.7) * (height - 1)])
        h, r = length / 2, thickness / 2
        verts = np.array([[-h, -r], [h, -r], [h, r], [-h, r]])
        shapes.append(dict(vertices=verts, value=float(rng.uniform(0.05, 0.35)), c0=mid - v * duration / 2,
                           velocity=v, theta0=theta))
    return PolygonScene(shapes, width, height, duration, seed, background, name="bars",
                        params={"n_bars": int(n_bars), "speed": float(speed), "speed_spread": float(speed_spread),
                                "length": length, "thickness": thickness, "oblique": float(oblique)})


@register("pinwheel", "disk of dark and light sectors turning about the image centre (optical axis); exact flow")
def pinwheel(width=240, height=180, duration=1.0, seed=0, n_sectors=8, omega=2.0, radius=None, background=0.8,
             value=0.2):
    """A disk of ``radius`` px (default 0.42 x the smaller side) centred in the image, cut into ``n_sectors``
    equal sectors, every other one dark (``value``), turning at ``omega`` rad/s (positive: from +x towards
    +y): the radial edges move along their normal at ``omega r`` px/s (normal flow = full flow, lifetime
    ``1 / (omega r)``). ``seed`` sets the starting angle."""
    rng = np.random.default_rng(seed)
    radius = float(radius or 0.42 * min(width, height))
    n_sectors = max(2, int(n_sectors)) // 2 * 2
    centre = np.array([(width - 1) / 2, (height - 1) / 2])
    n_arc = max(4, int(math.ceil(math.pi / math.acos(1 - 0.01 / radius) / n_sectors * 2)))
    theta0 = float(rng.uniform(0, 2 * np.pi))
    shapes = []
    for k in range(0, n_sectors, 2):
        a = 2 * np.pi * (k + np.linspace(0.0, 1.0, n_arc + 1)) / n_sectors
        verts = np.vstack([[0.0, 0.0], np.stack([radius * np.cos(a), radius * np.sin(a)], 1)])
        shapes.append(dict(vertices=verts, value=float(value), c0=centre, theta0=theta0, omega=float(omega)))
    return PolygonScene(shapes, width, height, duration, seed, background, name="pinwheel",
                        params={"n_sectors": n_sectors, "omega": float(omega), "radius": radius, "value": float(value)})
