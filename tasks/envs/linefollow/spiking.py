"""The spiking line follower: a Braitenberg-style network of the framework's layers, run by
``snn.engines.EventEngine`` in the loop.

    input (1, 128, 128) events -> SumPool2d (4, 8) -> Flatten -> Linear "columns" (512 -> C)
        -> LIF "column" (C column cells)  <- Linear "wta" (C x C, recurrent: every cell inhibits the others)
        -> Linear "readout" (C -> 4) -> LI "motor" (4 leaky integrators)

- ``columns``: events (either polarity) in the region of interest (rows below ``roi_top`` of the image:
  the floor just ahead, where the line is) are summed over 4 x 8 pixel blocks; every block excites the
  cell of its column band (``C`` bands across the image), weight ``w_in``.
- ``column``: a cell fires when its band gets ``~threshold / w_in`` events within its time constant; the
  line's dashes and edges make dense events in one or two bands, the floor's texture sparse ones
  everywhere.
- ``wta``: every spike inhibits the other column cells (``w_inh``, one step ``dt`` later): the line's band
  wins over the texture (winner-take-all across the image).
- ``readout`` / ``motor``: two pairs of leaky integrators, a fast one (``tau_fast``) and a slow one
  (``tau_slow``), each summing the column spikes weighted by the band's position ``x_c`` in [-1, 1] (a
  "right minus left" motor neuron) and by 1 (their total): the driver reads ``x = v0 / v1`` (where the
  line is, the population vector of the column code, as in a Braitenberg vehicle whose two motors are
  normalised by their sum) and ``dx/dt ~ (v0 / v1 - v2 / v3) / (tau_slow - tau_fast)`` (the slow pair
  lags), and steers ``-(kp x + kd dx/dt)``, clipped to [-1, 1].

Every node is a plain layer, so the network saves, exports to NIR and maps to hardware like any other.
Every control step the step's events go through ``EventEngine.run(events, until_t=step end)`` and the
four potentials are read at the step's end. ``kp`` and ``kd`` were tuned on seeded tracks, as the
classical follower's (docs/tasks.md).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

import snn

from ..camera import feed_obs, warm_up
from ..controller import Controller


@dataclass(frozen=True)
class SpikingLineParams:
    columns: int = 16
    roi_top: float = 0.35
    pool: tuple = (4, 8)
    w_in: float = 1.0
    tau_column: float = 8e-3
    threshold: float = 4.0
    w_inh: float = 0.6
    tau_fast: float = 0.02
    tau_slow: float = 0.06
    dt: float = 1e-4
    kp: float = 2.5
    kd: float = 0.10
    lost_below: float = 0.05


def build_network(width: int = 128, height: int = 128, params: SpikingLineParams | None = None) -> snn.Network:
    p = params or SpikingLineParams()
    ph, pw = p.pool
    hb, wb = height // ph, width // pw
    C = p.columns
    if wb % C:
        raise ValueError(f"{wb} block columns do not split into {C} bands")
    w = np.zeros((C, hb * wb), np.float32)
    row0 = int(np.ceil(p.roi_top * height / ph))
    for r in range(row0, hb):
        for c in range(wb):
            w[c * C // wb, r * wb + c] = p.w_in
    inh = np.full((C, C), -p.w_inh, np.float32)
    np.fill_diagonal(inh, 0.0)
    x = ((np.arange(C) + 0.5) / C * 2 - 1).astype(np.float32)        # band centres in [-1, 1]
    ro = np.stack([x, np.ones(C, np.float32), x, np.ones(C, np.float32)])
    tau = np.array([p.tau_fast, p.tau_fast, p.tau_slow, p.tau_slow])
    net = snn.Network(input_shape=(1, height, width), dt=p.dt)
    net.add("pool", snn.SumPool2d(p.pool))
    net.add("flat", snn.Flatten())
    net.add("columns", snn.Linear(weight=w, bias=False))
    net.add("column", snn.LIF(tau=p.tau_column, threshold=p.threshold))
    net.add("wta", snn.Linear(weight=inh, bias=False))
    net.add("readout", snn.Linear(weight=ro, bias=False))
    net.add("motor", snn.LI(tau=tau))
    net.connect("input", "pool")
    net.connect("pool", "flat")
    net.connect("flat", "columns")
    net.connect("columns", "column")
    net.connect("column", "wta")
    net.connect("wta", "column", recurrent=True)
    net.connect("column", "readout")
    net.connect("readout", "motor")
    net.connect("motor", "output")
    return net


class SpikingLineFollower(Controller):
    """See the module docstring."""

    name = "snn"

    def __init__(self, params: SpikingLineParams | None = None, width: int = 128, height: int = 128):
        from snn.engines.event import EventEngine
        self.params = params or SpikingLineParams()
        self.net = build_network(width, height, self.params)
        self.engine = EventEngine(self.net, t0=0)   # at rest at the env's t = 0
        warm_up(self.engine, "motor")                 # JIT before the loop, not in its first steps

    def reset(self, env, seed=None) -> None:
        self.engine.reset()
        self._x = 0.0
        self._dx = 0.0

    def act(self, obs, info):
        p = self.params
        t_end = feed_obs(self.engine, obs, info)
        v = self.engine.potential("motor", t=t_end)
        if v[1] > p.lost_below and v[3] > p.lost_below:      # else: keep the last estimate
            self._x = float(v[0] / v[1])
            self._dx = (self._x - float(v[2] / v[3])) / (p.tau_slow - p.tau_fast)
        u = -(p.kp * self._x + p.kd * self._dx)
        return np.array([min(1.0, max(-1.0, u))], np.float32)

    def to_nir(self):
        return self.net.to_nir()

    def describe(self) -> dict:
        return {"name": self.name, **asdict(self.params)}


def make_spiking(env, **kw) -> SpikingLineFollower:
    u = env.unwrapped
    return SpikingLineFollower(SpikingLineParams(**kw) if kw else None, u.width, u.height)


__all__ = ["SpikingLineFollower", "SpikingLineParams", "build_network", "make_spiking"]
