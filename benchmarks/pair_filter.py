"""DWCN's fused wavelet-pair kernel against its twin (pad + depthwise conv1d + reordering), in one run.

1. The five wavelet layers of a paper-recipe DWCN update (16 windows x 10 frames = 160 frames;
   4 x 7,680 inputs): forward + backward time of each, median of ``--repeats``, and the largest
   relative difference of output and gradients.
2. With ``--fits``: one paper-recipe DWCN epoch on synthetic data of the paper's map size with the
   fused kernel and with the twin patched in (same seed), and the largest score difference.

    python benchmarks/pair_filter.py [--repeats 5] [--threads 1] [--fits] [--frames 36]
"""
from __future__ import annotations


import torch

from bench_common import median_ms, run_kernel_benchmark

from scorelm.methods import dwcn
from scorelm.methods.pair_filter import pair_filter, pair_filter_length, pair_filter_ref



def layers(repeats: int, batch: int) -> None:
    # DWCN channels: input 4, then 16/32/64/128 after each stage's Conv1d(k=3)
    shapes, n, c = [], 7680, 4
    for c_next in (16, 32, 64, 128, 256):
        shapes.append((batch, c, n))
        n, c = pair_filter_length(n, 8) - 2, c_next
    print("wavelet layer (B, C, N)        fused ms   twin ms   ratio   max rel diff (y, dx, dw)")
    tot = [0.0, 0.0]
    for shape in shapes:
        x = torch.randn(shape, requires_grad=True)
        w = torch.randn(2 * shape[1], 1, 8, requires_grad=True)
        gy = torch.randn(shape[0], 2 * shape[1], pair_filter_length(shape[2], 8))
        res = {}
        for name, fn in (("fused", pair_filter), ("twin", pair_filter_ref)):
            def step(fn=fn):
                x.grad = w.grad = None
                y = fn(x, w)
                y.backward(gy)
                return y.detach(), x.grad, w.grad
            out = [t.clone() for t in step()]
            res[name] = (median_ms(step, repeats), out)
        diffs = [float((a - b).abs().max() / b.abs().max()) for a, b in zip(res["fused"][1], res["twin"][1])]
        tot[0] += res["fused"][0]
        tot[1] += res["twin"][0]
        print(f"{str(shape):28s} {res['fused'][0]:8.1f}  {res['twin'][0]:8.1f}  {res['twin'][0] / res['fused'][0]:6.2f}x   "
              + ", ".join(f"{d:.1e}" for d in diffs))
    print(f"{'all five layers':28s} {tot[0]:8.1f}  {tot[1]:8.1f}  {tot[1] / tot[0]:6.2f}x")


def main() -> None:
    run_kernel_benchmark(layers, {"dwcn": [(dwcn, "pair_filter", pair_filter_ref)]}, "twin", batch=160, warm_up="dwcn")


if __name__ == "__main__":
    main()
