"""The spiking ball tracker: a network of the framework's layers, run by ``snn.engines.EventEngine`` on the
stereo event stream, that finds the ball in each camera and pairs the two views.

Input: both cameras' events as one stream, input shape ``(4, 128, 128)``, channel ``2 camera + polarity``
(``stereo_input``). The network (``build_network``; Conv2d, SumPool2d, Delay and LIF only,
so it saves, exports to plain NIR and maps to hardware like any other):

    act        IF (2, 128, 128): one neuron per pixel and camera, both polarities (a 1x1 Conv2d, weight 1,
               threshold 0.5): a relay that fires once for each event, where the event is.
    place      LIF (2, 32, 32): place cells of ``cell`` x ``cell`` px (SumPool2d of act), tau ``place_tau``
               4 ms, threshold 2.5: a cell's membrane is a time surface of its 16 pixels (an exponentially
               decaying count of their events), and it fires only when three or more events fell in it
               within a few ms: the sensor's uncorrelated noise and hot pixels do not reach it, the ball's
               outline does. Winner-take-all by lateral inhibition: a Conv2d covering the whole grid takes
               ``inhibition`` from every other place cell of the camera one ``dt`` later (a recurrent edge),
               so only the cells the ball keeps driving hardest fire.
    onset      LIF (2, 32, 32): one spike per burst of a place cell: its place cell's spike, and the same
               spike taken back one ``dt`` later (``Delay(steps=1)``, weight -1), tau 2 ms, threshold 0.5;
               the burst's later spikes fall on the negative membrane.
    disparity  LIF (max_disparity + 1, 32, 32): coincidence cells, one per left place cell and disparity d
               (in cells): left cell (y, x) and right cell (y +- 1, x - d) together (a Conv2d over both
               cameras' onset maps; threshold 1.5, tau 2 ms). The active cells pair the two
               winners and give their coarse disparity.
    motion     LIF (16, 32, 32): delay-line velocity: an onset ``motion_delay`` s ago (``Delay``) and its
               neighbour's onset now in one of 8 directions (two Conv2d, threshold 1.5, tau ``motion_tau``),
               channel ``8 camera + direction``: the image velocity in cells per ``motion_delay``.

The ball's sub-pixel circle is read out from the act population: the spikes of act neurons within the
winning place cell's window, as exponentially decaying moments (time constant ``readout_tau``), with the
same algebraic circle fit as the classical tracker (``tracker._fit``). It is a population read-out of the
network's spikes done at the network's edge (a spike's position is where an act neuron sits), not a
second tracker: nothing outside the network sees the camera events.

``SNNDodger`` runs the network in the loop: each step it feeds the events delivered so far, in time
order, up to the *safe horizon* ``t - (usb timeout + transfer)`` (two USB links deliver packets out of
order across cameras; an event older than the horizon has surely arrived, as an AER merger's reorder
window), reads the winners, the disparity and the decoded circles, and feeds the two circles to the same
ballistic EKF and collision decision as the classical baseline (``tasks.ball.ekf``). So the comparison of
``snn`` and ``ekf`` is a comparison of the two trackers on the same throws, with one decision rule.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numba
import numpy as np

from .controllers import EKFDodger
from .ekf import EKFParams, stereo_match
from .tracker import CX, CY, N_COLS, OX, OY, RAD, S, SECTOR0, ST, T_LAST, USED, Track, add_event

# the 8 motion directions (dx, dy) in place cells
DIRECTIONS = ((1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1))


@dataclass(frozen=True)
class SpikingParams:
    """Parameters of the spiking tracker (see the module docstring). Times in s, sizes in px."""
    cell: int = 4
    place_tau: float = 4e-3
    place_threshold: float = 2.5
    inhibition: float = 1.0
    max_disparity: int = 12              # cells
    motion_delay: float = 8e-3
    motion_tau: float = 2e-3             # coincidence window of the motion cells
    dt: float = 1e-4                     # the recurrent (inhibition) edges deliver one dt later
    readout_tau: float = 5e-3
    readout_window: float = 64.0
    readout_ring: float = 2.0
    place_level: float = 1.5             # decayed place spikes for a winner
    winner_hold: float = 10e-3           # a silent WTA keeps its winner this long

    def as_dict(self) -> dict:
        return asdict(self)


def build_network(width: int = 128, height: int = 128, params: SpikingParams | None = None):
    """The spiking tracker's ``snn.Network`` for a stereo pair of ``width`` x ``height`` sensors (input
    ``(4, height, width)``: channel ``2 camera + polarity``)."""
    import snn

    p = params or SpikingParams()
    c = int(p.cell)
    if width % c or height % c:
        raise ValueError(f"the sensor ({width}x{height}) must be a whole number of {c}-px place cells")
    gw, gh = width // c, height // c
    net = snn.Network(input_shape=(4, height, width), dt=p.dt)
    net.add("act_conv", snn.Conv2d(weight=np.ones((2, 2, 1, 1), np.float32), groups=2, bias=False))
    net.add("act", snn.IF(threshold=0.5))
    net.add("pool", snn.SumPool2d(c))
    net.add("place", snn.LIF(tau=p.place_tau, threshold=p.place_threshold))
    # winner-take-all: every place spike inhibits every other place cell of its camera, one dt later
    wi = np.full((2, 1, 2 * gh - 1, 2 * gw - 1), -p.inhibition, np.float32)
    wi[:, 0, gh - 1, gw - 1] = 0.0
    net.add("inhibit", snn.Conv2d(weight=wi, padding=(gh - 1, gw - 1), groups=2, bias=False))
    # disparity: left cell (y, x) and right cell (y + dy, x - d), dy in -1..1 -> unit (d, y, x)
    nd = int(p.max_disparity) + 1
    wd = np.zeros((nd, 2, 3, 2 * nd - 1), np.float32)
    for d in range(nd):
        wd[d, 0, 1, nd - 1] = 1.0
        wd[d, 1, :, nd - 1 - d] = 1.0
    net.add("disp_in", snn.Conv2d(weight=wd, padding=(1, nd - 1), bias=False))
    net.add("disparity", snn.LIF(tau=2e-3, threshold=1.5))
    # motion: a place cell's spike motion_delay ago and its neighbour's (dx, dy) now -> unit (cam, k, y, x)
    nk = len(DIRECTIONS)
    w_past = np.ones((2 * nk, 1, 1, 1), np.float32)
    w_now = np.zeros((2 * nk, 1, 3, 3), np.float32)
    for cam in range(2):
        for k, (dx, dy) in enumerate(DIRECTIONS):
            w_now[cam * nk + k, 0, 1 + dy, 1 + dx] = 1.0
    # onset: one spike per burst of a place cell (its own spike, minus itself one dt later, tau 2 ms)
    one = np.ones((2, 1, 1, 1), np.float32)
    net.add("onset_now", snn.Conv2d(weight=one, groups=2, bias=False))
    net.add("onset_lag", snn.Delay(steps=1))
    net.add("onset_inh", snn.Conv2d(weight=-one, groups=2, bias=False))
    net.add("onset", snn.LIF(tau=2e-3, threshold=0.5))
    net.add("past", snn.Delay(seconds=p.motion_delay))
    net.add("mot_past", snn.Conv2d(weight=w_past, groups=2, bias=False))
    net.add("mot_now", snn.Conv2d(weight=w_now, padding=1, groups=2, bias=False))
    net.add("motion", snn.LIF(tau=p.motion_tau, threshold=1.5))
    for a, b in (("input", "act_conv"), ("act_conv", "act"), ("act", "pool"), ("pool", "place"),
                 ("place", "inhibit"), ("onset", "disp_in"), ("disp_in", "disparity"),
                 ("place", "onset_now"), ("onset_now", "onset"), ("place", "onset_lag"), ("onset_lag", "onset_inh"),
                 ("onset_inh", "onset"), ("onset", "past"),
                 ("past", "mot_past"), ("mot_past", "motion"), ("onset", "mot_now"), ("mot_now", "motion")):
        net.connect(a, b)
    for name in ("act", "place", "disparity", "motion"):          # one Output per population read out
        net.add(f"{name}_out", snn.Output())
        net.connect(name, f"{name}_out")
    net.connect("inhibit", "place", recurrent=True)
    return net


def stereo_input(ev_left, ev_right, width: int = 128, height: int = 128) -> np.ndarray:
    """Both cameras' events as one time-ordered generic input (fields ``t`` us, ``index`` into the
    network's ``(4, height, width)`` input)."""
    from snn.engines.event import make_spikes
    t = np.concatenate([ev_left["t"], ev_right["t"]])
    idx = []
    for cam, ev in enumerate((ev_left, ev_right)):
        idx.append(((cam * 2 + ev["p"].astype(np.int64)) * height + ev["y"].astype(np.int64)) * width
                   + ev["x"].astype(np.int64))
    i = np.concatenate(idx)
    order = np.argsort(t, kind="stable")
    return make_spikes(t[order].astype(np.int64), i[order])


@numba.njit(cache=True)
def decode_circle(t_us, x, y, c, gx, gy, gate, inv_tau, window, nd, ring, min_events):
    """Add act spikes (t us, x, y) within ``gate`` px of (gx, gy) to the read-out ``c`` (one row of the
    tracker's cluster columns: decayed moments, directional activities, circle fit; ``tracker.add_event``);
    once it holds ``min_events`` decayed spikes, only spikes within ``ring`` px of its circle count (a
    noise spike inside or beside the ball would pull a circle of a few pixels)."""
    for i in range(t_us.shape[0]):
        ex = float(x[i])
        ey = float(y[i])
        if math.hypot(ex - gx, ey - gy) > gate:
            continue
        if c[0, USED] != 0.0 and c[0, S] >= min_events and \
                abs(math.hypot(ex - c[0, CX], ey - c[0, CY]) - c[0, RAD]) > ring:
            continue
        ti = float(t_us[i])
        if c[0, USED] == 0.0:
            for j in range(N_COLS):
                c[0, j] = 0.0
            c[0, USED] = 1.0
            c[0, OX], c[0, OY] = gx, gy
            c[0, CX], c[0, CY] = ex, ey
            c[0, T_LAST] = ti
        add_event(c, 0, ti, ex, ey, inv_tau, nd, window)


class SNNDodger(EKFDodger):
    """The spiking tracker in the loop, with the shared EKF and decision (see the module docstring)."""

    name = "snn"

    #: the read-out's circle is more precise than the cluster tracker's (median error 0.05-0.07 px against
    #: 0.1 px on the first 30 ms of 40 throws), so the EKF is told so
    ekf_defaults = {"pixel_sigma": 0.1}

    def __init__(self, env=None, spiking: SpikingParams | dict | None = None, ekf=None, min_events: float = 8.0,
                 min_directions: int = 5):
        self.spiking_params = spiking if isinstance(spiking, SpikingParams) else SpikingParams(**(spiking or {}))
        self.min_events, self.min_directions = float(min_events), int(min_directions)
        self._net = None
        if not isinstance(ekf, EKFParams):
            ekf = EKFParams(**{**self.ekf_defaults, **(ekf or {})})
        super().__init__(env, ekf=ekf)

    def network(self):
        """The network this controller runs (``snn.Network``)."""
        if self._net is None:
            self._net = build_network(self.rig.width, self.rig.height, self.spiking_params)
        return self._net

    def reset_perception(self) -> None:
        super().reset_perception()
        from snn.engines.event import EventEngine
        if getattr(self, "engine", None) is None or self.engine.net is not self.network():
            self.engine = EventEngine(self.network(), record=["act", "place", "disparity", "motion"])
        self.engine.reset()
        p = self.spiking_params
        names = self.engine.node_names
        self._node = {n: names.index(n) for n in ("act", "place", "disparity", "motion")}
        self._w, self._h = self.rig.width, self.rig.height
        self._gw, self._gh = self._w // p.cell, self._h // p.cell
        self._place = np.zeros(2 * self._gw * self._gh)              # (cam, y, x) flat, as the network
        self._disp = np.zeros((int(p.max_disparity) + 1) * self._gw * self._gh)
        self._motion = np.zeros(2 * len(DIRECTIONS) * self._gw * self._gh)
        self._t_act = 0.0
        self._pending = []
        self._readout = [np.zeros((1, N_COLS)) for _ in range(2)]
        env = self.env
        self._lag_us = int(round((env.usb.timeout + env.usb.transfer) * 1e6))
        self.winners = [None, None]
        self._won_at = [0, 0]
        self.spikes = {n: 0 for n in self._node}

    # -- the network in the loop -------------------------------------------------------------------
    def _run_network(self, ev_left, ev_right, t_now_us: int) -> np.ndarray:
        """Feed what is certain by the safe horizon; returns the network's spikes."""
        if len(ev_left) or len(ev_right):
            self._pending.append(stereo_input(ev_left, ev_right, self._w, self._h))
        horizon = t_now_us - self._lag_us
        if horizon <= 0:
            from snn.engines.event import SPIKE_DTYPE
            return np.empty(0, SPIKE_DTYPE)
        if self._pending:
            x = np.concatenate(self._pending) if len(self._pending) > 1 else self._pending[0]
            x = x[np.argsort(x["t"], kind="stable")]
            cut = int(np.searchsorted(x["t"], horizon, side="right"))
            self._pending = [x[cut:]] if cut < len(x) else []
            out = [self.engine.feed(x[:cut])] if cut else []
        else:
            out = []
        out.append(self.engine.flush(horizon))
        return np.concatenate(out) if len(out) > 1 else out[0]

    def _decay_to(self, arr, t_us, tau, last):
        arr *= math.exp(-max(0.0, t_us - last) / (tau * 1e6))

    def _track(self, ev_left, ev_right, odometry, t):
        p = self.spiking_params
        t_now = int(round(t * 1e6))
        spikes = self._run_network(ev_left, ev_right, t_now)
        horizon = t_now - self._lag_us
        for name, k in self._node.items():
            self.spikes[name] += int(np.count_nonzero(spikes["node"] == k))
        # decayed spike counts of place, disparity and motion cells (their read-out)
        self._decay_to(self._place, horizon, p.place_tau, self._t_act)
        self._decay_to(self._disp, horizon, p.place_tau, self._t_act)
        self._decay_to(self._motion, horizon, p.place_tau, self._t_act)
        for arr, name in ((self._place, "place"), (self._disp, "disparity"), (self._motion, "motion")):
            s = spikes[spikes["node"] == self._node[name]]
            if len(s):
                age_us = (horizon - s["t"]) - s["t_ps"] * 1e-6           # spikes: int64 us + ps (docs/time.md)
                w = np.exp(-age_us * 1e-6 / p.place_tau)
                np.add.at(arr, s["index"], w)
        self._t_act = horizon
        n_cell = self._gw * self._gh
        act = spikes[spikes["node"] == self._node["act"]]
        for cam in range(2):
            pl = self._place[cam * n_cell:(cam + 1) * n_cell]
            k = int(np.argmax(pl))
            if pl[k] >= p.place_level:
                gy, gx = divmod(k, self._gw)
                self.winners[cam] = (gx, gy)
                self._won_at[cam] = horizon
            elif self.winners[cam] is not None and horizon - self._won_at[cam] > p.winner_hold * 1e6:
                self.winners[cam] = None          # the WTA has been silent too long: the ball is lost
            if self.winners[cam] is None:
                continue
            gx, gy = self.winners[cam]
            a = act[(act["index"] // (self._w * self._h)) == cam]
            if len(a):
                rem = a["index"] % (self._w * self._h)
                cx, cy = (gx + 0.5) * p.cell - 0.5, (gy + 0.5) * p.cell - 0.5
                c = self._readout[cam]
                r = max(c[0, RAD], 0.0)
                if c[0, USED] and c[0, S] >= self.min_events and \
                        math.hypot(c[0, CX] - cx, c[0, CY] - cy) <= p.cell + r:
                    cx, cy, gate = c[0, CX], c[0, CY], 2.0 * r + 3.0       # follow the read-out's own circle
                else:
                    gate = p.cell + 2.0 * r + 3.0                        # around the winning place cell
                decode_circle(a["t"].astype(np.float64), rem % self._w, rem // self._w, c, cx, cy, gate,
                              1.0 / (p.readout_tau * 1e6), float(p.readout_window), 8, float(p.readout_ring),
                              self.min_events)
        q = odometry[:3]
        ekf = self.ekf
        tracks = [self._readout_track(cam, horizon) for cam in range(2)]
        if not ekf.initialised:
            bl, br = tracks
            if bl is not None and br is not None and abs(bl.t - br.t) < 3000 and self._paired() \
                    and stereo_match(bl, br):
                ekf.init_from_stereo(0.5 * (bl.t + br.t) * 1e-6, bl, br, q)
                self._used = [bl.t, br.t]
            return
        meas = [(tr.t, cam, tr) for cam, tr in enumerate(tracks) if tr is not None and tr.t > self._used[cam]]
        self._fuse(meas, q)

    def _readout_track(self, cam, t_us):
        c = self._readout[cam]
        if c[0, USED] == 0.0 or self.winners[cam] is None:
            return None
        f = math.exp(-max(0.0, t_us - c[0, T_LAST]) / (self.spiking_params.readout_tau * 1e6))
        act = c[0, S] * f
        dirs = int(np.count_nonzero(c[0, SECTOR0:SECTOR0 + 8] * f >= 0.5))
        if act < self.min_events or dirs < self.min_directions:
            return None
        t_mean = c[0, T_LAST] + (c[0, ST] / c[0, S] if c[0, S] > 0 else 0.0)
        return Track(t=float(t_mean), t_last=float(c[0, T_LAST]), u=float(c[0, CX]), v=float(c[0, CY]),
                     radius=float(c[0, RAD]), activity=float(act), directions=dirs, valid=True)

    def _paired(self) -> bool:
        """The disparity cells pair the two winners: the left winner's cell has an active disparity unit
        at the winners' disparity (within one cell)."""
        (lx, ly), (rx, ry) = self.winners
        d = lx - rx
        if d < -1 or d > self.spiking_params.max_disparity + 1 or abs(ly - ry) > 1:
            return False
        n_cell = self._gw * self._gh
        for dd in (d - 1, d, d + 1):
            if 0 <= dd <= self.spiking_params.max_disparity and self._disp[dd * n_cell + ly * self._gw + lx] > 0.3:
                return True
        return False

    def motion(self, cam: int):
        """(dx, dy) px/s of the delay-line velocity cells at camera ``cam``'s winner, or None."""
        if self.winners[cam] is None:
            return None
        gx, gy = self.winners[cam]
        n_cell = self._gw * self._gh
        act = np.array([self._motion[(cam * len(DIRECTIONS) + k) * n_cell + gy * self._gw + gx]
                        for k in range(len(DIRECTIONS))])
        if act.sum() < 0.3:
            return None
        v = np.array(DIRECTIONS, float).T @ act / act.sum()
        return v * self.spiking_params.cell / self.spiking_params.motion_delay


def make_spiking(env=None, **options) -> SNNDodger:
    """The spiking controller of ``BallDodge-v0`` (``TaskSpec.controllers["snn"]``): options ``spiking``
    (a dict of ``SpikingParams`` fields), ``ekf`` (of ``EKFParams``), ``min_events``, ``min_directions``."""
    return SNNDodger(env, **options)


__all__ = ["SpikingParams", "build_network", "stereo_input", "decode_circle", "SNNDodger", "make_spiking",
           "DIRECTIONS"]
