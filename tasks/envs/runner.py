"""Running controllers in the environments: one episode (``run_episode``), a seeded evaluation
(``evaluate``) with the figures ``snn task eval`` prints, and the time each part takes.

Timing: the controller's ``act`` and the environment's ``step`` are each timed with the thread's CPU
clock (``time.thread_time``), so other processes on the machine do not count. ``cpu_pct_of_one_core`` is
the controller's CPU time over the simulated time (percent of one core kept busy at the control rate),
``sim_speed_x_realtime`` the simulated time over the environment's CPU time (simulated seconds per
second of one core, DVS simulation included; the controller excluded).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .registry import get_task, load, make_controller

EVAL_KEYS = ("env", "controller", "episodes", "success_pct", "control_hz", "cpu_pct_of_one_core",
             "sim_speed_x_realtime")


@dataclass
class EpisodeRecord:
    """What one episode did: per-step arrays of every numeric ``info`` entry (``steps[name]``), the
    reward, the last ``info``, the outcome and the time taken."""
    seed: int | None
    steps: dict = field(default_factory=dict)
    rewards: np.ndarray | None = None
    final_info: dict = field(default_factory=dict)
    terminated: bool = False
    truncated: bool = False
    n_steps: int = 0
    sim_s: float = 0.0
    controller_cpu_s: float = 0.0
    env_cpu_s: float = 0.0
    wall_s: float = 0.0
    video: str | None = None

    @property
    def cpu_pct_of_one_core(self) -> float:
        return 100.0 * self.controller_cpu_s / self.sim_s if self.sim_s else float("nan")

    @property
    def sim_speed_x_realtime(self) -> float:
        return self.sim_s / self.env_cpu_s if self.env_cpu_s else float("nan")


def _numeric(v) -> bool:
    return isinstance(v, (bool, int, float, np.integer, np.floating, np.bool_))


def run_episode(env, controller, seed: int | None = None, record: bool = True, video: str | None = None,
                fps: float = 50.0, max_steps: int | None = None, progress=None) -> EpisodeRecord:
    """Run one episode of ``controller`` in ``env`` (reset with ``seed``). ``record``: keep the per-step
    numeric ``info``; ``video``: write the episode as an MP4 there (``env`` needs
    ``render_mode="rgb_array"``; a frame every ``1/fps`` s of simulated time); ``progress``: a callable
    given the simulated seconds of each step (a tqdm bar's ``update``)."""
    rec = EpisodeRecord(seed=seed)
    writer = None
    if video is not None:
        from .video import VideoWriter
        writer = VideoWriter(video, fps=fps)
        rec.video = video
    w0 = time.perf_counter()
    obs, info = env.reset(seed=seed)
    controller.reset(env, seed)
    dt = env.unwrapped.dt
    every = max(1, int(round(1.0 / (fps * dt)))) if writer is not None else 0
    cols: dict[str, list] = {}
    rewards = []
    ctl_cpu = env_cpu = 0.0
    n = 0
    ok = False
    try:
        if writer is not None:
            writer.write(env.render())
        while True:
            c0 = time.thread_time()
            action = controller.act(obs, info)
            c1 = time.thread_time()
            obs, reward, terminated, truncated, info = env.step(action)
            c2 = time.thread_time()
            ctl_cpu += c1 - c0
            env_cpu += c2 - c1
            n += 1
            if record:
                rewards.append(reward)
                for k, v in info.items():
                    if _numeric(v):
                        cols.setdefault(k, []).append(v)
            if writer is not None and (n % every == 0 or terminated or truncated):
                writer.write(env.render())
            if progress is not None:
                progress(dt)
            if terminated or truncated or (max_steps is not None and n >= max_steps):
                break
        ok = True
    finally:
        if writer is not None:
            writer.close() if ok else writer.abort()
    controller.end_episode(info)
    rec.wall_s = time.perf_counter() - w0
    rec.steps = {k: np.asarray(v) for k, v in cols.items()}
    rec.rewards = np.asarray(rewards)
    rec.final_info = dict(info)
    rec.terminated, rec.truncated = bool(terminated), bool(truncated)
    rec.n_steps = n
    rec.sim_s = n * dt
    rec.controller_cpu_s, rec.env_cpu_s = ctl_cpu, env_cpu
    return rec


def evaluate(task: str, controller: str, episodes: int = 20, seed: int = 0, env_kwargs: dict | None = None,
             controller_options: dict | None = None, progress: bool = False, records: list | None = None,
             first_video: str | None = None, fps: float = 50.0) -> dict:
    """Run ``episodes`` episodes (seeds ``seed``, ``seed + 1``, ...) of ``controller`` on ``task`` and
    summarise them: the keys of ``EVAL_KEYS`` plus the task's metric (``TaskSpec.metric``) and its
    report's extra figures. ``records``: a list to receive the ``EpisodeRecord``s; ``first_video``: write
    the first episode as MP4 there, ``fps`` frames per simulated second."""
    import gymnasium
    spec = get_task(task)
    kwargs = dict(env_kwargs or {})
    if first_video is not None:
        kwargs["render_mode"] = "rgb_array"
    env = gymnasium.make(spec.env_id, **kwargs)
    try:
        ctl = make_controller(spec, controller, env, **(controller_options or {}))
        recs = []
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=episodes, unit="episode", desc=f"{spec.name} {controller}", leave=False, disable=None)
        for k in range(episodes):
            recs.append(run_episode(env, ctl, seed=seed + k, video=first_video if k == 0 else None, fps=fps))
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
        report = load(spec.report + ":summary")
        summary = report(recs, env.unwrapped)
        sim = sum(r.sim_s for r in recs)
        out = {"env": spec.name, "controller": controller, "episodes": episodes,
               "success_pct": round(100.0 * float(np.mean([s for s in summary.pop("success")])), 2),
               spec.metric: summary.pop(spec.metric),
               "control_hz": round(env.unwrapped.control_hz, 3),
               "cpu_pct_of_one_core": round(100.0 * sum(r.controller_cpu_s for r in recs) / sim, 3),
               "sim_speed_x_realtime": round(sim / sum(r.env_cpu_s for r in recs), 2)}
        out["extra"] = summary
        if records is not None:
            records.extend(recs)
        return out
    finally:
        env.close()


__all__ = ["EpisodeRecord", "run_episode", "evaluate", "EVAL_KEYS"]
