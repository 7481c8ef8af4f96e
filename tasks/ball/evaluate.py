"""Running controllers on seeded throws of ``BallDodge-v0`` and scoring them.

``run_episode(env, controller, seed)`` plays one throw and returns a record (a dict):
``seed``, the throw (``speed``, ``distance``, ``closest``, ``flight_time``), ``would_hit``, ``hit``,
``first_ball_event_t`` (s, the ball's first event in either camera, sensor time), the decision
(``decision_t``, ``label``, ``dodge``, ``forced``, ``revised``, ``redirected``; None without one) and
``decision_ms``, the decision's time after the first ball event (what the thesis calls the decision time), plus ``sim_s``,
``cpu_s`` (thread CPU time of controller and environment) and ``env_cpu_s`` (the environment alone).
A missing decision counts as "miss" (no dodge).

``summary(records)`` gives the issue's figures: ``episodes``, ``hit_prediction_recall_pct`` (would-be hits
predicted as hits), ``hit_prediction_precision_pct`` (predicted hits that would hit),
``median_decision_ms`` (over the episodes with a decision) and ``dodge_success_pct`` (would-be hits that
did not hit).
"""
from __future__ import annotations

import math

import numpy as np


def run_episode(env, controller, seed: int, video: str | None = None, fps: float = 500.0) -> dict:
    """One throw (see the module docstring), played by the task runner (``tasks.envs.runner.run_episode``;
    ``video``: write it as MP4 there, a frame every ``1/fps`` s of simulated time, ``env`` made with
    ``render_mode="rgb_array"``), as a flat record (``tasks.ball.report.rows``)."""
    from ..envs.runner import run_episode as play
    from .report import rows
    return rows([play(env, controller, seed=int(seed), record=False, video=video, fps=fps)])[0]


def evaluate(env, controller, seeds, progress: bool = False) -> list[dict]:
    """Records of ``controller`` on the throws of ``seeds`` (a tqdm bar with ``progress``)."""
    seeds = list(seeds)
    it = seeds
    if progress:
        from tqdm import tqdm
        it = tqdm(seeds, desc=f"BallDodge-v0 {getattr(controller, 'name', '')}", unit="throw", leave=False)
    return [run_episode(env, controller, s) for s in it]


def _pct(num: int, den: int) -> float:
    return float(100.0 * num / den) if den else float("nan")


def summary(records) -> dict:
    """The five figures of the issue (see the module docstring)."""
    would = np.array([r["would_hit"] for r in records], bool)
    pred = np.array([r["label"] == "hit" for r in records], bool)
    hit = np.array([r["hit"] for r in records], bool)
    lat = [r["decision_ms"] for r in records if r["decision_ms"] is not None]
    return {"episodes": len(records),
            "hit_prediction_recall_pct": _pct(int((pred & would).sum()), int(would.sum())),
            "hit_prediction_precision_pct": _pct(int((pred & would).sum()), int(pred.sum())),
            "median_decision_ms": float(np.median(lat)) if lat else float("nan"),
            "dodge_success_pct": _pct(int((would & ~hit).sum()), int(would.sum()))}


def details(records) -> dict:
    """More figures beside the summary: counts, accuracy, forced decisions, misses turned into hits."""
    would = np.array([r["would_hit"] for r in records], bool)
    pred = np.array([r["label"] == "hit" for r in records], bool)
    hit = np.array([r["hit"] for r in records], bool)
    lat = np.array([r["decision_ms"] for r in records if r["decision_ms"] is not None], float)
    sim = sum(r["sim_s"] for r in records)
    return {"would_hit": int(would.sum()), "predicted_hit": int(pred.sum()),
            "accuracy_pct": _pct(int((pred == would).sum()), len(records)),
            "no_decision": sum(r["label"] is None for r in records),
            "forced": sum(bool(r["forced"]) for r in records),
            "redirected": sum(bool(r.get("redirected")) for r in records),
            "false_alarm_hits": int((~would & hit).sum()),
            "decision_ms_p90": float(np.percentile(lat, 90)) if len(lat) else float("nan"),
            "sim_s": sim, "cpu_s": sum(r["cpu_s"] for r in records),
            "env_sim_speed_x_realtime": sim / max(sum(r["env_cpu_s"] for r in records), 1e-12)}


def clean(value):
    """JSON-ready: NaN -> None, numpy scalars -> Python."""
    if isinstance(value, dict):
        return {k: clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return None if math.isnan(float(value)) else float(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


__all__ = ["run_episode", "evaluate", "summary", "details", "clean"]
