"""Numba kernels of the pixel model: log conversion, threshold crossings between two samples, the
output-bus limiter. Between two samples a pixel's intensity is taken to be linear in time (exact for an
anti-aliased straight edge crossing the pixel at constant speed, whose coverage grows linearly), so every
crossing of ``ref +- C`` gets its own interpolated time (several crossings -> several events). The leak
ramp, which acts on the log level, is linear in log.

``crossings`` writes each pixel's events and advances its state in one pass (it used to count first and
fill in a second pass: one pass over the listed pixels is ~1.3x faster on the closed-loop envs,
``benchmarks/bench_tasks.py``); a pixel's state is written only once its events fit the buffer, so a
full buffer is grown and the pass resumed at that pixel, with the same events.
"""
from __future__ import annotations

import math

import numba
import numpy as np

NO_BLIND = -1e300       # blind_until sentinel: the pixel is not in a refractory period
_MAX_PER_PIXEL = 1 << 20  # safety cap on events of one pixel in one interval (never reached with sane input)


@numba.njit(cache=True)
def scan(intensity, rects, prev, eps, lnew, idx, lvals, mark, stamp, take):
    """Look at a new 2-D intensity image inside ``rects`` ((k, 4) int64 rows y0, y1, x0, x1, half-open;
    overlaps are fine: ``mark[i] == stamp`` once pixel i is listed): every pixel whose value differs from
    ``prev`` (flat) is listed in ``idx`` with its new ``log(clip(I, 0, 1e6) + eps)`` (NaN -> 0) in
    ``lvals``. Returns (number listed, largest |change of log| against ``lnew``). Without ``take`` nothing
    else changes (see ``commit``), so a sample can be rejected; with ``take`` the image is committed in
    the same pass (``prev`` and ``lnew`` of the listed pixels updated, as ``commit`` would)."""
    h, w = intensity.shape
    n = 0
    big = 0.0
    for q in range(rects.shape[0]):
        y0 = max(0, rects[q, 0])
        y1 = min(h, rects[q, 1])
        x0 = max(0, rects[q, 2])
        x1 = min(w, rects[q, 3])
        for y in range(y0, y1):
            row = intensity[y]
            base = y * w
            for x in range(x0, x1):
                v = row[x]
                i = base + x
                if v != prev[i] and mark[i] != stamp and n < idx.shape[0]:
                    mark[i] = stamp
                    fv = float(v)
                    if not (fv > 0.0):      # also catches NaN
                        fv = 0.0
                    elif fv > 1e6:
                        fv = 1e6
                    lv = math.log(fv + eps)
                    big = max(big, abs(lv - lnew[i]))
                    idx[n] = i
                    lvals[n] = lv
                    if take:
                        prev[i] = v
                        lnew[i] = lv
                    n += 1
    return n, big


@numba.njit(cache=True)
def commit(intensity, idx, n, lvals, prev, lnew):
    """Accept what ``scan`` listed: store the new intensities and log levels."""
    w = intensity.shape[1]
    for j in range(n):
        i = idx[j]
        prev[i] = intensity[i // w, i % w]
        lnew[i] = lvals[j]


@numba.njit(cache=True)
def max_gradient(lv, w, rects):
    """Largest log change across two pixels, ``max(|L[x+1] - L[x-1]|, |L[y+1] - L[y-1]|)`` of a flat log
    image inside ``rects`` (rows y0, y1, x0, x1; forward differences at the borders). An anti-aliased
    edge spreads its contrast over one or two pixels depending on its sub-pixel phase; over two pixels the
    estimate is phase-independent, and a pixel an edge crosses changes by at most that much per pixel of
    motion (exactly that for an axis-aligned edge, less for an oblique one, whose footprint is wider).
    Drives adaptive sampling."""
    g = 0.0
    h = lv.shape[0] // w
    for q in range(rects.shape[0]):
        for y in range(max(0, rects[q, 0]), min(h, rects[q, 1])):
            b = y * w
            for x in range(max(0, rects[q, 2]), min(w, rects[q, 3])):
                i = b + x
                xa = i - 1 if x > 0 else i
                xb = i + 1 if x + 1 < w else i
                ya = i - w if y > 0 else i
                yb = i + w if y + 1 < h else i
                g = max(g, abs(lv[xb] - lv[xa]), abs(lv[yb] - lv[ya]))
    return g


# The kernels pass only scalars to their helpers: passing arrays to a non-inlined numba function costs
# reference-count traffic per call, which dominated the per-pixel cost.

@numba.njit(cache=True)
def _frac(level, la, lb, lin):
    """Where on a segment from log level ``la`` to ``lb`` the level ``level`` is reached (0..1): with
    ``lin`` the intensity ``exp(L)`` is linear in time, else ``L`` itself is."""
    if lin:
        return math.expm1(level - la) / math.expm1(lb - la)
    return (level - la) / (lb - la)


@numba.njit(cache=True)
def _level_at(u, la, lb, lin):
    """The log level at fraction ``u`` of the segment (inverse of ``_frac``)."""
    if lin:
        return la + math.log1p(u * math.expm1(lb - la))
    return la + u * (lb - la)


@numba.njit(cache=True)
def _wake(t0, t1, la, lb, lin, r, b):
    """A pixel blind until ``b``: (reference, blind-until, still asleep over the whole segment)."""
    if b > NO_BLIND:
        if b >= t1:
            return r, b, True
        tb = b if b > t0 else t0
        return _level_at((tb - t0) / (t1 - t0), la, lb, lin), NO_BLIND, False   # reset to what it sees
    return r, b, False


@numba.njit(cache=True)
def _next(t0, t1, la, lb, lin, r, c_on, c_off, refr):
    """The next crossing on the segment from reference ``r``: (polarity or -1 if none, time, new
    reference, blind-until, whether more events may follow on this segment)."""
    if lb >= r + c_on:
        level = r + c_on
        pol = 1
    elif lb <= r - c_off:
        level = r - c_off
        pol = 0
    else:
        return -1, 0.0, r, NO_BLIND, False
    te = t0 + _frac(level, la, lb, lin) * (t1 - t0)
    te = min(max(te, t0), t1)
    if refr > 0.0:
        tb = te + refr
        if tb >= t1:
            return pol, te, level, tb, False
        return pol, te, _level_at((tb - t0) / (t1 - t0), la, lb, lin), NO_BLIND, True
    return pol, te, level, NO_BLIND, True


@numba.njit(cache=True)
def _segment(seg, t0, t1, lraw, lnew, ta, lk, t_origin):
    """Segment ``seg`` of a pixel's update: 0 = the leak ramp at constant level from its last update
    ``ta`` to ``t0``; 1 = the linear change from ``t0`` to ``t1``. Returns (start, end, level0, level1)."""
    if seg == 0:
        if lk == 0.0 or not ta < t0:
            return 0.0, 0.0, 0.0, 0.0
        return ta, t0, lraw + lk * (ta - t_origin), lraw + lk * (t0 - t_origin)
    return t0, t1, lraw + lk * (t0 - t_origin), lnew + lk * (t1 - t_origin)


@numba.njit(cache=True, inline="always")
def _quiet(i, t0, t1, lraw, lnew, tlast, leak, t_origin, r, con, coff):
    """Fast path for a pixel that is not refractory: both of its segments are monotone, so if their ends
    stay inside the band (r - C_off, r + C_on) it emits nothing."""
    lo = r - coff[i]
    hi = r + con[i]
    lk = leak[i]
    if lk == 0.0:
        return lnew[i] < hi and lnew[i] > lo
    la = lraw[i] + lk * (max(t0, tlast[i]) - t_origin)
    lb = lnew[i] + lk * (max(t1, t0) - t_origin)
    return la < hi and la > lo and lb < hi and lb > lo


@numba.njit(cache=True, inline="always")
def _due_time(i, lraw, leak, t_origin, ref, blind, con):
    """The earliest time (us) at which pixel ``i``'s leak ramp may reach its ON threshold, a microsecond
    early (``due_pixels`` makes the exact test): from its reference now, or, for a refractory pixel, from
    the level it will reset to when it wakes at ``blind[i]`` (``C_on / leak`` later); never without leak."""
    lk = leak[i]
    if not lk > 0.0:
        return 1e300
    if blind[i] > NO_BLIND:
        return blind[i] + con[i] / lk - 1.0
    return t_origin + (ref[i] + con[i] - lraw[i]) / lk - 1.0


@numba.njit(cache=True)
def due_pixels(t, t_due, lraw, lnew, tlast, leak, t_origin, ref, blind, con, coff, out):
    """The pixels whose leak ramp has reached a threshold by ``t`` (an ON event is due): listed into
    ``out``; returns how many. Candidates come from ``t_due``;
    for a pixel that is not refractory the test is ``_quiet``'s (a candidate that passes it gets its
    ``t_due`` refreshed); a refractory one is due at its ``t_due`` (its reset at wake-up, then the ramp).
    A catch-up of every pixel to ``t`` (``crossings`` over all pixels with
    ``t0 = t1 = t``) changes the others' state only by bookkeeping that changes nothing later (a ramp is
    the same ramp split anywhere; a wake-up resets the reference to the level at the wake-up time, when
    ever it is done), so catching up the listed pixels alone gives the same events for a read of one
    array."""
    n = 0
    for i in range(t_due.shape[0]):
        if t_due[i] <= t:
            if blind[i] > NO_BLIND or not _quiet(i, t, t, lraw, lnew, tlast, leak, t_origin, ref[i], con, coff):
                out[n] = i
                n += 1
            else:
                t_due[i] = max(_due_time(i, lraw, leak, t_origin, ref, blind, con), t)
    return n


@numba.njit(cache=True)
def crossings(t0, t1, idx, j0, n_idx, lraw, lnew, tlast, leak, t_origin, ref, blind, con, coff, refr, t_due,
              w, ev_t, ev_x, ev_y, ev_p, pos):
    """The events of the listed pixels ``idx[j0:n_idx]`` from their last update to ``t1``, written from
    slot ``pos`` of the chunk buffer ``ev_*`` (pixel order), and every listed pixel's state advanced
    (resets at the end of refractory periods need no event); with leak (``t_due`` not empty) each one's
    ``t_due`` is refreshed (``_due_time``). A pixel's level is constant (plus the leak ramp) from its last
    update to ``t0``, then linear to ``lnew`` at ``t1``; unlisted pixels saw no change and are brought up
    to date when next listed.

    Returns (j, pos): ``j == n_idx`` when every pixel is done, ``pos`` the slots filled; if the buffer runs
    out at pixel ``j``, that pixel is left untouched (its state is written only once its events fit) and
    the caller grows the buffer and calls again from ``j``. One pass, and no shared counter across
    pixels but ``pos``."""
    cap = ev_t.shape[0]
    leaky = t_due.shape[0] > 0
    for j in range(j0, n_idx):
        i = idx[j]
        r = ref[i]
        b = blind[i]
        if not (b <= NO_BLIND and _quiet(i, t0, t1, lraw, lnew, tlast, leak, t_origin, r, con, coff)):
            k = pos
            for seg in range(2):
                sa, sb, la, lb = _segment(seg, t0, t1, lraw[i], lnew[i], tlast[i], leak[i], t_origin)
                if not sb > sa:
                    continue
                lin = seg == 1          # a sample-to-sample change: intensity linear in time
                r, b, asleep = _wake(sa, sb, la, lb, lin, r, b)
                if asleep:
                    continue
                while k - pos < _MAX_PER_PIXEL:
                    pol, te, r, b2, more = _next(sa, sb, la, lb, lin, r, con[i], coff[i], refr)
                    if pol < 0:
                        break
                    if k < cap:
                        ev_t[k] = np.int64(math.floor(te + 0.5))
                        ev_x[k] = i % w
                        ev_y[k] = i // w
                        ev_p[k] = pol
                    k += 1
                    b = b2
                    if not more:
                        break
            if k > cap:
                return j, pos
            ref[i] = r
            blind[i] = b
            pos = k
        lraw[i] = lnew[i]
        if t1 > tlast[i]:
            tlast[i] = t1
        if leaky:
            t_due[i] = _due_time(i, lraw, leak, t_origin, ref, blind, con)
    return n_idx, pos


@numba.njit(cache=True)
def bus_limit(t, keep, period_us, max_delay_us, state):
    """Serialise events through an output bus carrying one event per ``period_us``: each event leaves at
    ``max(t, previous departure + period)``; one that would wait more than ``max_delay_us`` is dropped
    (``keep[i] = False``). ``state[0]`` is the last departure time (carried between chunks). ``t`` is
    rewritten in place with departure times; returns (dropped, delayed)."""
    last = state[0]
    dropped = 0
    delayed = 0
    for i in range(t.shape[0]):
        dep = last + period_us
        ti = float(t[i])
        if dep < ti:
            dep = ti
        if dep - ti > max_delay_us:
            keep[i] = False
            dropped += 1
            continue
        keep[i] = True
        if dep > ti:
            delayed += 1
        last = dep
        t[i] = np.int64(math.floor(dep + 0.5)) if dep > ti else t[i]
    state[0] = last
    return dropped, delayed
