"""BatchNorm (batch statistics) - ReLU - MaxPool2d(2) as one fused CPU kernel pair (the RD-map CNN blocks).

    y = MaxPool2d(2)(ReLU((x - mean_c) / sqrt(var_c + eps) * w_c + b_c))

x (N, C, H, W), H, W >= 2 -> y (N, C, H // 2, W // 2); mean and biased var over the N x H x W values of
each channel, as ``batch_norm.batch_norm_train``. The twin ``bn_relu_pool2d_ref`` is that chain:
``batch_norm.batch_norm_train_ref`` (PyTorch's ``F.batch_norm``) then ``pooling.relu_max_pool2d_ref``.

Why: the blocks of RD-CNN, CORAL, MixStyle, DARM and DDDG's backbone end in BatchNorm2d - ReLU -
MaxPool2d(2). With the two fused kernels of ``batch_norm.py`` and ``pooling.py`` chained, the
normalised map is written in full, read back by the pooling, and in the backward the pooling writes
a full-size gradient that is three quarters zeros, which the normalisation's backward then reads
twice. Here the forward normalises each window's four values in registers and writes only the
pooled values and a one-byte window position; the backward takes its two channel sums over the
windows that carry a gradient, and writes the input gradient in one pass (the windows' own
positions corrected afterwards). Measured in ``benchmarks/bn_relu_pool.py`` (one AMD EPYC core,
the four RD-CNN blocks at 64 frames, forward + backward): 31.3 ms against 50.7 ms for the two
kernels chained and 139 ms for PyTorch's modules; a paper-recipe RD-CNN epoch 1.09x faster than
with the chained kernels, DDDG's 1.03x. Together with the pooling kernel's branch-free windows,
RD-CNN's epoch went from 7.2-7.5 s to 6.1-6.2 s and CORAL's from 5.4-5.9 s to 5.0-5.3 s
(``benchmarks/competitor_fit_times.py``, 1,602 frames).

Agreement: the statistics are computed as in ``batch_norm.py`` (float32 sums per row, float64
across rows), each normalised value by the same expression, and the pooling keeps ``pooling.py``'s
rules (the first of equal maxima in row-major order of the window takes the gradient, a NaN is the
maximum, a maximum <= 0 gives 0 and no gradient). The outputs equal the chained twin's to rounding,
not bit for bit: the normalisation's backward sums run over the windows rather than over every
value, so they round differently (tested: y, the gradients of x, w and b, the statistics).

``bn_relu_pool2d`` takes the fused path for CPU float32/float64 input with parameters of its dtype
and more than one value per channel; anything else goes through the twin. The fused backward is
once-differentiable. ``BNReLUPool2d`` is the module form over a ``batch_norm.BatchNorm2d`` (its
parameters, running statistics and state-dict keys): the fused path where that module normalises
with batch statistics, its own forward then ``pooling.relu_max_pool2d`` everywhere else.
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import numba as nb
import numpy as np
import torch

from .batch_norm import (BatchNorm2d, affine_arrays, affine_grads, backward_buffers, batch_norm_train_ref,
                         batch_stats_fast_ok, channel_mean_var, save_batch_stats)
from .cpu_kernels import drop_stale_kernel_cache, run_chunked
from .pooling import max4, relu_out, relu_max_pool2d, relu_max_pool2d_ref

__all__ = ["bn_relu_pool2d", "bn_relu_pool2d_ref", "BNReLUPool2d"]

# the forward kernel inlines pooling.py's window rule and batch_norm.py's statistics
# (see cpu_kernels.drop_stale_kernel_cache)
drop_stale_kernel_cache(__file__, Path(__file__).with_name("pooling.py"), Path(__file__).with_name("batch_norm.py"))

# arithmetic may be reassociated and contracted (vectorised sums, fused multiply-adds), as in
# batch_norm.py; NaN and infinity are not assumed away, since the pooling's rule tests for NaN
_FLAGS = {"reassoc", "contract", "nsz", "arcp"}


def bn_relu_pool2d_ref(x: torch.Tensor, weight: Optional[torch.Tensor], bias: Optional[torch.Tensor],
                       eps: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Twin: (MaxPool2d(2)(ReLU(BatchNorm(x))), mean (C,), biased var (C,)); x (N, C, H, W)."""
    y, mean, var = batch_norm_train_ref(x, weight, bias, eps)
    return relu_max_pool2d_ref(y), mean, var


# ----------------------------------------------------------------------------------------
# Kernels over channels [c0, c1) of x (N, C, H, W)
# ----------------------------------------------------------------------------------------
@nb.njit(fastmath=_FLAGS, cache=True, nogil=True)
def _forward_range(x, flat, w, b, eps, out, pos, mean, var, scratch, c0, c1):
    """out (N, C, H/2, W/2) = relu(2 x 2 max of x * scale + shift), pos (int8, 0..3 or -1); mean, var (C,) float64.

    ``flat`` is x viewed as (N, C, H W): the statistics (``batch_norm.channel_mean_var``) run over whole
    planes, one vectorised loop each.
    """
    n_batch = flat.shape[0]
    n_rows, n_cols = out.shape[2], out.shape[3]
    for c in range(c0, c1):
        m, v = channel_mean_var(flat, c, scratch)
        inv = 1.0 / np.sqrt(v + eps)
        scratch[1] = inv * w[c]                      # scale
        scratch[2] = b[c] - m * inv * w[c]           # shift
        scale, shift = scratch[1], scratch[2]
        for n in range(n_batch):
            for i in range(n_rows):
                r0 = x[n, c, 2 * i]
                r1 = x[n, c, 2 * i + 1]
                o = out[n, c, i]
                ix = pos[n, c, i]
                for j in range(n_cols):
                    best, k = max4(r0[2 * j] * scale + shift, r0[2 * j + 1] * scale + shift,
                                    r1[2 * j] * scale + shift, r1[2 * j + 1] * scale + shift)
                    relu_out(best, k, o, ix, j)
        mean[c] = m
        var[c] = v


@nb.njit(inline="always")
def _dx(g, xv, mg, mf, k1, k2):
    return (g - mg - (xv - mf) * k2) * k1


@nb.njit(fastmath=_FLAGS, cache=True, nogil=True)
def _backward_range(x, gy, pos, w, mean, var, eps, dx, dw, db, scratch, c0, c1):
    """dx = w inv (g - mean(g) - (x - mean) inv^2 mean(g (x - mean))), g the pooled gradient at each
    window's position (zero elsewhere); dw = inv sum g (x - mean); db = sum g.

    The sums run over the windows that carry a gradient; dx is written in one vectorised pass as if
    every gradient were zero, then each such window's position is written again with its own.
    (Selecting each value's gradient inside that pass instead, as the pooling backward does, was
    2.3x slower; so were branch-free sums.)
    """
    n_batch, _, height, width = x.shape
    n_rows, n_cols = gy.shape[2], gy.shape[3]
    count = n_batch * height * width
    for c in range(c0, c1):
        scratch[0] = 0
        zero = scratch[0]
        scratch[1] = mean[c]
        mf = scratch[1]
        sum_g = 0.0
        sum_gx = 0.0
        for n in range(n_batch):
            part_g = zero
            part_gx = zero
            for i in range(n_rows):
                g = gy[n, c, i]
                ix = pos[n, c, i]
                r0 = x[n, c, 2 * i]
                r1 = x[n, c, 2 * i + 1]
                for j in range(n_cols):
                    k = ix[j]
                    if k >= 0:
                        xs = r0[2 * j + (k & 1)] if k < 2 else r1[2 * j + (k & 1)]
                        part_g += g[j]
                        part_gx += g[j] * (xs - mf)
            sum_g += part_g
            sum_gx += part_gx
        inv = 1.0 / np.sqrt(var[c] + eps)
        scratch[0] = inv * w[c]
        scratch[1] = sum_g / count
        scratch[2] = sum_gx / count * inv * inv
        k1, mg, k2 = scratch[0], scratch[1], scratch[2]
        for n in range(n_batch):
            for h in range(height):                  # every value as if its gradient were zero
                row = x[n, c, h]
                o = dx[n, c, h]
                for s in range(width):
                    o[s] = _dx(zero, row[s], mg, mf, k1, k2)
            for i in range(n_rows):                  # then each window's position with its gradient
                g = gy[n, c, i]
                ix = pos[n, c, i]
                for j in range(n_cols):
                    k = ix[j]
                    if k >= 0:
                        h, s = 2 * i + (k >> 1), 2 * j + (k & 1)
                        dx[n, c, h, s] = _dx(g[j], x[n, c, h, s], mg, mf, k1, k2)
        dw[c] = sum_gx * inv
        db[c] = sum_g


class _BNReLUPoolCPU(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, weight, bias, eps: float):
        xn, wn, bn = affine_arrays(x, weight, bias)             # (N, C, H, W)
        n_ch = xn.shape[1]
        shape = (xn.shape[0], n_ch, xn.shape[2] // 2, xn.shape[3] // 2)
        out = np.empty(shape, xn.dtype)
        pos = np.empty(shape, np.int8)
        mean = np.empty(n_ch)
        var = np.empty(n_ch)
        run_chunked(_forward_range, n_ch, (xn, xn.reshape(xn.shape[0], n_ch, -1), wn, bn, float(eps), out, pos, mean, var, np.empty(3, xn.dtype)))
        ctx.pos = pos
        return (torch.from_numpy(out), *save_batch_stats(ctx, x, weight, bias, wn, mean, var, eps))

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gy, _gmean, _gvar):
        x, xn, gyn, dx, dw, db = backward_buffers(ctx, gy)
        run_chunked(_backward_range, xn.shape[1], (xn, gyn, ctx.pos, ctx.wn, ctx.mean, ctx.var, ctx.eps, dx, dw, db,
                                                   np.empty(3, xn.dtype)))
        return (torch.from_numpy(dx), *affine_grads(dw, db, ctx.affine, x.dtype), None)


def bn_relu_pool2d(x: torch.Tensor, weight: Optional[torch.Tensor], bias: Optional[torch.Tensor],
                   eps: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(MaxPool2d(2)(ReLU(BatchNorm(x))), mean (C,), biased var (C,)), batch statistics; x (N, C, H, W), H, W >= 2.

    Fused on CPU (mean and var float64 there; the twin returns x's dtype); they carry no gradient.
    """
    if x.dim() != 4 or x.shape[2] < 2 or x.shape[3] < 2:
        raise ValueError(f"bn_relu_pool2d: need (N, C, H, W) with H, W >= 2; got {tuple(x.shape)}")
    if not batch_stats_fast_ok(x, weight, bias):
        return bn_relu_pool2d_ref(x, weight, bias, eps)
    return _BNReLUPoolCPU.apply(x, weight, bias, eps)


class BNReLUPool2d(BatchNorm2d):
    """BatchNorm2d, ReLU, MaxPool2d(2) as one module: (N, C, H, W) -> (N, C, H // 2, W // 2).

    Parameters, running statistics and state-dict keys are ``BatchNorm2d``'s (and so nn.BatchNorm2d's).
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self._check_input_dim(x)
        use_batch = self.training or not self.track_running_stats
        if (not use_batch or x.shape[2] < 2 or x.shape[3] < 2
                or not batch_stats_fast_ok(x, self.weight, self.bias)):
            return relu_max_pool2d(super().forward(x))
        y, mean, var = bn_relu_pool2d(x, self.weight, self.bias, self.eps)
        self.track_batch_statistics(mean, var, x.numel() // x.shape[1])
        return y
