"""What every flow estimator here shares: the per-event output record and chunk-by-chunk processing with
state kept between chunks (a stream fed in pieces gives the same output as the whole array)."""
from __future__ import annotations

import numpy as np

from encoders.events import EVENT_DTYPE, as_events

#: One row per input event. ``vx, vy``: optical flow in px/s (x right, y down), NaN where the method gave
#: none; ``lifetime``: seconds the event stays "alive" (the time its edge takes to move one pixel, 1 / speed),
#: 0 where there is no estimate (noise); ``cuts``: edge thinning (plane fitting only) - the index, in the
#: estimator's whole input stream, of an earlier event whose lifetime this event ends (its edge has moved
#: on), else -1. ``apply_thinning`` turns the cuts into final lifetimes.
FLOW_DTYPE = np.dtype([("vx", "<f4"), ("vy", "<f4"), ("lifetime", "<f4"), ("cuts", "<i8")])

NEVER = np.iinfo(np.int64).min // 2   # SAE entry of a pixel that has not fired (older than any event)
OFF, ON = 0, 1                         # polarity planes of the SAE


def empty_flow(n: int = 0) -> np.ndarray:
    out = np.empty(n, FLOW_DTYPE)
    out["vx"] = out["vy"] = np.nan
    out["lifetime"] = 0.0
    out["cuts"] = -1
    return out


def has_flow(flow: np.ndarray) -> np.ndarray:
    """Bool per event: the method gave a flow vector."""
    return np.isfinite(flow["vx"]) & np.isfinite(flow["vy"])


class FlowEstimator:
    """Base of the stateful estimators. Subclasses set ``name`` and implement ``reset()`` and
    ``_run(t, x, y, p, base, out)`` (a numba kernel writing ``out``'s fields for one chunk; ``base`` is the
    index of the chunk's first event in the whole stream; returns the number of events given a flow).

    ``process(chunk)`` -> ``FLOW_DTYPE`` array, one row per event. Chunks must come in time order (as an
    ``encoders.EventStream`` yields them). ``events_in`` and ``flows_out`` count what went through.
    """

    name = "flow"

    def __init__(self, width: int, height: int):
        if width is None or height is None:
            raise ValueError(f"{self.name}: the sensor size (width, height) is needed")
        self.width, self.height = int(width), int(height)
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"{self.name}: bad sensor size {width}x{height}")
        self.events_in = 0
        self.flows_out = 0
        self._last_t = None

    def reset(self):  # pragma: no cover - overridden
        raise NotImplementedError

    def _run(self, t, x, y, p, base, out):  # pragma: no cover - overridden
        raise NotImplementedError

    def _restart(self):
        self.events_in = 0
        self.flows_out = 0
        self._last_t = None

    def process(self, events) -> np.ndarray:
        ev = events if np.asarray(events).dtype == EVENT_DTYPE else as_events(events)
        out = empty_flow(ev.shape[0])
        if not ev.shape[0]:
            return out
        t = np.ascontiguousarray(ev["t"])
        if (self._last_t is not None and t[0] < self._last_t) or np.any(t[1:] < t[:-1]):
            from encoders.errors import TimeOrderError
            raise TimeOrderError(f"{self.name}: events must come in time order")
        x, y = np.ascontiguousarray(ev["x"]), np.ascontiguousarray(ev["y"])
        if int(x.max()) >= self.width or int(y.max()) >= self.height:
            raise ValueError(f"{self.name}: event coordinates outside the {self.width}x{self.height} sensor")
        n = self._run(t, x, y, np.ascontiguousarray(ev["p"]), self.events_in, out)
        self.events_in += ev.shape[0]
        self.flows_out += int(n)
        self._last_t = int(t[-1])
        return out

    def __repr__(self):
        return f"<{type(self).__name__} {self.width}x{self.height}>"


def apply_thinning(flow: np.ndarray, t_us: np.ndarray) -> np.ndarray:
    """Final lifetimes (s) after edge thinning: an event whose ``cuts`` names an earlier event ``k`` ends
    ``k``'s life at its own time, ``tau_k = min(tau_k, t - t_k)``. ``flow`` and ``t_us`` cover the whole
    stream from the estimator's first event (the indices in ``cuts`` count from there)."""
    life = flow["lifetime"].astype(np.float64).copy()
    src = np.flatnonzero(flow["cuts"] >= 0)
    if src.size:
        k = flow["cuts"][src]
        inside = k < len(life)
        src, k = src[inside], k[inside]
        dt = (np.asarray(t_us)[src] - np.asarray(t_us)[k]) * 1e-6
        np.minimum.at(life, k, dt)
    return life.astype(np.float32)
