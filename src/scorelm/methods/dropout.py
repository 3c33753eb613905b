"""Dropout as one fused CPU kernel pair (DWCN's wavelet layers), drawing its mask inside the kernel.

    y = x * keep / (1 - p),   keep ~ Bernoulli(1 - p) per value       x, y (B, ...) float

``Dropout`` is a drop-in subclass of ``nn.Dropout``: in training mode on a CPU float32/float64
tensor with 0 < p < 1 it runs the fused kernel; everywhere else (evaluation, p = 0 or 1, other
devices and dtypes, ``inplace=True``) PyTorch's own.

Why: PyTorch's CPU dropout draws its mask with ``bernoulli_`` and multiplies in further passes:
in a profile of a paper-recipe DWCN update (batches of 160 frames, one thread) the ten dropout
layers took about a tenth of the time (about 90 ms forward + backward for one 160 x 64 x 962
tensor). Here one pass draws each value's number, keeps the value where it is >= p, scales it
and records the mask (one byte per value); the backward multiplies the gradient by the recorded
mask and scale. Timed against ``nn.Dropout`` in ``benchmarks/dropout.py``.

Randomness: a counter-based generator, as GPU dropout kernels use. Each call takes one 31-bit
seed from PyTorch's global generator (so ``torch.manual_seed`` fixes the masks); value j of
sample b draws u = h(h(seed + b 0x9E3779B9) + j) with h a 32-bit integer hash (xor-shift and
multiply finaliser, ``counter_random.mix32``), uniform over 32 bits, and is kept where
u >= round(p 2^32). The draws do not depend on the thread count or on the order of work, and the
loop vectorises (a draw by numba's Mersenne Twister cost about 13 ns). The masks are other draws than PyTorch's dropout would make
with the same seed: the same distribution, not the same values. Tested: keep rate, scale,
gradient, determinism, no correlation between neighbouring draws.
"""
from __future__ import annotations

from pathlib import Path

import numba as nb
import numpy as np
import torch
from torch import nn

from .counter_random import row_key, value_hash
from .cpu_kernels import as_array, cpu_float, drop_stale_kernel_cache, run_chunked

__all__ = ["Dropout", "fused_dropout"]

# the kernel inlines counter_random's row_key and value_hash (see cpu_kernels.drop_stale_kernel_cache)
drop_stale_kernel_cache(__file__, Path(__file__).with_name("counter_random.py"))


@nb.njit(fastmath=True, cache=True, nogil=True)
def _forward_range(x, threshold, scale, seed, out, keep, b0, b1):
    """x (B, M) -> out = x * scale where u >= threshold else 0, keep (B, M) uint8.

    u = hash(hash(seed + b * 0x9E3779B9) + j), a uniform 32-bit draw per (sample b, value j).
    """
    n = x.shape[1]
    for b in range(b0, b1):
        key = row_key(seed, b)
        xr = x[b]
        o = out[b]
        k = keep[b]
        for j in range(n):
            kept = value_hash(key, j) >= threshold
            k[j] = kept
            o[j] = xr[j] * scale if kept else xr[j] * 0


@nb.njit(fastmath=True, cache=True, nogil=True)
def _backward_range(gy, keep, scale, gx, b0, b1):
    """gx = gy * keep * scale, (B, M)."""
    n = gy.shape[1]
    for b in range(b0, b1):
        g = gy[b]
        k = keep[b]
        o = gx[b]
        for j in range(n):
            o[j] = g[j] * scale * k[j]


class _DropoutCPU(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, p: float):
        xn = as_array(x).reshape(x.shape[0], -1)
        out = np.empty_like(xn)
        keep = np.empty(xn.shape, np.uint8)
        scale = xn.dtype.type(1.0 / (1.0 - p))
        threshold = np.uint32(min(int(round(p * 2 ** 32)), 2 ** 32 - 1))    # P(u >= threshold) = 1 - p
        seed = np.uint32(int(torch.randint(0, 2 ** 31 - 1, (1,))))
        run_chunked(_forward_range, len(xn), (xn, threshold, scale, seed, out, keep))
        ctx.keep, ctx.scale, ctx.shape = keep, scale, x.shape
        return torch.from_numpy(out).view(x.shape)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gy):
        gyn = as_array(gy).reshape(ctx.keep.shape)
        gx = np.empty_like(gyn)
        run_chunked(_backward_range, len(gyn), (gyn, ctx.keep, ctx.scale, gx))
        return torch.from_numpy(gx).view(ctx.shape), None


def _fast_ok(x: torch.Tensor) -> bool:
    """A non-empty CPU float32/float64 tensor with a sample axis: what the fused kernel takes."""
    return x.dim() >= 1 and cpu_float(x)


def fused_dropout(x: torch.Tensor, p: float) -> torch.Tensor:
    """Training-mode dropout of x (B, ...) on CPU float32/float64, 0 < p < 1 (see the module docstring)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"fused_dropout: p must be in (0, 1); got {p}")
    if not _fast_ok(x):
        raise ValueError(f"fused_dropout: need a non-empty CPU float32/float64 tensor; got {x.dtype} {tuple(x.shape)} on {x.device}")
    return _DropoutCPU.apply(x, p)


class Dropout(nn.Dropout):
    """nn.Dropout with the fused CPU kernel in training mode (same parameters: p, inplace)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.inplace or not 0.0 < self.p < 1.0 or not _fast_ok(x):
            return super().forward(x)
        return _DropoutCPU.apply(x, self.p)
