"""The event engine's input and output conversions in one pass each (numba).

At a million events per second the numpy versions cost a tenth of the run: input indices took ten
array passes (casts, the index, bounds, order), and writing the spikes field by field into the packed
``SPIKE_DTYPE`` record (and concatenating such records) goes through numpy's slow unaligned copies.
The same expressions are computed here element by element, so the results are identical.

Times: the engine works in picoseconds after its origin (``rel``); inputs arrive as microseconds on
their own clock, outputs leave as (``t`` microseconds, ``t_ps`` remainder) on that clock again
(``encoders.timeline``).
"""
from __future__ import annotations

import numpy as np

from .._jit import kernel

OK, BAD_COORD, BAD_ORDER, BAD_EARLY, BAD_SPAN = 0, 1, 2, 3, 4
MAX_SPAN_PS = 1 << 62   # times after the origin the engine takes (53 days; the queue's horizon fits above it)
MAX_SPAN_US = MAX_SPAN_PS // 1_000_000


@kernel
def xyp_indices(t, x, y, p, h, w, polarity, origin, t_rel, idx):
    """Camera events -> (picoseconds after ``origin`` us, flat input index) into ``t_rel`` / ``idx``:
    ``(pol h + y) w + x`` with ``pol = p > 0`` when ``polarity`` (input (2, H, W)), ``y w + x`` otherwise.
    Returns OK, or BAD_COORD (a coordinate outside ``w`` x ``h``; takes precedence), BAD_SPAN (a time
    more than ``MAX_SPAN_US`` after the origin), BAD_EARLY (a time before it), BAD_ORDER (times decrease)."""
    n = t.shape[0]
    bad_coord = False
    bad_span = False
    bad_early = False
    bad_order = False
    prev = np.int64(0)
    for k in range(n):
        du = np.int64(t[k]) - origin
        if du < 0:
            bad_early = True
            du = 0
        elif du > MAX_SPAN_US:
            bad_span = True
            du = 0
        tk = du * np.int64(1_000_000)
        xk = np.int64(x[k])
        yk = np.int64(y[k])
        if xk < 0 or xk >= w or yk < 0 or yk >= h:
            bad_coord = True
        if polarity:
            pol = np.int64(1) if np.int64(p[k]) > 0 else np.int64(0)
            idx[k] = (pol * h + yk) * w + xk
        else:
            idx[k] = yk * w + xk
        if k > 0 and tk < prev:
            bad_order = True
        prev = tk
        t_rel[k] = tk
    if bad_coord:
        return BAD_COORD
    if bad_span:
        return BAD_SPAN
    if bad_early:
        return BAD_EARLY
    if bad_order:
        return BAD_ORDER
    return OK


@kernel
def fill_spikes(s, out_t, out_pop, out_idx, n, origin, unit):
    """Output buffers -> ``SPIKE_DTYPE`` records: the time ``out_t * unit`` picoseconds after ``origin``
    microseconds (exact mode: unit = 1 ps; clocked: the grid's dt in ps) as ``t`` (us) + ``t_ps``."""
    for k in range(n):
        rel = out_t[k] * unit
        us = rel // 1_000_000
        s[k]["t"] = origin + us
        s[k]["t_ps"] = rel - us * 1_000_000
        s[k]["node"] = out_pop[k]
        s[k]["index"] = out_idx[k]


def concat_records(chunks, dtype) -> np.ndarray:
    """``np.concatenate`` of record arrays as one byte copy each (numpy copies packed records slowly);
    a single chunk is returned as it is."""
    if len(chunks) == 1:
        return chunks[0]
    total = sum(c.shape[0] for c in chunks)
    out = np.empty(total, dtype)
    raw = out.view(np.uint8)
    pos = 0
    for c in chunks:
        b = np.ascontiguousarray(c).view(np.uint8)
        raw[pos:pos + b.shape[0]] = b
        pos += b.shape[0]
    return out
