"""The numba settings of the simulator's kernels, in one place.

``kernel``: a compiled function (``cache=True``), ``error_model="numpy"`` (a float division by zero gives
inf/nan instead of raising: parameters are checked when a network is built, and a raising path costs
speed, see below) and **without numba's reference counting** (``_nrt=False``).

``inline``: a small helper whose code numba copies into its caller (``inline="always"``): for what runs
per synapse or per spike, where a call would cost more than the work.

Why no reference counting: every array a function binds (an argument of an inlined helper, a field read
from a namedtuple) gets an atomic increment and decrement, about 10 ns per array and call, unless LLVM's
reference-count pruning removes the pair; and it does not when a call or a raising operation lies between
them, or an array is unused on a path that holds a loop. In the event engine's loops that cost 10x the
work (measured: 107 ns instead of 8 ns per synaptic event on ``benchmarks/bench_event_engine.py``'s
network). The kernels allocate nothing (every buffer comes from Python, which keeps it alive while a
kernel runs), so they need no reference counts at all. ``_nrt`` is a numba compiler flag (numba >= 0.59
here); ``tests/test_snn_event_fast.py`` checks that the kernels are compiled with it.
"""
import numba

KERNEL_OPTIONS = dict(cache=True, error_model="numpy", _nrt=False)


def kernel(fn):
    return numba.njit(**KERNEL_OPTIONS)(fn)


def inline(fn):
    return numba.njit(cache=True, inline="always", error_model="numpy")(fn)


class Specialised:
    """A kernel called without numba's per-call type dispatch, for a caller whose argument types never
    change (an engine calling its kernels with its own arrays).

    A dispatcher call types every argument before it runs the compiled code; for the event engine's
    namedtuples of arrays that took ~20 us per call (measured on the slot-car driver's network, which calls
    ``EventEngine.run`` and ``potential`` every 1.5 ms), the compiled entry point itself ~1.6 us. The first
    call goes through the dispatcher (compiling or loading the cache as usual) and keeps the entry point of
    the overload it chose; later calls use it directly. ``check()`` (tests) re-types the arguments and says
    whether they still match."""

    __slots__ = ("kernel", "_entry", "_sig")

    def __init__(self, kernel_fn):
        self.kernel, self._entry, self._sig = kernel_fn, None, None

    def __call__(self, *args):
        if self._entry is None:
            out = self.kernel(*args)
            self._sig = tuple(self.kernel.typeof_pyval(a) for a in args)
            self._entry = self.kernel.overloads[self._sig].entry_point
            return out
        return self._entry(*args)

    def check(self, *args) -> bool:
        return self._sig is None or tuple(self.kernel.typeof_pyval(a) for a in args) == self._sig
