"""The SCORE step's skinny matrix products: torch's BLAS (the training path) against numpy's, same run.

A SCORE pretraining step applies the mixer's in-, x- and out-projections to every loop of every
peak sequence, R = 2 x N_v x 64 rows (131,072 for 64 frames of 16 peaks, both paths) of only 8-64
columns, and their gradients sum over all R rows. This times, on one thread, each product of the step
at those shapes: the row products (forward, and the input gradient) through ``row_linear`` (torch, in
row blocks) and through ``numpy.matmul`` into a preallocated output, and the weight gradients
(``grad^T x``, one call over all rows) through ``torch.mm`` and numpy. torch and numpy link different
BLAS builds (``threadpoolctl.threadpool_info()`` names them), so the two columns differ in rounding as
well as in speed; nothing here changes the training path, which stays torch's. CPU timings on shared
machines are noisy: the ratios of one run are the comparable numbers, and ``--repeats`` takes the
median of several.

    python benchmarks/blas_products.py [--rows 131072] [--repeats 5]
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import threadpoolctl
import torch

from scorelm.allocator import keep_freed_memory
from scorelm.methods.score.row_linear import row_linear

# (K, N) of the row products y = x W^T of one step: in_proj content and gate (32 -> 64 each), the
# x_proj (64 -> dt rank 2 + 2 x d_state 16), out_proj (64 -> 32); the input Linear (8 -> 32) is an
# nn.Linear with bias, so only its weight gradient is a product of this kind
ROW_PRODUCTS = {"in_proj (x, z)": (32, 64), "x_proj": (64, 34), "out_proj": (64, 32)}
WEIGHT_GRADS = {"in_proj (x, z)": (32, 64), "x_proj": (64, 34), "out_proj": (64, 32), "input Linear": (8, 32)}


def median_ms(fn, repeats: int, inner: int = 5) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - t0) / inner * 1e3)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, default=131072, help="R, the rows of one step (2 x valid peaks x loops)")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    keep_freed_memory()
    torch.set_num_threads(1)
    threadpoolctl.threadpool_limits(1, user_api="blas")
    blas = {i["user_api"] + ":" + i["internal_api"]: i.get("architecture") for i in threadpoolctl.threadpool_info()}
    print(f"one thread, R = {args.rows} rows; libraries: {blas}")
    g = torch.Generator().manual_seed(0)
    print(f"{'product':32s} {'torch ms':>9s} {'numpy ms':>9s} {'torch/numpy':>12s}  GFLOP/s torch, numpy")
    for name, (k, n) in ROW_PRODUCTS.items():
        for what, (kk, nn) in (("forward", (k, n)), ("input gradient", (n, k))):
            x = torch.randn(args.rows, kk, generator=g)
            w = torch.randn(nn, kk, generator=g)
            xn, wt, out = x.numpy(), np.ascontiguousarray(w.numpy().T), np.empty((args.rows, nn), np.float32)
            t = median_ms(lambda: row_linear(x, w), args.repeats)
            u = median_ms(lambda: np.matmul(xn, wt, out=out), args.repeats)
            flop = 2 * args.rows * kk * nn / 1e6
            print(f"{name + ', ' + what:32s} {t:9.2f} {u:9.2f} {t / u:12.2f}  {flop / t:.0f}, {flop / u:.0f}")
    for name, (k, n) in WEIGHT_GRADS.items():
        grad = torch.randn(args.rows, n, generator=g)
        x = torch.randn(args.rows, k, generator=g)
        gn, xn = grad.numpy(), x.numpy()
        t = median_ms(lambda: grad.t().mm(x), args.repeats)
        u = median_ms(lambda: gn.T @ xn, args.repeats)
        flop = 2 * args.rows * k * n / 1e6
        print(f"{name + ', weight gradient':32s} {t:9.2f} {u:9.2f} {t / u:12.2f}  {flop / t:.0f}, {flop / u:.0f}")


if __name__ == "__main__":
    main()
