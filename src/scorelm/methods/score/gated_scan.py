"""The SCORE mixer's scan stage as one fused operation: Delta projection, selective scan, gate.

    Delta = softplus(dt_low W^T + b)                  (batch, L, d_inner)
    y     = selective_scan(u, Delta, A, B, C, D)       (paper eqs. 2-3; see ``scan.py``)
    out   = y * SiLU(z)                                (batch, L, d_inner)

Shapes (one floating dtype): u, z (batch, L, d_inner); dt_low (batch, L, dt_rank);
W (d_inner, dt_rank); b (d_inner,); A (d_inner, d_state); B, C (batch, L, d_state);
D (d_inner,).

``gated_selective_scan_ref`` is the plain PyTorch twin (``F.linear``, ``F.softplus``,
``selective_scan_ref``, ``F.silu``; autograd). ``gated_selective_scan`` is the fast path:

* CUDA with ``mamba_ssm``: ``selective_scan_fn`` with its own ``z`` gate, ``delta_bias``
  and ``delta_softplus`` options (Mamba's own fusion), the rank-2 projection as a matmul.
* CPU float32/float64: numba kernels that compute Delta, the scan and the gate per
  sequence without materialising Delta, SiLU(z) or the ungated y, and a hand-written
  reverse-time backward that recomputes them (so the step needs none of the
  (batch, L, d_inner) intermediates of the unfused graph, nor the badly shaped
  (131072 x 2) projection matmuls). In float32, softplus uses the polynomial exponential
  of ``scan.py`` and log1p(e) = 2 atanh(e / (2 + e)) by its odd series (e in (0, 1], so
  the argument is at most 1/3; relative error below 1e-7).
* Work is split into fixed chunks of ``CHUNK`` sequences; chunks run on up to
  ``torch.get_num_threads()`` threads (the kernels release the GIL), every chunk keeps its
  own partial sums of the parameter gradients, and the partials are added in chunk order,
  so results do not depend on the thread count.

Measured on one AMD EPYC core (AVX2, float32, 1,024 x 64 x 64 x 16, ``benchmarks/scan.py``): forward
58-66 ms; backward 152 ms, 191 ms before the per-loop gate and parameter-gradient work moved out
of the reverse-time loop into passes of their own (per state update: recompute 0.85 ns, reverse
loop 0.7 ns, the per-loop work 1.3 ns before and 0.3 ns after). A SCORE pretraining step (64
frames, 992 valid peaks, both paths, one thread) took 0.64-0.70 s there against 0.76-0.83 s
before (interleaved runs), and 1.3 s before the exponential's integer steps were kept int32
(``scan._exp_f32``). The move changed the gradients' rounding (relative 1e-7 to 3e-7), not their
formulas. Measured alternatives for the backward, on an earlier machine
(recompute ~26 ms and reverse-time loop ~60 ms at these sizes): splitting that loop into two
or three passes with fewer arrays each (fewer runtime alias checks) changed nothing beyond noise;
recomputing exp(Delta A) instead of storing it was ~25 % slower (with today's exponential,
twice as slow on the EPYC core); a state layout (d_inner, d_state) with d_state a compile-time
constant (one vector per channel, horizontal sums over states) was ~3x slower. On the EPYC core:
taking dC's sum inside the recompute, and storing s_{t-1} E_t in place of S, made the backward
~25 % slower (the reduction stops the exponential's loop from vectorising).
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
from .scan import (_exp, _exp_f32, _mamba_scan_fn, _sigmoid, channels_first, check_scan_shapes, dispatch, selective_scan_ref,
                   state_step)

__all__ = ["gated_selective_scan", "gated_selective_scan_ref"]


# these kernels inline helpers of scan.py and read cpu_kernels.CHUNK (see cpu_kernels.drop_stale_kernel_cache)
drop_stale_kernel_cache(__file__, Path(__file__).with_name("scan.py"), Path(__file__).parents[1] / "cpu_kernels.py",
                        Path(__file__).parents[1] / "fast_math.py")


def _check_gate_shapes(u, dt_low, dt_weight, dt_bias, A, B, C, D, z) -> None:
    """Raise ValueError naming the argument whose shape does not fit ``u``."""
    if u.dim() != 3:
        raise ValueError(f"gated_selective_scan: `u` must be (batch, L, d_inner); got shape {tuple(u.shape)}")
    bsz, length, d_inner = u.shape
    if dt_weight.dim() != 2 or dt_weight.shape[0] != d_inner:
        raise ValueError(f"gated_selective_scan: `dt_weight` must be ({d_inner}, dt_rank); got {tuple(dt_weight.shape)}")
    expected = {"dt_low": (dt_low, (bsz, length, dt_weight.shape[1])), "dt_bias": (dt_bias, (d_inner,)),
                "z": (z, (bsz, length, d_inner))}
    for name, (t, shape) in expected.items():
        if tuple(t.shape) != shape:
            raise ValueError(f"gated_selective_scan: `{name}` must have shape {shape}; got {tuple(t.shape)}")
    check_scan_shapes(u, u, A, B, C, D)          # A, B, C, D against u (Delta is derived here, not passed)


def gated_selective_scan_ref(u, dt_low, dt_weight, dt_bias, A, B, C, D, z) -> torch.Tensor:
    """Plain PyTorch twin: selective_scan_ref(u, softplus(dt_low W^T + b), A, B, C, D) * SiLU(z)."""
    _check_gate_shapes(u, dt_low, dt_weight, dt_bias, A, B, C, D, z)
    delta = F.softplus(F.linear(dt_low, dt_weight, dt_bias))
    return selective_scan_ref(u, delta, A, B, C, D) * F.silu(z)


# ----------------------------------------------------------------------------------------
# Scalar helpers (float32: vectorisable polynomials; float64: libm)
# ----------------------------------------------------------------------------------------
@nb.njit(inline="always", fastmath=True, error_model="numpy")
def _log1p_unit_f32(e):
    """log(1 + e) for e in [0, 1]: 2 atanh(s), s = e / (2 + e) <= 1/3, odd series to s^13."""
    s = e / (np.float32(2.0) + e)
    s2 = s * s
    p = np.float32(1.0 / 13.0)
    p = p * s2 + np.float32(1.0 / 11.0)
    p = p * s2 + np.float32(1.0 / 9.0)
    p = p * s2 + np.float32(1.0 / 7.0)
    p = p * s2 + np.float32(1.0 / 5.0)
    p = p * s2 + np.float32(1.0 / 3.0)
    p = p * s2 + np.float32(1.0)
    return np.float32(2.0) * s * p


def _softplus(x):
    """softplus(x) = max(x, 0) + log1p(exp(-|x|))."""
    return max(x, 0.0) + math.log1p(math.exp(-abs(x)))


@overload(_softplus, inline="always")
def _softplus_overload(x):
    if isinstance(x, types.Float) and x.bitwidth == 32:
        return lambda x: max(x, np.float32(0.0)) + _log1p_unit_f32(_exp_f32(-abs(x)))
    return lambda x: max(x, 0.0) + math.log1p(math.exp(-abs(x)))


# ----------------------------------------------------------------------------------------
# Kernels over a range of sequences [b0, b1)
# ----------------------------------------------------------------------------------------
@nb.njit(inline="always", fastmath=True, error_model="numpy")
def _delta_row(dt_low, WT, bias, b, t, dt):
    """dt (i,) <- b + W dt_low[b, t] (pre-activation of Delta)."""
    d_inner = dt.shape[0]
    for i in range(d_inner):
        dt[i] = bias[i]
    for r in range(WT.shape[0]):
        w = dt_low[b, t, r]
        wr = WT[r]
        for i in range(d_inner):
            dt[i] += wr[i] * w


@nb.njit(fastmath=True, error_model="numpy", cache=True, nogil=True)
def _forward_range(u, dt_low, WT, bias, AT, B, C, D, z, out, b0, b1):
    """out[b0:b1] (b, L, i) = scan(u, softplus(W dt_low + b)) * SiLU(z)."""
    length, d_inner = u.shape[1], u.shape[2]
    s = np.empty((AT.shape[0], d_inner), u.dtype)
    dt = np.empty(d_inner, u.dtype)
    dtu = np.empty(d_inner, u.dtype)
    yt = np.empty(d_inner, u.dtype)
    for b in range(b0, b1):
        s[:, :] = 0
        for t in range(length):
            _delta_row(dt_low, WT, bias, b, t, dt)
            for i in range(d_inner):
                dt[i] = _softplus(dt[i])
                dtu[i] = dt[i] * u[b, t, i]
                yt[i] = D[i] * u[b, t, i]
            state_step(s, AT, B, C, b, t, dt, dtu, yt)
            for i in range(d_inner):
                zi = z[b, t, i]
                out[b, t, i] = yt[i] * zi * _sigmoid(zi)


@nb.njit(fastmath=True, error_model="numpy", cache=True, nogil=True)
def _backward_range(u, dt_low, WT, bias, AT, B, C, D, z, gy, du, ddt_low, dB, dC, dz,
                    dAT_c, dD_c, dWT_c, db_c, b0, b1):
    """Gradients of sequences [b0, b1); parameter partial sums go to chunk b // CHUNK.

    Per sequence, four passes:

    1. recompute the forward into S (L + 1, n, i) (S[t + 1] = s_t), the decays E (L, n, i),
       Delta, softplus'(pre) = sigmoid(pre), Delta u and the ungated y (L, i);
    2. the gate over all loops: g_t = gy_t SiLU(z_t) (the scan's output gradient) and
       dz = gy y sigmoid(z) (1 + z (1 - sigmoid(z)));
    3. the reverse-time state loop, h_t = C_t g_t + E_{t+1} h_{t+1}: dC_t = sum_i g_t s_t,
       dB_t = sum_i h_t Delta_t u_t, dA += h_t s_{t-1} E_t Delta_t, and per loop
       HB_t = sum_n h_t B_t and DDA_t = sum_n h_t s_{t-1} E_t A (L, i);
    4. per loop, in reverse time (the order of the parameter sums): du_t = D g_t + Delta_t HB_t,
       dpre = (DDA_t + u_t HB_t) sigmoid(pre), dD += g_t u_t, db += dpre, d dt_low = W^T dpre,
       dW += dpre dt_low^T.

    Passes 2 and 4 run over few arrays at a time, so their loops vectorise; folded into the
    reverse loop (an earlier version), the per-loop work touched about a dozen arrays, ran
    scalar and took 45 % of the backward.
    """
    length, d_inner = u.shape[1], u.shape[2]
    d_state = AT.shape[0]
    rank = WT.shape[0]
    one = u[0, 0, 0] * 0 + 1
    zero = one * 0
    S = np.empty((length + 1, d_state, d_inner), u.dtype)
    E = np.empty((length, d_state, d_inner), u.dtype)
    DT = np.empty((length, d_inner), u.dtype)
    SG = np.empty((length, d_inner), u.dtype)
    DTU = np.empty((length, d_inner), u.dtype)
    Y = np.empty((length, d_inner), u.dtype)
    G = np.empty((length, d_inner), u.dtype)
    HB = np.empty((length, d_inner), u.dtype)
    DDA = np.empty((length, d_inner), u.dtype)
    h = np.empty((d_state, d_inner), u.dtype)
    pre = np.empty(d_inner, u.dtype)
    for b in range(b0, b1):
        c = b // CHUNK
        ub, zb, gyb, dzb, dub = u[b], z[b], gy[b], dz[b], du[b]
        S[0, :, :] = 0
        for t in range(length):                  # 1. recompute the forward
            ut, dtr, sgr, yr, dtur = ub[t], DT[t], SG[t], Y[t], DTU[t]
            _delta_row(dt_low, WT, bias, b, t, pre)
            for i in range(d_inner):
                dtr[i] = _softplus(pre[i])
                sgr[i] = _sigmoid(pre[i])
                dtur[i] = dtr[i] * ut[i]
                yr[i] = D[i] * ut[i]
            St1, St, Et = S[t + 1], S[t], E[t]
            for n in range(d_state):
                bn = B[b, t, n]
                cn = C[b, t, n]
                s1, s0, en, an = St1[n], St[n], Et[n], AT[n]
                for i in range(d_inner):
                    e = _exp(dtr[i] * an[i])
                    en[i] = e
                    v = e * s0[i] + dtur[i] * bn
                    s1[i] = v
                    yr[i] += cn * v
        for t in range(length):                  # 2. the gate
            zt, gyt, yr, gt, dzt = zb[t], gyb[t], Y[t], G[t], dzb[t]
            for i in range(d_inner):
                zi = zt[i]
                sz = _sigmoid(zi)
                gi = gyt[i]
                gt[i] = gi * zi * sz
                dzt[i] = gi * yr[i] * sz * (one + zi * (one - sz))
        h[:, :] = 0
        dA = dAT_c[c]
        for t in range(length - 1, -1, -1):     # 3. the reverse-time state loop
            St1, St, Et = S[t + 1], S[t], E[t]
            gt, dtur, dtr, hb, dda = G[t], DTU[t], DT[t], HB[t], DDA[t]
            hb[:] = 0
            dda[:] = 0
            for n in range(d_state):
                bn = B[b, t, n]
                cn = C[b, t, n]
                s1, s0, en, hn, an, dan = St1[n], St[n], Et[n], h[n], AT[n], dA[n]
                acc_c = zero
                acc_b = zero
                for i in range(d_inner):
                    hv = hn[i] + gt[i] * cn                    # h_t = C_t g_t + E_{t+1} h_{t+1}
                    acc_c += gt[i] * s1[i]
                    acc_b += hv * dtur[i]
                    da = hv * s0[i] * en[i]                    # dL/d(Delta_t A_i,n)
                    dda[i] += da * an[i]
                    hb[i] += hv * bn
                    dan[i] += da * dtr[i]
                    hn[i] = hv * en[i]                         # carry to t - 1
                dC[b, t, n] = acc_c
                dB[b, t, n] = acc_b
        dDc = dD_c[c]
        dbc = db_c[c]
        dWc = dWT_c[c]
        for t in range(length - 1, -1, -1):     # 4. per-loop gradients
            ut, gt, dtr, hb, dda, sgr, dut = ub[t], G[t], DT[t], HB[t], DDA[t], SG[t], dub[t]
            for i in range(d_inner):
                dDc[i] += gt[i] * ut[i]
                dut[i] = gt[i] * D[i] + dtr[i] * hb[i]
                dp = (dda[i] + ut[i] * hb[i]) * sgr[i]         # dL/d(pre-activation of Delta)
                dda[i] = dp
                dbc[i] += dp
            for r in range(rank):
                w = dt_low[b, t, r]
                wr = WT[r]
                dwr = dWc[r]
                acc = zero
                for i in range(d_inner):
                    acc += dda[i] * wr[i]
                    dwr[i] += dda[i] * w
                ddt_low[b, t, r] = acc


# ----------------------------------------------------------------------------------------
# autograd Function
# ----------------------------------------------------------------------------------------
def _gate_arrays(u, dt_low, dt_weight, dt_bias, A, B, C, D, z) -> list[np.ndarray]:
    """The kernels' inputs: contiguous arrays, W transposed to (R, i) and A to (n, i)."""
    return [as_array(t) for t in (u, dt_low, dt_weight.t(), dt_bias, A.t(), B, C, D, z)]


class _GatedScanCPU(torch.autograd.Function):
    @staticmethod
    def forward(ctx, u, dt_low, dt_weight, dt_bias, A, B, C, D, z):
        arrays = _gate_arrays(u, dt_low, dt_weight, dt_bias, A, B, C, D, z)
        out = np.empty_like(arrays[0])
        run_chunked(_forward_range, u.shape[0], (*arrays, out))
        ctx.save_for_backward(u, dt_low, dt_weight, dt_bias, A, B, C, D, z)
        return torch.from_numpy(out)

    @staticmethod
    def backward(ctx, gout):
        u = ctx.saved_tensors[0]
        arrays = _gate_arrays(*ctx.saved_tensors)
        un, dtl, WT, _, AT, Bn, Cn, Dn, _ = arrays
        bsz = len(un)
        grads = (np.empty_like(un), np.empty_like(dtl), np.empty_like(Bn), np.empty_like(Cn), np.empty_like(un))
        partials = (chunk_partials(bsz, AT.shape, un.dtype), chunk_partials(bsz, Dn.shape, un.dtype),
                    chunk_partials(bsz, WT.shape, un.dtype), chunk_partials(bsz, Dn.shape, un.dtype))
        run_chunked(_backward_range, bsz, (*arrays, as_array(gout.to(u.dtype)), *grads, *partials))
        du, ddt_low, dB, dC, dz = (torch.from_numpy(a) for a in grads)
        dAT, dD, dWT, db = (sum_partials(p, u.dtype) for p in partials)
        return du, ddt_low, dWT.t().contiguous(), db, dAT.t().contiguous(), dB, dC, dD, dz


def _mamba_cuda(u, dt_low, dt_weight, dt_bias, A, B, C, D, z):
    """mamba_ssm's kernel (channels-first layout) with its fused z gate, delta bias and softplus."""
    y = _mamba_scan_fn(channels_first(u), channels_first(F.linear(dt_low, dt_weight)), A.contiguous(),
                       channels_first(B), channels_first(C), D.contiguous(), z=channels_first(z),
                       delta_bias=dt_bias.contiguous(), delta_softplus=True)
    return y.transpose(1, 2)


def gated_selective_scan(u, dt_low, dt_weight, dt_bias, A, B, C, D, z) -> torch.Tensor:
    """Fused Delta projection + selective scan + SiLU gate; same contract as :func:`gated_selective_scan_ref`."""
    _check_gate_shapes(u, dt_low, dt_weight, dt_bias, A, B, C, D, z)
    return dispatch("gated_selective_scan", (u, dt_low, dt_weight, dt_bias, A, B, C, D, z), _GatedScanCPU.apply,
                    _mamba_cuda if _mamba_scan_fn is not None else None, gated_selective_scan_ref)
