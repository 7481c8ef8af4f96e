"""The task registry: every closed-loop environment, its gymnasium registration and its controllers.

A task is one ``TaskSpec``: the gymnasium id (``mahowald/NAME-vN``), the entry point of its ``Env`` (a
``"module:Class"`` string, imported only when the env is made), a one-line description, its controllers
(``name -> "module:factory"``; ``factory(env, **options) -> Controller``), its default evaluation
(episodes are "seeded" with ``seed + k``) and the module that summarises episodes and draws them
(``report``: ``summary(records, env) -> dict`` and ``plots(records, env, out_dir) -> [paths]``).
``register_task(spec)`` adds it to gymnasium and to this registry; ``tasks.envs`` registers the tasks
of this package when imported, and ``snn task list|run|eval`` reads them from here.

A controller (``tasks.envs.controller.Controller``) has ``name``, ``reset(env, seed)`` before each
episode and ``act(obs, info) -> action`` once per step; ``info`` is the previous step's.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field

import gymnasium

NAMESPACE = "mahowald"


@dataclass(frozen=True)
class TaskSpec:
    """One environment and what runs and measures it (see the module docstring)."""
    name: str                                   # "SlotCar-v0" (gymnasium id: NAMESPACE/name)
    entry_point: str                            # "tasks.envs.slotcar.env:SlotCarEnv"
    description: str
    controllers: dict = field(default_factory=dict)   # name -> "module:factory"
    report: str = ""                            # module with summary(records, env) and plots(...)
    metric: str = ""                            # the eval key beside success_pct (e.g. "mean_lap_s")
    kwargs: dict = field(default_factory=dict)  # default env kwargs of the registration

    @property
    def env_id(self) -> str:
        return f"{NAMESPACE}/{self.name}"


_TASKS: dict[str, TaskSpec] = {}


def register_task(spec: TaskSpec) -> None:
    """Register ``spec`` with gymnasium (``gymnasium.make(spec.env_id)``) and with ``snn task``."""
    _TASKS[spec.name] = spec
    if spec.env_id not in gymnasium.registry:
        gymnasium.register(id=spec.env_id, entry_point=spec.entry_point, kwargs=dict(spec.kwargs),
                           disable_env_checker=False)


def tasks() -> dict[str, TaskSpec]:
    """{name: TaskSpec} of every registered task."""
    return dict(_TASKS)


def get_task(name: str) -> TaskSpec:
    """The task ``name`` (``"SlotCar-v0"``, ``"mahowald/SlotCar-v0"``); a one-line KeyError otherwise."""
    key = name.split("/", 1)[1] if name.startswith(NAMESPACE + "/") else name
    if key not in _TASKS:
        raise KeyError(f"unknown task {name!r} (known: {', '.join(sorted(_TASKS)) or 'none'})")
    return _TASKS[key]


def load(ref: str):
    """The object a ``"module:attribute"`` string names."""
    mod, _, attr = ref.partition(":")
    return getattr(importlib.import_module(mod), attr)


def make_controller(task: str | TaskSpec, name: str, env, **options):
    """Controller ``name`` of ``task`` for ``env`` (the env made for it; wrappers are fine)."""
    spec = task if isinstance(task, TaskSpec) else get_task(task)
    if name not in spec.controllers:
        raise KeyError(f"{spec.name} has no controller {name!r} (known: {', '.join(spec.controllers)})")
    return load(spec.controllers[name])(env, **options)


__all__ = ["TaskSpec", "register_task", "tasks", "get_task", "make_controller", "load", "NAMESPACE"]
