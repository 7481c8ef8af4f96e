"""numba kernels of the clocked engine's neuron recursion (CPU): one fused pass over all time steps,
forward and backward. The step rules are those of ``snn.neurons`` (see each model's docstring).

The step itself is the model's own rule (``lif_step``, ``alif_step``, ``cubalif_step`` from
``snn/neurons``), the one the event engine's clocked mode calls too; only the smooth-spike relaxation
(``smooth=True``) is written here, as it is not a neuron model but a training device.

Layout: signals are float32 ``[T, B*N]`` (C order), per-neuron coefficients float32 ``[N]``, state
``[B*N]``. Work is split over ``(batch, block of neurons)`` with ``prange``; the innermost loop runs over
contiguous neurons so it vectorises. Reset is detached from the graph (standard practice: no gradient
through the reset), the spike's gradient is the surrogate's pseudo-derivative.

Saved for backward (the backprop memory of a population, per neuron and step): ``u`` (the membrane
before threshold, float32: 4 bytes), for ALIF the adaptation before the spike (+4 bytes), for a
refractory population the uint8 mask (+1 byte). Spikes are recomputed from ``u``.

Each kernel exists twice: ``KERNELS[name][True]`` is compiled with ``parallel=True``, ``[False]`` is
serial (used for small jobs, where starting the thread pool costs more than the work).
"""
from __future__ import annotations

import math
import types

import numpy as np
from numba import njit, prange

from ..neurons.alif import alif_step
from ..neurons.base import refractory_after, refractory_tick
from ..neurons.cubalif import cubalif_step
from ..neurons.lif import lif_step

BLOCK = 256
PARALLEL_MIN = 1 << 18  # below this many neuron-steps a thread launch costs more than it saves


@njit(cache=True, inline="always")
def surrogate_derivative(x, code, p):
    one = np.float32(1.0)
    if code == 0:  # fast sigmoid
        d = one + np.float32(p) * abs(x)
        return one / (d * d)
    if code == 1:  # arctan
        y = np.float32(0.5 * math.pi * p) * x
        return one / (one + y * y)
    d = one - abs(x) / np.float32(p)  # triangle
    return d / np.float32(p) if d > 0 else np.float32(0.0)


@njit(cache=True, inline="always")
def surrogate_primitive(x, code, p):
    """A smooth function whose derivative is ``surrogate_derivative`` (see ``snn.surrogate``)."""
    half = np.float32(0.5)
    pf = np.float32(p)
    if code == 0:
        return half + x / (np.float32(1.0) + pf * abs(x))
    if code == 1:
        aa = np.float32(0.5 * math.pi * p)
        return half + np.float32(math.atan(aa * x)) / aa
    y = min(max(x, -pf), pf) / pf
    return half * (1 + y) ** 2 if y < 0 else np.float32(1.0) - half * (1 - y) ** 2


def lif_forward(q, c, v0, a0, ref0, a, b0, kc, g, th, vr, rho, beta,
                reset_code, n_ref, spiking, adaptive, smooth, sg_code, sg_param, z, u, am, mask, v, ad, ref):
    """LIF / IF / LI / ALIF over ``T`` steps. Writes outputs ``z`` (spikes, or LI's membrane), saved
    ``u``, ``am`` (ALIF), ``mask`` (refractory) and the final state ``v``, ``ad``, ``ref``.
    ``smooth``: the spike is the surrogate's primitive instead of the Heaviside (no refractoriness).

    Each ``(batch, block)`` task is a call of ``_lif_forward_task`` (not inlined): numba's parfor pass,
    asked to analyse the inlined step rules inside ``prange``, recursed without end (RecursionError in
    ``get_parfor_reductions`` on populations large enough for the parallel variant)."""
    N = a.shape[0]
    nb = (N + BLOCK - 1) // BLOCK
    for task in prange((q.shape[1] // N) * nb):
        _lif_forward_task(task, q, c, v0, a0, ref0, a, b0, kc, g, th, vr, rho, beta, reset_code, n_ref,
                          spiking, adaptive, smooth, sg_code, sg_param, z, u, am, mask, v, ad, ref)


@njit(cache=True)
def _lif_forward_task(task, q, c, v0, a0, ref0, a, b0, kc, g, th, vr, rho, beta,
                      reset_code, n_ref, spiking, adaptive, smooth, sg_code, sg_param, z, u, am, mask, v, ad, ref):
    """One ``(batch, block of neurons)`` task of ``lif_forward``."""
    T, M = q.shape
    N = a.shape[0]
    nb = (N + BLOCK - 1) // BLOCK
    one, zero = np.float32(1.0), np.float32(0.0)
    plain = spiking and not adaptive and n_ref == 0 and not smooth
    bi = task // nb
    n0 = (task % nb) * BLOCK
    n1 = min(n0 + BLOCK, N)
    m = n1 - n0
    j0 = bi * N + n0
    vv = v0[j0:j0 + m].copy()
    aa, gg, tt, rr = a[n0:n1], g[n0:n1], th[n0:n1], vr[n0:n1]
    cst = b0[n0:n1] + kc[n0:n1] * c[n0:n1]
    dd = tt - rr
    if plain:  # the common case, kept branch-free (``lif_step``) so that it vectorises
        for k in range(T):
            qk, zk, uk_ = q[k, j0:j0 + m], z[k, j0:j0 + m], u[k, j0:j0 + m]
            for i in range(m):
                uk, s, vv[i] = lif_step(vv[i], qk[i], False, aa[i], cst[i], gg[i], tt[i], rr[i], reset_code)
                uk_[i] = uk
                zk[i] = one if s else zero
        v[j0:j0 + m] = vv
        ref[j0:j0 + m] = ref0[j0:j0 + m]
        return
    rf = ref0[j0:j0 + m].copy()
    adp = a0[j0:j0 + m].copy() if adaptive else np.zeros(m, np.float32)
    for k in range(T):
        for i in range(m):
            n = n0 + i
            j = j0 + i
            masked, rf[i] = refractory_tick(rf[i], n_ref)
            if n_ref > 0:
                mask[k, j] = 1 if masked else 0
            if smooth:  # the smooth relaxation (training only): the spike is the surrogate's primitive
                uk = aa[i] * vv[i] + cst[i] + q[k, j] * gg[i]
                u[k, j] = uk
                theta = tt[i]
                if adaptive:
                    adk = rho[n] * adp[i]
                    am[k, j] = adk
                    theta += beta[n] * adk
                zf = surrogate_primitive(uk - theta, sg_code, sg_param)
                z[k, j] = zf
                vv[i] = uk - zf * dd[i] if reset_code == 0 else uk * (one - zf) + zf * rr[i]
                if adaptive:
                    adp[i] = adk + zf
                continue
            if adaptive:
                uk, adk, s, vv[i], adp[i] = alif_step(vv[i], adp[i], q[k, j], masked, aa[i], cst[i], gg[i],
                                                       tt[i], rr[i], rho[n], beta[n], reset_code)
                am[k, j] = adk
            else:
                uk, s, vv[i] = lif_step(vv[i], q[k, j], masked, aa[i], cst[i], gg[i], tt[i], rr[i], reset_code)
            u[k, j] = uk
            if not spiking:
                z[k, j] = uk
                continue
            z[k, j] = one if s else zero
            rf[i] = refractory_after(rf[i], s, n_ref)
    v[j0:j0 + m] = vv
    ref[j0:j0 + m] = rf
    if adaptive:
        ad[j0:j0 + m] = adp


def lif_backward(gz, gvT, gaT, u, am, mask, a, kc, g, th, vr, rho, beta,
                 reset_code, n_ref, spiking, adaptive, smooth, sg_code, sg_param, gq, gc, gv0, ga0):
    """Reverse pass of ``lif_forward``: ``gq [T, M]``, ``gc [M]`` (summed over time), ``gv0``, ``ga0``."""
    T, M = gz.shape
    N = a.shape[0]
    B = M // N
    nb = (N + BLOCK - 1) // BLOCK
    zero = np.float32(0.0)
    plain = spiking and not adaptive and n_ref == 0 and not smooth
    for task in prange(B * nb):
        bi = task // nb
        n0 = (task % nb) * BLOCK
        n1 = min(n0 + BLOCK, N)
        m = n1 - n0
        j0 = bi * N + n0
        gv = gvT[j0:j0 + m].copy()  # dL/dv_k (membrane after reset at step k)
        ga = gaT[j0:j0 + m].copy() if adaptive else np.zeros(m, np.float32)  # dL/da_k (after the spike)
        acc = np.zeros(m, np.float32)
        aa, gg, tt, kk = a[n0:n1], g[n0:n1], th[n0:n1], kc[n0:n1]
        if plain:
            for k in range(T - 1, -1, -1):
                gzk, uk_, gqk = gz[k, j0:j0 + m], u[k, j0:j0 + m], gq[k, j0:j0 + m]
                for i in range(m):
                    x = uk_[i] - tt[i]
                    sd = surrogate_derivative(x, sg_code, sg_param)
                    keep = zero if (reset_code == 1 and x > zero) else np.float32(1.0)
                    gu = gv[i] * keep + gzk[i] * sd
                    gqk[i] = gu * gg[i]
                    acc[i] += gu
                    gv[i] = aa[i] * gu
        else:
            for k in range(T - 1, -1, -1):
                for i in range(m):
                    n = n0 + i
                    j = j0 + i
                    uk = u[k, j]
                    masked = n_ref > 0 and mask[k, j] != 0
                    if not spiking:
                        gu = gz[k, j] + gv[i]
                    else:
                        theta = tt[i]
                        if adaptive:
                            theta += beta[n] * am[k, j]
                        gzt = gz[k, j] + ga[i]  # a_k = a_k^- + z_k
                        sd = zero
                        if not masked:
                            sd = surrogate_derivative(uk - theta, sg_code, sg_param)
                        dvdu = np.float32(1.0)
                        gs = gzt  # gradient reaching the spike (the reset is detached ...)
                        if smooth:  # ... except for the smooth model, where it is differentiated
                            zf = surrogate_primitive(uk - theta, sg_code, sg_param)
                            if reset_code == 1:
                                dvdu = np.float32(1.0) - zf
                                gs = gzt + gv[i] * (vr[n] - uk)
                            else:
                                gs = gzt - gv[i] * (tt[i] - vr[n])
                        elif reset_code == 1 and uk > theta and not masked:
                            dvdu = zero
                        gu = gv[i] * dvdu + gs * sd
                        if adaptive:
                            ga[i] = rho[n] * (ga[i] - beta[n] * sd * gs)
                    gq[k, j] = zero if masked else gu * gg[i]
                    acc[i] += gu
                    gv[i] = aa[i] * gu
        for i in range(m):
            j = j0 + i
            gv0[j] = gv[i]
            ga0[j] = ga[i] if adaptive else zero
            gc[j] = kk[i] * acc[i]


def cuba_forward(q, c, i0, v0, ref0, a_s, kc_i, a_m, kk, b0, kc_v, g, th, vr,
                 reset_code, n_ref, z, u, mask, cur, v, ref):
    """CubaLIF over ``T`` steps (state: synaptic current ``cur`` after the step's input, membrane ``v``);
    one ``_cuba_forward_task`` call per ``(batch, block)`` task (see ``lif_forward``)."""
    N = a_s.shape[0]
    nb = (N + BLOCK - 1) // BLOCK
    for task in prange((q.shape[1] // N) * nb):
        _cuba_forward_task(task, q, c, i0, v0, ref0, a_s, kc_i, a_m, kk, b0, kc_v, g, th, vr, reset_code, n_ref,
                           z, u, mask, cur, v, ref)


@njit(cache=True)
def _cuba_forward_task(task, q, c, i0, v0, ref0, a_s, kc_i, a_m, kk, b0, kc_v, g, th, vr,
                       reset_code, n_ref, z, u, mask, cur, v, ref):
    """One ``(batch, block of neurons)`` task of ``cuba_forward``."""
    T, M = q.shape
    N = a_s.shape[0]
    nb = (N + BLOCK - 1) // BLOCK
    bi = task // nb
    n0 = (task % nb) * BLOCK
    n1 = min(n0 + BLOCK, N)
    base = bi * N
    for n in range(n0, n1):
        j = base + n
        v[j] = v0[j]
        cur[j] = i0[j]
        ref[j] = ref0[j]
    for k in range(T):
        for n in range(n0, n1):
            j = base + n
            masked, ref[j] = refractory_tick(ref[j], n_ref)
            if n_ref > 0:
                mask[k, j] = masked
            uk, s, cur[j], v[j] = cubalif_step(cur[j], v[j], q[k, j], masked, a_s[n], kc_i[n], a_m[n], kk[n],
                                               b0[n], kc_v[n], g[n], c[n], th[n], vr[n], reset_code)
            u[k, j] = uk
            z[k, j] = 1.0 if s else 0.0
            ref[j] = refractory_after(ref[j], s, n_ref)


def cuba_backward(gz, giT, gvT, u, mask, a_s, kc_i, a_m, kk, kc_v, g, th,
                  reset_code, n_ref, sg_code, sg_param, gq, gc, gi0, gv0):
    """Reverse pass of ``cuba_forward``."""
    T, M = gz.shape
    N = a_s.shape[0]
    B = M // N
    nb = (N + BLOCK - 1) // BLOCK
    for task in prange(B * nb):
        bi = task // nb
        n0 = (task % nb) * BLOCK
        n1 = min(n0 + BLOCK, N)
        base = bi * N
        m = n1 - n0
        gv = np.empty(m, np.float32)  # dL/dv_k (after reset)
        gi = np.empty(m, np.float32)  # dL/dI_k (current after the step's input)
        acc = np.zeros(m, np.float64)
        for i in range(m):
            gv[i] = gvT[base + n0 + i]
            gi[i] = giT[base + n0 + i]
        for k in range(T - 1, -1, -1):
            for i in range(m):
                n = n0 + i
                j = base + n
                uk = u[k, j]
                masked = n_ref > 0 and mask[k, j] != 0
                sd = 0.0
                dvdu = 1.0
                if not masked:
                    sd = surrogate_derivative(uk - th[n], sg_code, sg_param)
                    if reset_code == 1 and uk > th[n]:
                        dvdu = 0.0
                gu = gv[i] * dvdu + gz[k, j] * sd
                gim = gi[i]  # I_k = I_k^- + g q_k
                gq[k, j] = 0.0 if masked else gim * g[n]
                acc[i] += kc_i[n] * gim + kc_v[n] * gu
                gv[i] = a_m[n] * gu
                gi[i] = a_s[n] * gim + kk[n] * gu
        for i in range(m):
            j = base + n0 + i
            gv0[j] = gv[i]
            gi0[j] = gi[i]
            gc[j] = acc[i]


def _variant(func, suffix):
    # a distinct function object and name, so the two compilations get distinct numba cache entries
    f = types.FunctionType(func.__code__, func.__globals__, func.__name__ + suffix, func.__defaults__)
    f.__qualname__ = func.__qualname__ + suffix
    f.__doc__ = func.__doc__
    return f


KERNELS = {}
for _f in (lif_forward, lif_backward, cuba_forward, cuba_backward):
    KERNELS[_f.__name__] = {True: njit(cache=True, parallel=True)(_f),
                            False: njit(cache=True)(_variant(_f, "_serial"))}


def kernel(name: str, work: int):
    """The compiled kernel ``name`` for a job of ``work`` neuron-steps."""
    return KERNELS[name][work >= PARALLEL_MIN]
