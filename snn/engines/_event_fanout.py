"""Fan-out of one presynaptic element through one synaptic operator, computed on the fly.

Every operator is a row of ``op_ip`` (int64, columns ``K_*``) plus slices of the flat weight array ``W``
(float64) and of the flat integer array ``iaux``. ``fanout`` writes the (postsynaptic flat index, weight)
pairs reached from one presynaptic flat index into preallocated buffers:

- DENSE: a Linear matrix stored transposed ([n_in, n_out], C order) so a column is contiguous (with
  ``K_DLY``: a per-connection delay table laid out like the weights, at ``D[K_AUX]``);
- CSR: a sparse Linear (indptr + indices in ``iaux``, weights in ``W``);
- CONV: Conv2d and SumPool2d (a pool is a conv with weight 1 within each channel), as a *tap table*;
- SCALE: one-to-one with a per-element weight (e.g. a NIR Scale);
- DELAY: not a fan-out; the run kernels turn it into queue entries (per-element delays).

Weights equal to 0 are not connections: they are left out of the tables and not counted as synaptic events.
Flat indices are C order over the layer's shape, e.g. (c * H + y) * W + x for (C, H, W).

**The convolution, written once.** A conv is applied backwards, from one input pixel to the output
pixels it reaches (a transposed convolution). Its tap table lists, per input channel ``ci``, the kernel
taps ``(ky, kx)`` that have a nonzero weight, in (ky, kx) order, each as ``(oky, okx) = (ky dy - py,
kx dx - px)`` with its run of entries (output channel, weight) in channel order. Input pixel ``(iy, ix)``
reaches, through tap ``(oky, okx)``, the output pixel ``((iy - oky) / sy, (ix - okx) / sx)`` when that
division is exact and lands inside the output (``tap_pixel``); the target of entry ``(co, w)`` is then
``co * H_out * W_out + pixel``. Every path that walks a conv (``fanout`` here, the event engine's fused
deliveries in both modes) loops over ``conv_taps`` and calls ``tap_pixel``: targets come in the order
(ky, kx, co), so sums happen in the same order everywhere. Zero weights cost nothing (the spiking corner
network's 9x9 latch kernels are 96 % zeros). Layout in ``iaux`` at ``K_TAPS``: ``c_in + 1`` tap
pointers, then three ints per tap (oky, okx, first entry) and a final entry count; entries' channels at
``K_ENTS``, weights at ``W[K_WOFF + e]``.
"""
from __future__ import annotations

import numpy as np

from .._jit import inline

DENSE, CSR, CONV, SCALE, DELAY = 0, 1, 2, 4, 5
KIND_NAMES = {DENSE: "dense", CSR: "csr", CONV: "conv", SCALE: "scale", DELAY: "delay"}
NIP = 16  # columns of op_ip
# common columns
K_KIND, K_NIN, K_NOUT, K_WOFF, K_AUX, K_MAXFAN = 0, 1, 2, 3, 4, 5
# conv columns
K_CIN, K_HIN, K_WIN, K_HOUT, K_WOUT, K_SY, K_SX, K_TAPS, K_ENTS = 6, 7, 8, 9, 10, 11, 12, 13, 14
# dense / csr columns
K_DLY = 6          # DENSE: 1 when a per-connection delay table sits at D[K_AUX]
TAP_STRIDE = 3     # ints per tap: oky, okx, first entry


def conv_out_size(n, k, s, p, d):
    return (n + 2 * p - d * (k - 1) - 1) // s + 1


def max_fanout(op_ip, o) -> int:
    """Upper bound on the pairs one presynaptic element produces through operator ``o`` (sizes buffers)."""
    return int(op_ip[o, K_MAXFAN])


@inline
def conv_geometry(op_ip, o):
    """Conv operator ``o`` as values: ``(n_in, c_in, h_in, w_in, sy, sx, h_out, w_out, taps, ents, woff)``
    (read once per spike, or once per run of them)."""
    return (op_ip[o, K_NIN], op_ip[o, K_CIN], op_ip[o, K_HIN], op_ip[o, K_WIN], op_ip[o, K_SY], op_ip[o, K_SX],
            op_ip[o, K_HOUT], op_ip[o, K_WOUT], op_ip[o, K_TAPS], op_ip[o, K_ENTS], op_ip[o, K_WOFF])


@inline
def conv_source(geo, src):
    """(input channel, row, column) of flat input index ``src`` of a conv (``conv_geometry``)."""
    w_in = geo[3]
    hw_in = geo[2] * w_in
    ci = src // hw_in
    rem = src - ci * hw_in
    iy = rem // w_in
    return ci, iy, rem - iy * w_in


@inline
def conv_taps(geo, iaux, ci):
    """The taps of input channel ``ci``: ``(first, last + 1, base)``; tap ``k`` is at
    ``iaux[base + TAP_STRIDE * k ...]``: (oky, okx, first entry), the next tap's first entry ending it."""
    ptr = geo[8]
    return iaux[ptr + ci], iaux[ptr + ci + 1], ptr + geo[1] + 1


@inline
def tap_pixel(iy, ix, oky, okx, sy, sx, h_out, w_out):
    """Output pixel (``oy * w_out + ox``) that input pixel ``(iy, ix)`` reaches through tap ``(oky, okx)``,
    or -1 when it reaches none (outside the output, or between strided positions)."""
    ny = iy - oky
    nx = ix - okx
    if ny < 0 or nx < 0:
        return -1
    if sy != 1:
        if ny % sy != 0:
            return -1
        ny = ny // sy
    if sx != 1:
        if nx % sx != 0:
            return -1
        nx = nx // sx
    if ny >= h_out or nx >= w_out:
        return -1
    return ny * w_out + nx


@inline
def fanout(op_ip, o, W, iaux, src, wscale, out_idx, out_w, n0):
    """Append the targets of presynaptic ``src`` through operator ``o`` (weights times ``wscale``) at ``n0``;
    returns the new count. The caller sizes the buffers with ``max_fanout``; writes are still
    bounds-checked (a full buffer stops the fan-out rather than writing past it)."""
    kind = op_ip[o, K_KIND]
    cap = out_idx.shape[0]
    n = n0
    if src >= 0 and src < op_ip[o, K_NIN]:
        if kind == DENSE:
            n_out = op_ip[o, K_NOUT]
            base = op_ip[o, K_WOFF] + src * n_out
            for j in range(n_out):
                w = W[base + j]
                if w != 0.0 and n < cap:
                    out_idx[n] = j
                    out_w[n] = w * wscale
                    n += 1
        elif kind == CSR:
            aux = op_ip[o, K_AUX]
            ind0 = aux + op_ip[o, K_NIN] + 1
            woff = op_ip[o, K_WOFF]
            for k in range(iaux[aux + src], iaux[aux + src + 1]):
                w = W[woff + k]
                if w != 0.0 and n < cap:
                    out_idx[n] = iaux[ind0 + k]
                    out_w[n] = w * wscale
                    n += 1
        elif kind == CONV:
            geo = conv_geometry(op_ip, o)
            _, _, _, _, sy, sx, h_out, w_out, _, ents, woff = geo
            ci, iy, ix = conv_source(geo, src)
            k0, k1, tb = conv_taps(geo, iaux, ci)
            hw_out = h_out * w_out
            for k in range(k0, k1):
                at = tb + TAP_STRIDE * k
                pix = tap_pixel(iy, ix, iaux[at], iaux[at + 1], sy, sx, h_out, w_out)
                if pix < 0:
                    continue
                for e in range(iaux[at + 2], iaux[at + 2 + TAP_STRIDE]):
                    if n < cap:
                        out_idx[n] = iaux[ents + e] * hw_out + pix
                        out_w[n] = W[woff + e] * wscale
                        n += 1
        elif kind == SCALE:
            w = W[op_ip[o, K_WOFF] + src]
            if w != 0.0 and n < cap:
                out_idx[n] = src
                out_w[n] = w * wscale
                n += 1
    W.shape
    return n


# --- building operators (Python side) ------------------------------------------------------------

def conv_table(weight, c_in, groups, dilation, padding):
    """The tap table of a conv: ``(tap_ptr [c_in + 1], taps [n_taps, 3] (oky, okx, first entry) + final
    count, entry channels, entry weights, longest fan-out)`` from ``weight`` ``[c_out, c_in/groups, kh, kw]``."""
    w = np.asarray(weight, np.float64)
    c_out, cin_g, kh, kw = w.shape
    cout_g = c_out // groups
    tap_ptr = [0]
    taps, chans, wts = [], [], []
    fan = 0
    for ci in range(c_in):
        g, ci_l = divmod(ci, cin_g)
        sub = w[g * cout_g:(g + 1) * cout_g, ci_l]                      # [cout_g, kh, kw]
        ky, kx, co = np.nonzero(sub.transpose(1, 2, 0))                 # (ky, kx, co) order
        n_here = 0
        if ky.size:
            key = ky * kw + kx
            starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
            for s, e in zip(starts, np.r_[starts[1:], ky.size]):
                taps.append((ky[s] * dilation[0] - padding[0], kx[s] * dilation[1] - padding[1], len(chans)))
                chans.extend((g * cout_g + co[s:e]).tolist())
                wts.extend(sub[co[s:e], ky[s], kx[s]].tolist())
            n_here = ky.size
        tap_ptr.append(len(taps))
        fan = max(fan, n_here)
    tap_arr = np.array(taps, np.int64).reshape(-1, TAP_STRIDE)
    flat = np.concatenate([tap_arr.ravel(), [0, 0, len(chans)]]).astype(np.int64)  # sentinel: entry count
    return np.array(tap_ptr, np.int64), flat, np.array(chans, np.int64), np.array(wts, np.float64), fan


def make_conv_op(c_in, h_in, w_in, weight, stride=(1, 1), padding=(0, 0), dilation=(1, 1), groups=1,
                 woff=0, aux=0):
    """A conv operator: ``(ip, W part, iaux part)``; ``woff`` / ``aux`` are where the parts will sit in the
    program's flat ``W`` / ``iaux``."""
    c_out, _, kh, kw = np.shape(weight)
    tap_ptr, taps, chans, wts, fan = conv_table(weight, c_in, groups, dilation, padding)
    ip = np.zeros(NIP, np.int64)
    h_out = conv_out_size(h_in, kh, stride[0], padding[0], dilation[0])
    w_out = conv_out_size(w_in, kw, stride[1], padding[1], dilation[1])
    ip[K_KIND] = CONV
    ip[K_NIN] = c_in * h_in * w_in
    ip[K_NOUT] = c_out * h_out * w_out
    ip[K_WOFF] = woff
    ip[K_MAXFAN] = fan
    ip[[K_CIN, K_HIN, K_WIN, K_HOUT, K_WOUT, K_SY, K_SX]] = c_in, h_in, w_in, h_out, w_out, stride[0], stride[1]
    ip[K_TAPS] = aux
    ip[K_ENTS] = aux + tap_ptr.size + taps.size
    return ip, wts, np.concatenate([tap_ptr, taps, chans])


def pool_weight(channels, kernel_size):
    """SumPool2d as a grouped conv: weight 1 from each channel to itself."""
    return np.ones((channels, 1, *kernel_size))


def make_dense_op(weight, woff):
    """A dense Linear; ``weight`` is [n_out, n_in], stored transposed at ``woff``."""
    ip = np.zeros(NIP, np.int64)
    ip[K_KIND] = DENSE
    ip[K_NOUT], ip[K_NIN] = weight.shape
    ip[K_WOFF] = woff
    ip[K_MAXFAN] = weight.shape[0]
    return ip, np.ascontiguousarray(weight.T, dtype=np.float64).ravel()


def make_csr_op(weight, woff, aux):
    """A sparse Linear from a dense [n_out, n_in] matrix (zeros dropped)."""
    wt = np.asarray(weight, np.float64).T  # rows = presynaptic
    n_in, n_out = wt.shape
    rows, cols = np.nonzero(wt)
    indptr = np.zeros(n_in + 1, np.int64)
    np.add.at(indptr, rows + 1, 1)
    indptr = np.cumsum(indptr)
    ip = np.zeros(NIP, np.int64)
    ip[K_KIND] = CSR
    ip[K_NIN], ip[K_NOUT] = n_in, n_out
    ip[K_WOFF] = woff
    ip[K_AUX] = aux
    ip[K_MAXFAN] = int(np.diff(indptr).max()) if n_in else 0
    return ip, wt[rows, cols].astype(np.float64), np.concatenate([indptr, cols.astype(np.int64)])
