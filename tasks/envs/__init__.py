"""Closed-loop tasks: gymnasium environments seen through the DVS simulator, and their controllers.

Importing ``tasks`` (or ``mahowald``) registers the environments, so that

    import gymnasium, mahowald
    env = gymnasium.make("mahowald/SlotCar-v0", obs_type="events")
    obs, info = env.reset(seed=0)             # obs: {"events": int64 (max_events, 4), "count": n}
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

The contract every environment here follows (``tasks.envs.base.DVSEnv``; docs/tasks.md):

- a gymnasium 1.x ``Env`` registered as ``mahowald/NAME-vN`` by a ``TaskSpec`` (``tasks.envs.registry``),
  passing ``gymnasium.utils.env_checker.check_env``, working in ``gymnasium.make_vec`` (sync and async);
- ``reset(seed=s)`` fixes everything random (world layout, sensor mismatch and noise): the same seed gives
  the same events and the same episode;
- the observation is what the simulated event camera (``tasks.envs.camera.EventCamera``, driving
  ``encoders.simulator.PixelArray``) delivered during the step, rendered from the world's state:
  ``obs_type="events"`` (a padded event array and a count, ``events_from_obs`` unpads it) or
  ``"frames"`` (ON/OFF count frames); the sensor's noise and latency are modelled and are parameters;
- ``control_hz`` sets the control rate; ``render_mode="rgb_array"`` gives the world and the events side by
  side; ``tasks.envs.video.record_episode`` writes an episode as MP4;
- controllers (``tasks.envs.controller``) have ``reset(env, seed)`` and ``act(obs, info)``; each task
  names its own in its ``TaskSpec``, for ``snn task run|eval``.
"""
from __future__ import annotations

from .registry import TaskSpec, get_task, make_controller, register_task, tasks

register_task(TaskSpec(
    name="SlotCar-v0",
    entry_point="tasks.envs.slotcar.env:SlotCarEnv",
    description="slot car on a 15-turn 805 cm track seen from above by a DAVIS240; throttle + brake at 666 Hz",
    controllers={"classical": "tasks.envs.slotcar.classical:make_classical",
                 "snn": "tasks.envs.slotcar.spiking:make_spiking",
                 "human": "tasks.envs.slotcar.human:make_human"},
    report="tasks.envs.slotcar.report",
    metric="mean_lap_s",
))

register_task(TaskSpec(
    name="LineFollow-v0",
    entry_point="tasks.envs.linefollow.env:LineFollowEnv",
    description="ground vehicle following a dashed line on a textured floor, forward-tilted DVS128; steering",
    controllers={"classical": "tasks.envs.linefollow.classical:make_classical",
                 "snn": "tasks.envs.linefollow.spiking:make_spiking"},
    report="tasks.envs.linefollow.report",
    metric="mean_abs_lateral_error",
))

register_task(TaskSpec(
    name="BallDodge-v0",
    entry_point="tasks.envs.ball_dodge:BallDodgeEnv",
    description="quadrotor with a stereo DVS128 pair dodging a ball thrown from 3-6 m at 5-30 m/s; 1 kHz",
    controllers={"snn": "tasks.ball.spiking:make_spiking", "ekf": "tasks.ball.controllers:make_ekf"},
    report="tasks.ball.report",
    metric="dodge_success_pct",
))

_LAZY = {
    "DVSEnv": ("tasks.envs.base", "DVSEnv"),
    "EventCamera": ("tasks.envs.camera", "EventCamera"),
    "events_from_obs": ("tasks.envs.camera", "events_from_obs"),
    "Controller": ("tasks.envs.controller", "Controller"),
    "run_episode": ("tasks.envs.runner", "run_episode"),
    "evaluate": ("tasks.envs.runner", "evaluate"),
    "record_episode": ("tasks.envs.video", "record_episode"),
}


def __getattr__(name):      # heavy parts (numba kernels, the simulator) load on first use
    if name in _LAZY:
        import importlib
        mod, attr = _LAZY[name]
        return getattr(importlib.import_module(mod), attr)
    raise AttributeError(f"module 'tasks.envs' has no attribute {name!r}")


__all__ = ["TaskSpec", "register_task", "tasks", "get_task", "make_controller", *_LAZY]
