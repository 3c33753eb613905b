"""DWCN's learnable wavelet layer as a fused CPU kernel pair: a low/high filter pair per channel, stride 2.

    y[b, o C + c, m] = sum_k w[2 c + o, 0, k] x[b, c, 2 m + k - (K - 2)]      o = 0 (low), 1 (high)

x (B, C, N) float, w (2C, 1, K) (PyTorch's depthwise layout: the pair of channel c in rows 2c,
2c + 1), out (B, 2C, M) with the low-pass channels first, M = floor((N + K - 1) / 2); samples
outside [0, N) are zeros. With w the reversed analysis filters of a wavelet this is one step of
``pywt.dwt(x, mode="zero")`` (DWCN's initialisation). ``pair_filter_ref`` is the twin: F.pad, a
depthwise ``conv1d`` (groups C, stride 2) and the channel reordering, with autograd.

Why: in a profile of a paper-recipe DWCN update (batches of 160 frames, both networks, one
thread) the five wavelet layers took about a quarter of the time, mostly in the depthwise
convolution's backward, at a few GFLOP/s beside the dense convolutions' 60-75. Here each row of
x is split once into its even and odd samples (zero-padded); every output, input-gradient and
filter-gradient value is then a short sum of unit-stride products, compiled per filter length:
5.4x faster than the twin over the five layers (``benchmarks/pair_filter.py``). Work is split
over chunks of samples (``cpu_kernels.run_chunked``); each chunk keeps its own filter-gradient
sums, added in chunk order, so results do not depend on the thread count.

The sums run tap by tap in float32 (float64 for float64 input): the same values as the twin to
rounding (tested: outputs and the gradients of x and w), not the same bits. Other devices and
dtypes use the twin; the fused backward is once-differentiable. Where x needs no gradient (DWCN's
first layer, whose input is the data) the backward computes only the filter gradient: 8.3 against
14.3 ms at that layer's (160, 4, 7680), K = 8, one thread.
"""
from __future__ import annotations

from functools import lru_cache

import numba as nb
import numpy as np
import torch
import torch.nn.functional as F

from .cpu_kernels import CHUNK, as_array, chunk_partials, cpu_float, run_chunked, sum_partials

__all__ = ["pair_filter", "pair_filter_ref", "pair_filter_length"]


def pair_filter_length(n: int, taps: int) -> int:
    """Output length M for input length n: pywt's 'zero' mode, floor((n + taps - 1) / 2)."""
    return (n + taps - 1) // 2


def pair_filter_ref(x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Twin: x (B, C, N), weight (2C, 1, K) -> (B, 2C, M): zero padding, depthwise stride-2 conv, low channels first."""
    n, taps = x.shape[-1], weight.shape[-1]
    m = pair_filter_length(n, taps)
    # pywt "zero" mode: out[i] = sum_j dec[j] x[2i + 1 - j], i.e. K - 2 zeros on the left
    left = taps - 2
    right = 2 * (m - 1) + taps - n - left
    y = F.conv1d(F.pad(x, (left, right)), weight, stride=2, groups=x.shape[1])      # (B, 2C, M), pairs (lo, hi)
    return torch.cat([y[:, 0::2], y[:, 1::2]], dim=1)


# ----------------------------------------------------------------------------------------
# Kernels over samples [b0, b1), compiled per filter length K (a constant, so that the tap loops
# unroll and the loops over positions vectorise: with K a run-time argument the forward took 8x
# longer). Each row is split into its even and odd samples, zero-padded by K on both sides
# (``_PAD``); tap k reads phase ph = (k - left) mod 2 at offset s = (k - left - ph) / 2,
# left = K - 2: y[m] = sum_k w[k] xp[ph_k][m + s_k].
# ----------------------------------------------------------------------------------------
@nb.njit(inline="always")
def _split_row(row, xp, pad):
    """row (N,) -> xp[0, pad + j] = row[2j], xp[1, pad + j] = row[2j + 1]; the rest of xp stays zero."""
    n = row.shape[0]
    n1 = n // 2
    for j in range(n1):
        xp[0, pad + j] = row[2 * j]
        xp[1, pad + j] = row[2 * j + 1]
    if n % 2:
        xp[0, pad + n1] = row[n - 1]


@lru_cache(maxsize=None)
def _kernels(taps: int):
    """(forward, backward) for filters of ``taps`` coefficients (numba caches each length)."""
    left = taps - 2
    pad = taps

    @nb.njit(fastmath=True, cache=True, nogil=True)
    def forward(x, w, out, b0, b1):
        """x (B, C, N), w (C, 2, K) -> out (B, 2C, M)."""
        n_ch, n = x.shape[1], x.shape[2]
        m_out = out.shape[2]
        xp = np.zeros((2, (n + 1) // 2 + 2 * pad), x.dtype)
        for b in range(b0, b1):
            for c in range(n_ch):
                _split_row(x[b, c], xp, pad)
                lo = out[b, c]
                hi = out[b, n_ch + c]
                wl = w[c, 0]
                wh = w[c, 1]
                for m in range(m_out):
                    acc_l = wl[0] * 0
                    acc_h = acc_l
                    for k in range(taps):
                        ph = (k - left) % 2
                        v = xp[ph, pad + m + (k - left - ph) // 2]
                        acc_l += wl[k] * v
                        acc_h += wh[k] * v
                    lo[m] = acc_l
                    hi[m] = acc_h

    @nb.njit(fastmath=True, cache=True, nogil=True)
    def backward(x, w, gy, chunk, need_dx, dx, dw_c, b0, b1):
        """dx (B, C, N; written only with ``need_dx``) and per-chunk filter sums dw_c (chunks, C, 2, K)
        from gy (B, 2C, M).

        ``chunk`` (samples per partial sum) is an argument, not the imported constant: numba's
        cache checks only this file, and would keep a changed CHUNK's old value.
        """
        n_ch, n = x.shape[1], x.shape[2]
        m_out = gy.shape[2]
        n0, n1 = (n + 1) // 2, n // 2
        xp = np.zeros((2, n0 + 2 * pad), x.dtype)
        gp = np.zeros((2, m_out + 2 * pad), x.dtype)          # low and high output gradients, padded
        dp = np.empty((2, n0), x.dtype)
        for b in range(b0, b1):
            dw = dw_c[b // chunk]
            for c in range(n_ch):
                _split_row(x[b, c], xp, pad)
                gp[0, pad:pad + m_out] = gy[b, c]
                gp[1, pad:pad + m_out] = gy[b, n_ch + c]
                wl = w[c, 0]
                wh = w[c, 1]
                if need_dx:
                    for ph in range(2):                         # dx of phase ph: taps of that phase
                        for j in range(n0):
                            acc = wl[0] * 0
                            for k in range(taps):
                                if (k - left) % 2 == ph:
                                    i = pad + j - (k - left - ph) // 2
                                    acc += wl[k] * gp[0, i] + wh[k] * gp[1, i]
                            dp[ph, j] = acc
                for k in range(taps):                           # dw: one dot product per tap and filter
                    ph = (k - left) % 2
                    s = (k - left - ph) // 2
                    acc_l = wl[0] * 0
                    acc_h = acc_l
                    for m in range(m_out):
                        v = xp[ph, pad + m + s]
                        acc_l += gp[0, pad + m] * v
                        acc_h += gp[1, pad + m] * v
                    dw[c, 0, k] += acc_l
                    dw[c, 1, k] += acc_h
                if need_dx:
                    drow = dx[b, c]
                    for j in range(n1):
                        drow[2 * j] = dp[0, j]
                        drow[2 * j + 1] = dp[1, j]
                    if n0 > n1:
                        drow[n - 1] = dp[0, n1]

    return forward, backward


class _PairFilterCPU(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, weight):
        xn = as_array(x)
        c, taps = xn.shape[1], weight.shape[-1]
        wn = as_array(weight).reshape(c, 2, taps)
        out = np.empty((xn.shape[0], 2 * c, pair_filter_length(xn.shape[2], taps)), xn.dtype)
        run_chunked(_kernels(taps)[0], len(xn), (xn, wn, out))
        ctx.save_for_backward(x, weight)
        return torch.from_numpy(out)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gy):
        x, weight = ctx.saved_tensors
        xn = as_array(x)
        c, taps = xn.shape[1], weight.shape[-1]
        wn = as_array(weight).reshape(c, 2, taps)
        gyn = as_array(gy.to(x.dtype))
        need_dx = bool(ctx.needs_input_grad[0])       # not for the first layer, whose input is the data
        dx = np.empty_like(xn) if need_dx else np.empty((1, 1, 1), xn.dtype)
        dw_c = chunk_partials(len(xn), (c, 2, taps), xn.dtype)
        run_chunked(_kernels(taps)[1], len(xn), (xn, wn, gyn, CHUNK, need_dx, dx, dw_c))
        return (torch.from_numpy(dx) if need_dx else None), sum_partials(dw_c, weight.dtype).view_as(weight)


def pair_filter(x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """x (B, C, N), weight (2C, 1, K), K >= 2 -> (B, 2C, M), M = pair_filter_length(N, K); fused on CPU."""
    if (x.dim() != 3 or weight.dim() != 3 or weight.shape[0] != 2 * x.shape[1] or weight.shape[1] != 1
            or weight.shape[2] < 2 or x.shape[2] < 1):
        raise ValueError(f"pair_filter: need x (B, C, N >= 1) and weight (2C, 1, K >= 2); "
                         f"got {tuple(x.shape)} and {tuple(weight.shape)}")
    if not cpu_float(x, weight):
        return pair_filter_ref(x, weight)
    return _PairFilterCPU.apply(x, weight)
