"""The event-driven engine: input events in, output spikes with exact times out, no global clock.

``EventEngine(net, mode="exact" | "clocked", dt=None, input_shape=None, t0=None)`` compiles a
``snn.Network`` into flat arrays (``_event_compile``) and runs it with numba (``_event_exact``,
``_event_clocked``):

- ``feed(events)`` -> output spikes; state (membranes, queued delayed spikes, pending predicted
  crossings) is kept between calls, so a live stream can be fed chunk by chunk;
- ``flush(until_t)`` -> the spikes up to ``until_t`` (microseconds) once no more input before it
  will come; ``run(events, until_t=None)`` = ``feed`` + ``flush``;
- ``counts`` (input events, synaptic events, spikes, per node), ``potential(name, t)`` (sample the
  membrane, e.g. of an ``LI`` readout), ``reset()``.

The engine works on a copy of the network's graph with every shape resolved; it never changes the
network it is given (``input_shape`` sets the copy's). It compiles the weights when it is built: build a
new engine after changing them.

Inputs are the project's event record (``t`` in microseconds, ``x``, ``y``, ``p``): for an input
shape ``(2, H, W)`` an event is input neuron ``(p, y, x)``, for ``(1, H, W)`` or ``(H, W)`` it is
``(y, x)`` (polarity ignored); any other input takes a structured array with fields ``t`` (us) and
``index`` (flat C-order input index), e.g. ``make_spikes``. Events must be time-ordered.

Time (``docs/time.md``): times are microseconds on the input's own clock, epoch timestamps included. The
engine's *origin* ``t0`` is when the network is at rest and, in clocked mode, where its grid starts; it
defaults to the first input event's time (or, if ``flush`` comes first, its ``until_t``). Inside, times
are int64 picoseconds after the origin (up to 53 days after it). Output spikes are ``SPIKE_DTYPE`` =
(``t`` int64 us on the input's clock, ``t_ps`` int32 picoseconds past ``t``, ``node`` int32, ``index``
int64 flat C-order neuron index): exact, nothing rounded. ``engine.node_names[node]`` names the
population; by default those feeding an ``Output`` are recorded (``record="all"`` or a list of names).

Modes. ``"exact"``: continuous time: each neuron decays analytically when touched; CubaLIF/ALIF/biased
crossings between inputs are predicted and queued; ``Delay`` in steps and recurrent edges (one step) need
``dt``, delays in seconds are used as given. ``"clocked"``: the clocked engine's time grid
``t_k = t0 + k dt``: inputs with ``t_k <= t < t_{k+1}`` are delivered at step ``k`` (``snn.bridge.to_input``
bins the same way for the ``ClockedEngine``), and every population is updated with the clocked engine's
float32 step rule in the same order, so on the same grid both engines give identical spike trains.
"""
from __future__ import annotations

import numpy as np

from encoders.errors import TimeOrderError
from encoders.timeline import PS_PER_US, grid_origin, seconds_to_ps

from .._jit import Specialised
from . import _event_clocked as ec_run
from . import _event_compile as ec
from . import _event_exact as ex
from . import _event_heap as eh
from . import _event_io as eio

SPIKE_DTYPE = np.dtype([("t", "<i8"), ("t_ps", "<i4"), ("node", "<i4"), ("index", "<i8")])
_HORIZON_PS = 10 ** 18  # predicted crossings further than ~11.6 days ahead are not queued


class EventEngine:
    """Event-driven simulation of a ``snn.Network`` (see the module docstring)."""

    def __init__(self, net, mode: str = "exact", dt: float | None = None, input_shape=None,
                 method: str = "exact", record=None, t0: int | None = None, sparse: bool = True,
                 heap_capacity: int = 1 << 16, out_capacity: int = 1 << 16, fast: bool = True):
        graph = net.resolved(input_shape)
        dt = net.dt if dt is None else float(dt)
        if mode == "clocked" and not dt:
            raise ValueError("mode='clocked' needs dt (seconds), as the ClockedEngine")
        self.net, self.mode, self.dt, self.method, self.fast = net, mode, dt, method, fast
        self.program = ec.compile_network(graph, mode=mode, dt=dt, method=method, record=record, sparse=sparse,
                                          fast=fast)
        self.node_names = list(self.program.pop_names)
        self.input_shape = tuple(graph.input_shape)
        self._t0 = None if t0 is None else grid_origin(None, t0)
        self.dt_ps = seconds_to_ps(dt) if mode == "clocked" else None
        self._heap_capacity, self._out_capacity = heap_capacity, out_capacity
        arrays = self.program.arrays
        self._slots = ec.state_slots(arrays) if mode == "exact" and np.any(arrays.pop_cl) else None
        # the kernels, called with this engine's own arrays only: without per-call type dispatch
        self._run = Specialised(ex.run_exact if mode == "exact" else ec_run.run_clocked)
        self._advance_all = Specialised(ex.advance_all)
        self.reset()

    @property
    def t0(self) -> int | None:
        """The origin (us on the input's clock): given, or learnt from the first input; None before."""
        return self._origin

    @property
    def paths(self) -> dict:
        """Which path each projection takes: ``{"input -> conv -> lif": "taps" | "general"}``."""
        names = {ec.PATH_TAPS: "taps", ec.PATH_GENERAL: "general"}
        return {d: names[int(c)] for d, c in zip(self.program.proj_desc, self.program.proj_path)}

    # --- state -----------------------------------------------------------------------------------
    def reset(self):
        """Back to rest at ``t0`` (a learnt origin is forgotten): membranes at rest, empty queue, zero counts."""
        pr = self.program
        npop = pr.pop_model.shape[0]
        n = int(pr.pop_off[-1])
        self._origin = None
        self._queue = eh.new_queue(self._heap_capacity)
        cap = self._out_capacity
        self._out = ex.Outputs(np.empty(cap, np.int64), np.empty(cap, np.int32), np.empty(cap, np.int64))
        bs = max(pr.buf_size, 1)
        self._bufs = ex.Buffers(np.empty(bs, np.int64), np.empty(bs, np.float64), np.empty(bs, np.int64),
                                np.empty(bs, np.float64))
        self._memo = ex.new_memo(pr.n_memo if self.mode == "exact" else 0)
        if self.mode == "exact":
            self._st = ex.new_state(*(self._to_slots(pr.init[s]) for s in ("v", "i", "a")), npop)
        else:
            syn, spk = np.zeros(npop, np.int64), np.zeros(npop, np.int64)
            f32 = (lambda x: x.astype(np.float64).astype(np.float32))
            self._st = ec_run.ClockedState(
                v=f32(pr.init["v"]), i=f32(pr.init["i"]), a=f32(pr.init["a"]), ref=np.zeros(n, np.int32),
                acc=np.zeros(n, np.float64), fired=np.zeros(n, np.int64), n_fired=np.zeros(npop, np.int64),
                flag=np.zeros(n, np.bool_), syn=syn, spikes=spk)
        self._ctl = np.zeros(ex.CTL_SIZE, np.int64)
        self._ctl[ex.CTL_MAX_PUSH] = pr.max_push
        self._pending_t = np.zeros(0, np.int64)   # inputs (ps after the origin, or steps) not yet processed
        self._pending_i = np.zeros(0, np.int64)
        self._done_until = -1                     # processed through here (ps or step)
        self._last_input = None                   # time (ps) or step of the latest input fed
        if self._t0 is not None:
            self._start(self._t0)

    def _start(self, origin: int):
        """Fix the origin (given, or the first input or flush) and queue the crossings of bias-driven
        neurons from rest."""
        self._origin = int(origin)
        pr = self.program
        if self.mode == "exact" and np.any(pr.pop_cross == 1):
            while self._queue.t.shape[0] - self._queue.size[0] < int(pr.pop_off[-1]) + pr.max_push:
                self._queue = eh.grow(self._queue)
            ex.init_predictions(pr.arrays, self._st, self._queue, _HORIZON_PS)

    # --- input -----------------------------------------------------------------------------------
    def _enqueue(self, events):
        ev = np.asarray(events)
        if self._origin is None:
            if "t" not in (ev.dtype.names or ()):
                raise TypeError(f"expected a structured array with field t; got dtype {ev.dtype}")
            if not ev.shape[0]:
                return
            self._start(grid_origin(ev["t"][0]))
        t_rel, idx = input_indices(ev, self.input_shape, self._origin)
        if self.mode == "clocked":
            tt = t_rel // self.dt_ps
            if tt.size and tt[0] <= self._done_until:
                raise TimeOrderError(f"input at t={self._us(t_rel[0])} us falls in a grid step already run")
        else:
            tt = t_rel
            if tt.size and tt[0] <= self._done_until:
                raise TimeOrderError(f"input at t={self._us(t_rel[0])} us is earlier than the time already "
                                     "simulated (flush(until_t) promised no input before it)")
        if self._pending_t.size and tt.size and tt[0] < self._pending_t[-1]:
            raise TimeOrderError("input chunk starts before the previous chunk ended")
        if tt.size:
            self._last_input = int(tt[-1])
        if self._pending_t.size:
            self._pending_t = np.concatenate([self._pending_t, tt])
            self._pending_i = np.concatenate([self._pending_i, idx])
        else:  # (the usual live case: everything before was processed)
            self._pending_t, self._pending_i = np.ascontiguousarray(tt, np.int64), np.ascontiguousarray(idx, np.int64)

    def _us(self, rel_ps) -> float:
        return self._origin + int(rel_ps) / PS_PER_US

    def feed(self, events) -> np.ndarray:
        """Process a time-ordered chunk; returns the output spikes that are certain so far.

        The last instant of the chunk (exact) or its last grid step (clocked) is held back until the
        next chunk or ``flush``, because more input at that same time could still come.
        """
        return eio.concat_records(self._feed(events), SPIKE_DTYPE)

    def flush(self, until_t: float | None = None) -> np.ndarray:
        """Process everything up to ``until_t`` (us on the input's clock, inclusive; default: the last
        input fed)."""
        return eio.concat_records(self._flush(until_t), SPIKE_DTYPE)

    def run(self, events, until_t: float | None = None) -> np.ndarray:
        """``feed(events)`` then ``flush(until_t)``; returns all the spikes. (Exact mode, ``until_t`` at or
        after the chunk's last event: one pass of the kernel instead of two, the same spikes: a live
        controller's step.)"""
        if until_t is not None and self.mode == "exact":
            self._enqueue(events)
            if self._origin is not None and self._pending_t.size:
                rel = _rel_ps(until_t, self._origin)
                if rel >= int(self._pending_t[-1]):
                    return eio.concat_records(self._advance(rel, inclusive=True), SPIKE_DTYPE)
            chunks = self._advance(int(self._pending_t[-1]), inclusive=False) if self._pending_t.size else []
            return eio.concat_records(chunks + self._flush(until_t), SPIKE_DTYPE)
        return eio.concat_records(self._feed(events) + self._flush(until_t), SPIKE_DTYPE)

    def _feed(self, events) -> list:
        self._enqueue(events)
        if not self._pending_t.size:
            return []
        return self._advance(int(self._pending_t[-1]), inclusive=False)

    def _flush(self, until_t) -> list:
        if until_t is None:
            if self._last_input is None:
                return []
            limit = self._last_input
        else:
            if self._origin is None:
                self._start(grid_origin(until_t))
            rel = _rel_ps(until_t, self._origin)
            if rel < 0:
                return []
            limit = rel if self.mode == "exact" else rel // self.dt_ps
        return self._advance(limit, inclusive=True)

    # --- the loop --------------------------------------------------------------------------------
    def _advance(self, limit: int, inclusive: bool) -> list:
        """Run the kernel up to ``limit``; returns the spikes as a list of record chunks (joined once,
        by the public call)."""
        ctl = self._ctl
        ctl[ex.CTL_INPUT] = 0
        chunks = []
        arrays = self.program.arrays
        while True:
            if self.mode == "exact":
                status = self._run(arrays, self._st, self._queue, self._bufs, self._out, self._memo,
                                   self._pending_t, self._pending_i, ctl, int(limit), bool(inclusive), _HORIZON_PS)
            else:
                k_limit = limit + 1 if inclusive else limit
                status = self._run(arrays, self._st, self._queue, self._bufs, self._out,
                                   self._pending_t, self._pending_i, ctl, int(k_limit))
            if ctl[ex.CTL_NOUT]:
                chunks.append(self._spikes(int(ctl[ex.CTL_NOUT])))
                ctl[ex.CTL_NOUT] = 0
            if status == ex.DONE:
                break
            if status == ex.NEED_HEAP:
                self._queue = eh.grow(self._queue)
        used = int(ctl[ex.CTL_INPUT])
        self._pending_t = self._pending_t[used:]
        self._pending_i = self._pending_i[used:]
        self._done_until = max(self._done_until, limit if inclusive else limit - 1)
        return chunks

    def _spikes(self, n: int) -> np.ndarray:
        s = np.empty(n, SPIKE_DTYPE)
        unit = 1 if self.mode == "exact" else self.dt_ps
        eio.fill_spikes(s, *self._out, n, self._origin, unit)
        return s

    def _to_slots(self, x):
        """A copy of per-neuron values ``x`` (flat C order per population) in the exact state's layout
        (``_event_compile.state_slots``)."""
        if self._slots is None:
            return x.copy()
        out = np.empty_like(x)
        out[self._slots] = x
        return out

    # --- inspection ------------------------------------------------------------------------------
    @property
    def counts(self) -> dict:
        """Input events consumed, synaptic events delivered and spikes emitted (total and per node)."""
        syn, spk = self._st.syn, self._st.spikes
        per = {name: {"synaptic_events": int(syn[k]), "spikes": int(spk[k])}
               for k, name in enumerate(self.node_names) if k > 0}
        return {"input_events": int(self._ctl[ex.CTL_CONSUMED]), "synaptic_events": int(syn.sum()),
                "spikes": int(spk[1:].sum()), "per_node": per}

    def potential(self, name: str, t: float | None = None) -> np.ndarray:
        """Membrane of population ``name`` (its shape) at ``t`` (us on the input's clock; exact mode: default
        = the last time processed; clocked mode: the state after the last step run, ``t`` ignored)."""
        k = self.node_names.index(name)
        pr = self.program
        g0, g1 = int(pr.pop_off[k]), int(pr.pop_off[k + 1])
        if self.mode == "clocked":
            return self._st.v[g0:g1].astype(np.float64).reshape(pr.pop_shapes[k])
        st = self._st
        v, i, a, tl = st.v.copy(), st.i.copy(), st.a.copy(), st.t_last.copy()
        if t is None:
            rel = int(self._ctl[ex.CTL_TIME])
        elif self._origin is None:
            rel = 0
        else:
            rel = _rel_ps(t, self._origin)
        self._advance_all(pr.arrays, v, i, a, tl, int(rel))
        where = slice(g0, g1) if self._slots is None else self._slots[g0:g1]
        return v[where].reshape(pr.pop_shapes[k])


def _rel_ps(t_us, origin: int) -> int:
    """Picoseconds from ``origin`` (us) to ``t_us`` (an int, or a float of fractional microseconds)."""
    if isinstance(t_us, (int, np.integer)):
        return (int(t_us) - origin) * PS_PER_US
    return int(round((float(t_us) - origin) * PS_PER_US))


def input_indices(events, shape, origin: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(picoseconds after ``origin`` us, flat input index) of an event chunk for an input of ``shape``
    (see the module docstring); ``ValueError`` for coordinates outside the input or times before the
    origin / more than 53 days after it, ``TimeOrderError`` for decreasing times."""
    ev = np.asarray(events)
    names = ev.dtype.names or ()
    if "t" not in names:
        raise TypeError(f"expected a structured array with field t; got dtype {ev.dtype}")
    fast = _fast_xyp(ev, names, shape, origin)
    if fast is not None:
        return fast
    t = ev["t"]
    if np.issubdtype(t.dtype, np.integer):
        du = t.astype(np.int64) - np.int64(origin)
        early, span = du.size and du.min() < 0, du.size and du.max() > eio.MAX_SPAN_US
        t_rel = du * PS_PER_US
    else:
        rel = (t.astype(np.float64) - float(origin)) * PS_PER_US
        early, span = rel.size and rel.min() < -0.5, rel.size and rel.max() > eio.MAX_SPAN_PS
        t_rel = np.rint(rel).astype(np.int64) if not span else np.zeros(rel.shape, np.int64)
    if "index" in names:
        idx = ev["index"].astype(np.int64)
    elif {"x", "y"} <= set(names):
        x, y = ev["x"].astype(np.int64), ev["y"].astype(np.int64)
        if len(shape) == 3 and shape[0] == 2 and "p" in names:
            h, w = shape[1], shape[2]
            pol = (ev["p"].astype(np.int64) > 0).astype(np.int64)
            idx = (pol * h + y) * w + x
        elif len(shape) == 3 and shape[0] == 1 or len(shape) == 2:
            h, w = shape[-2], shape[-1]
            idx = y * w + x
        else:
            raise ValueError(f"events with x/y/p need an input shape (2, H, W), (1, H, W) or (H, W); "
                             f"this network's is {shape} (give a field 'index' instead)")
        if x.size and (x.max() >= w or y.max() >= h or x.min() < 0 or y.min() < 0):
            raise ValueError(f"event coordinates outside the input's {w}x{h} pixels")
    else:
        raise TypeError("events need fields x, y (and p) or index")
    n_in = int(np.prod(shape))
    if idx.size and (idx.min() < 0 or idx.max() >= n_in):
        raise ValueError(f"input index outside 0..{n_in - 1}")
    if span:
        raise ValueError(_span_message(origin))
    if early:
        raise TimeOrderError(_early_message(origin))
    if t_rel.size > 1 and np.any(np.diff(t_rel) < 0):
        raise TimeOrderError("input events are not time-ordered")
    return t_rel, idx


def _span_message(origin):
    return (f"input time more than 53 days after the engine's origin t0={origin} us "
            "(EventEngine(t0=...) sets the origin; by default it is the first input's time)")


def _early_message(origin):
    return (f"input time before the engine's origin t0={origin} us "
            "(EventEngine(t0=...) sets the origin; by default it is the first input's time)")


_XYP = {}  # Specialised xyp_indices per kind of field arrays: a small feed's dispatch cost


def _fast_xyp(ev, names, shape, origin):
    """``input_indices`` for integer camera events (t, x, y[, p]) in one numba pass (the same
    arithmetic and the same errors as the numpy path); None where that path is needed."""
    if "index" in names or not {"x", "y"} <= set(names) or ev.ndim != 1:
        return None
    polarity = len(shape) == 3 and shape[0] == 2 and "p" in names
    if not (polarity or len(shape) == 3 and shape[0] == 1 or len(shape) == 2):
        return None
    fields = [ev["t"], ev["x"], ev["y"]] + ([ev["p"]] if polarity else [])
    if any(f.dtype.kind not in "iu" for f in fields):
        return None
    h, w = int(shape[-2]), int(shape[-1])
    t_rel = np.empty(ev.shape[0], np.int64)
    idx = np.empty(ev.shape[0], np.int64)
    # one compiled call per kind of field arrays (what numba types: dtype, layout, alignment, writeable)
    key = (polarity,) + tuple((f.dtype.str, f.flags.c_contiguous, f.flags.aligned, f.flags.writeable) for f in fields)
    call = _XYP.get(key)
    if call is None:
        call = _XYP.setdefault(key, Specialised(eio.xyp_indices))
    status = call(fields[0], fields[1], fields[2], fields[3] if polarity else fields[1], int(h), int(w),
                  bool(polarity), int(origin), t_rel, idx)
    if status == eio.BAD_COORD:
        raise ValueError(f"event coordinates outside the input's {w}x{h} pixels")
    if status == eio.BAD_SPAN:
        raise ValueError(_span_message(origin))
    if status == eio.BAD_EARLY:
        raise TimeOrderError(_early_message(origin))
    if status == eio.BAD_ORDER:
        raise TimeOrderError("input events are not time-ordered")
    return t_rel, idx


def make_spikes(t_us, index) -> np.ndarray:
    """Generic input spikes: a structured array with fields ``t`` (int64 us, or float64 us for times
    between microseconds) and ``index`` (flat input index)."""
    t_us = np.asarray(t_us)
    a = np.empty(t_us.shape[0], [("t", t_us.dtype if t_us.dtype.kind == "f" else "<i8"), ("index", "<i8")])
    a["t"] = t_us
    a["index"] = index
    return a
