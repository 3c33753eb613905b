"""A bias-free linear map over many rows, computed in row blocks: the same values, faster on the CPU.

``row_linear(x, weight)`` is ``F.linear(x, weight)`` (its twin) for x (..., K) and weight (N, K)
-> (..., N). The SCORE mixer applies its in-, x- and out-projections to every loop of every peak
sequence, 2 x N_v x 64 rows per batch (about 131,000) of only K, N = 32-64 columns. For so few columns
one BLAS call over all rows runs below what the machine can do: on the AVX-512 AMD EPYC of the later
``paper_regen`` seeds (freed memory kept, as the command line keeps it) the (131,072 x 32) x (32 x 64)
product took 12.6 ms in one call and 8.8 ms in blocks of 4,096 rows, whose inputs and outputs stay in
cache (10.2 and 6.8 ms on two threads); the other shapes gain little. A whole training step is 1.11-1.12x
faster on two threads; on one thread the difference is within the machine's noise (0.97-1.01x in
``benchmarks/score_inference.py``, which times both in the same run). The row-wise products, the
forward and the input gradient, are therefore computed block by block into one output; every row's
value is the same dot products as in the single call, so the results are identical (tested against
``F.linear``'s autograd, values and gradients, bit for bit). The weight gradient sums over all rows and
stays one call, in the same form as autograd's (``grad^T x``), so it too is unchanged.

Blocks are ``ROW_BLOCK`` rows; the remainder joins the last block, so no block is smaller than
``ROW_BLOCK`` (a BLAS may take another code path for a few rows). Inputs with fewer than
``2 * ROW_BLOCK`` rows, CUDA tensors and inputs that do not need the mixer's layout (non-contiguous)
take ``F.linear`` itself.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["ROW_BLOCK", "row_linear"]

#: rows per block of the blocked products (inputs and outputs of a block stay in L2 at K, N <= 64)
ROW_BLOCK = 4096


def _blocks(n_rows: int) -> list[tuple[int, int]]:
    """[start, stop) row blocks of ROW_BLOCK rows, the remainder joined to the last one."""
    starts = list(range(0, n_rows - ROW_BLOCK + 1, ROW_BLOCK)) or [0]
    stops = starts[1:] + [n_rows]
    return list(zip(starts, stops))


def _blocked_mm(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """a (M, K) @ b (K, N) -> (M, N), one ``torch.mm`` per row block of a into one output."""
    out = a.new_empty(a.shape[0], b.shape[1])
    for i, j in _blocks(a.shape[0]):
        torch.mm(a[i:j], b, out=out[i:j])
    return out


class _RowLinear(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x2d: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        ctx.save_for_backward(x2d, weight)
        return _blocked_mm(x2d, weight.t())

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        x2d, weight = ctx.saved_tensors
        grad = grad.contiguous()
        grad_x = _blocked_mm(grad, weight) if ctx.needs_input_grad[0] else None
        grad_w = grad.t().mm(x2d) if ctx.needs_input_grad[1] else None     # autograd's form for W^T column-major
        return grad_x, grad_w


def row_linear(x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """``F.linear(x, weight)`` without bias, x (..., K), weight (N, K) -> (..., N); blocked over rows on the CPU."""
    n_rows = x.numel() // x.shape[-1] if x.shape[-1] else 0
    if (x.device.type != "cpu" or n_rows < 2 * ROW_BLOCK or not x.is_contiguous()
            or not weight.is_contiguous() or x.dtype != weight.dtype):
        return F.linear(x, weight)
    y = _RowLinear.apply(x.reshape(n_rows, x.shape[-1]), weight)
    return y.view(*x.shape[:-1], weight.shape[0])
