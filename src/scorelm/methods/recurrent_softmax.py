"""DDDG's recurrent Gumbel-softmax mask as one fused CPU kernel pair.

    p_{-1} = logits;   p_i = softmax((p_{i-1} + G_i) / tau)  (over K);   z = max(0, p_0, ..., p_{k-1})

logits (B, K), noise G (k, B, K) (Gumbel(0, 1) draws), tau > 0 -> z (B, K), the elementwise running
maximum. ``recurrent_gumbel_max_ref`` is the twin: the same k steps as PyTorch ops (``torch.softmax``,
``torch.maximum``) with autograd, as DDDG's masker was written.

Why: DDDG's masker (upstream k = 256 samples, B = 80 rows of K = 384 features at the paper's batch)
runs twice per update, once with gradients, as 256 steps of four small tensor operations each
and twice that many in the backward: about a quarter of a paper-recipe DDDG update on one core,
almost all of it per-operation overhead. Here each row runs its k steps in one loop over K values
(the exponential is ``fast_math``'s vectorised one), keeping the k soft samples (k x B x K values,
31 MB at the paper's sizes), and the backward walks the steps in reverse
with PyTorch's rules: the softmax's p (g - <g, p>), and ``torch.maximum``'s split of the gradient
(all of it to the larger argument, half to each where they are equal, which happens often here:
at temperature 0.1 the samples saturate to exact zeros and ones). Rows are split over threads in
chunks (``cpu_kernels.run_chunked``); no sum crosses rows, so results do not depend on the thread
count. Measured in ``benchmarks/recurrent_softmax.py`` (one AMD EPYC core, paper sizes): forward +
backward 39.8 ms against the twin's 98.5 (2.5x); without gradients the twin is as fast (19 against
22 ms) and keeps nothing, so it runs there; a paper-recipe DDDG epoch 1.09x faster.

The same values as the twin to rounding (the exponential's, and the softmax's sum order), tested
in float64 and float32 with gradients, ties included; CPU float32/float64 only, otherwise the twin.
The fused backward is once-differentiable.
"""
from __future__ import annotations

from pathlib import Path

import numba as nb
import numpy as np
import torch

from .cpu_kernels import as_array, cpu_float, drop_stale_kernel_cache, run_chunked
from .fast_math import exp as _exp

__all__ = ["recurrent_gumbel_max", "recurrent_gumbel_max_ref"]

# sums and maxima may be reassociated (vectorised); NaN and infinity are not assumed away
_FLAGS = {"reassoc", "contract", "arcp", "nsz"}

# the kernels inline fast_math.py's exponential (see cpu_kernels.drop_stale_kernel_cache)
drop_stale_kernel_cache(__file__, Path(__file__).with_name("fast_math.py"))


def recurrent_gumbel_max_ref(logits: torch.Tensor, noise: torch.Tensor, tau: float) -> torch.Tensor:
    """Twin: logits (B, K), noise (k, B, K) -> (B, K), k recurrent softmax samples, running maximum."""
    z = torch.zeros_like(logits)
    for i in range(noise.shape[0]):
        logits = torch.softmax((logits + noise[i]) / tau, dim=1)
        z = torch.maximum(z, logits)
    return z


# ----------------------------------------------------------------------------------------
# Kernels over rows [b0, b1)
# ----------------------------------------------------------------------------------------
@nb.njit(fastmath=_FLAGS, cache=True, nogil=True)
def _forward_range(logits, noise, inv_tau, z, samples, b0, b1):
    """z (B, K) <- running maximum of the k samples of each row; samples (k, B, K) <- the samples."""
    k, _, n = noise.shape
    prev = np.empty(n, logits.dtype)
    cur = np.empty(n, logits.dtype)
    for b in range(b0, b1):
        zr = z[b]
        for j in range(n):
            prev[j] = logits[b, j]
            zr[j] = 0
        for i in range(k):
            # cur = softmax((prev + G_i) / tau), max-shifted as torch.softmax (written out here: through
            # an inlined helper the loops ran 2x slower)
            g = noise[i, b]
            m = (prev[0] + g[0]) * inv_tau
            for j in range(n):
                s = (prev[j] + g[j]) * inv_tau
                cur[j] = s
                m = max(m, s)
            total = cur[0] * 0
            for j in range(n):
                e = _exp(cur[j] - m)
                cur[j] = e
                total += e
            scale = (total * 0 + 1) / total          # in the row's dtype
            for j in range(n):
                cur[j] = cur[j] * scale
                zr[j] = max(zr[j], cur[j])
            out = samples[i, b]
            for j in range(n):
                out[j] = cur[j]
            prev, cur = cur, prev


@nb.njit(fastmath=_FLAGS, cache=True, nogil=True)
def _backward_range(samples, gz, inv_tau, glogits, b0, b1):
    """glogits (B, K) from gz (B, K): the k steps in reverse (softmax and maximum backward, PyTorch's rules)."""
    k, _, n = samples.shape
    running = np.empty((k, n), samples.dtype)          # running[i] = max(0, p_0, ..., p_i) of the row
    gcarry = np.empty(n, samples.dtype)                # gradient of the running maximum
    gnext = np.empty(n, samples.dtype)                 # gradient reaching p_i through step i + 1
    gtot = np.empty(n, samples.dtype)
    half = samples[0, 0, 0] * 0 + 0.5
    for b in range(b0, b1):
        for j in range(n):
            running[0, j] = max(samples[0, b, j] * 0, samples[0, b, j])
        for i in range(1, k):
            for j in range(n):
                running[i, j] = max(running[i - 1, j], samples[i, b, j])
        gcarry[:] = gz[b]
        gnext[:] = 0
        for i in range(k - 1, -1, -1):
            p = samples[i, b]
            dot = gnext[0] * 0
            for j in range(n):
                prev = running[i - 1, j] if i > 0 else p[j] * 0
                g = gcarry[j]
                if p[j] > prev:                        # torch.maximum(prev, p): all to the larger one,
                    gp = g
                    gcarry[j] = g * 0
                elif p[j] < prev:
                    gp = g * 0
                else:                                  # half to each where they are equal
                    gp = g * half
                    gcarry[j] = g * half
                t = gp + gnext[j]
                gtot[j] = t
                dot += t * p[j]
            for j in range(n):
                gnext[j] = p[j] * (gtot[j] - dot) * inv_tau
        glogits[b] = gnext


class _RecurrentMaxCPU(torch.autograd.Function):
    @staticmethod
    def forward(ctx, logits, noise, tau: float):
        ln, gn = as_array(logits), as_array(noise.to(logits.dtype))
        z = np.empty_like(ln)
        samples = np.empty(gn.shape, ln.dtype)
        run_chunked(_forward_range, len(ln), (ln, gn, ln.dtype.type(1.0 / tau), z, samples))
        ctx.samples, ctx.tau = samples, tau
        return torch.from_numpy(z)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gz):
        gzn = as_array(gz.to(torch.from_numpy(ctx.samples).dtype))
        glogits = np.empty_like(gzn)
        run_chunked(_backward_range, len(gzn), (ctx.samples, gzn, gzn.dtype.type(1.0 / ctx.tau), glogits))
        return torch.from_numpy(glogits), None, None


def recurrent_gumbel_max(logits: torch.Tensor, noise: torch.Tensor, tau: float) -> torch.Tensor:
    """logits (B, K), noise (k, B, K) -> (B, K): k recurrent softmax samples at temperature tau, running maximum.

    Fused on CPU for float32/float64 where the logits need a gradient (the noise carries none); otherwise
    the twin, which without gradients is as fast (19 against 22 ms at the paper's sizes) and keeps no samples.
    """
    if logits.dim() != 2 or noise.dim() != 3 or tuple(noise.shape[1:]) != tuple(logits.shape) or noise.shape[0] < 1:
        raise ValueError(f"recurrent_gumbel_max: need logits (B, K) and noise (k >= 1, B, K); "
                         f"got {tuple(logits.shape)} and {tuple(noise.shape)}")
    if not tau > 0:
        raise ValueError(f"recurrent_gumbel_max: tau must be > 0; got {tau}")
    if not (cpu_float(logits, noise) and torch.is_grad_enabled() and logits.requires_grad) or noise.requires_grad:
        return recurrent_gumbel_max_ref(logits, noise, tau)
    return _RecurrentMaxCPU.apply(logits, noise, float(tau))
