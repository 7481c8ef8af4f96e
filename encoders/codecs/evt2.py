"""Prophesee EVT 2.0 (32-bit words) and EVT 2.1 (64-bit, vectorised) encodings.

EVT 2.0 word, the 4 most significant bits giving the type:

====  =============  =====================================================================
type  name           payload
====  =============  =====================================================================
0x0   CD_OFF         time low = bits 27..22 (6 bits), x = bits 21..11, y = bits 10..0
0x1   CD_ON          likewise, polarity 1
0x8   EVT_TIME_HIGH  bits 27..0: time bits 33..6
0xA   EXT_TRIGGER    time low = bits 27..22, channel id = bits 12..8, value = bit 0
0xE   OTHERS         skipped, counted in ``skipped["evt2_others"]``
0xF   CONTINUED      skipped, counted in ``skipped["evt2_continued"]``
====  =============  =====================================================================

EVT 2.1 word: 64 bits whose upper 32 bits are laid out like an EVT 2.0 word (type, 6-bit time low, x, y
for EVT_NEG 0x0 / EVT_POS 0x1; TIME_HIGH 0x8; EXT_TRIGGER 0xA; OTHERS 0xE) and whose lower 32 bits are,
for CD words, a validity mask: bit i set means an event at ``x + i``. Stored as one little-endian 64-bit
word (the default, as GenX320 sends it and Metavision writes it) or, with ``legacy=True``
(``% format EVT21;endianness=legacy``, IMX636 style), as the upper 32-bit half first.

Times have 34 bits and wrap after 2**34 us (4 h 46 min); the decoder unwraps (a TIME_HIGH more than half
its range below the previous one starts a new loop) and the encoders keep each TIME_HIGH step below half
the range. Events before the first TIME_HIGH are dropped (``skipped["evt2_before_time"]``). Reserved word
types are invalid: skipped and counted in ``skipped["evt2_reserved"]``.
"""
from __future__ import annotations

import numba
import numpy as np

from . import WordDecoder

TIME_WRAP_US = 1 << 34
HALF_HIGH = 1 << 27
MAX_HIGH_STEP = HALF_HIGH - 1

# decoder state (int64); _BACK counts decoded times earlier than the one before them, _TMAX holds that one
_THIGH, _LOOPS, _HAVE_TIME, _TMAX, _BACK = range(5)
_STATE_LEN = 6
SKIP_REASONS = ("evt2_others", "evt2_continued", "evt2_reserved", "evt2_before_time", "evt2_out_of_bounds")


@numba.njit(cache=True, nogil=True)
def _decode21_kernel(words, start, hi_first, out, trig_t, trig_id, trig_v, state, counts, max_x, max_y):
    """Decode EVT 2.1 words, each a pair of uint32 in ``words`` (the type half first when ``hi_first``), from
    uint32 index ``start``. Returns (events, triggers, next uint32 index)."""
    n = words.shape[0] - (words.shape[0] % 2)
    cap = out.shape[0]
    tcap = trig_t.shape[0]
    thigh = state[_THIGH]
    loops = state[_LOOPS]
    have = state[_HAVE_TIME]
    tmax = state[_TMAX]
    back = state[_BACK]
    ne = 0
    nt = 0
    i = start
    while i < n and ne + 32 <= cap and nt < tcap:
        if hi_first:
            w = np.int64(words[np.uint64(i)])
            mask = np.int64(words[np.uint64(i + 1)])
        else:
            w = np.int64(words[np.uint64(i + 1)])
            mask = np.int64(words[np.uint64(i)])
        typ = w >> 28
        if typ == 0x0 or typ == 0x1:
            if have == 0:
                while mask:   # count the set bits
                    counts[3] += 1
                    mask &= mask - 1
            else:
                t = (loops << 34) | (thigh << 6) | ((w >> 22) & 0x3F)
                x0 = (w >> 11) & 0x7FF
                y = w & 0x7FF
                x = x0
                while mask:   # one event per set bit, lowest first
                    if mask & 1:
                        if x > max_x or y > max_y:
                            counts[4] += 1
                        else:
                            r = out[np.uint64(ne)]
                            r.t = t
                            r.x = x
                            r.y = y
                            r.p = typ
                            ne += 1
                            back += t < tmax
                            tmax = max(tmax, t)
                    mask >>= 1
                    x += 1
        elif typ == 0x8:
            h = w & 0x0FFFFFFF
            if have != 0 and thigh - h > HALF_HIGH:
                loops += 1
            thigh = h
            have = 1
        elif typ == 0xA:
            if have == 0:
                counts[3] += 1
            else:
                trig_t[nt] = (loops << 34) | (thigh << 6) | ((w >> 22) & 0x3F)
                trig_id[nt] = (w >> 8) & 0x1F
                trig_v[nt] = w & 1
                nt += 1
        elif typ == 0xE:
            counts[0] += 1
        elif typ == 0xF:
            counts[1] += 1
        else:
            counts[2] += 1
        i += 2
    state[_THIGH] = thigh
    state[_LOOPS] = loops
    state[_HAVE_TIME] = have
    state[_TMAX] = tmax
    state[_BACK] = back
    return ne, nt, i


@numba.njit(cache=True, nogil=True)
def _decode20_kernel(words, start, out, trig_t, trig_id, trig_v, state, counts, max_x, max_y):
    """EVT 2.0: one event per CD word; the same word layout and state as the upper halves of EVT 2.1.

    Speed: runs of CD words (types 0 and 1, i.e. words below 0x20000000) go through a tight inner loop
    that writes every event at ``out[ne]`` and keeps it by adding the bounds test to ``ne`` (no branch);
    the dropped ones are counted per run, not per word. Before the first TIME_HIGH the x limit is -1, so
    the same test drops the events that have no time yet.
    Hot indices are cast to uint64 (they are never negative): numba then drops its negative-index
    wraparound, which cost about a third of the loop."""
    n = words.shape[0]
    cap = out.shape[0]
    tcap = trig_t.shape[0]
    thigh = state[_THIGH]
    loops = state[_LOOPS]
    have = state[_HAVE_TIME]
    tbase = (loops << 34) | (thigh << 6)
    tprev = state[_TMAX]
    sign = 0
    mx = max_x if have != 0 else -1
    rejected = 0   # CD events failing the bounds test: before time while have == 0, out of bounds after
    ne = 0
    nt = 0
    i = start
    while i < n and ne < cap and nt < tcap:
        stop = min(n, i + cap - ne)   # one word makes at most one event
        i0 = i
        ne0 = ne
        while i < stop:
            w = np.int64(words[np.uint64(i)])
            if w >= 0x20000000:
                break
            x = (w >> 11) & 0x7FF
            y = w & 0x7FF
            r = out[np.uint64(ne)]
            r.t = tbase | ((w >> 22) & 0x3F)
            r.x = x
            r.y = y
            r.p = w >> 28
            i += 1
            ne += (x <= mx) & (y <= max_y)
        if i > i0:
            # the time-order check, fused into the decode: the run's words, still in L1, compared pairwise
            # (a vectorised pass, cheaper than a test in the loop above); kept or not, a dropped word can only
            # cause a needless check. sign turns negative once a time goes back.
            sign |= (tbase | ((np.int64(words[np.uint64(i0)]) >> 22) & 0x3F)) - tprev
            for q in range(i0 + 1, i):
                sign |= ((np.int64(words[np.uint64(q)]) >> 22) & 0x3F) - ((np.int64(words[np.uint64(q - 1)]) >> 22) & 0x3F)
            tprev = tbase | ((np.int64(words[np.uint64(i - 1)]) >> 22) & 0x3F)
        rejected += (i - i0) - (ne - ne0)
        if i >= stop:
            continue
        w = np.int64(words[np.uint64(i)])
        i += 1
        typ = w >> 28
        if typ == 0x8:
            h = w & 0x0FFFFFFF
            if have == 0:
                counts[3] += rejected   # all dropped so far had no time
                rejected = 0
                have = 1
                mx = max_x
            elif thigh - h > HALF_HIGH:
                loops += 1
            thigh = h
            tbase = (loops << 34) | (thigh << 6)
        elif typ == 0xA:
            if have == 0:
                counts[3] += 1
            else:
                trig_t[nt] = tbase | ((w >> 22) & 0x3F)
                trig_id[nt] = (w >> 8) & 0x1F
                trig_v[nt] = w & 1
                nt += 1
        elif typ == 0xE:
            counts[0] += 1
        elif typ == 0xF:
            counts[1] += 1
        else:
            counts[2] += 1
    counts[4 if have != 0 else 3] += rejected
    state[_THIGH] = thigh
    state[_LOOPS] = loops
    state[_HAVE_TIME] = have
    state[_TMAX] = tprev
    state[_BACK] += sign < 0
    return ne, nt, i


class _Evt2Base(WordDecoder):
    _word_dtype = np.dtype("<u4")
    skip_reasons = SKIP_REASONS

    def reset(self):
        super().reset()
        self.state = np.zeros(_STATE_LEN, np.int64)

    @property
    def backward_steps(self) -> int:
        """Decoded events earlier than an event decoded before them (0: the output is time-ordered)."""
        return int(self.state[_BACK])


class Evt2Decoder(_Evt2Base):
    """Stateful EVT 2.0 decoder (see ``encoders.codecs.evt3.Evt3Decoder`` for the interface).
    Trigger ``kind`` is the channel id, ``value`` the edge (0/1)."""
    word_bytes = 4
    max_events_per_word = 1

    def _run(self, words, start, ev, trig):
        return _decode20_kernel(words, start, ev, trig["t"], trig["kind"], trig["value"], self.state,
                                self._counts, self.max_x, self.max_y)


class Evt21Decoder(_Evt2Base):
    """Stateful EVT 2.1 decoder; ``legacy=True`` reads words stored upper half first."""
    word_bytes = 8   # the kernel reads each word as a pair of uint32
    max_events_per_word = 32

    def __init__(self, width=None, height=None, chunk_events=1 << 20, time_base: int = 0, legacy: bool = False):
        self.legacy = bool(legacy)
        super().__init__(width, height, chunk_events, time_base)

    def _run(self, words, start, ev, trig):
        return _decode21_kernel(words, start, self.legacy, ev, trig["t"], trig["kind"], trig["value"], self.state,
                                self._counts, self.max_x, self.max_y)


# --- encoders ----------------------------------------------------------------------------------------------

@numba.njit(cache=True, nogil=True)
def _encode_kernel(t, x, y, p, vectorise, out, state):
    """EVT 2.0 words (``vectorise`` False: one uint32 per event) or EVT 2.1 words (``vectorise`` True: pairs
    (mask, word), runs of same t/y/p with increasing x within 32 pixels share one word).
    ``state`` = [absolute t >> 6 of the last TIME_HIGH, started]. Returns (uint32 written, events done)."""
    n = t.shape[0]
    cap = out.shape[0]
    high = state[0]
    k = 0
    i = 0
    per = 2 if vectorise else 1
    if n > 0 and state[1] == 0:
        if vectorise:
            out[k] = 0
            k += 1
        out[k] = 0x80000000
        k += 1
        high = 0
        state[1] = 1
    while i < n and k + 2 * per <= cap:
        ti = np.int64(t[i])
        th = ti >> 6
        while high < th and k + per <= cap:
            high += min(th - high, MAX_HIGH_STEP)
            if vectorise:
                out[k] = 0
                k += 1
            out[k] = 0x80000000 | (high & 0x0FFFFFFF)
            k += 1
        if k + per > cap:
            break
        pi = np.int64(p[i]) & 1
        x0 = np.int64(x[i])
        word = (pi << 28) | ((ti & 0x3F) << 22) | (x0 << 11) | np.int64(y[i])
        if vectorise:
            mask = np.int64(1)
            j = i
            while (j + 1 < n and t[j + 1] == t[i] and y[j + 1] == y[i] and (np.int64(p[j + 1]) & 1) == pi
                   and x[j + 1] > x[j] and np.int64(x[j + 1]) - x0 < 32):
                j += 1
                mask |= np.int64(1) << (np.int64(x[j]) - x0)
            out[k] = mask
            out[k + 1] = word
            k += 2
            i = j + 1
        else:
            out[k] = word
            k += 1
            i += 1
    state[0] = high
    return k, i


class Evt2Encoder:
    """Streaming EVT 2.0 (``version="2.0"``) or EVT 2.1 (``version="2.1"``) encoder; the interface of
    ``encoders.codecs.evt3.Evt3Encoder``. EVT 2.1 output is the default little-endian 64-bit layout."""

    def __init__(self, version: str = "2.0", time_base: int = 0):
        if version not in ("2.0", "2.1"):
            raise ValueError("version must be '2.0' or '2.1'")
        self.vectorise = version == "2.1"
        self.state = np.zeros(2, np.int64)
        self.last_t = 0
        self.time_base = int(time_base)   # the words carry t - time_base (the decoder's time_base adds it back)

    def encode(self, events) -> bytes:
        ev = np.asarray(events)
        n = ev.shape[0]
        if n == 0:
            return b""
        t = np.ascontiguousarray(ev["t"], dtype=np.int64) - self.time_base
        x = np.ascontiguousarray(ev["x"])
        y = np.ascontiguousarray(ev["y"])
        p = np.ascontiguousarray(ev["p"])
        if t[0] < self.last_t or (n > 1 and np.any(t[1:] < t[:-1])) or t[0] < 0:
            raise ValueError(f"EVT 2 encoding needs non-negative, non-decreasing times (from {self.last_t} us)")
        if int(x.max()) >= 2048 or int(y.max()) >= 2048 or (x.dtype.kind == "i" and int(x.min()) < 0) or \
                (y.dtype.kind == "i" and int(y.min()) < 0):
            raise ValueError("EVT 2 coordinates must lie in 0..2047")
        steps = np.diff(t >> 6, prepend=self.state[0])
        n_high = int(((steps + MAX_HIGH_STEP - 1) // MAX_HIGH_STEP).sum()) + 1
        per = 2 if self.vectorise else 1
        out = np.empty(per * (n + n_high) + 4, np.uint32)
        k, done = _encode_kernel(t, x, y, p, self.vectorise, out, self.state)
        if done != n:
            raise RuntimeError(f"EVT 2 encoder stopped after {done} of {n} events")
        self.last_t = int(t[-1])
        return out[:k].astype("<u4").tobytes()


def encode(events, version: str = "2.0") -> bytes:
    """EVT 2.0 / 2.1 bytes for a whole time-ordered event array, clock starting at 0."""
    return Evt2Encoder(version).encode(events)


def decode(buf, version: str = "2.0", width=None, height=None, legacy=False):
    """Events of a complete EVT 2.0 / 2.1 byte buffer (fresh state)."""
    d = Evt2Decoder(width, height) if version == "2.0" else Evt21Decoder(width, height, legacy=legacy)
    return d.decode(buf)
