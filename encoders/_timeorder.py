"""The time-order policy of every stream: what to do with an event whose time does not fit its neighbours.

A single glitched time (one flipped byte, a ``t + 1e9`` outlier) must cost that event only, never the rest
of the recording; a real clock reset or jump, which the following events confirm, is kept and reported.
The rule (``CONFIRM`` = 8 following events decide):

- an event earlier than the last kept time ``L`` (a *backward* step) is a **reset** when most of the next
  ``CONFIRM`` events are also earlier than ``L`` (they follow the new time line): it is kept and ``L``
  moves back to it; otherwise it is an isolated **glitch**: dropped and counted;
- an event at or after ``L`` is a forward **glitch** when more of the next ``CONFIRM`` events fall back
  into ``[L, t)`` (the old time line) than stay at or after ``t``, and at least two do (one event falling
  back is as likely a glitch of its own); otherwise it is kept (a jump that the following events confirm
  is an ordinary, kept, step).

Where the look-ahead is short (the last events of a stream, or of a chunk from a source whose chunks keep
their boundaries) the rule leans on the past: a forward event is kept, a backward one without followers is
dropped.

Only the slow path runs this rule: ``count_disorder`` (or a decoder kernel that counts backward steps
while decoding) first tells whether a block has any backward step at all; a time-ordered block is passed
on untouched. One place for the rule: ``EventStream`` (encoders/stream.py) applies it to every reader.
"""
from __future__ import annotations

import numba
import numpy as np

from .events import concat_events

CONFIRM = 8                     # following events that decide between a glitch and a reset / jump
NO_TIME = -(1 << 62)            # "no event kept yet"

# counters returned by the kernel
GLITCH, RESET = 0, 1


@numba.njit(cache=True, nogil=True)
def count_disorder(t, last):
    """Number of backward steps in ``t`` (the first compared with ``last``)."""
    n = 0
    prev = last
    for i in range(t.shape[0]):
        v = t[i]
        n += v < prev
        prev = v
    return n


@numba.njit(cache=True, nogil=True)
def classify(t, n_decide, last, keep, counts, resets):
    """Decide ``keep[i]`` for ``i < n_decide`` (later events serve as look-ahead only).

    ``last``: the last kept time before ``t[0]`` (``NO_TIME`` at the start). ``counts[GLITCH]`` /
    ``counts[RESET]`` are incremented; the first resets are written to ``resets`` as (time before, time
    after) rows. Returns the last kept time."""
    n = t.shape[0]
    for i in range(n_decide):
        ti = t[i]
        stop = min(n, i + 1 + CONFIRM)
        if ti < last:
            follow = 0
            back = 0
            for j in range(i + 1, stop):
                if t[j] < last:
                    follow += 1
                else:
                    back += 1
            if follow > back:
                k = counts[RESET]
                if k < resets.shape[0]:
                    resets[k, 0] = last
                    resets[k, 1] = ti
                counts[RESET] += 1
                keep[i] = True
                last = ti
            else:
                counts[GLITCH] += 1
                keep[i] = False
        else:
            stay = 0
            back = 0
            for j in range(i + 1, stop):
                tj = t[j]
                if tj >= ti:
                    stay += 1
                elif tj >= last:
                    back += 1
            if back > stay and back >= 2:   # one event falling back is as likely that event's glitch
                counts[GLITCH] += 1
                keep[i] = False
            else:
                keep[i] = True
                last = ti
    return last


@numba.njit(cache=True, nogil=True)
def first_backward(t, last):
    """Index of the first event earlier than its predecessor (``last`` before ``t[0]``), or -1."""
    prev = last
    for i in range(t.shape[0]):
        if t[i] < prev:
            return i
        prev = t[i]
    return -1


class OrderGuard:
    """Applies the policy to consecutive blocks of one stream.

    ``feed(block)`` returns the blocks to pass on now. To judge the last events of a block the rule needs
    the events after them, so the guard holds the last ``CONFIRM`` events of every block back until the next
    block (or ``finish()``) arrives; they come out as a short block of their own (no copy of the big one).
    With ``hold=False`` (sources whose chunks are meaningful: a simulator's time windows, a camera's packets)
    nothing is held back and the last events of a chunk are judged by the events before them only.
    """

    MAX_RESETS_KEPT = 64

    def __init__(self, hold: bool = True):
        self.hold = hold   # False: a source whose chunk boundaries mean something (time windows, packets)
        self.last = NO_TIME
        self.held = None
        self.counts = np.zeros(2, np.int64)
        self.resets = np.zeros((self.MAX_RESETS_KEPT, 2), np.int64)

    @property
    def glitches(self) -> int:
        return int(self.counts[GLITCH])

    @property
    def n_resets(self) -> int:
        return int(self.counts[RESET])

    def reset_list(self):
        k = min(self.n_resets, self.MAX_RESETS_KEPT)
        return [(int(a), int(b)) for a, b in self.resets[:k]]

    def _judge(self, ev, final):
        """Split ``ev`` (held events first) into (decided and kept events, new held events)."""
        t = ev["t"]
        n = len(ev)
        n_decide = n if final else max(0, n - CONFIRM)
        keep = np.empty(n_decide, np.bool_)
        resets_before = self.n_resets
        self.last = classify(t, n_decide, self.last, keep, self.counts, self.resets)
        out = ev[:n_decide]
        if not keep.all():
            out = out[keep]
        parts = [out] if len(out) else []
        if self.n_resets != resets_before and len(out) > 1:   # cut at kept resets: every block time-ordered
            ot = out["t"]
            parts = [p for p in np.split(out, np.flatnonzero(ot[1:] < ot[:-1]) + 1) if len(p)]
        return parts, (None if final else ev[n_decide:].copy())

    def feed(self, b):
        t = b["t"]
        n = len(b)
        if not self.hold:   # judge with the look-ahead this block gives; nothing is held back
            if count_disorder(t, self.last) == 0:
                self.last = int(t[-1])
                return [b]
            return self._judge(b, True)[0]
        held = self.held
        if held is None:
            if count_disorder(t, self.last) == 0:    # the common case: nothing to judge
                if n > CONFIRM:
                    self.held = b[n - CONFIRM:].copy()
                    self.last = int(t[n - CONFIRM - 1])
                    return [b[:n - CONFIRM]]
                self.held = b.copy()
                return []
            out, self.held = self._judge(b, False)
            return out
        ht = held["t"]
        if count_disorder(ht, self.last) == 0 and count_disorder(t, int(ht[-1])) == 0:
            if n > CONFIRM:
                self.held = b[n - CONFIRM:].copy()
                self.last = int(t[n - CONFIRM - 1])
                return [held, b[:n - CONFIRM]]
            self.held = concat_events([held, b])
            return []
        out, self.held = self._judge(concat_events([held, b]), False)
        return out

    def finish(self):
        if self.held is None or not len(self.held):
            return []
        out, _ = self._judge(self.held, True)
        self.held = None
        return out


def filter_array(ev, last=NO_TIME):
    """Apply the policy to a whole array at once. Returns (kept events, glitches, resets list, n_resets)."""
    g = OrderGuard()
    g.last = last
    if count_disorder(ev["t"], last) == 0:
        return ev, 0, [], 0
    parts, _ = g._judge(ev, True)
    return concat_events(parts), g.glitches, g.reset_list(), g.n_resets
