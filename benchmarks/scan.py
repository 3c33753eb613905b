"""Selective-scan throughput: fast kernels vs their plain PyTorch reference twins, same run.

Times forward + backward (all input gradients) of ``selective_scan`` against
``selective_scan_ref``, and of SCORE's fused mixer stage ``gated_selective_scan`` (Delta
projection, scan, SiLU gate) against ``gated_selective_scan_ref``, on the paper's shapes
(sequences x 64 loops x 64 channels x 16 states, Delta rank 2), and the kernels' float32
exponential against numpy's vectorised ``np.exp`` over the same number of values. Prints
each pair and its ratio. CPU timings on shared machines are noisy; the ratios are the
comparable numbers.

    python benchmarks/scan.py [--batch 1024] [--repeats 3] [--ref-batch 256] [--threads 1]
"""
from __future__ import annotations

import argparse
import statistics
import time

import torch

import numba as nb
import numpy as np
from latency import timed

from scorelm.methods.score.gated_scan import gated_selective_scan, gated_selective_scan_ref
from scorelm.methods.fast_math import exp_f32 as _exp_f32
from scorelm.methods.score.scan import selective_scan, selective_scan_ref


def make_inputs(batch: int, length: int, d_inner: int, d_state: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    u = torch.randn(batch, length, d_inner, generator=g)
    delta = torch.nn.functional.softplus(torch.randn(batch, length, d_inner, generator=g) - 2.0)
    A = -torch.arange(1, d_state + 1, dtype=torch.float32).repeat(d_inner, 1)
    B = torch.randn(batch, length, d_state, generator=g)
    C = torch.randn(batch, length, d_state, generator=g)
    D = torch.ones(d_inner)
    return [t.requires_grad_() for t in (u, delta, A, B, C, D)]


def make_gated_inputs(batch: int, length: int, d_inner: int, d_state: int, rank: int = 2, seed: int = 0):
    """u, dt_low, W, b, A, B, C, D, z of SCORE's mixer stage at initialisation-like scales."""
    g = torch.Generator().manual_seed(seed)
    u = torch.randn(batch, length, d_inner, generator=g)
    dt_low = torch.randn(batch, length, rank, generator=g)
    weight = torch.randn(d_inner, rank, generator=g) / rank ** 0.5
    bias = torch.full((d_inner,), -2.0)
    A = -torch.arange(1, d_state + 1, dtype=torch.float32).repeat(d_inner, 1)
    B = torch.randn(batch, length, d_state, generator=g)
    C = torch.randn(batch, length, d_state, generator=g)
    D = torch.ones(d_inner)
    z = torch.randn(batch, length, d_inner, generator=g)
    return [t.requires_grad_() for t in (u, dt_low, weight, bias, A, B, C, D, z)]


@nb.njit(fastmath=True, error_model="numpy")
def _kernel_exp(x, out):
    for i in range(x.shape[0]):
        out[i] = _exp_f32(x[i])


def time_fwd_bwd(fn, inputs, repeats: int) -> tuple[float, float]:
    fwd, bwd = [], []
    for _ in range(repeats):
        for t in inputs:
            t.grad = None
        t0 = time.perf_counter()
        y = fn(*inputs)
        t1 = time.perf_counter()
        y.backward(torch.ones_like(y))
        t2 = time.perf_counter()
        fwd.append(t1 - t0)
        bwd.append(t2 - t1)
    return statistics.median(fwd), statistics.median(bwd)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=1024, help="sequences (peaks) for the fast kernel")
    ap.add_argument("--ref-batch", type=int, default=256, help="sequences for the (slow) reference; scaled linearly")
    ap.add_argument("--length", type=int, default=64)
    ap.add_argument("--d-inner", type=int, default=64)
    ap.add_argument("--d-state", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    shape = (args.length, args.d_inner, args.d_state)
    time_fwd_bwd(selective_scan, make_inputs(4, *shape), 1)                    # compile / load kernels
    f_fwd, f_bwd = time_fwd_bwd(selective_scan, make_inputs(args.batch, *shape), args.repeats)
    r_fwd, r_bwd = time_fwd_bwd(selective_scan_ref, make_inputs(args.ref_batch, *shape), max(1, args.repeats // 2))
    scale = args.batch / args.ref_batch
    r_fwd, r_bwd = r_fwd * scale, r_bwd * scale
    print(f"shapes: {args.batch} sequences x {args.length} loops x {args.d_inner} channels x {args.d_state} states, "
          f"{args.threads} thread(s)")
    print(f"fast      fwd {f_fwd * 1e3:9.1f} ms  bwd {f_bwd * 1e3:9.1f} ms  total {(f_fwd + f_bwd) * 1e3:9.1f} ms")
    print(f"reference fwd {r_fwd * 1e3:9.1f} ms  bwd {r_bwd * 1e3:9.1f} ms  total {(r_fwd + r_bwd) * 1e3:9.1f} ms"
          f"  (measured at {args.ref_batch} sequences, scaled x{scale:g})")
    print(f"speed-up fwd+bwd: {(r_fwd + r_bwd) / (f_fwd + f_bwd):.1f}x (target >= 10x)")

    time_fwd_bwd(gated_selective_scan, make_gated_inputs(4, *shape), 1)
    g_fwd, g_bwd = time_fwd_bwd(gated_selective_scan, make_gated_inputs(args.batch, *shape), args.repeats)
    gr_fwd, gr_bwd = time_fwd_bwd(gated_selective_scan_ref, make_gated_inputs(args.ref_batch, *shape),
                                  max(1, args.repeats // 2))
    gr_fwd, gr_bwd = gr_fwd * scale, gr_bwd * scale
    print("gated (SCORE's mixer stage: Delta projection + scan + SiLU gate)")
    print(f"fast      fwd {g_fwd * 1e3:9.1f} ms  bwd {g_bwd * 1e3:9.1f} ms  total {(g_fwd + g_bwd) * 1e3:9.1f} ms")
    print(f"reference fwd {gr_fwd * 1e3:9.1f} ms  bwd {gr_bwd * 1e3:9.1f} ms  total {(gr_fwd + gr_bwd) * 1e3:9.1f} ms"
          f"  (measured at {args.ref_batch} sequences, scaled x{scale:g})")
    print(f"speed-up fwd+bwd: {(gr_fwd + gr_bwd) / (g_fwd + g_bwd):.1f}x")

    n = args.batch * args.length * args.d_inner * args.d_state      # one exponential per state update
    x = np.random.default_rng(0).uniform(-20.0, 0.0, n).astype(np.float32)
    out = np.empty_like(x)
    kernel = float(np.median(timed(lambda: _kernel_exp(x, out), 1, args.repeats)))     # ms
    ref = float(np.median(timed(lambda: np.exp(x, out=out), 1, args.repeats)))
    print(f"float32 exponential over {n:,} values: kernel {kernel:.1f} ms, numpy np.exp {ref:.1f} ms "
          f"(kernel / numpy {kernel / ref:.2f})")


if __name__ == "__main__":
    main()
