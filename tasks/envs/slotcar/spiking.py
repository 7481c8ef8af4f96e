"""The spiking driver: a network of the framework's layers, run by ``snn.engines.EventEngine`` in the loop,
that finds the car along the track from the DAVIS's events and sets the throttle from what it learned
about each place.

The network (``build_network``; every node is a plain layer, so it saves, exports to NIR and maps to
hardware like any other):

    input (2, 180, 240) events -> SumPool2d 4x4 -> Flatten -> Linear "where" (2 x 2 700 -> P)
        -> LIF "place" (P place cells)  <- Linear "wta" (P x P, recurrent: lateral inhibition on the ring)
        -> Linear "readout" (P -> 3) -> LI "drive" (3 leaky integrators)

- ``pool`` / ``where``: events are summed over 4x4 pixel blocks per polarity; each ON block the track
  passes through (pixels within ``radius_px`` of the centre line) excites the place cell that most of its
  track pixels belong to (by their nearest track vertex, ``Track.vertex_lut``; ``P`` places of equal
  length), weight ``w_in``; OFF blocks and blocks off the track have no synapse. The car is brighter
  than the track, so its ON events are its front edge: the place code says where the car's front is.
- ``place``: a cell fires when ``~threshold / w_in`` events of its stretch of track arrive within its time
  constant: the car's outline does that; scattered noise (0.1 Hz per pixel, hot pixels) does not.
- ``wta``: a spike inhibits the place cells 2 to ``inh_reach`` places away on either side (``w_inh``, one
  step ``dt`` later): the car's place and its neighbour win, stray events near the car (the tail of its
  outline, noise) are suppressed. A ring of place-selective cells with local winner-take-all; far from
  the car the threshold alone keeps the noise out.
- ``readout`` / ``drive``: three leaky integrators (``tau_drive``) sum the place spikes with the per-place
  weights ``throttle[p]``, ``brake[p]`` and 1. The driver reads them once per control step: throttle
  ``v0 / v2``, brake when ``v1 / v2 > 1/2`` (a population-vector read-out of the place code); when
  ``v2`` has decayed below ``lost_below`` no place is active (standing start, car lost) and the driver
  gives ``start_throttle``.

The per-place weights are the driver's throttle profile (``ThrottleProfile`` with ``P`` segments, where
the car's centre is when its front is at the place, plus ``lead_m`` for the loop's latency, interpolated
between segments): they start from the curvature plan and are tuned in
the loop, with this network driving, by the same evolutionary rule as the classical driver
(``tasks.envs.slotcar.evolve``); the tuned weights for the default track ship in
``data/spiking_profile.json``.

Every control step, the step's events go through ``EventEngine.run(events, until_t=step end)`` (exact,
event-driven mode: each neuron decays analytically between its inputs) and the three potentials are
read at the step's end (``EventEngine.potential``).
"""
from __future__ import annotations

import os
from dataclasses import asdict, dataclass

import numpy as np

import snn

from ..camera import feed_obs, warm_up
from ..controller import Controller
from .classical import ThrottleProfile, default_profile_path
from .track import Track


@dataclass(frozen=True)
class SpikingParams:
    n_places: int = 180
    radius_px: float = 7.0
    pool: int = 4                 # events are summed over pool x pool pixel blocks first
    w_in: float = 1.0
    tau_place: float = 4e-3
    threshold: float = 2.5
    w_inh: float = 1.5
    inh_reach: int = 8            # a place cell inhibits the cells 2..inh_reach places away
    tau_drive: float = 2e-3
    dt: float = 1e-4              # the recurrent (winner-take-all) edge's one-step delay
    lead_m: float = 0.01          # read the profile this far ahead of the car's centre (latency)
    lost_below: float = 0.05
    start_throttle: float = 0.45


def place_map(track: Track, width: int, height: int, n_places: int, radius_px: float, pool: int = 1):
    """int32 (height // pool, width // pool): the place cell of each ``pool`` x ``pool`` block of pixels
    (the place most of its track pixels belong to, by their nearest track vertex), -1 off the track."""
    lut, verts = track.vertex_lut(width, height, 1.0, radius_px)
    places = np.where(lut >= 0, (lut.astype(np.int64) * n_places) // len(verts), -1)
    hb, wb = height // pool, width // pool
    blocks = places[: hb * pool, : wb * pool].reshape(hb, pool, wb, pool).transpose(0, 2, 1, 3).reshape(hb, wb, -1)
    out = np.full((hb, wb), -1, np.int32)
    for (i, j) in zip(*np.nonzero((blocks >= 0).any(axis=2))):
        v = blocks[i, j][blocks[i, j] >= 0]
        out[i, j] = np.bincount(v).argmax()
    return out


def build_network(track: Track, profile: ThrottleProfile, params: SpikingParams | None = None,
                  width: int = 240, height: int = 180, readout=None) -> snn.Network:
    """The spiking driver's network for ``track`` with read-out weights from ``profile`` (one segment per
    place cell: place ``p``'s throttle and brake weights, see the module docstring). ``readout``: other
    read-out weights (k, P) instead (``clone`` reads the place code through an identity)."""
    p = params or SpikingParams()
    P = p.n_places
    if len(profile) != P:
        raise ValueError(f"the profile has {len(profile)} segments, the network {P} places")
    places = place_map(track, width, height, P, p.radius_px, p.pool).ravel()
    w = np.zeros((P, 2 * places.size), np.float32)          # (OFF, ON) channels, flattened channel-major
    on_track = np.flatnonzero(places >= 0)
    w[places[on_track], places.size + on_track] = p.w_in      # ON events only: the car's front edge
    inh = np.zeros((P, P), np.float32)                   # lateral inhibition beyond the neighbours
    for d in range(2, p.inh_reach + 1):
        for sgn in (1, -1):
            inh[(np.arange(P) + sgn * d) % P, np.arange(P)] = -p.w_inh
    ro = np.stack([profile.throttle, profile.brake, np.ones(P)]).astype(np.float32)   # place p's weights
    net = snn.Network(input_shape=(2, height, width), dt=p.dt)
    net.add("pool", snn.SumPool2d(p.pool))
    net.add("flat", snn.Flatten())
    net.add("where", snn.Linear(weight=w, bias=False))
    net.add("place", snn.LIF(tau=p.tau_place, threshold=p.threshold))
    net.add("wta", snn.Linear(weight=inh, bias=False))
    if readout is not None:
        ro = np.asarray(readout, np.float32)
    net.add("readout", snn.Linear(weight=ro, bias=False))
    net.add("drive", snn.LI(tau=p.tau_drive))
    net.connect("input", "pool")
    net.connect("pool", "flat")
    net.connect("flat", "where")
    net.connect("where", "place")
    net.connect("place", "wta")
    net.connect("wta", "place", recurrent=True)
    net.connect("place", "readout")
    net.connect("readout", "drive")
    net.connect("drive", "output")
    return net


class SpikingDriver(Controller):
    """The spiking driver (see the module docstring)."""

    name = "snn"
    plan_pool = "mean"             # a place's read-out weight: the plan averaged over the place ...
    plan_guard_m = 0.025           # ... accelerating 2.5 cm later than the plan (the place code's spread)

    def __init__(self, track: Track, profile: ThrottleProfile | None = None, params: SpikingParams | None = None,
                 width: int = 240, height: int = 180, car_length_m: float = 0.07):
        from snn.engines.event import EventEngine
        self._engine_cls = EventEngine
        self.params = params or SpikingParams()
        self.track = track
        self.track_length_m = track.length_m
        self.width, self.height = width, height
        self.car_length_m = car_length_m
        self.n_segments = self.params.n_places
        if profile is None:          # the untuned guess, moved from where the car's centre is to its front
            c = ThrottleProfile.from_curvature(track, self.n_segments)
            k = int(round(self.place_lead_m / track.length_m * self.n_segments))
            profile = ThrottleProfile(np.roll(c.throttle, -k), np.roll(c.brake, -k))
        self.set_profile(profile)
        warm_up(self.engine, "drive")                 # JIT before the loop, not in its first steps

    def set_profile(self, profile: ThrottleProfile) -> None:
        """New read-out weights (the network is rebuilt and recompiled)."""
        self.profile = profile.copy()
        self.net = build_network(self.track, self.profile, self.params, self.width, self.height)
        self.engine = self._engine_cls(self.net, t0=0)   # at rest at the env's t = 0

    @property
    def place_lead_m(self) -> float:
        """How far ahead of the car's centre the profile read at the place that fires is (m, may be
        negative): the place code says where the car's front is; the profile is meant ``lead_m`` ahead of
        its centre."""
        return self.params.lead_m - 0.5 * self.car_length_m

    def segment_of(self, track_position_m: float) -> int:
        """The place whose cell fires when the car's centre is at ``track_position_m`` (its front's)."""
        return int((track_position_m + 0.5 * self.car_length_m) / self.track_length_m * self.n_segments) \
            % self.n_segments

    def profile_from_plan(self, car, a_lat: float, brake_frac: float) -> ThrottleProfile:
        """The curvature plan (``ThrottleProfile.from_plan``) as per-place weights: averaged over each place
        (the population read-out interpolates), accelerating ``plan_guard_m`` later, and read where the
        car's centre is ``lead_m`` ahead when its front is at the place."""
        return ThrottleProfile.from_plan(self.track, self.n_segments, car, a_lat, brake_frac,
                                         lead_m=self.place_lead_m, guard_m=self.plan_guard_m, pool=self.plan_pool)

    def reset(self, env, seed=None) -> None:
        self.engine.reset()
        self._a = np.zeros(2, np.float32)

    def drive(self, t_us: float) -> np.ndarray:
        """The three read-out potentials at ``t_us``."""
        return self.engine.potential("drive", t=t_us)

    def act(self, obs, info):
        p = self.params
        t_end = feed_obs(self.engine, obs, info)
        v0, v1, v2 = self.drive(t_end).tolist()      # Python floats: no numpy scalars per step
        if v2 < p.lost_below:
            return np.array([p.start_throttle, 0.0], np.float32)
        if v1 / v2 > 0.5:
            return np.array([0.0, 1.0], np.float32)
        return np.array([min(1.0, max(0.0, v0 / v2)), 0.0], np.float32)

    def to_nir(self):
        """The network as a ``nir.NIRGraph`` (every node plain NIR)."""
        return self.net.to_nir()

    def describe(self) -> dict:
        return {"name": self.name, **asdict(self.params)}


def make_spiking(env, profile: str | ThrottleProfile | None = None, **kw) -> SpikingDriver:
    """The spiking driver for ``env`` (``profile``: a ``ThrottleProfile`` or JSON path of ``n_places``
    segments, ``"curvature"`` for the untuned guess, or None: the tuned one on the default track)."""
    u = env.unwrapped
    params = SpikingParams(**kw) if kw else SpikingParams()
    if isinstance(profile, str) and profile != "curvature":
        profile = ThrottleProfile.load(profile)
    elif profile is None and u.track.name == "default" and os.path.exists(default_profile_path("spiking")):
        loaded = ThrottleProfile.load(default_profile_path("spiking"))
        profile = loaded if len(loaded) == params.n_places else None
    elif isinstance(profile, str):
        profile = None
    return SpikingDriver(u.track, profile, params, u.width, u.height, u.car.length)


__all__ = ["SpikingDriver", "SpikingParams", "build_network", "place_map", "make_spiking"]
