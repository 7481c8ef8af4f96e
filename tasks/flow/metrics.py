"""Flow and lifetime measures against per-event truth.

Every measure is over the events that have both an estimate and a defined truth (finite true flow with a
non-zero normal component), unless it says otherwise. ``v`` is the estimate, ``u`` the truth (px/s), each
``(M, 2)``:

- ``aee``: average endpoint error ``mean |v - u|`` (px/s);
- ``aee_1px``: the endpoint error over the time in which the true flow moves one pixel,
  ``mean |v - u| / |u|`` (px per 1-px displacement: a relative error, comparable across speeds);
- ``angular_error_deg``: mean angle between ``v`` and ``u`` in the image plane (degrees, 0..180);
- ``outlier_pct``: share of events with ``EE > 3 px`` and ``EE > 5 % of |u| dt`` where ``EE = |v - u| dt`` is
  the endpoint error over the displacement interval ``dt`` (the MVSEC convention; ``dt = 1/32 s`` here by
  default, the indoor_flying frame interval; a stated parameter);
- ``density_pct``: share of *all* events given a flow;
- lifetime: ``|tau - tau_true|`` over events given a lifetime > 0 with a finite true lifetime; the
  cumulative fractions under 1, 5 and 10 ms (``lifetime_within_*ms_pct``) and the median.
"""
from __future__ import annotations

import numpy as np

from .base import has_flow

OUTLIER_DT_S = 1.0 / 32        # displacement interval of the outlier measure (s)
LIFETIME_LEVELS_S = (1e-3, 5e-3, 10e-3)


def flow_errors(est_vx, est_vy, true_flow) -> dict:
    """Per-event arrays: endpoint error (px/s), relative error, angular error (deg) of estimates against
    ``true_flow`` (M, 2); NaN where either side is missing."""
    u = np.asarray(true_flow, np.float64)
    vx, vy = np.asarray(est_vx, np.float64), np.asarray(est_vy, np.float64)
    ee = np.hypot(vx - u[:, 0], vy - u[:, 1])
    mag = np.hypot(u[:, 0], u[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(mag > 0, ee / mag, np.nan)
        cos = (vx * u[:, 0] + vy * u[:, 1]) / (np.hypot(vx, vy) * mag)
    ang = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return {"ee": ee, "rel": rel, "angle": ang, "mag": mag}


MIN_SPEED = 1.0          # px/s: slower true flow is not scored (direction undefined, relative error unbounded)
MIN_NORMAL_RATIO = 0.1   # the normal flow of an edge sliding along itself (< 10 % of the full speed) is not scored


def truth_mask(flow, normal_flow=None, min_speed: float = MIN_SPEED, min_normal_ratio: float = MIN_NORMAL_RATIO):
    """Events whose truth is scored: finite, at least ``min_speed`` px/s, and (with ``normal_flow``) a normal
    component of at least ``min_normal_ratio`` of the full speed (an edge moving along itself, or a corner,
    has no well-defined normal flow)."""
    u = np.asarray(flow, np.float64)
    mag = np.hypot(u[:, 0], u[:, 1])
    ok = np.isfinite(mag) & (mag >= min_speed)
    if normal_flow is not None:
        n = np.asarray(normal_flow, np.float64)
        nm = np.hypot(n[:, 0], n[:, 1])
        ok &= np.isfinite(nm) & (nm >= min_speed) & (nm >= min_normal_ratio * mag)
    return ok


def flow_scores(flow, true_flow, true_lifetime=None, outlier_dt_s: float = OUTLIER_DT_S, valid=None) -> dict:
    """The measures of the module docstring for ``FLOW_DTYPE`` rows against per-event truth ``true_flow``;
    ``valid``: events whose truth is scored (default: finite and at least ``MIN_SPEED``)."""
    n = len(flow)
    est = has_flow(flow)
    err = flow_errors(flow["vx"], flow["vy"], true_flow)
    if valid is None:
        valid = truth_mask(true_flow)
    valid = est & valid & np.isfinite(err["ee"])
    out = {"events": int(n), "flows": int(est.sum()), "scored": int(valid.sum()),
           "density_pct": 100.0 * est.mean() if n else float("nan")}
    if valid.any():
        ee, mag = err["ee"][valid], err["mag"][valid]
        disp = ee * outlier_dt_s
        out.update(aee=float(ee.mean()), aee_median=float(np.median(ee)), aee_1px=float(err["rel"][valid].mean()),
                   angular_error_deg=float(err["angle"][valid].mean()),
                   angular_error_median_deg=float(np.median(err["angle"][valid])),
                   outlier_pct=float(100.0 * np.mean((disp > 3.0) & (disp > 0.05 * mag * outlier_dt_s))))
    else:
        out.update(aee=float("nan"), aee_median=float("nan"), aee_1px=float("nan"), angular_error_deg=float("nan"),
                   angular_error_median_deg=float("nan"), outlier_pct=float("nan"))
    if true_lifetime is not None:
        out.update(lifetime_scores(flow["lifetime"], true_lifetime))
    return out


def lifetime_scores(lifetime, true_lifetime, levels=LIFETIME_LEVELS_S) -> dict:
    """Cumulative fractions (%) of ``|tau - tau_true|`` under each level, over events with an estimate
    (lifetime > 0) and a finite truth; plus the median error (s) and the count."""
    tau = np.asarray(lifetime, np.float64)
    ref = np.asarray(true_lifetime, np.float64)
    ok = (tau > 0) & np.isfinite(ref) & np.isfinite(tau)
    out = {"lifetime_scored": int(ok.sum())}
    err = np.abs(tau[ok] - ref[ok])
    for lv in levels:
        out[f"lifetime_within_{lv * 1e3:g}ms_pct"] = float(100.0 * np.mean(err < lv)) if ok.any() else float("nan")
    out["lifetime_error_median_ms"] = float(np.median(err) * 1e3) if ok.any() else float("nan")
    return out


def lifetime_cdf(lifetime, true_lifetime, max_ms: float = 20.0, steps: int = 201):
    """(error levels in ms, cumulative fraction) of the lifetime error, for plotting."""
    tau = np.asarray(lifetime, np.float64)
    ref = np.asarray(true_lifetime, np.float64)
    ok = (tau > 0) & np.isfinite(ref)
    err = np.sort(np.abs(tau[ok] - ref[ok]) * 1e3)
    lv = np.linspace(0.0, max_ms, steps)
    frac = np.searchsorted(err, lv, side="right") / max(len(err), 1)
    return lv, frac
