"""Prophesee EVT 3.0: 16-bit little-endian words, the 4 most significant bits giving the word type.

====  ============  ============================================================================
type  name          payload (bits of the 16-bit word)
====  ============  ============================================================================
0x0   ADDR_Y        y = bits 10..0 (bit 11: master/slave system type, ignored)
0x2   ADDR_X        one CD event at x = bits 10..0, polarity = bit 11, with the current y and time
0x3   VECT_BASE_X   base x = bits 10..0 and polarity = bit 11 for the vector words that follow
0x4   VECT_12       events at base + i for each set bit i of bits 11..0; then base += 12
0x5   VECT_8        events at base + i for each set bit i of bits 7..0; then base += 8
0x6   TIME_LOW      the lower 12 bits of the 24-bit time base
0x8   TIME_HIGH     the upper 12 bits of the 24-bit time base
0xA   EXT_TRIGGER   channel id = bits 11..8, value (edge) = bit 0, at the current time
0xE   OTHERS        vendor extensions: skipped, counted in ``skipped["evt3_others"]``
0x7   CONTINUED_4   extra data of a previous word: skipped, counted in ``skipped["evt3_continued"]``
0xF   CONTINUED_12  likewise
====  ============  ============================================================================

The time base is 24 bits, so it wraps every 2**24 us (16.78 s). The decoder unwraps it: a TIME_HIGH
value more than half the range (2048) below the previous one starts a new loop. The encoder keeps every
step of TIME_HIGH below half the range (inserting intermediate TIME_HIGH words across long gaps) so that
its output always unwraps back to the exact input times. Decoding starts at time 0 with zero loops; CD
events and triggers met before the first TIME_HIGH have no defined time and are dropped (counted in
``skipped["evt3_before_time"]``), as Prophesee's own decoders do.

Reserved word types (0x1, 0x9, 0xB, 0xC, 0xD) are invalid: skipped and counted in ``skipped["evt3_reserved"]``.
"""
from __future__ import annotations

import numba
import numpy as np

from . import WordDecoder

TIME_WRAP_US = 1 << 24
HALF_HIGH = 2048          # half the range of the 12-bit TIME_HIGH field
MAX_HIGH_STEP = HALF_HIGH - 1

# state vector of the decoder (int64)
_Y, _BASE, _POL, _TLOW, _THIGH, _LOOPS, _HAVE_TIME, _TEMIT, _BACK = range(9)
_STATE_LEN = 10
# _TEMIT: the time of the last time-base period in which an event was written; _BACK: periods with events
# that start earlier than it (backward steps of the output: the time-order check, fused into the decoder)
SKIP_REASONS = ("evt3_others", "evt3_continued", "evt3_reserved", "evt3_before_time", "evt3_out_of_bounds")


@numba.njit(cache=True, nogil=True)
def _decode_kernel(words, start, out, trig_t, trig_id, trig_v, state, counts, max_x, max_y):
    """Decode ``words[start:]`` into the event records ``out`` until the words or the output room run out.

    Returns (events written, triggers written, index of the next word to decode). The state is saved
    so the next call continues exactly where this one stopped.

    Speed: runs of ADDR_Y / ADDR_X / TIME_LOW words (the bulk of a recording) go through a tight inner
    loop; the other words through the dispatch below it. Every ADDR_X event is written at ``out[ne]`` and
    kept by adding the bounds test to ``ne`` (no branch); before the first TIME_HIGH the x limit is -1, so
    the same test drops the events that have no time yet. Vector words lying wholly inside the sensor
    write all their 8 / 12 slots and keep the set bits. Writes past ``ne`` stay inside the 12 records of
    room kept by the loop condition.
    Hot indices are cast to uint64 (they are never negative): numba then drops its negative-index
    wraparound, which cost about a third of the loop.
    """
    n = words.shape[0]
    room = out.shape[0] - 12   # a VECT_12 word writes up to 12 records
    tcap = trig_t.shape[0]
    y = state[_Y]
    base = state[_BASE]
    pol = state[_POL]
    tlow = state[_TLOW]
    thigh = state[_THIGH]
    loops = state[_LOOPS]
    have = state[_HAVE_TIME]
    tcur = (loops << 24) | (thigh << 12) | tlow
    temit = state[_TEMIT]
    back = state[_BACK]
    mark = 0                       # events written before the current time-base period began
    mx = max_x if have != 0 else -1
    yok = y <= max_y
    rejected = 0   # events failing the bounds test: before time while have == 0, out of bounds after
    ne = 0
    nt = 0
    i = start
    while i < n and ne <= room and nt < tcap:
        stop = min(n, i + room + 1 - ne)   # each word of the inner loop makes at most one event
        while i < stop:
            w = np.int64(words[np.uint64(i)])
            if w & 0xD000:                 # not ADDR_Y (0x0) / ADDR_X (0x2)
                if (w >> 12) != 0x6:       # nor TIME_LOW: to the dispatch
                    break
                i += 1
                if ne != mark:             # the period that ends here wrote events: check its order
                    back += tcur < temit
                    temit = tcur
                    mark = ne
                tlow = w & 0xFFF
                tcur = (loops << 24) | (thigh << 12) | tlow
                continue
            i += 1
            v = w & 0x7FF
            if w & 0x2000:                 # ADDR_X
                r = out[np.uint64(ne)]
                r.t = tcur
                r.x = v
                r.y = y
                r.p = (w >> 11) & 1
                ok = yok & (v <= mx)
                ne += ok
                rejected += 1 - ok
            else:                          # ADDR_Y
                y = v
                yok = y <= max_y
        if i >= stop:
            continue
        w = np.int64(words[np.uint64(i)])
        i += 1
        typ = w >> 12
        if typ == 0x5 or typ == 0x4:
            nbits = 8 if typ == 0x5 else 12
            mask = w & ((1 << nbits) - 1)
            if yok and base + nbits - 1 <= mx:   # all slots inside the sensor (and time known)
                for b in range(nbits):
                    r = out[np.uint64(ne)]
                    r.t = tcur
                    r.x = base + b
                    r.y = y
                    r.p = pol
                    ne += (mask >> b) & 1
            else:
                x = base
                while mask:   # visit set bits only
                    if mask & 1:
                        if yok and x <= mx:
                            r = out[np.uint64(ne)]
                            r.t = tcur
                            r.x = x
                            r.y = y
                            r.p = pol
                            ne += 1
                        else:
                            rejected += 1
                    mask >>= 1
                    x += 1
            base += nbits
        elif typ == 0x3:
            base = w & 0x7FF
            pol = (w >> 11) & 1
        elif typ == 0x8:
            h = w & 0xFFF
            if have == 0:
                counts[3] += rejected   # all dropped so far had no time
                rejected = 0
                have = 1
                mx = max_x
            elif thigh - h > HALF_HIGH:
                loops += 1
            if ne != mark:
                back += tcur < temit
                temit = tcur
                mark = ne
            thigh = h
            tcur = (loops << 24) | (thigh << 12) | tlow
        elif typ == 0xA:
            if have == 0:
                counts[3] += 1
            else:
                trig_t[nt] = tcur
                trig_id[nt] = (w >> 8) & 0xF
                trig_v[nt] = w & 1
                nt += 1
        elif typ == 0xE:
            counts[0] += 1
        elif typ == 0x7 or typ == 0xF:
            counts[1] += 1
        else:
            counts[2] += 1
    counts[4 if have != 0 else 3] += rejected
    if ne != mark:
        back += tcur < temit
        temit = tcur
    state[_TEMIT] = temit
    state[_BACK] = back
    state[_Y] = y
    state[_BASE] = base
    state[_POL] = pol
    state[_TLOW] = tlow
    state[_THIGH] = thigh
    state[_LOOPS] = loops
    state[_HAVE_TIME] = have
    return ne, nt, i


class Evt3Decoder(WordDecoder):
    """Stateful EVT 3.0 decoder: ``decode(buf)`` returns the events of a byte buffer, keeping the time
    base, row, vector base and wrap count for the next buffer. Triggers go to ``self.triggers``
    (``kind`` = channel id, ``value`` = edge 0/1); dropped words are counted in ``self.skipped``.

    ``width`` / ``height``, when given, drop (and count) events outside the sensor; ``time_base`` is added
    to every decoded time (the inverse of the encoder's ``time_base``).
    """
    word_bytes = 2
    max_events_per_word = 12
    _word_dtype = np.dtype("<u2")
    skip_reasons = SKIP_REASONS

    def reset(self):
        super().reset()
        self.state = np.zeros(_STATE_LEN, np.int64)
        self.state[_TEMIT] = -(1 << 62)

    @property
    def backward_steps(self) -> int:
        """Backward time steps between decoded events (0: the output is time-ordered)."""
        return int(self.state[_BACK])

    def _run(self, words, start, ev, trig):
        return _decode_kernel(words, start, ev, trig["t"], trig["kind"], trig["value"], self.state, self._counts,
                              self.max_x, self.max_y)

    @property
    def clock_us(self) -> int:
        """The decoder's current (unwrapped) time in microseconds, ``time_base`` included."""
        s = self.state
        return int((s[_LOOPS] << 24) | (s[_THIGH] << 12) | s[_TLOW]) + self.time_base


# --- encoder ----------------------------------------------------------------------------------------------

_E_HIGH, _E_LOW, _E_Y, _E_STARTED = range(4)


@numba.njit(cache=True, nogil=True)
def _encode_kernel(t, x, y, p, out, state):
    """Encode time-ordered events into EVT 3.0 words. Consecutive events with the same time, row and
    polarity and increasing x become VECT_BASE_X + VECT_12 / VECT_8 words. Returns the number of words."""
    n = t.shape[0]
    cap = out.shape[0]
    high = state[_E_HIGH]   # absolute t >> 12 (not wrapped)
    low = state[_E_LOW]
    cur_y = state[_E_Y]
    k = 0
    i = 0
    if n > 0 and state[_E_STARTED] == 0:
        out[k] = 0x8000  # TIME_HIGH 0: starts the decoder's clock
        k += 1
        high = 0
        state[_E_STARTED] = 1
    while i < n and k + 8 <= cap:
        ti = np.int64(t[i])
        th = ti >> 12
        while high < th and k < cap:  # walk the time base in steps below half the wrap range
            high += min(th - high, MAX_HIGH_STEP)
            out[k] = 0x8000 | (high & 0xFFF)
            k += 1
        if k + 4 > cap:
            break
        tl = ti & 0xFFF
        if tl != low:
            out[k] = 0x6000 | tl
            k += 1
            low = tl
        yi = np.int64(y[i])
        if yi != cur_y:
            out[k] = yi & 0x7FF
            k += 1
            cur_y = yi
        pi = np.int64(p[i]) & 1
        j = i
        while (j + 1 < n and t[j + 1] == t[i] and y[j + 1] == y[i] and (np.int64(p[j + 1]) & 1) == pi
               and x[j + 1] > x[j]):
            j += 1
        if j == i:
            out[k] = 0x2000 | (pi << 11) | (np.int64(x[i]) & 0x7FF)
            k += 1
            i += 1
            continue
        # a run i..j of same (t, y, p) with increasing x: vectors, re-based across gaps of 12 pixels or more
        while i <= j and k + 2 <= cap:
            base = np.int64(x[i])
            out[k] = 0x3000 | (pi << 11) | (base & 0x7FF)
            k += 1
            while i <= j and np.int64(x[i]) < base + 12 and k < cap:
                mask = 0
                m = i
                while m <= j and np.int64(x[m]) < base + 12:
                    mask |= 1 << (np.int64(x[m]) - base)
                    m += 1
                if m > j and mask < 256:
                    out[k] = 0x5000 | mask       # the run's tail fits in 8: VECT_8
                else:
                    out[k] = 0x4000 | mask
                k += 1
                i = m
                base += 12
    state[_E_HIGH] = high
    state[_E_LOW] = low
    state[_E_Y] = cur_y
    return k, i


class Evt3Encoder:
    """Streaming EVT 3.0 encoder: ``encode(events)`` returns the bytes of a time-ordered chunk, keeping the
    time base and row for the next chunk. The words carry ``t - time_base``, which must be >= 0 and never
    go backwards; x and y must fit 11 bits (< 2048)."""

    def __init__(self, time_base: int = 0):
        self.state = np.array([0, -1, -1, 0], np.int64)
        self.time_base = int(time_base)
        self.last_t = 0

    def encode(self, events) -> bytes:
        ev = np.asarray(events)
        n = ev.shape[0]
        if n == 0:
            return b""
        t = np.asarray(ev["t"], dtype=np.int64) - self.time_base
        x = np.ascontiguousarray(ev["x"])
        y = np.ascontiguousarray(ev["y"])
        p = np.ascontiguousarray(ev["p"])
        if t[0] < self.last_t or (n > 1 and np.any(t[1:] < t[:-1])):
            raise ValueError("EVT 3.0 encoding needs events in non-decreasing time, starting at or after "
                             f"{self.last_t + self.time_base} us")
        if t[0] < 0:
            raise ValueError(f"EVT 3.0 cannot encode times before the time base ({self.time_base} us)")
        if int(x.max()) >= 2048 or int(y.max()) >= 2048 or (x.dtype.kind == "i" and int(x.min()) < 0) or \
                (y.dtype.kind == "i" and int(y.min()) < 0):
            raise ValueError("EVT 3.0 coordinates must lie in 0..2047")
        high = np.maximum(self.state[_E_HIGH], 0)
        th = t >> 12
        steps = np.diff(th, prepend=high)
        n_high = int(((steps + MAX_HIGH_STEP - 1) // MAX_HIGH_STEP).sum())
        out = np.empty(4 * n + n_high + 8, np.uint16)
        k, done = _encode_kernel(t, x, y, p, out, self.state)
        if done != n:  # cannot happen with the room given above; guard against silent loss
            raise RuntimeError(f"EVT 3.0 encoder stopped after {done} of {n} events")
        self.last_t = int(t[-1])
        return out[:k].tobytes()


def encode(events, time_base: int = 0) -> bytes:
    """EVT 3.0 words (little-endian bytes) for a whole time-ordered event array; the words' clock starts at
    0 = ``time_base`` us."""
    return Evt3Encoder(time_base).encode(events)


def decode(buf, width=None, height=None, time_base: int = 0) -> np.ndarray:
    """Events of a complete EVT 3.0 byte buffer (fresh state). For streams use ``Evt3Decoder``."""
    return Evt3Decoder(width, height, time_base=time_base).decode(buf)
