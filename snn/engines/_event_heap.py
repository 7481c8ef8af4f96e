"""A binary min-heap in preallocated numba arrays: the event engine's time-ordered queue.

``Queue(t, meta, w, size)``: an entry is ``t[k]`` (int64: picoseconds in exact mode, steps in clocked
mode), ``meta[k] = (seq, a, b, c)`` and ``w[k]`` (float64 payload); ``seq`` (an insertion counter) breaks
ties first-in-first-out, so the engine is deterministic. ``a, b, c`` are three int64 payload words (see
the run kernels for what they mean). ``size`` (int64[2]) holds the entry count and the next sequence
number. The arrays never grow inside a kernel: callers check ``free`` before pushing and return a
"need more" status; ``grow`` doubles them in Python.
"""
from __future__ import annotations

from collections import namedtuple

import numpy as np

from .._jit import inline

EMPTY = np.iinfo(np.int64).max
SEQ, A, B, C = 0, 1, 2, 3          # columns of meta
COUNT, NEXT_SEQ = 0, 1             # slots of size

Queue = namedtuple("Queue", "t meta w size")


def new_queue(capacity: int) -> Queue:
    capacity = max(int(capacity), 16)
    return Queue(np.empty(capacity, np.int64), np.empty((capacity, 4), np.int64), np.empty(capacity, np.float64),
                 np.zeros(2, np.int64))


def grow(q: Queue) -> Queue:
    """Double the capacity, keeping the entries (Python side, outside every kernel loop)."""
    n = int(q.size[COUNT])
    g = new_queue(2 * q.t.shape[0])
    g.t[:n] = q.t[:n]
    g.meta[:n] = q.meta[:n]
    g.w[:n] = q.w[:n]
    g.size[:] = q.size
    return g


@inline
def free(q):
    return q.t.shape[0] - q.size[COUNT]


@inline
def top_time(q):
    """Time of the earliest entry, ``EMPTY`` (int64 max) when empty."""
    return q.t[0] if q.size[COUNT] > 0 else EMPTY


@inline
def _less(q, i, j):
    return q.t[i] < q.t[j] or (q.t[i] == q.t[j] and q.meta[i, SEQ] < q.meta[j, SEQ])


@inline
def _swap(q, i, j):
    t = q.t[i]
    q.t[i] = q.t[j]
    q.t[j] = t
    w = q.w[i]
    q.w[i] = q.w[j]
    q.w[j] = w
    for k in range(4):
        x = q.meta[i, k]
        q.meta[i, k] = q.meta[j, k]
        q.meta[j, k] = x


@inline
def push(q, t, a, b, c, w):
    """Push one entry; returns False (and pushes nothing) when the heap is full."""
    n = q.size[COUNT]
    if n >= q.t.shape[0]:
        return False
    q.t[n] = t
    q.meta[n, SEQ] = q.size[NEXT_SEQ]
    q.meta[n, A] = a
    q.meta[n, B] = b
    q.meta[n, C] = c
    q.w[n] = w
    q.size[NEXT_SEQ] += 1
    q.size[COUNT] = n + 1
    i = n
    while i > 0:
        parent = (i - 1) >> 1
        if _less(q, i, parent):
            _swap(q, i, parent)
            i = parent
        else:
            break
    return True


@inline
def pop(q):
    """Remove the earliest entry; returns (t, a, b, c, w). Caller checks the heap is not empty."""
    t = q.t[0]
    a = q.meta[0, A]
    b = q.meta[0, B]
    c = q.meta[0, C]
    w = q.w[0]
    n = q.size[COUNT] - 1
    q.size[COUNT] = n
    if n > 0:
        q.t[0] = q.t[n]
        q.w[0] = q.w[n]
        for k in range(4):
            q.meta[0, k] = q.meta[n, k]
        i = 0
        while True:
            left = 2 * i + 1
            if left >= n:
                break
            m = left
            right = left + 1
            if right < n and _less(q, right, left):
                m = right
            if _less(q, m, i):
                _swap(q, i, m)
                i = m
            else:
                break
    return t, a, b, c, w
