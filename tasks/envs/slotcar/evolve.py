"""The thesis' evolutionary rule for a throttle profile (jAER's ``EvolutionaryThrottleController``):
"raise the throttle somewhere and keep it if the laps succeed; after a crash go back and brake before the
crash point".

One trial is an episode of ``laps_per_trial`` laps with the current profile:

- the trial succeeds: the profile becomes the last successful one, and a *bump* is added to it: the
  throttle rises by a tent of height ``bump`` over ``bump_fraction`` of the track around a point drawn
  with likelihood ``1 - throttle`` (slow parts first), and the brake flags under it are lifted (braking
  that is no longer needed goes away);
- the car crashes at segment ``k``: the profile goes back to the last successful one and the brake is set
  on the ``brake_m`` of track that end ``brake_gap_m`` before the crash point.

It works on any driver that exposes ``profile`` (a ``ThrottleProfile``), ``segment_of(track_position_m)``,
``profile_from_plan(car, a_lat, brake_frac)`` (stage 1),
``n_segments`` and ``track_length_m``, and ``set_profile(profile)`` if it must rebuild something (the
spiking driver's read-out weights): the classical driver (one segment per track vertex) and the spiking
one (one per place cell). ``evolve`` returns the fastest profile that succeeded and the history of trials.
``harden`` then runs validation episodes on fresh seeds and brakes before every crash they find, until a
round passes, so that the profile survives sensor noise it was not tuned on.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..runner import run_episode
from .classical import ThrottleProfile


@dataclass(frozen=True)
class EvolutionParams:
    laps_per_trial: int = 2        # successful laps before a reward (jAER: numSuccessfulLapsToReward)
    bump: float = 0.03             # largest throttle increase of a bump (throttleChange)
    bump_fraction: float = 0.08    # fraction of the track a bump spans (fractionOfTrackToSpeedUp)
    brake_m: float = 0.06          # braking length set before a crash point ...
    brake_gap_m: float = 0.08      # ... ending this far before it


def _segments(driver, metres: float) -> int:
    n = driver.n_segments
    return max(1, int(round(metres / driver.track_length_m * n)))


def add_bump(profile: ThrottleProfile, rng, p: EvolutionParams) -> ThrottleProfile:
    """Raise the throttle by a tent of height ``bump`` over ``bump_fraction`` of the track and lift the
    brake under it; the centre is drawn so that where the throttle is low is likelier."""
    n = len(profile)
    out = profile.copy()
    centre = int(rng.integers(0, n))
    for _ in range(3 * n):                  # accept/reject: likelihood 1 - throttle
        b = int(rng.integers(0, n))
        if profile.throttle[b] < rng.random():
            centre = b
            break
    width = max(2, int(round(p.bump_fraction * n)))
    k = np.arange(-(width // 2), width // 2 + 1)
    shape = 1.0 - np.abs(k) / (width / 2 + 1)
    idx = (centre + k) % n
    out.throttle[idx] = np.clip(out.throttle[idx] + p.bump * shape, 0.0, 1.0)
    out.brake[idx] = 0.0
    return out


def add_brake(profile: ThrottleProfile, driver, crash_segment: int, p: EvolutionParams) -> ThrottleProfile:
    """Brake over the ``brake_m`` of track that end ``brake_gap_m`` before the crash point."""
    n = len(profile)
    out = profile.copy()
    gap, length = _segments(driver, p.brake_gap_m), _segments(driver, p.brake_m)
    end = crash_segment - gap
    out.brake[np.arange(end - length, end) % n] = 1.0
    return out


def _apply(driver, profile):
    if hasattr(driver, "set_profile"):
        driver.set_profile(profile)
    else:
        driver.profile = profile


def evolve(env, driver, trials: int = 200, seed: int = 0, params: EvolutionParams | None = None,
           progress: bool = False, log=None) -> tuple[ThrottleProfile, list]:
    """Tune ``driver``'s profile in ``env`` (an env made with ``laps = params.laps_per_trial``) by the
    evolutionary rule; returns (best successful profile, history rows)."""
    p = params or EvolutionParams()
    rng = np.random.default_rng(seed)
    good = driver.profile.copy()
    current = good.copy()
    best, best_lap = None, math.inf
    history = []
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=trials, unit="trial", desc="evolve", leave=False, disable=None)
    for k in range(trials):
        _apply(driver, current)
        rec = run_episode(env, driver, seed=1000 + seed * 100003 + k, record=False)
        info = rec.final_info
        laps = info["lap_times"]
        row = {"trial": k, "crash": bool(info["crash"]), "laps": len(laps),
               "mean_lap_s": float(np.mean(laps)) if laps else None, "mean_throttle": float(current.throttle.mean()),
               "brake_segments": int((current.brake > 0.5).sum())}
        if info["crash"] or not info.get("finished", False):
            crash_at = driver.segment_of(info["track_position_m"])
            row["crash_segment"] = crash_at
            current = add_brake(good, driver, crash_at, p)
        else:
            lap = float(np.mean(laps[1:] if len(laps) > 1 else laps))    # flying laps
            if lap < best_lap:
                best, best_lap = current.copy(), lap
            good = current
            current = add_bump(good, rng, p)
        history.append(row)
        if log is not None:
            log(row)
        if bar is not None:
            bar.set_postfix(best=f"{best_lap:.3f} s" if best is not None else "-")
            bar.update(1)
    if bar is not None:
        bar.close()
    best = best if best is not None else good
    _apply(driver, best)
    return best, history


@dataclass(frozen=True)
class PlanParams:
    a_lat: float = 10.0          # start: lateral acceleration of the plan (m/s^2)
    brake_frac: float = 0.95     # start: fraction of the motor brake's deceleration the plan counts on
    a_step: float = 0.5          # raise a_lat by this after a success ...
    brake_step: float = 0.03     # ... and after a crash go back and brake earlier by this


def evolve_plan(env, driver, trials: int = 30, seed: int = 0, params: PlanParams | None = None,
                log=None) -> tuple[ThrottleProfile, dict, list]:
    """Stage 1: the evolutionary rule on the two numbers of the curvature plan
    (``ThrottleProfile.from_plan``): after a successful trial raise the lateral acceleration by
    ``a_step`` ("raise the throttle, keep it if the laps succeed"); after a crash go back to the last
    successful plan and brake earlier (``brake_frac`` down by ``brake_step``: "add braking").
    Returns (best profile, its knobs, history)."""
    p = params or PlanParams()
    u = env.unwrapped
    good = None
    knobs = {"a_lat": p.a_lat, "brake_frac": p.brake_frac}
    best, best_knobs, best_lap = None, None, math.inf
    history = []
    for k in range(trials):
        prof = driver.profile_from_plan(u.car, knobs["a_lat"], knobs["brake_frac"])
        _apply(driver, prof)
        rec = run_episode(env, driver, seed=1000 + seed * 100003 + k, record=False)
        info = rec.final_info
        laps = info["lap_times"]
        ok = bool(info.get("finished")) and not info["crash"]
        row = {"trial": k, **{n: round(v, 4) for n, v in knobs.items()}, "crash": not ok,
               "mean_lap_s": float(np.mean(laps)) if laps else None}
        history.append(row)
        if log is not None:
            log(row)
        if ok:
            lap = float(np.mean(laps[1:] if len(laps) > 1 else laps))
            if lap < best_lap:
                best, best_knobs, best_lap = prof, dict(knobs), lap
            good = dict(knobs)
            knobs["a_lat"] += p.a_step
        else:
            knobs = dict(good) if good is not None else dict(knobs)
            knobs["brake_frac"] = max(0.3, knobs["brake_frac"] - p.brake_step)
            if good is None:
                knobs["a_lat"] = max(2.0, knobs["a_lat"] - p.a_step)
    if best is None:
        raise RuntimeError("no plan completed its laps; start from a lower a_lat")
    _apply(driver, best)
    return best, best_knobs, history


def validate_plan(env, driver, knobs: dict, rounds: int = 6, episodes: int = 10, seed: int = 10_000,
                  params: PlanParams | None = None, log=None) -> tuple[ThrottleProfile, dict, list]:
    """Run the plan ``knobs`` on ``episodes`` fresh seeds; while any crashes, back off (``a_lat`` down by
    ``a_step``, ``brake_frac`` by half a ``brake_step``) and run a new round."""
    p = params or PlanParams()
    u = env.unwrapped
    knobs = dict(knobs)
    history = []
    for r in range(rounds):
        prof = driver.profile_from_plan(u.car, knobs["a_lat"], knobs["brake_frac"])
        _apply(driver, prof)
        crashes, laps = 0, []
        for e in range(episodes):
            rec = run_episode(env, driver, seed=seed + r * episodes + e, record=False)
            laps += rec.final_info["lap_times"]
            crashes += int(rec.final_info["crash"] or not rec.final_info.get("finished", False))
        row = {"round": r, **{k: round(v, 4) for k, v in knobs.items()}, "crashes": crashes,
               "mean_lap_s": float(np.mean(laps)) if laps else None}
        history.append(row)
        if log is not None:
            log(row)
        if not crashes:
            return prof, knobs, history
        knobs["a_lat"] -= p.a_step
        knobs["brake_frac"] = max(0.3, knobs["brake_frac"] - p.brake_step / 2)
    return prof, knobs, history


def harden(env, driver, rounds: int = 6, episodes: int = 10, seed: int = 10_000,
           params: EvolutionParams | None = None, log=None) -> tuple[ThrottleProfile, list]:
    """Validate ``driver``'s profile on ``episodes`` fresh seeds per round and brake before each crash found
    (the crash rule of ``evolve``), until a round has no crash or ``rounds`` are done."""
    p = params or EvolutionParams()
    history = []
    prof = driver.profile.copy()
    for r in range(rounds):
        crashes = []
        laps = []
        for e in range(episodes):
            _apply(driver, prof)
            rec = run_episode(env, driver, seed=seed + r * episodes + e, record=False)
            info = rec.final_info
            laps += info["lap_times"]
            if info["crash"] or not info.get("finished", False):
                crashes.append(driver.segment_of(info["track_position_m"]))
        row = {"round": r, "crashes": len(crashes), "mean_lap_s": float(np.mean(laps)) if laps else None}
        history.append(row)
        if log is not None:
            log(row)
        if not crashes:
            break
        for c in crashes:
            prof = add_brake(prof, driver, c, p)
    _apply(driver, prof)
    return prof, history


__all__ = ["EvolutionParams", "PlanParams", "evolve", "evolve_plan", "validate_plan", "harden", "add_bump", "add_brake"]
