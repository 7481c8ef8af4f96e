"""mahowald ``tasks``: what the networks are for (corners, flow, control) and their classical baselines.

Importing it registers the closed-loop gymnasium environments (``mahowald/SlotCar-v0``, ...; see
``tasks.envs``)."""
from . import envs  # noqa: F401  (registers the gymnasium environments)
