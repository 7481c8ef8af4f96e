"""An event camera in a closed loop: ``encoders.simulator.PixelArray`` fed with the scene as the world
evolves during one control step, and what the camera delivers at the end of the step.

The offline simulator (``encoders.simulator.simulate``) pulls images from a render function of time over
a whole recording. In a closed loop the future is not known: the world moves only once the controller's
action for the step has arrived. ``EventCamera.advance(t1, render, speed)`` therefore samples the scene
inside one step, ``(t0, t1]``, where the world's trajectory is known (the action is held over the step):

- sub-samples: ``n = ceil(speed * (t1 - t0) / max_px_per_sample)`` equal sub-steps (at least one, at most
  ``max_samples``), so no edge moves more than ``max_px_per_sample`` pixels between two samples. Within a
  sample the pixel model takes the intensity linear in time, which is exact while an edge stays inside a
  pixel; every crossing then gets its own interpolated time (``docs/simulator.md``). The offline
  simulator's gradient rule (a change of at most a quarter threshold per sample) would take ~20 samples
  per 1.5 ms step for a car edge of contrast 2.6:1 at 3 m/s; half a pixel keeps event counts exact per
  sample and bounds a timestamp's error by one sub-step (``docs/tasks.md`` measures both);
- the pixel array's noise (shot noise, leak, hot pixels), threshold mismatch, refractory period, output
  bus and latency come from the sensor preset (``encoders.simulator.PRESETS``) and its overrides;
- latency: an event is stamped ``latency`` after the change that caused it (the preset's figure unless
  ``latency`` is given) and delivered at the end of the first step whose end is not before its
  timestamp, so an event may arrive one or more steps after the change. The control period itself
  batches events as a USB packet timer does (the DAVIS's early-packet timer of 1.5 ms in the slot-car
  work): an event waits between 0 and one period.

Observations (``EventCamera.observation``): ``obs_type="events"`` gives a ``dict`` with ``"events"``, an
``int64 (max_events, 4)`` array whose rows are ``t`` (us since reset), ``x``, ``y``, ``p`` (1 = ON), padded
with zeros after row ``count``, and ``"count"``, the number of rows filled; when more than ``max_events``
arrive in one step the newest ``max_events`` are kept and the rest counted (``info["events_dropped"]``).
``obs_type="frames"`` gives ``uint8 (2, H, W)`` event counts of the step, channel 0 OFF and 1 ON
(``encoders.representations.count_frame(..., polarity="split")``, saturating at 255).
``events_from_obs(obs)`` turns an events observation back into the project's event record.
"""
from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from encoders.events import EVENT_DTYPE, concat_events
from encoders.representations import count_frame
from encoders.simulator import PixelArray, get_sensor

OBS_TYPES = ("events", "frames")
EVENT_COLUMNS = ("t", "x", "y", "p")     # the columns of obs["events"]


class EventCamera:
    """One simulated DVS seen through a control loop (see the module docstring).

    ``sensor``: a preset name of ``encoders.simulator.PRESETS`` or a ``Sensor``; ``latency``: seconds from
    a change to its event (``None``: the preset's); ``sensor_overrides``: any other ``Sensor`` field
    (``shot_noise_hz=0``, ``sigma_c=0.05``, ...). ``noise=False`` turns off every noise source and the
    mismatch (an ideal pixel array of the same thresholds, refractory period and latency).
    """

    def __init__(self, width: int, height: int, sensor="davis240", latency: float | None = None,
                 noise: bool = True, max_px_per_sample: float = 0.5, max_samples: int = 64,
                 max_events: int = 2048, sensor_overrides: dict | None = None):
        overrides = dict(sensor_overrides or {})
        if latency is not None:
            if not latency >= 0:
                raise ValueError(f"latency must be >= 0 seconds, got {latency}")
            overrides["latency_us"] = float(latency) * 1e6
        if not noise:
            overrides.update(shot_noise_hz=0.0, leak_hz=0.0, hot_pixels=0, sigma_c=0.0)
        self.sensor = get_sensor(sensor, **overrides)
        if self.sensor.width is not None and (self.sensor.width, self.sensor.height) != (width, height):
            raise ValueError(f"sensor {self.sensor.name} is {self.sensor.width}x{self.sensor.height}, "
                             f"the scene is {width}x{height}")
        if not max_px_per_sample > 0:
            raise ValueError("max_px_per_sample must be positive")
        if int(max_events) < 1:
            raise ValueError("max_events must be at least 1")
        self.width, self.height = int(width), int(height)
        self.max_px_per_sample = float(max_px_per_sample)
        self.max_samples = int(max_samples)
        self.max_events = int(max_events)
        self.pixels: PixelArray | None = None
        self._pending = np.empty(0, EVENT_DTYPE)
        self.t_us = 0
        self.samples = 0

    @property
    def latency(self) -> float:
        """Seconds from a change to its event."""
        return float(self.sensor.latency_us) * 1e-6

    def reset(self, image, seed: int, t_us: int = 0) -> None:
        """A fresh pixel array (mismatch and noise from ``seed``) looking at ``image`` at ``t_us``."""
        self.pixels = PixelArray(self.width, self.height, self.sensor, seed=int(seed))
        self.pixels.reset(float(t_us), image)
        self._pending = np.empty(0, EVENT_DTYPE)
        self.t_us = int(t_us)
        self.samples = 0

    def advance(self, t1_us: int, render, speed_px_s: float) -> np.ndarray:
        """Sample ``render(t_seconds) -> image`` or ``(image, rects)`` over ``(t_prev, t1_us]`` and return the
        events delivered by ``t1_us`` (time-ordered ``EVENT_DTYPE``). ``speed_px_s``: a bound of the image
        speed of anything in view during the step (px/s)."""
        if self.pixels is None:
            raise RuntimeError("EventCamera.advance before reset")
        t0, t1 = self.t_us, int(t1_us)
        if t1 <= t0:
            raise ValueError(f"step end {t1} us is not after {t0} us")
        travel = max(0.0, float(speed_px_s)) * (t1 - t0) * 1e-6
        n = min(self.max_samples, max(1, math.ceil(travel / self.max_px_per_sample - 1e-9)))
        px = self.pixels
        for k in range(1, n + 1):
            t = t0 + (t1 - t0) * k / n
            r = render(t * 1e-6)
            img, rects = r if isinstance(r, tuple) else (r, None)
            px.step(t, img, rects)
        self.samples += n
        ev = px.flush(float(t1))
        if len(self._pending):
            ev = concat_events([self._pending, ev])
        if len(ev) and ev["t"][-1] > t1:              # stamped after the step's end: delivered later
            cut = int(np.searchsorted(ev["t"], t1, side="right"))
            self._pending, ev = ev[cut:].copy(), ev[:cut]
        else:
            self._pending = np.empty(0, EVENT_DTYPE)
        self.t_us = t1
        return ev

    @property
    def stats(self) -> dict:
        """The pixel array's counters (signal, noise, bus) plus the sub-samples taken."""
        out = dict(self.pixels.stats) if self.pixels is not None else {}
        out["camera_samples"] = self.samples
        return out

    # -- observations ----------------------------------------------------------------------------------
    def observation_space(self, obs_type: str, t_max_us: int) -> spaces.Space:
        if obs_type == "events":
            hi = np.broadcast_to(np.array([t_max_us, self.width - 1, self.height - 1, 1], np.int64),
                                 (self.max_events, 4))
            return spaces.Dict({"events": spaces.Box(0, hi.copy(), shape=(self.max_events, 4), dtype=np.int64),
                                "count": spaces.Discrete(self.max_events + 1)})
        if obs_type == "frames":
            return spaces.Box(0, 255, shape=(2, self.height, self.width), dtype=np.uint8)
        raise ValueError(f"obs_type must be one of {OBS_TYPES}, not {obs_type!r}")

    def observation(self, obs_type: str, ev: np.ndarray):
        """(observation, events dropped) of one step's delivered events."""
        if obs_type == "frames":
            c = count_frame(ev, self.width, self.height, polarity="split")
            return np.minimum(c, 255).astype(np.uint8), 0
        dropped = max(0, len(ev) - self.max_events)
        if dropped:
            ev = ev[dropped:]                     # keep the newest
        arr = np.zeros((self.max_events, 4), np.int64)
        n = len(ev)
        arr[:n, 0] = ev["t"]
        arr[:n, 1] = ev["x"]
        arr[:n, 2] = ev["y"]
        arr[:n, 3] = ev["p"]
        return {"events": arr, "count": np.int64(n)}, dropped


def events_from_obs(obs) -> np.ndarray:
    """The events of an ``obs_type="events"`` observation as an ``EVENT_DTYPE`` array (``t`` in us since
    the episode's reset). Accepts one observation, not a batch of a vector env (index it first)."""
    n = int(obs["count"])
    a = np.asarray(obs["events"])[:n]
    ev = np.empty(n, EVENT_DTYPE)
    ev["t"], ev["x"], ev["y"], ev["p"] = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
    return ev


#: ``obs["events"]``'s rows seen as records: a structured view of the int64 array, no copy
OBS_ROW_DTYPE = np.dtype([(name, "<i8") for name in EVENT_COLUMNS])


def obs_event_view(obs) -> np.ndarray:
    """The events of an ``obs_type="events"`` observation as a 1-D record array with int64 fields ``t``,
    ``x``, ``y``, ``p`` that *views* ``obs["events"]`` (no copy; ``events_from_obs`` makes a copy in the
    project's ``EVENT_DTYPE``). What the spiking controllers feed to ``EventEngine`` every step: at 666 Hz
    the copy was a tenth of the controller's own time."""
    n = int(obs["count"])
    a = obs["events"]
    if not (isinstance(a, np.ndarray) and a.dtype == np.int64 and a.ndim == 2 and a.shape[1] == 4
            and a.flags.c_contiguous):
        return events_from_obs(obs)
    return a[:n].view(OBS_ROW_DTYPE)[:, 0]


def feed_obs(engine, obs, info) -> float:
    """Run ``engine`` (an ``EventEngine`` at rest at the episode's ``t = 0``, ``t0=0``) on the events of
    ``obs`` up to the step's time ``info["t"]``, or only let it leak there when the step brought none;
    returns that time (us), where the controller reads the network. The one engine step every spiking
    controller takes."""
    t_end = info["t"] * 1e6
    if int(obs["count"]):
        engine.run(obs_event_view(obs), until_t=t_end)
    elif t_end > 0:
        engine.flush(t_end)
    return t_end


def warm_up(engine, readout: str) -> None:
    """Compile ``engine``'s kernels for the loop before it runs: an ON event at every pixel fed as the
    loop feeds them (``feed_obs``: spikes and read-out happen), a step without events, a read of ``readout``'s potential, then ``engine.reset()``.
    numba compiles on first use (tens of seconds for the exact engine when its cache is cold, e.g. after
    any source change: ``encoders._numba_cache``); without this the first control steps paid for it and
    ``cpu_pct_of_one_core`` counted it as control. Spiking controllers call it when they are built."""
    h, w = engine.input_shape[-2:]
    y, x = np.divmod(np.arange(h * w, dtype=np.int64), w)
    rows = np.stack([np.full(h * w, 500, np.int64), x, y, np.ones(h * w, np.int64)], axis=1)   # every pixel ON
    feed_obs(engine, {"events": rows, "count": np.int64(len(rows))}, {"t": 1e-3})   # spikes, read-out
    feed_obs(engine, {"events": rows, "count": np.int64(0)}, {"t": 2e-3})
    engine.potential(readout, t=2e3)
    engine.reset()


__all__ = ["EventCamera", "events_from_obs", "obs_event_view", "feed_obs", "warm_up", "OBS_TYPES", "EVENT_COLUMNS"]
