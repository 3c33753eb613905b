"""Selective scan of the SCORE temporal branch (paper eqs. 2-3).

For every sequence ``b`` and inner channel ``i`` the state ``s`` (``d_state`` wide) obeys

    s_t = exp(Delta_t A_i) * s_{t-1} + Delta_t B_t u_t          (s_0 = 0)
    y_t = C_t . s_t + D_i u_t

with ``B_t, C_t`` shared over inner channels. Shapes (all one floating dtype):

    u      (batch, L, d_inner)   content stream after the causal convolution and SiLU
    delta  (batch, L, d_inner)   positive step sizes Delta (already through softplus)
    A      (d_inner, d_state)    negative state rates (A = -exp(A_log))
    B, C   (batch, L, d_state)   input-dependent input/readout vectors
    D      (d_inner,)            skip gains
    ->  y  (batch, L, d_inner)

``selective_scan_ref`` is the plain PyTorch twin (autograd through a Python loop).
``selective_scan`` is the fast path:

* CUDA tensors with ``mamba_ssm`` importable: ``selective_scan_fn`` (its shared B/C
  layout is (batch, d_state, L); converted here).
* otherwise a ``torch.autograd.Function`` whose forward and hand-written reverse-time
  backward are numba kernels. The kernels walk one sequence at a time with the state laid
  out (d_state, d_inner) so that the inner loop runs over contiguous channels (vectorised,
  no horizontal sums); the backward recomputes the forward states of one sequence into a
  small buffer (L x d_state x d_inner, 256 KiB at paper sizes) instead of storing
  (batch, L, d_inner, d_state) tensors between passes. In float32 the kernels use
  ``fast_math``'s vectorisable exponential (Cody-Waite reduction + degree-6 polynomial,
  relative error below 3e-7 for |x| <= 20 and below 5e-7 over its clamp range [-87, 88]);
  float64 uses ``math.exp``. The kernels are compiled with numba's ``numpy`` error model: its
  default ``python`` model checks every float division for zero, which
  keeps loops with a sigmoid from vectorising (about 10x slower), and the exponential
  takes its floor by integer truncation rather than a libm call for the same reason.
* Work is split into fixed chunks of ``CHUNK`` sequences; ``cpu_kernels.run_chunked`` spreads
  contiguous runs of chunks over up to ``torch.get_num_threads()`` Python threads (the
  kernels release the GIL; numba's own threading layer would reset torch's OpenMP thread
  count). dA and dD are summed per chunk, then in chunk order, so results are identical
  for every thread count.

Measured alternatives at 1,024 x 64 x 64 x 16 (float32, one core): the same fused loop
with libm ``expf`` was ~3.5x slower in the forward; precomputing exp(Delta A) as a
vectorised torch tensor costs more than the whole fused forward and needs
(batch, L, d_inner, d_state) buffers; the fused kernel is >100x faster than the reference
twin forward + backward (``benchmarks/scan.py``). The exponential's integer steps must stay
int32 (see ``fast_math.exp_f32``): with one int64 intermediate the exponential alone cost 4.5 cycles
per value instead of 1.6, and this forward took 107 ms instead of 46 ms (AMD EPYC, AVX2).

numba caches each kernel beside the module that defines it and checks only that module's
source, so ``gated_scan``'s kernels, which inline helpers from here (``state_step``,
``_sigmoid``), would keep stale machine code after an edit here; ``gated_scan`` removes their
cache indexes when this file is newer (``cpu_kernels.drop_stale_kernel_cache``), and this
module does the same for its own kernels, which read ``cpu_kernels.CHUNK`` and inline
``fast_math``'s exponential.

Per-sequence helpers (``_forward_seq``, ``_backward_seq``, ``_pad_sequence``) are inlined
into the cached range kernels (``inline="always"``), never compiled as cached functions of
their own: with the backward helper cached separately, the first run after a cache
invalidation gave dDelta and dA bits (up to 2.9e-6 apart on values up to 35) that differed
from every run that loaded the cache or ran with ``NUMBA_DISABLE_CACHING=1``, so a fit's
rounding depended on whether it compiled. Inlined, all three compile paths give the same
bits (tested); timing is unchanged (51.8-55.5 against 53.6-54.0 ms median for 256 x 64 x 64
x 16 forward + backward, one core).

The SCORE mixer calls ``gated_scan.gated_selective_scan``, which fuses the Delta projection
and the output gate into these kernels; ``selective_scan`` serves RadrNet-DS-CI's blocks.

``causal_conv_silu`` (with twin ``causal_conv_silu_ref``) is the block's input stage,
SiLU(causal depthwise Conv1d), as one numba kernel pair; torch's depthwise Conv1d plus SiLU
on CPU was several times slower than the scan itself in the training step.
"""
from __future__ import annotations

import math
from pathlib import Path

import numba as nb
import numpy as np
import torch
import torch.nn.functional as F
from numba import types
from numba.extending import overload

from ..cpu_kernels import CHUNK, as_array, chunk_partials, drop_stale_kernel_cache, run_chunked, sum_partials
from ..fast_math import exp as _exp, exp_f32 as _exp_f32

try:  # optional CUDA kernels (soft import)
    from mamba_ssm.ops.selective_scan_interface import selective_scan_fn as _mamba_scan_fn
except Exception:  # pragma: no cover - depends on the installation
    _mamba_scan_fn = None

__all__ = ["selective_scan", "selective_scan_ref", "causal_conv_silu", "causal_conv_silu_ref", "check_scan_shapes", "has_mamba_cuda"]

# the kernels below read ``cpu_kernels.CHUNK`` as a compile-time constant and inline ``fast_math``'s exponential
drop_stale_kernel_cache(__file__, Path(__file__).parents[1] / "cpu_kernels.py", Path(__file__).parents[1] / "fast_math.py")


def has_mamba_cuda() -> bool:
    """True when the CUDA ``mamba_ssm`` selective-scan kernel is importable."""
    return _mamba_scan_fn is not None


def check_scan_shapes(u, delta, A, B, C, D) -> None:
    """Raise ValueError naming the argument whose shape does not fit ``u``."""
    if u.dim() != 3:
        raise ValueError(f"selective_scan: `u` must be (batch, L, d_inner); got shape {tuple(u.shape)}")
    bsz, length, d_inner = u.shape
    if A.dim() != 2 or A.shape[0] != d_inner:
        raise ValueError(f"selective_scan: `A` must be ({d_inner}, d_state); got {tuple(A.shape)}")
    d_state = A.shape[1]
    expected = {"delta": (delta, (bsz, length, d_inner)), "B": (B, (bsz, length, d_state)),
                "C": (C, (bsz, length, d_state)), "D": (D, (d_inner,))}
    for name, (t, shape) in expected.items():
        if tuple(t.shape) != shape:
            raise ValueError(f"selective_scan: `{name}` must have shape {shape}; got {tuple(t.shape)}")


# ----------------------------------------------------------------------------------------
# Reference twin
# ----------------------------------------------------------------------------------------
def selective_scan_ref(u: torch.Tensor, delta: torch.Tensor, A: torch.Tensor, B: torch.Tensor,
                       C: torch.Tensor, D: torch.Tensor) -> torch.Tensor:
    """Plain PyTorch loop over time; (batch, L, d_inner). Differentiable by autograd."""
    check_scan_shapes(u, delta, A, B, C, D)
    bsz, length, d_inner = u.shape
    d_state = A.shape[1]
    decay = torch.exp(delta.unsqueeze(-1) * A)                        # (b, L, i, n)
    drive = (delta * u).unsqueeze(-1) * B.unsqueeze(2)                # (b, L, i, n)
    s = u.new_zeros(bsz, d_inner, d_state)
    ys = []
    for t in range(length):
        s = decay[:, t] * s + drive[:, t]
        ys.append(torch.einsum("bin,bn->bi", s, C[:, t]))
    return torch.stack(ys, dim=1) + u * D


# ----------------------------------------------------------------------------------------
# numba kernels
# ----------------------------------------------------------------------------------------
@nb.njit(inline="always", fastmath=True, error_model="numpy")
def state_step(s, AT, B, C, b, t, dt, dtu, yt):
    """One loop of eqs. (2)-(3) for sequence b: s (n, i) <- exp(dt A) s + dtu B_t, then yt (i,) += C_t . s.

    dt (i,) is Delta_t and dtu (i,) Delta_t u_t; yt arrives holding D u_t.
    """
    for n in range(AT.shape[0]):
        bn = B[b, t, n]
        cn = C[b, t, n]
        sn = s[n]
        an = AT[n]
        for i in range(AT.shape[1]):
            v = _exp(dt[i] * an[i]) * sn[i] + dtu[i] * bn
            sn[i] = v
            yt[i] += cn * v


@nb.njit(inline="always", fastmath=True, error_model="numpy")
def _forward_seq(u, delta, AT, B, C, D, y, b, s, dtu):
    """Forward of sequence b; s (n, i) and dtu (i,) are scratch."""
    length, d_inner = u.shape[1], u.shape[2]
    s[:, :] = 0
    for t in range(length):
        ut = u[b, t]
        dt = delta[b, t]
        yt = y[b, t]
        for i in range(d_inner):
            yt[i] = D[i] * ut[i]
            dtu[i] = dt[i] * ut[i]
        state_step(s, AT, B, C, b, t, dt, dtu, yt)


@nb.njit(fastmath=True, error_model="numpy", cache=True, nogil=True)
def _forward_range(u, delta, AT, B, C, D, y, b0, b1):
    """Sequences [b0, b1): u, delta, y (b, L, i); AT (n, i); B, C (b, L, n); D (i,)."""
    s = np.empty((AT.shape[0], AT.shape[1]), u.dtype)
    dtu = np.empty(AT.shape[1], u.dtype)
    for b in range(b0, b1):
        _forward_seq(u, delta, AT, B, C, D, y, b, s, dtu)


@nb.njit(inline="always", fastmath=True, error_model="numpy")
def _backward_seq(u, delta, AT, B, C, D, gy, du, ddelta, dAT_acc, dB, dC, dD_acc, b, S, E, h, dtu, ddt, dut):
    """Reverse-time backward of sequence b; adds its dA (n, i) and dD (i,) into the accumulators.

    With h_t = dL/ds_t = C_t gy_t + exp(Delta_{t+1} A) h_{t+1}:
    dC_t = sum_i gy_t s_t, dB_t = sum_i h_t Delta_t u_t, du_t = D gy_t + sum_n h_t Delta_t B_t,
    dDelta_t = sum_n h_t (s_{t-1} exp(Delta_t A) A + B_t u_t), dA = sum_{b,t} h_t s_{t-1} exp(Delta_t A) Delta_t.
    S (L + 1, n, i) holds S[t + 1] = s_t (S[0] = 0), E (L, n, i) the decays exp(Delta_t A).
    """
    length, d_inner = u.shape[1], u.shape[2]
    d_state = AT.shape[0]
    zero = u[0, 0, 0] * 0
    S[0, :, :] = 0
    for t in range(length):                      # recompute the forward states
        for i in range(d_inner):
            dtu[i] = delta[b, t, i] * u[b, t, i]
        for n in range(d_state):
            bn = B[b, t, n]
            for i in range(d_inner):
                e = _exp(delta[b, t, i] * AT[n, i])
                E[t, n, i] = e
                S[t + 1, n, i] = e * S[t, n, i] + dtu[i] * bn
    h[:, :] = 0
    for t in range(length - 1, -1, -1):
        for i in range(d_inner):
            dD_acc[i] += gy[b, t, i] * u[b, t, i]
            dut[i] = gy[b, t, i] * D[i]
            ddt[i] = 0
            dtu[i] = delta[b, t, i] * u[b, t, i]
        for n in range(d_state):
            bn = B[b, t, n]
            cn = C[b, t, n]
            acc_c = zero
            for i in range(d_inner):
                acc_c += gy[b, t, i] * S[t + 1, n, i]
            acc_b = zero
            for i in range(d_inner):
                hv = h[n, i] + gy[b, t, i] * cn
                acc_b += hv * dtu[i]
                h[n, i] = hv
            dC[b, t, n] = acc_c
            dB[b, t, n] = acc_b
            for i in range(d_inner):
                hv = h[n, i]
                da = hv * S[t, n, i] * E[t, n, i]          # dL/d(Delta_t A_i,n)
                ddt[i] += da * AT[n, i] + hv * bn * u[b, t, i]
                dAT_acc[n, i] += da * delta[b, t, i]
                dut[i] += hv * delta[b, t, i] * bn
                h[n, i] = hv * E[t, n, i]                  # carry to t - 1
        for i in range(d_inner):
            du[b, t, i] = dut[i]
            ddelta[b, t, i] = ddt[i]


@nb.njit(fastmath=True, error_model="numpy", cache=True, nogil=True)
def _backward_range(u, delta, AT, B, C, D, gy, du, ddelta, dB, dC, dAT_c, dD_c, b0, b1):
    """Sequences [b0, b1): writes du, ddelta, dB, dC; dA and dD partial sums go to chunk b // CHUNK."""
    length, d_inner = u.shape[1], u.shape[2]
    d_state = AT.shape[0]
    S = np.empty((length + 1, d_state, d_inner), u.dtype)
    E = np.empty((length, d_state, d_inner), u.dtype)
    h = np.empty((d_state, d_inner), u.dtype)
    dtu = np.empty(d_inner, u.dtype)
    ddt = np.empty(d_inner, u.dtype)
    dut = np.empty(d_inner, u.dtype)
    for b in range(b0, b1):
        c = b // CHUNK
        _backward_seq(u, delta, AT, B, C, D, gy, du, ddelta, dAT_c[c], dB, dC, dD_c[c], b, S, E, h, dtu, ddt, dut)


def _scan_arrays(u, delta, A, B, C, D) -> list[np.ndarray]:
    """The kernels' inputs: contiguous arrays, A transposed to (n, i)."""
    return [as_array(t) for t in (u, delta, A.t(), B, C, D)]


class _SelectiveScanCPU(torch.autograd.Function):
    @staticmethod
    def forward(ctx, u, delta, A, B, C, D):
        arrays = _scan_arrays(u, delta, A, B, C, D)
        y = np.empty_like(arrays[0])
        run_chunked(_forward_range, u.shape[0], (*arrays, y))
        ctx.save_for_backward(u, delta, A, B, C, D)
        return torch.from_numpy(y).to(u.device)

    @staticmethod
    def backward(ctx, gy):
        u = ctx.saved_tensors[0]
        arrays = _scan_arrays(*ctx.saved_tensors)
        un, dn, ATn, Bn, Cn, Dn = arrays
        grads = (np.empty_like(un), np.empty_like(dn), np.empty_like(Bn), np.empty_like(Cn))
        dAT_c, dD_c = chunk_partials(len(un), ATn.shape, un.dtype), chunk_partials(len(un), Dn.shape, un.dtype)
        run_chunked(_backward_range, len(un), (*arrays, as_array(gy.to(u.dtype)), *grads, dAT_c, dD_c))
        du, ddelta, dB, dC = (torch.from_numpy(g) for g in grads)
        return (du, ddelta, sum_partials(dAT_c, u.dtype).t().contiguous(), dB, dC, sum_partials(dD_c, u.dtype))


def channels_first(t: torch.Tensor) -> torch.Tensor:
    """(batch, L, dim) -> contiguous (batch, dim, L), mamba_ssm's layout."""
    return t.transpose(1, 2).contiguous()


def _mamba_cuda(u, delta, A, B, C, D):
    """Call mamba_ssm's CUDA kernel; its layout is channels-first (batch, dim, L)."""
    y = _mamba_scan_fn(channels_first(u), channels_first(delta), A.contiguous(), channels_first(B),
                       channels_first(C), D.contiguous(), z=None, delta_bias=None, delta_softplus=False)
    return y.transpose(1, 2)


def dispatch(name: str, tensors: tuple, cpu, cuda, ref) -> torch.Tensor:
    """Route one scan call over ``tensors`` (u first), which must share one dtype.

    CUDA: ``cuda`` (mamba_ssm's kernel; None where it does not import) or else ``ref``;
    CPU float32/float64: ``cpu`` (the numba kernels); any other dtype: ``ref``.
    """
    dtypes = {t.dtype for t in tensors}
    if len(dtypes) != 1:
        raise ValueError(f"{name}: all inputs must share one dtype; got {sorted(map(str, dtypes))}")
    u = tensors[0]
    if u.is_cuda:
        return (cuda or ref)(*tensors)
    if u.dtype not in (torch.float32, torch.float64):
        return ref(*tensors)
    return cpu(*tensors)


def selective_scan(u: torch.Tensor, delta: torch.Tensor, A: torch.Tensor, B: torch.Tensor,
                   C: torch.Tensor, D: torch.Tensor) -> torch.Tensor:
    """Fast selective scan; same contract and result as :func:`selective_scan_ref`."""
    check_scan_shapes(u, delta, A, B, C, D)
    return dispatch("selective_scan", (u, delta, A, B, C, D), _SelectiveScanCPU.apply,
                    _mamba_cuda if _mamba_scan_fn is not None else None, selective_scan_ref)


# ----------------------------------------------------------------------------------------
# Causal depthwise convolution + SiLU (the scan's input stage)
# ----------------------------------------------------------------------------------------
def _sigmoid(x):
    """Logistic function in the argument's own float type (no float64 promotion in float32 kernels)."""
    return 1.0 / (1.0 + math.exp(-x))


@overload(_sigmoid, inline="always")
def _sigmoid_overload(x):
    if isinstance(x, types.Float) and x.bitwidth == 32:
        return lambda x: np.float32(1.0) / (np.float32(1.0) + _exp_f32(-x))
    return lambda x: 1.0 / (1.0 + math.exp(-x))


@nb.njit(inline="always", fastmath=True, error_model="numpy")
def _pad_sequence(x, b, xp):
    """xp (L + K - 1, i) = sequence b of x with K - 1 leading zero loops (the causal padding)."""
    pad = xp.shape[0] - x.shape[1]
    xp[:pad, :] = 0
    xp[pad:, :] = x[b]


@nb.njit(fastmath=True, error_model="numpy", cache=True, nogil=True)
def _conv_silu_forward_range(x, wT, bias, y, b0, b1):
    """Sequences [b0, b1): x, y (b, L, i); wT (K, i); y = SiLU(causal depthwise conv(x))."""
    length, d = x.shape[1], x.shape[2]
    k_width = wT.shape[0]
    xp = np.empty((length + k_width - 1, d), x.dtype)
    for b in range(b0, b1):
        _pad_sequence(x, b, xp)
        for t in range(length):
            yt = y[b, t]
            for i in range(d):
                yt[i] = bias[i]
            for k in range(k_width):
                xk = xp[t + k]
                wk = wT[k]
                for i in range(d):
                    yt[i] += wk[i] * xk[i]
            for i in range(d):
                yt[i] = yt[i] * _sigmoid(yt[i])


@nb.njit(fastmath=True, error_model="numpy", cache=True, nogil=True)
def _conv_silu_backward_range(x, wT, bias, gy, dx, dw_c, db_c, b0, b1):
    """Sequences [b0, b1): writes dx (b, L, i); dwT (K, i) and dbias (i,) partials go to chunk b // CHUNK."""
    length, d = x.shape[1], x.shape[2]
    k_width = wT.shape[0]
    pad = k_width - 1
    xp = np.empty((length + pad, d), x.dtype)
    dxp = np.empty((length + pad, d), x.dtype)
    pre = np.empty(d, x.dtype)
    g = np.empty(d, x.dtype)
    one = bias[0] * 0 + 1                                    # 1 in the kernel's float type
    for b in range(b0, b1):
        dw, db = dw_c[b // CHUNK], db_c[b // CHUNK]
        _pad_sequence(x, b, xp)
        dxp[:, :] = 0
        for t in range(length):
            for i in range(d):
                pre[i] = bias[i]
            for k in range(k_width):
                for i in range(d):
                    pre[i] += wT[k, i] * xp[t + k, i]
            for i in range(d):
                sg = _sigmoid(pre[i])
                gi = gy[b, t, i] * sg * (one + pre[i] * (one - sg))   # dL/d(pre)
                g[i] = gi
                db[i] += gi
            for k in range(k_width):
                for i in range(d):
                    dxp[t + k, i] += wT[k, i] * g[i]
                    dw[k, i] += g[i] * xp[t + k, i]
        dx[b] = dxp[pad:]


def causal_conv_silu_ref(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """SiLU(causal depthwise Conv1d) in plain PyTorch: x (b, L, i), weight (i, 1, K), bias (i,) -> (b, L, i)."""
    length = x.shape[1]
    pre = F.conv1d(x.transpose(1, 2), weight, bias, padding=weight.shape[-1] - 1, groups=x.shape[2])
    return F.silu(pre[..., :length].transpose(1, 2))


class _CausalConvSiLUCPU(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, weight, bias):
        xn, wn, bn = as_array(x), as_array(weight[:, 0, :].t()), as_array(bias)
        y = np.empty_like(xn)
        run_chunked(_conv_silu_forward_range, len(xn), (xn, wn, bn, y))
        ctx.save_for_backward(x, weight, bias)
        return torch.from_numpy(y)

    @staticmethod
    def backward(ctx, gy):
        x, weight, bias = ctx.saved_tensors
        xn, wn, bn = as_array(x), as_array(weight[:, 0, :].t()), as_array(bias)
        dx = np.empty_like(xn)
        dw_c, db_c = chunk_partials(len(xn), wn.shape, xn.dtype), chunk_partials(len(xn), bn.shape, xn.dtype)
        run_chunked(_conv_silu_backward_range, len(xn), (xn, wn, bn, as_array(gy.to(x.dtype)), dx, dw_c, db_c))
        return torch.from_numpy(dx), sum_partials(dw_c, x.dtype).t()[:, None, :].contiguous(), sum_partials(db_c, x.dtype)


def causal_conv_silu(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """Fast SiLU(causal depthwise Conv1d): same contract and result as :func:`causal_conv_silu_ref`."""
    if x.dim() != 3 or tuple(weight.shape[:2]) != (x.shape[2], 1) or tuple(bias.shape) != (x.shape[2],):
        raise ValueError(f"causal_conv_silu: need x (b, L, i), weight (i, 1, K), bias (i,); got "
                         f"{tuple(x.shape)}, {tuple(weight.shape)}, {tuple(bias.shape)}")
    if x.is_cuda or x.dtype not in (torch.float32, torch.float64) or len({x.dtype, weight.dtype, bias.dtype}) != 1:
        return causal_conv_silu_ref(x, weight, bias)
    return _CausalConvSiLUCPU.apply(x, weight, bias)
