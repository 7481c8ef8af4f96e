"""Slot-car episodes summarised (``summary``), raced against each other (``races``) and drawn (``plots``)."""
from __future__ import annotations

import os

import numpy as np


def _laps(r):
    return list(r.final_info.get("lap_times", []))


def summary(records, env) -> dict:
    """``success`` (per episode: every lap done, no crash), ``mean_lap_s`` (over every lap completed,
    the first from the standing start), and extra figures: laps, crashes, flying laps (2nd on), race
    times (the sum of an episode's laps, episodes that finished)."""
    laps = [t for r in records for t in _laps(r)]
    flying = [t for r in records for t in _laps(r)[1:]]
    races = [float(sum(_laps(r))) if r.final_info.get("finished") else None for r in records]
    return {
        "success": [bool(r.final_info.get("finished")) and not r.final_info.get("crash") for r in records],
        "mean_lap_s": round(float(np.mean(laps)), 4) if laps else None,
        "laps_completed": len(laps),
        "crashes": int(sum(bool(r.final_info.get("crash")) for r in records)),
        "mean_flying_lap_s": round(float(np.mean(flying)), 4) if flying else None,
        "best_lap_s": round(float(np.min(laps)), 4) if laps else None,
        "race_s": [None if t is None else round(t, 4) for t in races],
    }


def races(a_records, b_records) -> dict:
    """Race ``a`` against ``b`` episode by episode (same seeds): ``a`` wins a race when it finished and
    ``b`` crashed or was slower over the same laps. Returns {"races", "a_wins", "win_pct"}."""
    wins = 0
    n = min(len(a_records), len(b_records))
    for ra, rb in zip(a_records, b_records):
        fa, fb = ra.final_info.get("finished"), rb.final_info.get("finished")
        if fa and (not fb or sum(_laps(ra)) < sum(_laps(rb))):
            wins += 1
    return {"races": n, "a_wins": wins, "win_pct": round(100.0 * wins / n, 2) if n else None}


def plots(records, env, out_dir: str, label: str = "") -> list:
    """PNGs: the speed along the track (one line per lap, brake in red), lap times per episode, and the
    track coloured by the first episode's speed. Returns the paths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(out_dir, exist_ok=True)
    u = env.unwrapped
    L = u.track.length_m
    paths = []
    r0 = records[0]
    st = r0.steps
    fig, ax = plt.subplots(figsize=(10, 4.2))
    if len(st.get("progress", [])):
        prog = st["progress"]
        lap = np.floor(prog).astype(int)
        shown = [k for k in np.unique(lap) if np.count_nonzero(lap == k) > 20]
        for k in shown:
            m = lap == k
            ax.plot((prog[m] - k) * L, st["speed"][m], lw=1.2, label=f"lap {k + 1}")
        br = st["brake"].astype(bool)
        ax.scatter(((prog - lap) * L)[br], st["speed"][br], s=4, c="red", label="motor brake", zorder=3)
        ax2 = ax.twinx()
        last = shown[-1] if shown else 0
        m = lap == last
        ax2.plot((prog[m] - last) * L, st["throttle"][m], color="0.6", lw=0.8, label=f"throttle (lap {last + 1})")
        ax2.set_ylim(0, 1.05)
        ax2.set_ylabel("throttle (PWM duty)")
        ax2.legend(loc="lower right", fontsize=8)
    ax.set_xlabel("position along the track (m from the start line)")
    ax.set_ylabel("speed (m/s)")
    ax.set_xlim(0, L)
    ax.set_title(f"SlotCar-v0 {label}: speed profile, episode seed {r0.seed} "
                 f"({'crash' if r0.final_info.get('crash') else 'no crash'})")
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    p = os.path.join(out_dir, "speed_profile.png")
    _save(fig, p)
    plt.close(fig)
    paths.append(p)

    fig, ax = plt.subplots(figsize=(8, 3.6))
    for i, r in enumerate(records):
        lt = _laps(r)
        if lt:
            ax.plot(np.arange(1, len(lt) + 1), lt, "o-", ms=4, lw=1, alpha=0.7, label=f"seed {r.seed}" if i < 8 else None)
        if r.final_info.get("crash"):
            ax.plot([len(lt) + 1], [np.mean(lt) if lt else 0], "rx", ms=8)
    ax.set_xlabel("lap")
    ax.set_ylabel("lap time (s)")
    ax.set_title(f"SlotCar-v0 {label}: lap times of {len(records)} episodes (x: crash)")
    ax.grid(alpha=0.3)
    if len(records) <= 8 and any(_laps(r) for r in records):
        ax.legend(fontsize=8)
    p = os.path.join(out_dir, "lap_times.png")
    _save(fig, p)
    plt.close(fig)
    paths.append(p)

    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    xy = u.track.xy
    ax.plot(xy[:, 0], xy[:, 1], color="0.8", lw=6, zorder=1)
    if len(st.get("progress", [])):
        s_px = (st["progress"] % 1.0) * u.track.length_px
        idx = u.track.index(s_px)
        sc = ax.scatter(xy[idx, 0], xy[idx, 1], c=st["speed"], s=3, cmap="viridis", zorder=2)
        fig.colorbar(sc, ax=ax, label="speed (m/s)")
    x0, y0 = xy[0]
    ax.plot([x0], [y0], "k|", ms=14, mew=2, label="start line")
    ax.set_xlim(0, u.width)
    ax.set_ylim(u.height, 0)
    ax.set_aspect("equal")
    ax.set_xlabel("x (px of the DAVIS240)")
    ax.set_ylabel("y (px)")
    ax.set_title(f"{u.track.name} track: {u.track.length_cm:.0f} cm, {u.track.turns()} turns")
    ax.legend(fontsize=8, loc="lower right")
    p = os.path.join(out_dir, "track_speed.png")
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


__all__ = ["summary", "races", "plots"]
