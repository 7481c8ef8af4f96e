"""The pixel array: state, mismatch, noise and the output bus, advanced one sample at a time."""
from __future__ import annotations

from collections import Counter

import numpy as np

from ..events import EVENT_DTYPE, concat_events
from . import kernels
from .sensor import Sensor, get_sensor


class PixelArray:
    """Simulated DVS pixels of one sensor, fed with intensity images at increasing times.

    ``reset(t_us, image)`` sets every reference level from the first image; ``step(t_us, image)`` adds the
    events of the interval since the previous sample (intensity linear in time in between); ``look(image)``
    tells how much a candidate image would change the pixels without taking it (``step(t_us)`` then takes
    it), so a driver can reject a sample and take a shorter step;
    ``flush(t_us)`` returns everything up to ``t_us`` as one time-sorted event chunk with the noise of that
    window merged in, the constant latency added and the bus limit applied. ``stats`` counts signal and
    noise events, samples, and events delayed / dropped by the bus. Deterministic for a given ``seed``.
    """

    def __init__(self, width: int, height: int, sensor="ideal", seed: int = 0, **overrides):
        self.sensor: Sensor = get_sensor(sensor, **overrides)
        s = self.sensor
        if s.width is not None and (s.width, s.height) != (width, height):
            raise ValueError(f"sensor {s.name} is {s.width}x{s.height}, the images are {width}x{height}")
        if s.c_on <= 0 or s.c_off <= 0:
            raise ValueError("contrast thresholds must be positive")
        self.width, self.height = int(width), int(height)
        n = self.width * self.height
        mismatch, noise, hot, ref0 = np.random.SeedSequence(seed).spawn(4)
        rm = np.random.default_rng(mismatch)
        self.con = np.maximum(s.c_on + s.sigma_c * rm.standard_normal(n), s.c_min)
        self.coff = np.maximum(s.c_off + s.sigma_c * rm.standard_normal(n), s.c_min)
        if s.leak_hz > 0:
            lr = s.leak_hz * np.exp(s.leak_sigma * rm.standard_normal(n) - 0.5 * s.leak_sigma ** 2)
            self.leak = lr * self.con * 1e-6          # log units per microsecond
        else:
            self.leak = np.zeros(n)
        self._leaky = bool(self.leak.any())
        self._rng = np.random.default_rng(noise)
        rh = np.random.default_rng(hot)
        k = min(int(s.hot_pixels), n) if s.hot_pixel_hz > 0 else 0
        self.hot_index = np.sort(rh.choice(n, size=k, replace=False)) if k else np.empty(0, np.int64)
        self.hot_polarity = rh.integers(0, 2, size=k).astype(np.uint8)
        self._ref_rng = np.random.default_rng(ref0)
        self.ref = np.zeros(n)
        self.lraw = np.zeros(n)                        # log level at each pixel's last update ...
        self.tlast = np.zeros(n)                       # ... and that update's time (us)
        self._due = np.zeros(n, np.int64)
        self._t_due = np.full(n, -1e300)             # when each pixel's leak may fire (kernels._due_time)
        self.blind = np.full(n, kernels.NO_BLIND)
        self._no_due = np.empty(0)
        self._committed = False
        self._lnew = np.zeros(n)
        self._inten = np.full(n, -1.0, np.float32)   # last intensity seen (-1: none yet)
        self._idx = np.zeros(n, np.int64)
        self._lvals = np.zeros(n)
        self._mark = np.zeros(n, np.int64)
        self._stamp = 0
        self._looked = None
        self._full = np.array([[0, self.height, 0, self.width]], np.int64)
        self._grow(1 << 14)                         # the signal events of the current chunk, by field
        self._n_idx = 0
        self._steps_since_gradient = 0
        self.last_change = 0.0
        self._n_buf = 0
        self._bus = np.array([-1e300])
        self.t_us = None
        self.t_flushed = None
        self.t_origin = 0.0
        self.max_gradient = 0.0
        self.stats = Counter()

    # -- input ---------------------------------------------------------------------------------------
    def look(self, image, rects=None) -> float:
        """Scan a candidate next image (only inside ``rects`` when given: (k, 4) rows y0, y1, x0, x1
        bounding every pixel that may have changed) without taking it; returns the largest |change of
        log intensity| it would bring. ``step`` then takes the image looked at last."""
        return self._look(image, rects, False)

    def _look(self, image, rects, take: bool) -> float:
        """``look``; with ``take`` the image is committed in the same pass (``step(t, image)``)."""
        img = np.asarray(image)
        if img.shape != (self.height, self.width):
            raise ValueError(f"image shape {img.shape} != ({self.height}, {self.width})")
        if img.dtype == np.uint8:
            img = img.astype(np.float32) / np.float32(255.0)
        elif img.dtype == np.uint16:
            img = img.astype(np.float32) / np.float32(65535.0)
        elif img.dtype != np.float32:
            img = img.astype(np.float32)
        rects = self._full if rects is None else np.asarray(rects, np.int64).reshape(-1, 4)
        self._stamp += 1
        self._n_idx, self.last_change = kernels.scan(img, rects, self._inten, float(self.sensor.log_eps),
                                                     self._lnew, self._idx, self._lvals, self._mark, self._stamp,
                                                     take)
        self._looked = img
        self._looked_rects = rects
        self._committed = take
        return self.last_change

    def _take(self) -> None:
        if not self._committed:
            kernels.commit(self._looked, self._idx, self._n_idx, self._lvals, self._inten, self._lnew)
        self._looked = None
        if self._looked_rects is not self._full and self._n_idx == 0:
            return                         # nothing moved: keep the gradient of what moved last
        # the largest gradient of what moves changes slowly: refresh it every 16 samples, where the
        # image changed (everywhere when no rectangles were given)
        if self._steps_since_gradient % 16 == 0:
            self.max_gradient = kernels.max_gradient(self._lnew, self.width, self._looked_rects)
        self._steps_since_gradient += 1

    def reset(self, t_us: float, image) -> None:
        self._inten[:] = np.nan                       # differs from everything: the first image is taken whole
        self._steps_since_gradient = 0
        self._look(image, None, True)
        self._take()
        self.t_origin = float(t_us)
        self.lraw[:] = self._lnew
        self.tlast[:] = float(t_us)
        self.ref[:] = self._lnew
        if self.sensor.noisy:   # a real array starts at random phases, not with every pixel just reset
            self.ref -= self._ref_rng.random(self.ref.shape[0]) * self.con
        self.blind[:] = kernels.NO_BLIND
        self._t_due[:] = -1e300                       # the first flush looks at every pixel
        self.t_us = self.t_flushed = float(t_us)
        self._n_buf = 0
        self._bus[0] = -1e300

    def step(self, t_us: float, image=None, rects=None) -> int:
        """Advance to ``t_us`` (> the previous sample) seeing ``image`` (default: the one given to ``look``
        last); returns the signal events added. ``rects`` optionally bounds the pixels that changed since
        the previous image (see ``look``)."""
        if self.t_us is None:
            raise RuntimeError("call reset() with the first image before step()")
        t_us = float(t_us)
        if not t_us > self.t_us:
            raise ValueError(f"sample time {t_us} us is not after the previous one ({self.t_us} us)")
        if image is not None:
            self._look(image, rects, True)
        elif self._looked is None:
            raise RuntimeError("step() without an image needs look() first")
        self._take()
        total = self._advance(self.t_us, t_us, self._idx, self._n_idx)
        self.t_us = t_us
        self.stats["samples"] += 1
        self.stats["signal"] += total
        return total

    def _grow(self, cap: int) -> None:
        old = getattr(self, "_buf", None)
        self._buf = (np.empty(cap, np.int64), np.empty(cap, np.uint16), np.empty(cap, np.uint16),
                     np.empty(cap, np.uint8))
        if old is not None:
            for a, b in zip(self._buf, old):
                a[:self._n_buf] = b[:self._n_buf]

    def _advance(self, t0, t1, idx, n_idx) -> int:
        """Events of the listed pixels up to t1, appended to the chunk buffer (``kernels.crossings``: one
        pass that also advances the pixels' state, even without events; resumed after growing the buffer
        when it runs out)."""
        t_due = self._t_due if self._leaky else self._no_due
        start = self._n_buf
        j, pos = 0, start
        while True:
            j, pos = kernels.crossings(t0, t1, idx, j, n_idx, self.lraw, self._lnew, self.tlast, self.leak,
                                       self.t_origin, self.ref, self.blind, self.con, self.coff,
                                       float(self.sensor.refractory_us), t_due, self.width, *self._buf, pos)
            if j >= n_idx:
                break
            self._n_buf = pos
            self._grow(2 * len(self._buf[0]))
        self._n_buf = pos
        return pos - start

    # -- output --------------------------------------------------------------------------------------
    def _noise(self, t0: float, t1: float) -> list:
        s, rng, out = self.sensor, self._rng, []
        dt_s = (t1 - t0) * 1e-6
        n_px = self.width * self.height
        if s.shot_noise_hz > 0 and dt_s > 0:
            n = int(rng.poisson(s.shot_noise_hz * n_px * dt_s))
            if n:
                idx = rng.integers(0, n_px, size=n)
                ev = np.empty(n, EVENT_DTYPE)
                ev["t"] = np.floor(rng.uniform(t0, t1, size=n) + 0.5)
                ev["x"], ev["y"] = idx % self.width, idx // self.width
                ev["p"] = rng.integers(0, 2, size=n)
                out.append(ev)
                self.stats["shot_noise"] += n
        if len(self.hot_index) and dt_s > 0:
            per = rng.poisson(s.hot_pixel_hz * dt_s, size=len(self.hot_index))
            n = int(per.sum())
            if n:
                sel = np.repeat(np.arange(len(self.hot_index)), per)
                idx = self.hot_index[sel]
                ev = np.empty(n, EVENT_DTYPE)
                ev["t"] = np.floor(rng.uniform(t0, t1, size=n) + 0.5)
                ev["x"], ev["y"] = idx % self.width, idx // self.width
                ev["p"] = self.hot_polarity[sel]
                out.append(ev)
                self.stats["hot_pixel"] += n
        return out

    def flush(self, t_us: float | None = None) -> np.ndarray:
        """All events up to ``t_us`` (default: the last sample) as one sorted chunk."""
        t_us = self.t_us if t_us is None else float(t_us)
        if self._leaky:   # bring every pixel's leak ramp up to date (changed pixels already are) ...
            t_leak = min(t_us, self.t_us)
            # ... by walking only those a full walk would change (kernels.due_pixels: same events)
            n_due = kernels.due_pixels(t_leak, self._t_due, self.lraw, self._lnew, self.tlast, self.leak,
                                       self.t_origin, self.ref, self.blind, self.con, self.coff, self._due)
            self.stats["signal"] += self._advance(t_leak, t_leak, self._due, n_due)
        parts = self._noise(self.t_flushed, t_us)
        if self._n_buf:
            n, (bt, bx, by, bp) = self._n_buf, self._buf
            sig = np.empty(n, EVENT_DTYPE)
            sig["t"], sig["x"], sig["y"], sig["p"] = bt[:n], bx[:n], by[:n], bp[:n]
            parts.insert(0, sig)
            self._n_buf = 0
        self.t_flushed = t_us
        if not parts:
            return np.empty(0, EVENT_DTYPE)
        ev = concat_events(parts)
        # sort by time, ties by pixel (row-major), so the order does not depend on how pixels were visited
        key = ev["t"] * (self.width * self.height) + ev["y"].astype(np.int64) * self.width + ev["x"]
        ev = ev[np.argsort(key, kind="stable")]
        s = self.sensor
        if s.latency_us:
            ev["t"] += int(round(s.latency_us))
        if s.max_rate_eps:
            t = ev["t"].copy()
            keep = np.empty(len(ev), np.bool_)
            dropped, delayed = kernels.bus_limit(t, keep, 1e6 / float(s.max_rate_eps), float(s.max_delay_us),
                                                 self._bus)
            ev["t"] = t
            if dropped:
                ev = ev[keep]
            self.stats["bus_dropped"] += int(dropped)
            self.stats["bus_delayed"] += int(delayed)
        self.stats["events"] += len(ev)
        return ev
