"""Batch and instance normalisation with batch statistics, as one fused CPU kernel pair (the CNN competitors).

    y[n, c, s] = (x[n, c, s] - mean_c) / sqrt(var_c + eps) * w_c + b_c

x (N, C, S) (any trailing shape flattened to S), statistics over the N x S values of each channel
(var biased, as PyTorch normalises with). Instance normalisation is the same operation on
(1, B C, L).

Why: in a profile of a paper-recipe RD-CNN epoch (one thread) the BatchNorm2d layers took about
a quarter of the time, and in BDC the InstanceNorm1d layers about a fifth; PyTorch's CPU kernels
ran at about 1 ns per value forward and 0.7 ns backward at these shapes. These kernels make two
passes over each channel for the statistics (float32 sums per row, float64 across rows) and one
to write y; the backward makes one pass for its two sums and one to write the gradient.
Measured against PyTorch's modules in the same run (``benchmarks/batch_norm.py``, one AMD EPYC
core, forward + backward): 2.1x on RD-CNN's first BatchNorm2d, 3.9x on BDC's first
InstanceNorm1d, 2.1x on DWCN's first BatchNorm1d; paper-recipe epochs 1.08-1.19x faster.

The same values as PyTorch's ``F.batch_norm`` with ``training=True`` to rounding, not bit for
bit (tested: y, the gradients of x, w, b and the running statistics). Channels are split over
threads in chunks (``cpu_kernels.run_chunked``); each channel's sums stay in one thread, so
results do not depend on the thread count.

``BatchNorm1d``, ``BatchNorm2d`` and ``InstanceNorm1d`` are drop-in subclasses of PyTorch's
modules (the same parameters, buffers and state-dict keys): they take the fused path where
PyTorch would normalise with batch statistics on a CPU float32/float64 tensor, and PyTorch's own
forward everywhere else (evaluation with running statistics, other devices and dtypes, unbatched
input, a single value per channel, which PyTorch refuses while training).
"""
from __future__ import annotations

from typing import Optional

import numba as nb
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .cpu_kernels import as_array, cpu_float, run_chunked

__all__ = ["batch_norm_train", "batch_norm_train_ref", "batch_stats_fast_ok", "BatchNorm1d", "BatchNorm2d", "InstanceNorm1d"]


def batch_norm_train_ref(x: torch.Tensor, weight: Optional[torch.Tensor], bias: Optional[torch.Tensor],
                         eps: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Twin: (y, mean (C,), biased var (C,)) with PyTorch's batch-statistics normalisation; x (N, C, ...)."""
    dims = [0] + list(range(2, x.dim()))
    with torch.no_grad():
        mean = x.mean(dim=dims)
        var = x.var(dim=dims, unbiased=False)
    return F.batch_norm(x, None, None, weight, bias, True, 0.0, eps), mean, var


# ----------------------------------------------------------------------------------------
# Kernels over channels [c0, c1) of x (N, C, S)
# ----------------------------------------------------------------------------------------
@nb.njit(inline="always")
def channel_mean_var(x, c, scratch):
    """(mean, biased var) of channel c of x (N, C, S), both float64: sums in x's dtype per row, in
    float64 across rows; ``scratch`` (>= 2,) in x's dtype casts the zero and the mean to it."""
    n_batch, _, size = x.shape
    count = n_batch * size
    scratch[0] = 0
    zero = scratch[0]
    acc = 0.0
    for n in range(n_batch):
        row = x[n, c]
        part = zero
        for s in range(size):
            part += row[s]
        acc += part
    m = acc / count
    scratch[1] = m
    mf = scratch[1]
    acc = 0.0
    for n in range(n_batch):
        row = x[n, c]
        part = zero
        for s in range(size):
            d = row[s] - mf
            part += d * d
        acc += part
    return m, acc / count


@nb.njit(fastmath=True, cache=True, nogil=True)
def _forward_range(x, w, b, eps, y, mean, var, scratch, c0, c1):
    """y = (x - mean) / sqrt(var + eps) * w + b per channel; mean, var (C,) float64 (var biased).

    ``scratch`` (3,) in x's dtype casts the per-channel constants to it.
    """
    n_batch, _, size = x.shape
    for c in range(c0, c1):
        m, v = channel_mean_var(x, c, scratch)
        inv = 1.0 / np.sqrt(v + eps)
        scratch[1] = inv * w[c]                      # scale
        scratch[2] = b[c] - m * inv * w[c]           # shift
        scale, shift = scratch[1], scratch[2]
        for n in range(n_batch):
            row = x[n, c]
            out = y[n, c]
            for s in range(size):
                out[s] = row[s] * scale + shift
        mean[c] = m
        var[c] = v


@nb.njit(fastmath=True, cache=True, nogil=True)
def _backward_range(x, gy, w, mean, var, eps, dx, dw, db, scratch, c0, c1):
    """dx = w inv (g - mean(g) - (x - mean) inv^2 mean(g (x - mean))); dw = inv sum g (x - mean); db = sum g."""
    n_batch, _, size = x.shape
    count = n_batch * size
    for c in range(c0, c1):
        scratch[0] = 0
        zero = scratch[0]
        scratch[1] = mean[c]
        mf = scratch[1]
        sum_g = 0.0
        sum_gx = 0.0
        for n in range(n_batch):
            row = x[n, c]
            g = gy[n, c]
            part_g = zero
            part_gx = zero
            for s in range(size):
                part_g += g[s]
                part_gx += g[s] * (row[s] - mf)
            sum_g += part_g
            sum_gx += part_gx
        inv = 1.0 / np.sqrt(var[c] + eps)
        scratch[0] = inv * w[c]
        scratch[1] = sum_g / count
        scratch[2] = sum_gx / count * inv * inv
        k1, mg, k2 = scratch[0], scratch[1], scratch[2]
        scratch[0] = mean[c]
        mf = scratch[0]
        for n in range(n_batch):
            row = x[n, c]
            g = gy[n, c]
            out = dx[n, c]
            for s in range(size):
                out[s] = (g[s] - mg - (row[s] - mf) * k2) * k1
        dw[c] = sum_gx * inv
        db[c] = sum_g


def affine_arrays(x: torch.Tensor, weight: Optional[torch.Tensor], bias: Optional[torch.Tensor]):
    """(x, w, b) as the kernels take them: contiguous arrays, w ones and b zeros where absent."""
    xn = as_array(x)
    n_ch = xn.shape[1]
    wn = np.ones(n_ch, xn.dtype) if weight is None else as_array(weight)
    bn = np.zeros(n_ch, xn.dtype) if bias is None else as_array(bias)
    return xn, wn, bn


def affine_grads(dw: np.ndarray, db: np.ndarray, affine: tuple, dtype: torch.dtype):
    """The kernels' float64 (dw, db) as tensors of ``dtype``; None for a parameter the call did not have."""
    return (torch.from_numpy(dw).to(dtype) if affine[0] else None,
            torch.from_numpy(db).to(dtype) if affine[1] else None)


def save_batch_stats(ctx, x: torch.Tensor, weight: Optional[torch.Tensor], bias: Optional[torch.Tensor],
                     wn: np.ndarray, mean: np.ndarray, var: np.ndarray, eps: float) -> tuple[torch.Tensor, torch.Tensor]:
    """A fused forward's bookkeeping: keep on ``ctx`` what its backward reads; (mean, var) as outputs without gradient."""
    ctx.save_for_backward(x)
    ctx.wn, ctx.mean, ctx.var, ctx.eps = wn, mean, var, float(eps)
    ctx.affine = (weight is not None, bias is not None)
    mean_t, var_t = torch.from_numpy(mean), torch.from_numpy(var)
    ctx.mark_non_differentiable(mean_t, var_t)
    return mean_t, var_t


def backward_buffers(ctx, gy: torch.Tensor):
    """A fused backward's inputs and outputs: (x, x array, gy array in x's dtype, dx, dw (C,), db (C,) float64)."""
    (x,) = ctx.saved_tensors
    xn = as_array(x)
    n_ch = xn.shape[1]
    return x, xn, as_array(gy.to(x.dtype)), np.empty_like(xn), np.empty(n_ch), np.empty(n_ch)


class _BatchNormCPU(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, weight, bias, eps: float):
        xn, wn, bn = affine_arrays(x, weight, bias)             # (N, C, S)
        n_ch = xn.shape[1]
        y = np.empty_like(xn)
        mean = np.empty(n_ch)
        var = np.empty(n_ch)
        run_chunked(_forward_range, n_ch, (xn, wn, bn, float(eps), y, mean, var, np.empty(3, xn.dtype)))
        return (torch.from_numpy(y), *save_batch_stats(ctx, x, weight, bias, wn, mean, var, eps))

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gy, _gmean, _gvar):
        x, xn, gyn, dx, dw, db = backward_buffers(ctx, gy)
        run_chunked(_backward_range, xn.shape[1], (xn, gyn, ctx.wn, ctx.mean, ctx.var, ctx.eps, dx, dw, db,
                                                   np.empty(3, xn.dtype)))
        return (torch.from_numpy(dx), *affine_grads(dw, db, ctx.affine, x.dtype), None)


def batch_stats_fast_ok(x: torch.Tensor, *params: Optional[torch.Tensor]) -> bool:
    """x (N, C, ...) with more than one value per channel, parameters of its dtype, on CPU in float32/float64."""
    return (x.dim() >= 2 and x.shape[0] * (x.numel() // max(1, x.shape[0] * x.shape[1])) > 1
            and cpu_float(x, *params))


def batch_norm_train(x: torch.Tensor, weight: Optional[torch.Tensor], bias: Optional[torch.Tensor],
                     eps: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(y, mean (C,), biased var (C,)) normalising x (N, C, ...) with its batch statistics; fused on CPU.

    mean and var are float64 on the fast path (the twin returns x's dtype); they carry no gradient.
    """
    if not batch_stats_fast_ok(x, weight, bias):
        return batch_norm_train_ref(x, weight, bias, eps)
    shape = x.shape
    y, mean, var = _BatchNormCPU.apply(x.reshape(shape[0], shape[1], -1), weight, bias, eps)
    return y.view(shape), mean, var


class _FastBatchStats:
    """forward() of a PyTorch BatchNorm module with the fused kernels where it normalises with batch statistics."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self._check_input_dim(x)
        use_batch = self.training or not self.track_running_stats
        if not use_batch or not batch_stats_fast_ok(x, self.weight, self.bias):
            return super().forward(x)
        y, mean, var = batch_norm_train(x, self.weight, self.bias, self.eps)
        self.track_batch_statistics(mean, var, x.numel() // x.shape[1])
        return y

    def track_batch_statistics(self, mean: torch.Tensor, var: torch.Tensor, count: int) -> None:
        """Update the running statistics with one training batch's mean and biased var (C,) over
        ``count`` values per channel, as PyTorch's BatchNorm does (unbiased var, momentum or
        cumulative average); nothing outside training or without running statistics."""
        if not (self.training and self.track_running_stats):
            return
        with torch.no_grad():
            self.num_batches_tracked.add_(1)
            factor = 1.0 / float(self.num_batches_tracked) if self.momentum is None else self.momentum
            self.running_mean.mul_(1 - factor).add_(mean.to(self.running_mean.dtype), alpha=factor)
            unbiased = var * (count / (count - 1))
            self.running_var.mul_(1 - factor).add_(unbiased.to(self.running_var.dtype), alpha=factor)


class BatchNorm1d(_FastBatchStats, nn.BatchNorm1d):
    """nn.BatchNorm1d with the fused CPU kernels for batch statistics; (N, C) or (N, C, L)."""


class BatchNorm2d(_FastBatchStats, nn.BatchNorm2d):
    """nn.BatchNorm2d with the fused CPU kernels for batch statistics; (N, C, H, W)."""


class InstanceNorm1d(nn.InstanceNorm1d):
    """nn.InstanceNorm1d with the fused CPU kernels: (B, C, L) normalised per (sample, channel) row.

    Only the default configuration (no running statistics) takes the fused path; affine
    parameters, when present, are applied per channel after it.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() != 3 or self.track_running_stats or not batch_stats_fast_ok(x.reshape(1, -1, x.shape[-1])):
            return super().forward(x)
        b, c, n = x.shape
        y, _, _ = batch_norm_train(x.reshape(1, b * c, n), None, None, self.eps)
        y = y.view(b, c, n)
        if self.affine:
            y = y * self.weight[:, None] + self.bias[:, None]
        return y
