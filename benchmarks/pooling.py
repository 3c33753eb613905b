"""The fused ReLU + max-pool kernels against their PyTorch twins, in one run.

1. Each pooling stage of the CNN competitors at its paper-recipe size (RD-CNN family:
   batches of 64 frames, 2 x 2 pools of the four blocks; BDC: batches of 16 windows x 10
   frames, 1-D pools 2/2/4/4 of its first four stages): forward + backward time of the fused
   kernel and of the twin (ReLU then max_pool), median of ``--repeats``, and a check that
   values and gradients are the same bits.
2. With ``--fits``: one paper-recipe epoch of BDC on synthetic data of the paper's map size,
   with the fused kernels and with the twins patched in (same seed, so the same fit), and
   whether the fitted scores agree bit for bit. The RD-map CNN blocks pool inside the fused
   BatchNorm - ReLU - MaxPool pair in training (``benchmarks/bn_relu_pool.py``).

    python benchmarks/pooling.py [--repeats 10] [--threads 1] [--fits] [--frames 36]
"""
from __future__ import annotations


import torch

from bench_common import median_ms, run_kernel_benchmark

from scorelm.methods import pooling



def stages(repeats: int) -> None:
    cases = [(f"RD-CNN block {i + 1} (64, {c}, {h}, {w})", (64, c, h, w), None)
             for i, (c, h, w) in enumerate([(16, 64, 120), (32, 32, 60), (48, 16, 30), (48, 8, 15)])]
    cases += [(f"BDC stage {i + 1} (160, {c}, {n}), pool {p}", (160, c, n), p)
              for i, (c, n, p) in enumerate([(16, 7649, 2), (32, 3822, 2), (64, 1909, 4), (128, 475, 4)])]
    print("stage                                      fused ms   twin ms   ratio   same bits")
    tot_f = tot_r = 0.0
    for name, shape, p in cases:
        x0 = torch.randn(shape)
        fast = pooling.relu_max_pool2d if p is None else (lambda t, p=p: pooling.relu_max_pool1d(t, p))
        ref = pooling.relu_max_pool2d_ref if p is None else (lambda t, p=p: pooling.relu_max_pool1d_ref(t, p))
        gy = torch.randn(ref(x0).shape)
        x = x0.clone().requires_grad_()

        def run(fn):
            def go():
                x.grad = None
                fn(x).backward(gy)
                return x.grad
            return go
        y_same = torch.equal(fast(x0), ref(x0))
        g_same = torch.equal(run(fast)().clone(), run(ref)().clone())
        tf, tr = median_ms(run(fast), repeats), median_ms(run(ref), repeats)
        tot_f, tot_r = tot_f + tf, tot_r + tr
        print(f"{name:42s} {tf:8.1f}  {tr:8.1f}  {tr / tf:6.2f}x   {y_same and g_same}")
    print(f"{'all stages':42s} {tot_f:8.1f}  {tot_r:8.1f}  {tot_r / tot_f:6.2f}x")


def main() -> None:
    patches = [(pooling, "relu_max_pool2d", pooling.relu_max_pool2d_ref),
               (pooling, "relu_max_pool1d", pooling.relu_max_pool1d_ref)]
    run_kernel_benchmark(stages, {"bdc": patches}, "twin", repeats=10, warm_up="bdc")


if __name__ == "__main__":
    main()
