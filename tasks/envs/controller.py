"""The controller contract of the closed-loop tasks.

A controller is built for one environment by its task's factory (``TaskSpec.controllers``), then, for
each episode, ``reset(env, seed)`` (``env``: the environment, wrapped or not; read the world's model from
``env.unwrapped``) and, at every step, ``act(obs, info) -> action`` where ``obs`` and ``info`` are what
``reset`` / the previous ``step`` returned. Controllers that learn between episodes (the slot car's
evolutionary throttle rule) do it in ``end_episode(info)``, called after the last step.
"""
from __future__ import annotations


class Controller:
    """Base class (see the module docstring). ``name`` is what ``snn task`` prints."""

    name = "controller"

    def reset(self, env, seed: int | None = None) -> None:
        pass

    def act(self, obs, info):
        raise NotImplementedError

    def end_episode(self, info: dict) -> None:
        pass

    def describe(self) -> dict:
        """Parameters worth reporting (JSON-able)."""
        return {"name": self.name}


__all__ = ["Controller"]
