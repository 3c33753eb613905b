"""ReLU followed by non-overlapping max pooling, as one fused CPU kernel pair (the CNN competitors).

    relu_max_pool2d(x):    (B, C, H, W)  -> (B, C, H // 2, W // 2)   = MaxPool2d(2)(ReLU(x))
    relu_max_pool1d(x, p): (B, C, N)     -> (B, C, N // p)           = MaxPool1d(p)(ReLU(x))

Both equal ReLU(MaxPool(x)), because ReLU is monotone; a trailing row, column or sample that
fills no window is dropped (PyTorch's floor mode).

The blocks of RD-CNN and the RD-map family (CORAL, MixStyle, DARM, DDDG's backbone) end in
ReLU - MaxPool2d(2), and BDC's five stages in ReLU - MaxPool1d(p). On CPU PyTorch's pooling
with indices is a slow kernel: in a profile of one BDC epoch it took 17 % of the time
forward and 6 % backward, for a stage that is pure data movement. The fused kernels read
each input once, write the pooled values and a one-byte position per window (int8; -1 where
the maximum is not positive, so its gradient is zero), and the backward scatters the output
gradient to that position.

They give exactly the values and gradients of the twins ``relu_max_pool2d_ref`` and
``relu_max_pool1d_ref`` (PyTorch's ``relu`` then ``max_pool``), bit for bit, including their
rules for ties (the first maximum in row-major order of the window takes the gradient) and NaN
(a NaN is the maximum of its window, passes the ReLU and takes the window's gradient). Tested in
``tests/methods/test_pooling.py``; timed against the twins in ``benchmarks/pooling.py``.

Other devices and dtypes other than float32/float64 go through the twins; the fused backward
is once-differentiable (no double backward, which none of the methods takes).
"""
from __future__ import annotations

from functools import lru_cache

import numba as nb
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .cpu_kernels import as_array, cpu_float, run_chunked

__all__ = ["relu_max_pool1d", "relu_max_pool1d_ref", "relu_max_pool2d", "relu_max_pool2d_ref",
           "ReLUMaxPool1d", "ReLUMaxPool2d"]


def relu_max_pool2d_ref(x: torch.Tensor) -> torch.Tensor:
    """Twin: MaxPool2d(2)(ReLU(x)), x (B, C, H, W)."""
    return F.max_pool2d(F.relu(x), 2)


def relu_max_pool1d_ref(x: torch.Tensor, pool: int) -> torch.Tensor:
    """Twin: MaxPool1d(pool)(ReLU(x)), x (B, C, N)."""
    return F.max_pool1d(F.relu(x), pool)


# ----------------------------------------------------------------------------------------
# Kernels
# ----------------------------------------------------------------------------------------
# Kernels over planes [p0, p1). A window's position k counts its elements in row-major order
# (2 x 2: k = 2 r + q; 1-D: the sample offset). The update rule is PyTorch's (``v > best or v is NaN``): the first of equal maxima is kept, a NaN is the
# maximum (the last NaN of the window). The ReLU then maps a maximum <= 0 to 0, where the twin's
# gradient is zero for the whole window (ReLU's backward stops where x <= 0), so the position is
# stored as -1; a NaN passes the ReLU and takes the gradient, as in the twin.
# The rule is applied in two steps so that the common case compiles without unpredictable
# branches: the window's maximum by ``v > best`` alone (exact when the window holds no NaN), then,
# only for a window with a NaN (rare, so a predictable branch), the full rule again. Written as
# one loop with ``v > best or v != v``, LLVM left that loop unvectorised on maps narrower than 32
# values and branched on every comparison: 4.6 ns per value at width 30 against 0.7 now.
@nb.njit(inline="always")
def max4(a, b, c, d):
    """(maximum, its row-major position 0..3) of one 2 x 2 window under PyTorch's rule."""
    best = a
    k = 0
    if b > best:
        best = b
        k = 1
    if c > best:
        best = c
        k = 2
    if d > best:
        best = d
        k = 3
    if (a != a) | (b != b) | (c != c) | (d != d):
        best = a
        k = 0
        if b > best or b != b:
            best = b
            k = 1
        if c > best or c != c:
            best = c
            k = 2
        if d > best or d != d:
            best = d
            k = 3
    return best, k


@nb.njit(inline="always")
def relu_out(best, k, o, ix, j):
    if best > 0.0 or best != best:
        o[j] = best
        ix[j] = k
    else:
        o[j] = 0.0
        ix[j] = -1


@nb.njit(fastmath=False, cache=True, nogil=True)
def _pool2_forward_range(x, out, pos, p0, p1):
    """x (P, H, W) -> out (P, H // 2, W // 2) = relu(2 x 2 max), pos (same shape, int8, 0..3 or -1)."""
    n_rows, n_cols = out.shape[1], out.shape[2]
    for p in range(p0, p1):
        for i in range(n_rows):
            r0 = x[p, 2 * i]
            r1 = x[p, 2 * i + 1]
            o = out[p, i]
            ix = pos[p, i]
            for j in range(n_cols):
                best, k = max4(r0[2 * j], r0[2 * j + 1], r1[2 * j], r1[2 * j + 1])
                relu_out(best, k, o, ix, j)


@nb.njit(fastmath=False, cache=True, nogil=True)
def _pool2_backward_range(gy, pos, zero, gx, p0, p1):
    """gx (P, H, W) <- gy (P, H // 2, W // 2) at each window's position, ``zero`` elsewhere (one pass of writes)."""
    n_rows, n_cols = gy.shape[1], gy.shape[2]
    for p in range(p0, p1):
        for i in range(n_rows):
            g = gy[p, i]
            ix = pos[p, i]
            r0 = gx[p, 2 * i]
            r1 = gx[p, 2 * i + 1]
            for j in range(n_cols):
                k = ix[j]
                gj = g[j]
                r0[2 * j] = gj if k == 0 else zero
                r0[2 * j + 1] = gj if k == 1 else zero
                r1[2 * j] = gj if k == 2 else zero
                r1[2 * j + 1] = gj if k == 3 else zero
            for j in range(2 * n_cols, gx.shape[2]):     # a column that fills no window
                r0[j] = zero
                r1[j] = zero
        for i in range(2 * n_rows, gx.shape[1]):         # a row that fills no window
            gx[p, i, :] = zero


@lru_cache(maxsize=None)
def _pool1_kernels(pool: int):
    """The 1-D kernel pair for one window length, compiled with ``pool`` as a constant.

    With the length a run-time argument the window loop compiled to about 9 ns per window
    (2,560 x 7,649 float32 values, pool 2: 92 ms forward) against 0.7 ns with a constant
    (7 ms). numba's cache keys a closure by the values it closes over, so each length is
    compiled once per machine.
    """

    @nb.njit(fastmath=False, cache=True, nogil=True)
    def forward(x, out, pos, p0, p1):
        """x (P, N) -> out (P, N // pool) = relu(max over pool samples), pos (same shape, int8, 0..pool-1 or -1)."""
        n_out = out.shape[1]
        for p in range(p0, p1):
            row = x[p]
            o = out[p]
            ix = pos[p]
            for j in range(n_out):
                base = j * pool
                best = row[base]
                k = 0
                nan = best != best
                for q in range(1, pool):                # see max4: the rule in two steps
                    v = row[base + q]
                    nan |= v != v
                    if v > best:
                        best = v
                        k = q
                if nan:
                    best = row[base]
                    k = 0
                    for q in range(1, pool):
                        v = row[base + q]
                        if v > best or v != v:
                            best = v
                            k = q
                relu_out(best, k, o, ix, j)

    @nb.njit(fastmath=False, cache=True, nogil=True)
    def backward(gy, pos, zero, gx, p0, p1):
        """gx (P, N) <- gy (P, N // pool) at each window's position, ``zero`` elsewhere (one pass of writes)."""
        n_out = gy.shape[1]
        for p in range(p0, p1):
            g = gy[p]
            ix = pos[p]
            row = gx[p]
            for j in range(n_out):
                k = ix[j]
                gj = g[j]
                base = j * pool
                for q in range(pool):
                    row[base + q] = gj if k == q else zero
            for j in range(n_out * pool, row.shape[0]):        # samples that fill no window
                row[j] = zero

    return forward, backward


class _ReLUMaxPoolCPU(torch.autograd.Function):
    """x (P, H, W) with pool None: the 2 x 2 pool; x (P, N) with pool p: the 1-D pool."""

    @staticmethod
    def forward(ctx, x, pool):
        xn = as_array(x)
        if pool is None:
            out = np.empty((xn.shape[0], xn.shape[1] // 2, xn.shape[2] // 2), xn.dtype)
            pos = np.empty(out.shape, np.int8)
            run_chunked(_pool2_forward_range, len(xn), (xn, out, pos))
        else:
            out = np.empty((xn.shape[0], xn.shape[1] // pool), xn.dtype)
            pos = np.empty(out.shape, np.int8)
            run_chunked(_pool1_kernels(pool)[0], len(xn), (xn, out, pos))
        ctx.save_for_backward(torch.from_numpy(pos))
        ctx.shape, ctx.pool = xn.shape, pool
        return torch.from_numpy(out)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gy):
        (pos,) = ctx.saved_tensors
        gyn = as_array(gy)
        gx = np.empty(ctx.shape, gyn.dtype)
        zero = gyn.dtype.type(0)                  # the kernels' zero in the gradient's dtype
        if ctx.pool is None:
            run_chunked(_pool2_backward_range, len(gx), (gyn, pos.numpy(), zero, gx))
        else:
            run_chunked(_pool1_kernels(ctx.pool)[1], len(gx), (gyn, pos.numpy(), zero, gx))
        return torch.from_numpy(gx), None


def relu_max_pool2d(x: torch.Tensor) -> torch.Tensor:
    """MaxPool2d(2)(ReLU(x)): x (B, C, H, W), H, W >= 2 -> (B, C, H // 2, W // 2); fused on CPU."""
    if x.dim() != 4 or x.shape[2] < 2 or x.shape[3] < 2:
        raise ValueError(f"relu_max_pool2d: need (B, C, H, W) with H, W >= 2; got {tuple(x.shape)}")
    if not cpu_float(x):
        return relu_max_pool2d_ref(x)
    b, c, h, w = x.shape
    y = _ReLUMaxPoolCPU.apply(x.reshape(b * c, h, w), None)
    return y.view(b, c, h // 2, w // 2)


def relu_max_pool1d(x: torch.Tensor, pool: int) -> torch.Tensor:
    """MaxPool1d(pool)(ReLU(x)): x (B, C, N), N >= pool -> (B, C, N // pool); fused on CPU."""
    if pool < 1 or pool > 127:
        raise ValueError(f"relu_max_pool1d: pool must be in 1..127; got {pool}")
    if x.dim() != 3 or x.shape[2] < pool:
        raise ValueError(f"relu_max_pool1d: need (B, C, N) with N >= {pool}; got {tuple(x.shape)}")
    if not cpu_float(x):
        return relu_max_pool1d_ref(x, pool)
    b, c, n = x.shape
    y = _ReLUMaxPoolCPU.apply(x.reshape(b * c, n), pool)
    return y.view(b, c, n // pool)


class ReLUMaxPool2d(nn.Module):
    """ReLU then MaxPool2d(2), as one module (no parameters): (B, C, H, W) -> (B, C, H // 2, W // 2)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return relu_max_pool2d(x)


class ReLUMaxPool1d(nn.Module):
    """ReLU then MaxPool1d(pool), as one module (no parameters): (B, C, N) -> (B, C, N // pool)."""

    def __init__(self, pool: int):
        super().__init__()
        self.pool = int(pool)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return relu_max_pool1d(x, self.pool)

    def extra_repr(self) -> str:
        return f"pool={self.pool}"
