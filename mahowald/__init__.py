"""mahowald: a neuromorphic spiking-network framework for event cameras.

The import packages are ``encoders`` (I/O, simulator, representations), ``snn`` (the spike simulator),
``tasks`` (corner detection, flow, control) and ``hw`` (neuromorphic hardware). This package holds only
the ``snn`` command line, which sits above all of them; importing it registers the closed-loop gymnasium
environments (``gymnasium.make("mahowald/SlotCar-v0")``).
"""
__version__ = "0.1.0"

import tasks as _tasks  # noqa: E402,F401  (registers the gymnasium environments: mahowald/SlotCar-v0, ...)
