"""Slot-car tracks: a closed centre line seen from above by the camera ("eye of god").

A track is a closed path in sensor pixels, sampled every ``DS_PX`` (0.25 px) of arc length, with its
signed curvature (1/px, positive turning left in image coordinates, y down) and a scale (``cm_per_px``).
Two ways to make one:

- ``generate_track(seed, turns=15, length_cm=805, length_px=900)``: a table-top circuit folded to fit the
  sensor, a frame along its borders with hairpin loops, made of straights and constant-radius arcs like
  real track pieces, scaled so that the centre line is ``length_px`` pixels long, with the arcs' radii and
  the gaps between neighbouring parts of the track checked. ``default_track()`` is
  ``generate_track(DEFAULT_SEED)`` (kept in ``data/default_track.json``): 15 turns over 805 cm spanning
  900 px of a DAVIS240 (0.894 cm per pixel), as the reference thesis' track;
- ``Track.from_points(points, cm_per_px)``: a vertex list along the centre line (px; as a track is
  clicked in jAER's track editor), joined by a periodic cubic spline (chord-length parameter); or
  ``Track.from_corners(corners, radii, cm_per_px)``: a polygon whose corners are rounded by arcs.

``Track.save(path)`` / ``Track.load(path)`` keep the vertex list as JSON.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass

import numba
import numpy as np

DS_PX = 0.25                 # arc-length spacing of the samples (px)
DEFAULT_SEED = 0             # generate_track(DEFAULT_SEED) is the default track (kept in data/default_track.json)
SENSOR = (240, 180)          # DAVIS240


@dataclass(frozen=True)
class TrackLook:
    """Intensities (linear, (0, 1]) of the top-down view and the band's width."""
    table: float = 0.55      # the table around the track
    road: float = 0.22       # the track's plastic
    slot: float = 0.12       # the slot line along the centre
    car: float = 0.85        # the car's body
    road_width_cm: float = 9.0
    slot_width_cm: float = 0.8


class Track:
    """A closed slot-car track (see the module docstring). ``xy`` (M, 2) px at ``s = i * DS_PX``,
    ``kappa`` (M,) signed curvature (1/px), ``cm_per_px``; ``source`` is the JSON-able description it
    was made from."""

    def __init__(self, xy, kappa, cm_per_px: float, source: dict, name: str = "track"):
        self.xy = np.ascontiguousarray(xy, np.float64)
        self.kappa = np.ascontiguousarray(kappa, np.float64)
        if self.xy.ndim != 2 or self.xy.shape[1] != 2 or len(self.kappa) != len(self.xy) or len(self.xy) < 16:
            raise ValueError("a track needs (M, 2) samples and M curvatures, M >= 16")
        if not cm_per_px > 0:
            raise ValueError("cm_per_px must be positive")
        self.cm_per_px = float(cm_per_px)
        self.source = source
        self.name = name
        d = np.diff(self.xy, axis=0, append=self.xy[:1])
        self.heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        self.n = len(self.xy)

    # -- sizes -----------------------------------------------------------------------------------------
    @property
    def length_px(self) -> float:
        return self.n * DS_PX

    @property
    def length_cm(self) -> float:
        return self.length_px * self.cm_per_px

    @property
    def length_m(self) -> float:
        return self.length_cm * 1e-2

    @property
    def m_per_px(self) -> float:
        return self.cm_per_px * 1e-2

    def bbox(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) of the centre line (px)."""
        return (*self.xy.min(0), *self.xy.max(0))

    # -- geometry --------------------------------------------------------------------------------------
    def index(self, s_px) -> np.ndarray:
        """Sample index at arc length ``s_px`` (wrapped)."""
        return np.floor(np.asarray(s_px, np.float64) / DS_PX).astype(np.int64) % self.n

    def at(self, s_px: float) -> tuple[float, float, float]:
        """(x, y, heading) of the centre line at arc length ``s_px`` (wrapped; linear between samples)."""
        u = (float(s_px) / DS_PX) % self.n
        i = int(u)
        f = u - i
        j = i + 1 if i + 1 < self.n else 0
        x = self.xy[i, 0] + f * (self.xy[j, 0] - self.xy[i, 0])
        y = self.xy[i, 1] + f * (self.xy[j, 1] - self.xy[i, 1])
        h = self.heading[i] + f * (self.heading[j] - self.heading[i] if j else 0.0)
        return x, y, h

    def curvature_at(self, s_px, smooth_px: float = 0.0) -> np.ndarray:
        """Signed curvature (1/px) at ``s_px``; with ``smooth_px`` averaged over that much track centred
        there (what a car of that wheelbase feels)."""
        k = self.kappa if smooth_px <= 0 else self.smoothed_kappa(smooth_px)
        return k[self.index(s_px)]

    def smoothed_kappa(self, window_px: float) -> np.ndarray:
        """Curvature averaged over a centred window of ``window_px`` (periodic)."""
        key = round(float(window_px), 6)
        cache = self.__dict__.setdefault("_smooth", {})
        if key not in cache:
            w = max(1, int(round(window_px / DS_PX)))
            c = np.concatenate([self.kappa[-w:], self.kappa, self.kappa[:w]])
            cs = np.cumsum(np.concatenate([[0.0], c]))
            h = w // 2
            idx = np.arange(self.n) + w
            cache[key] = (cs[idx + (w - h)] - cs[idx - h]) / w
        return cache[key]

    def turns(self, min_deg: float = 15.0, straight_radius_cm: float = 150.0) -> int:
        """Number of turns: maximal runs of one sign of curvature tighter than ``straight_radius_cm``
        that turn by at least ``min_deg`` (a straight, or a change of direction, separates two turns)."""
        kmin = self.cm_per_px / straight_radius_cm
        k = np.where(np.abs(self.kappa) > kmin, np.sign(self.kappa), 0.0)
        if np.all(k == k[0]):
            return 1 if k[0] != 0 else 0
        start = int(np.flatnonzero(k != k[0])[0])         # begin the scan where a run begins
        k = np.roll(k, -start)
        kap = np.roll(self.kappa, -start)
        n, i = 0, 0
        while i < self.n:
            j = i
            while j < self.n and k[j] == k[i]:
                j += 1
            if k[i] != 0 and abs(np.degrees(kap[i:j].sum() * DS_PX)) >= min_deg:
                n += 1
            i = j
        return n

    def min_radius_cm(self) -> float:
        return float(1.0 / max(np.abs(self.kappa).max(), 1e-12) * self.cm_per_px)

    def vertex_lut(self, width: int, height: int, spacing_px: float = 1.0, radius_px: float = 7.0):
        """(lut, vertices): ``vertices`` (V, 2) px every ``spacing_px`` along the centre line and ``lut``
        int32 (height, width), the nearest vertex of each pixel within ``radius_px`` of the line (-1
        elsewhere). The classical tracker's track model."""
        step = max(1, int(round(spacing_px / DS_PX)))
        verts = np.ascontiguousarray(self.xy[::step])
        lut = np.full((height, width), -1, np.int32)
        best = np.full((height, width), np.inf)
        _nearest_vertex(verts, float(radius_px), lut, best)
        return lut, verts

    # -- construction ----------------------------------------------------------------------------------
    @classmethod
    def from_points(cls, points, cm_per_px: float, name: str = "track") -> "Track":
        """A periodic cubic spline through ``points`` ((N, 2) px along the centre line, N >= 4, not
        repeating the first point at the end). The start line is at the first point."""
        p = np.asarray(points, np.float64)
        if p.ndim != 2 or p.shape[1] != 2 or len(p) < 4:
            raise ValueError("a track needs at least 4 vertices as an (N, 2) array of pixel coordinates")
        if np.allclose(p[0], p[-1]):
            p = p[:-1]
        if not np.all(np.isfinite(p)):
            raise ValueError("track vertices must be finite")
        xy, kappa = _spline_track(p)
        return cls(xy, kappa, cm_per_px, {"points": p.tolist(), "cm_per_px": float(cm_per_px)}, name)

    @classmethod
    def from_corners(cls, corners, radii, cm_per_px: float, name: str = "track") -> "Track":
        """A polygon (``corners`` (N, 2) px) whose every corner is rounded by an arc of ``radii`` (px,
        scalar or (N,)); the arcs' tangent points must fit on the edges. The start line is a quarter of
        the way along the longest straight."""
        c = np.asarray(corners, np.float64)
        r = np.broadcast_to(np.asarray(radii, np.float64), (len(c),)).copy()
        xy, kappa = _filleted_polygon(c, r)
        start = _straight_start(kappa)
        xy, kappa = np.roll(xy, -start, 0), np.roll(kappa, -start)
        return cls(xy, kappa, cm_per_px, {"corners": c.tolist(), "radii": r.tolist(),
                                          "cm_per_px": float(cm_per_px)}, name)

    @classmethod
    def from_dict(cls, d: dict, name: str = "track") -> "Track":
        if "corners" in d:
            return cls.from_corners(d["corners"], d["radii"], d["cm_per_px"], name=d.get("name", name))
        if "points" in d:
            return cls.from_points(d["points"], d["cm_per_px"], name=d.get("name", name))
        raise ValueError("a track description needs 'points' or 'corners' + 'radii', and 'cm_per_px'")

    def to_dict(self) -> dict:
        return {"name": self.name, **self.source}

    def save(self, path) -> None:
        """The vertex list as JSON, written atomically."""
        from encoders import _atomic
        with _atomic.atomic_output(path) as tmp, open(tmp, "w") as f:
            json.dump(self.to_dict(), f, indent=1)

    @classmethod
    def load(cls, path) -> "Track":
        with open(path) as f:
            try:
                d = json.load(f)
            except json.JSONDecodeError as e:
                raise ValueError(f"{path}: not a JSON track description ({e})") from None
        return cls.from_dict(d)

    def describe(self) -> dict:
        x0, y0, x1, y1 = self.bbox()
        return {"name": self.name, "length_cm": round(self.length_cm, 1), "length_px": round(self.length_px, 1),
                "cm_per_px": round(self.cm_per_px, 4), "turns": self.turns(),
                "min_radius_cm": round(self.min_radius_cm(), 1),
                "bbox_px": [round(float(v), 1) for v in (x0, y0, x1, y1)]}

    def __repr__(self):
        d = self.describe()
        return f"<Track {d['name']}: {d['length_cm']} cm, {d['turns']} turns, {d['length_px']} px>"


# -- geometry helpers --------------------------------------------------------------------------------------
@numba.njit(cache=True)
def _nearest_vertex(verts, radius, lut, best):
    h, w = lut.shape
    r2 = radius * radius
    for i in range(verts.shape[0]):
        vx, vy = verts[i, 0], verts[i, 1]
        for y in range(max(0, int(math.floor(vy - radius))), min(h, int(math.ceil(vy + radius)) + 1)):
            for x in range(max(0, int(math.floor(vx - radius))), min(w, int(math.ceil(vx + radius)) + 1)):
                d = (x - vx) ** 2 + (y - vy) ** 2
                if d <= r2 and d < best[y, x]:
                    best[y, x] = d
                    lut[y, x] = i


def _filleted_polygon(c, r):
    """Dense samples and curvature of a closed polygon with corners rounded by arcs of radius ``r``."""
    n = len(c)
    if n < 3:
        raise ValueError("a polygon track needs at least 3 corners")
    pts, kap = [], []
    tangent_in = []          # (entry point, exit point, centre, radius, signed turn) per corner
    for i in range(n):
        a, b, d = c[i - 1], c[i], c[(i + 1) % n]
        u = (b - a) / np.linalg.norm(b - a)
        v = (d - b) / np.linalg.norm(d - b)
        turn = math.atan2(u[0] * v[1] - u[1] * v[0], float(u @ v))     # signed heading change
        if abs(turn) < 1e-6:
            tangent_in.append((b, b, None, 0.0, 0.0))
            continue
        t = r[i] * math.tan(abs(turn) / 2)
        p_in, p_out = b - u * t, b + v * t
        normal = np.array([-u[1], u[0]]) * math.copysign(1.0, turn)
        tangent_in.append((p_in, p_out, p_in + normal * r[i], r[i], turn))
    for i in range(n):
        p_in, p_out, centre, rad, turn = tangent_in[i]
        nxt_in = tangent_in[(i + 1) % n][0]
        edge = np.linalg.norm(c[(i + 1) % n] - c[i])
        used = np.linalg.norm(c[i] - p_out) + np.linalg.norm(c[(i + 1) % n] - nxt_in)
        if used > edge + 1e-9:
            raise ValueError(f"corner radii too large for the edge from corner {i} to {(i + 1) % n}")
        if centre is not None:          # the arc, then the straight to the next corner's entry
            a0 = math.atan2(p_in[1] - centre[1], p_in[0] - centre[0])
            m = max(2, int(math.ceil(abs(turn) * rad / DS_PX * 4)))
            ang = a0 + np.linspace(0.0, turn, m, endpoint=False)
            pts.append(centre + rad * np.stack([np.cos(ang), np.sin(ang)], 1))
            kap.append(np.full(m, math.copysign(1.0 / rad, turn)))
        seg = nxt_in - p_out
        m = max(1, int(math.ceil(np.linalg.norm(seg) / DS_PX * 4)))
        f = np.linspace(0.0, 1.0, m, endpoint=False)[:, None]
        pts.append(p_out + f * seg)
        kap.append(np.zeros(m))
    return _resample(np.concatenate(pts), np.concatenate(kap))


def _straight_start(kappa) -> int:
    """Index a quarter of the way along the longest run of zero curvature (0 if there is none)."""
    z = np.abs(kappa) < 1e-12
    if not z.any() or z.all():
        return 0
    first = int(np.flatnonzero(~z)[0])
    zz = np.roll(z, -first)                 # start the scan on a curve
    best, best_at, i, n = 0, 0, 0, len(zz)
    while i < n:
        if zz[i]:
            j = i
            while j < n and zz[j]:
                j += 1
            if j - i > best:
                best, best_at = j - i, i
            i = j
        else:
            i += 1
    return (first + best_at + best // 4) % n


def _resample(p, k):
    """Resample a dense closed polyline (with per-point curvature) every DS_PX of arc length."""
    d = np.linalg.norm(np.diff(p, axis=0, append=p[:1]), axis=1)
    s = np.concatenate([[0.0], np.cumsum(d)])
    total = s[-1]
    m = int(round(total / DS_PX))
    su = np.arange(m) * (total / m)
    pc = np.concatenate([p, p[:1]])
    x = np.interp(su, s, pc[:, 0])
    y = np.interp(su, s, pc[:, 1])
    idx = np.clip(np.searchsorted(s, su, side="right") - 1, 0, len(k) - 1)
    return np.stack([x, y], 1), k[idx]


def _spline_track(p):
    """Periodic cubic spline through p (chord-length parameter), sampled every DS_PX, with curvature."""
    n = len(p)
    h = np.linalg.norm(np.roll(p, -1, 0) - p, axis=1)
    if np.any(h <= 1e-9):
        raise ValueError("track vertices must not repeat")
    # second derivatives M of a periodic cubic spline: h[i-1] M[i-1] + 2 (h[i-1] + h[i]) M[i] + h[i] M[i+1]
    # = 6 ((p[i+1] - p[i]) / h[i] - (p[i] - p[i-1]) / h[i-1])
    a = np.zeros((n, n))
    hm = np.roll(h, 1)
    for i in range(n):
        a[i, (i - 1) % n] += hm[i]
        a[i, i] += 2 * (hm[i] + h[i])
        a[i, (i + 1) % n] += h[i]
    slope = (np.roll(p, -1, 0) - p) / h[:, None]
    rhs = 6 * (slope - np.roll(slope, 1, 0))
    mm = np.linalg.solve(a, rhs)
    pts, kap = [], []
    for i in range(n):
        j = (i + 1) % n
        m = max(4, int(math.ceil(h[i] / DS_PX * 4)))
        u = np.linspace(0.0, h[i], m, endpoint=False)[:, None]
        hi = h[i]
        A, B = (hi - u) / hi, u / hi
        pos = A * p[i] + B * p[j] + ((A ** 3 - A) * mm[i] + (B ** 3 - B) * mm[j]) * hi * hi / 6
        d1 = (p[j] - p[i]) / hi + ((1 - 3 * A ** 2) * mm[i] + (3 * B ** 2 - 1) * mm[j]) * hi / 6
        d2 = A * mm[i] + B * mm[j]
        cross = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
        pts.append(pos)
        kap.append(cross / np.maximum(np.linalg.norm(d1, axis=1) ** 3, 1e-12))
    return _resample(np.concatenate(pts), np.concatenate(kap))


# -- the generator ---------------------------------------------------------------------------------------
def generate_track(seed: int = DEFAULT_SEED, turns: int = 15, length_cm: float = 805.0, length_px: float = 900.0,
                   width: int = SENSOR[0], height: int = SENSOR[1], margin_px: float = 8.0,
                   min_radius_cm: float = 10.0, max_radius_cm: float = 30.0, min_gap_cm: float = 14.0,
                   max_tries: int = 2000) -> Track:
    """A random closed track of ``turns`` turns whose centre line is ``length_px`` long on a
    ``width`` x ``height`` sensor (see the module docstring).

    The layout is that of a table-top slot-car circuit folded to fit: a frame along the sensor's
    borders (four corners, some cut into two 45-degree turns) with hairpin loops hanging from its top
    or rising from its bottom straight; a narrow loop's U-turn is one 180-degree arc (3 turns per loop),
    a wide one two 90-degree arcs and a straight (4 turns). Positions, widths, depths, radii and the
    frame are random; the loops' depths are then scaled so that the path is ``length_px`` long. A track
    is kept when it fits within ``margin_px`` of the border, every arc's radius lies in
    [``min_radius_cm``, ``max_radius_cm``], parts of the track that are not neighbours along it stay
    ``min_gap_cm`` apart and ``Track.turns()`` counts ``turns``. Deterministic for a ``seed``; ValueError
    when no track is found in ``max_tries`` attempts."""
    if turns < 4:
        raise ValueError("a track needs at least 4 turns")
    rng = np.random.default_rng(seed)
    cm_per_px = length_cm / length_px
    r_lo, r_hi = min_radius_cm / cm_per_px, max_radius_cm / cm_per_px
    gap = min_gap_cm / cm_per_px
    combos = [(a, b, c) for a in range(8) for b in range(6) for c in range(5)
              if 4 + 3 * a + 4 * b + c == turns and a + b >= 1]
    if not combos:
        raise ValueError(f"no frame-and-hairpins layout has {turns} turns")
    for _ in range(max_tries):
        a, b, c = combos[int(rng.integers(len(combos)))]
        plan = _plan(rng, a, b, c, width, height, margin_px, r_lo, r_hi, gap)
        if plan is None:
            continue
        track = _scale_depths(plan, length_px, cm_per_px, gap, f"generated(seed={seed}, turns={turns})")
        if track is None:
            continue
        x0, y0, x1, y1 = track.bbox()
        if x0 < margin_px or y0 < margin_px or x1 > width - 1 - margin_px or y1 > height - 1 - margin_px:
            continue
        if track.turns() != turns or not _separated(track, gap):
            continue
        return track
    raise ValueError(f"no track with {turns} turns over {length_cm} cm fits {width}x{height} px "
                     f"(seed {seed}, {max_tries} tries)")


def _plan(rng, n_u, n_w, n_cut, width, height, margin, r_lo, r_hi, gap):
    """A random frame with hairpin loops: (function depth_scale -> (corners, radii), max depth scale)."""
    fw = rng.uniform(0.75, 1.0) * (width - 1 - 2 * margin)       # the frame's size and place
    fh = rng.uniform(0.75, 1.0) * (height - 1 - 2 * margin)
    x0 = margin + rng.uniform(0, width - 1 - 2 * margin - fw)
    y0 = margin + rng.uniform(0, height - 1 - 2 * margin - fh)
    x1, y1 = x0 + fw, y0 + fh
    kinds = ["u"] * n_u + ["w"] * n_w
    rng.shuffle(kinds)
    loops = []
    for k in kinds:
        r_top = rng.uniform(r_lo, min(r_hi, 1.4 * r_lo))
        if k == "u":
            r = rng.uniform(r_lo, min(r_hi, 1.5 * r_lo))
            loops.append({"kind": k, "w": 2 * r, "r_bottom": r, "r_top": r_top})
        else:
            w = rng.uniform(2 * r_lo + 0.3 * gap, 2 * r_lo + 1.5 * gap)
            loops.append({"kind": k, "w": w, "r_bottom": rng.uniform(r_lo, 0.45 * w), "r_top": r_top})
    r_frame = [rng.uniform(r_lo, min(r_hi, 2.0 * r_lo)) for _ in range(4)]
    # loops left to right along the frame, each on its top or bottom side; a loop's leg and its
    # neighbour's (or the frame's corner) need room for both fillets and the gap
    spacing = [max(gap, r_frame[0] + loops[0]["r_top"])]
    spacing += [max(gap, loops[i]["r_top"] + loops[i + 1]["r_top"]) for i in range(len(loops) - 1)]
    spacing += [max(gap, r_frame[1] + loops[-1]["r_top"])]
    slack = fw - sum(lp["w"] for lp in loops) - sum(spacing)
    if slack < 0:
        return None
    extra = rng.dirichlet(np.ones(len(spacing))) * slack
    x = x0
    for i, lp in enumerate(loops):
        x += spacing[i] + extra[i]
        lp["xl"], lp["xr"] = x, x + lp["w"]
        lp["side"] = "top" if rng.random() < 0.6 else "bottom"
        lp["depth"] = rng.uniform(0.55, 1.0)
        lp["skew"] = rng.uniform(-0.2, 0.2) * lp["w"]
        x += lp["w"]
    cut_corners = set(rng.choice(4, size=n_cut, replace=False).tolist()) if n_cut else set()
    cut_len = [rng.uniform(1.2 * r_lo, 2.2 * r_lo) for _ in range(4)]
    max_depth = (y1 - y0) - gap - r_lo

    def build(scale):
        pts, rad = [], []

        def corner(p, r, k):        # frame corner k, possibly cut into two 45-degree turns
            if k in cut_corners:
                p = np.asarray(p, float)
                prev_pt, next_pt = frame[(k - 1) % 4], frame[(k + 1) % 4]
                u = (p - prev_pt) / np.linalg.norm(p - prev_pt)
                v = (next_pt - p) / np.linalg.norm(next_pt - p)
                pts.extend([p - u * cut_len[k], p + v * cut_len[k]])
                rad.extend([r, r])
            else:
                pts.append(np.asarray(p, float))
                rad.append(r)

        frame = [np.array([x0, y1]), np.array([x1, y1]), np.array([x1, y0]), np.array([x0, y0])]
        corner(frame[0], r_frame[0], 0)
        for lp in loops:                                   # bottom side, eastwards
            if lp["side"] == "bottom":
                d = lp["depth"] * scale
                pts += [np.array([lp["xl"], y1]), np.array([lp["xl"] + lp["skew"], y1 - d]),
                        np.array([lp["xr"] + lp["skew"], y1 - d]), np.array([lp["xr"], y1])]
                rad += [lp["r_top"], lp["r_bottom"], lp["r_bottom"], lp["r_top"]]
        corner(frame[1], r_frame[1], 1)
        corner(frame[2], r_frame[2], 2)
        for lp in reversed(loops):                         # top side, westwards
            if lp["side"] == "top":
                d = lp["depth"] * scale
                pts += [np.array([lp["xr"], y0]), np.array([lp["xr"] + lp["skew"], y0 + d]),
                        np.array([lp["xl"] + lp["skew"], y0 + d]), np.array([lp["xl"], y0])]
                rad += [lp["r_top"], lp["r_bottom"], lp["r_bottom"], lp["r_top"]]
        corner(frame[3], r_frame[3], 3)
        return np.array(pts), np.array(rad)

    return build, max_depth


def _scale_depths(plan, length_px, cm_per_px, gap, name):
    """Scale the loops' depths so that the track is ``length_px`` long (its length is affine in them)."""
    build, max_depth = plan
    try:
        la = Track.from_corners(*build(0.5 * max_depth), cm_per_px).length_px
        lb = Track.from_corners(*build(max_depth), cm_per_px).length_px
    except ValueError:
        return None
    if lb < length_px or lb - la < 1e-6:
        return None
    scale = 0.5 * max_depth + (length_px - la) / (lb - la) * 0.5 * max_depth
    if not (2 * gap < scale <= max_depth):
        return None
    try:
        corners, radii = build(scale)
        track = Track.from_corners(corners, radii, cm_per_px, name=name)
    except ValueError:
        return None
    return Track.from_corners(corners, radii, (length_px * cm_per_px) / track.length_px, name=name)


def _separated(track: Track, gap_px: float) -> bool:
    """Parts of the centre line more than 3 gaps apart along the track are at least ``gap_px`` apart."""
    step = max(1, int(round(1.0 / DS_PX)))
    p = track.xy[::step]
    s = np.arange(len(p)) * step * DS_PX
    d2 = ((p[:, None, :] - p[None, :, :]) ** 2).sum(-1)
    ds = np.abs(s[:, None] - s[None, :])
    ds = np.minimum(ds, track.length_px - ds)
    far = ds > 3 * gap_px
    return bool(np.all(d2[far] >= gap_px ** 2))


_DEFAULT: Track | None = None
DEFAULT_TRACK_FILE = os.path.join(os.path.dirname(__file__), "data", "default_track.json")


def default_track() -> Track:
    """The default track (15 turns, 805 cm, 900 px on a DAVIS240): ``generate_track(DEFAULT_SEED)``, read
    from ``data/default_track.json`` so that it stays the same whatever numpy's random streams do (a test
    checks that the generator still makes it)."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = Track.load(DEFAULT_TRACK_FILE)
        _DEFAULT.name = "default"
    return _DEFAULT


__all__ = ["Track", "TrackLook", "generate_track", "default_track", "DEFAULT_SEED", "DS_PX"]
