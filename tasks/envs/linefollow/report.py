"""LineFollow episodes summarised (``summary``) and drawn (``plots``)."""
from __future__ import annotations

import os

import numpy as np


def summary(records, env) -> dict:
    """``success`` (per episode: followed the line to the end of the course), ``mean_abs_lateral_error``
    (m, over every step of every episode), and extra figures: per-episode mean / max |error|, the
    fraction of the course covered."""
    errs = [np.abs(r.steps.get("lateral_error", np.zeros(0))) for r in records]
    allerr = np.concatenate(errs) if errs else np.zeros(0)
    return {
        "success": [bool(r.final_info.get("finished")) for r in records],
        "mean_abs_lateral_error": round(float(allerr.mean()), 5) if allerr.size else None,
        "left_lane": int(sum(bool(r.final_info.get("left_lane")) for r in records)),
        "episode_mean_abs_error": [round(float(e.mean()), 5) if e.size else None for e in errs],
        "episode_max_abs_error": [round(float(e.max()), 5) if e.size else None for e in errs],
        "progress": [round(float(r.final_info.get("progress", 0.0)), 4) for r in records],
    }


def plots(records, env, out_dir: str, label: str = "") -> list:
    """PNGs: the lateral error along the line for every episode, and the first episode's line with the
    vehicle's path. Returns the paths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(out_dir, exist_ok=True)
    paths = []
    fig, ax = plt.subplots(figsize=(10, 4))
    for i, r in enumerate(records):
        st = r.steps
        if len(st.get("distance", [])):
            ax.plot(st["distance"], 100 * st["lateral_error"], lw=0.9, alpha=0.8,
                    label=f"seed {r.seed}" + (" (left the lane)" if r.final_info.get("left_lane") else ""))
    u = env.unwrapped
    ax.axhline(100 * u.lane, color="r", ls="--", lw=0.8)
    ax.axhline(-100 * u.lane, color="r", ls="--", lw=0.8, label="lane edge")
    ax.set_xlabel("distance along the line (m)")
    ax.set_ylabel("lateral error (cm, + left of the line)")
    ax.set_title(f"LineFollow-v0 {label}: lateral error of {len(records)} episodes")
    ax.grid(alpha=0.3)
    if len(records) <= 8:
        ax.legend(fontsize=8)
    p = os.path.join(out_dir, "lateral_error.png")
    _save(fig, p)
    plt.close(fig)
    paths.append(p)

    r0 = records[0]
    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    from .world import make_line
    line = make_line(int(r0.final_info["line_seed"]), u.line_params)
    ax.plot(line.xy[:, 0], line.xy[:, 1], color="0.5", lw=3, label="painted line", zorder=1)
    st = r0.steps
    if "distance" in st and len(st["distance"]):
        idx = np.clip((st["distance"] / line.ds).astype(int), 0, len(line.xy) - 1)
        h = line.heading[idx]
        px = line.xy[idx, 0] - np.sin(h) * st["lateral_error"]
        py = line.xy[idx, 1] + np.cos(h) * st["lateral_error"]
        ax.plot(px, py, color="tab:orange", lw=1.2, label=f"vehicle (seed {r0.seed})", zorder=2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"LineFollow-v0 {label}: the line and the path driven")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    p = os.path.join(out_dir, "path.png")
    _save(fig, p)
    plt.close(fig)
    paths.append(p)
    return paths


def _save(fig, path) -> None:
    """The figure as a PNG, written atomically (encoders._atomic)."""
    from encoders import _atomic
    fig.tight_layout()
    with _atomic.atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")


__all__ = ["summary", "plots"]
