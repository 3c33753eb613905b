"""BatchNorm - ReLU - MaxPool2d(2) as one fused kernel pair against the chained kernels and PyTorch, in one run.

1. Each block of the RD-map CNN family at its paper-recipe size (batches of 64 frames, the four
   blocks' BatchNorm2d - ReLU - MaxPool2d(2)), training mode, forward + backward, median of
   ``--repeats``: the fused pair (``bn_relu_pool``), the two fused kernels chained
   (``batch_norm.BatchNorm2d`` then ``pooling.relu_max_pool2d``) and PyTorch's modules
   (``nn.BatchNorm2d``, ``nn.ReLU``, ``nn.MaxPool2d``), with the largest relative difference of
   output and input gradient against PyTorch's.
2. With ``--fits``: one paper-recipe epoch of RD-CNN and DDDG on synthetic data of the paper's map
   size, with the fused pair and with the chained kernels patched in (same seed), and the largest
   window-score difference that results.

    python benchmarks/bn_relu_pool.py [--repeats 5] [--threads 1] [--fits] [--frames 36]
"""
from __future__ import annotations

import torch
from torch import nn

from bench_common import median_ms, run_kernel_benchmark

from scorelm.methods import rdcnn
from scorelm.methods.batch_norm import BatchNorm2d
from scorelm.methods.bn_relu_pool import BNReLUPool2d
from scorelm.methods.pooling import relu_max_pool2d


class ChainedKernels(BatchNorm2d):
    """The earlier path: the fused batch normalisation, then the fused ReLU + max pooling."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return relu_max_pool2d(super().forward(x))


def torch_modules(c: int) -> nn.Module:
    return nn.Sequential(nn.BatchNorm2d(c), nn.ReLU(), nn.MaxPool2d(2))


def blocks(repeats: int) -> None:
    shapes = [(64, 16, 64, 120), (64, 32, 32, 60), (64, 48, 16, 30), (64, 48, 8, 15)]
    print("block                          fused ms  chained ms  torch ms   vs chained  vs torch   max rel diff (y, dx)")
    tot = {"fused": 0.0, "chained": 0.0, "torch": 0.0}
    for i, shape in enumerate(shapes):
        x = (3 * torch.randn(shape) + 1).requires_grad_()
        gy = torch.randn(shape[0], shape[1], shape[2] // 2, shape[3] // 2)
        res = {}
        for label, make in (("fused", BNReLUPool2d), ("chained", ChainedKernels), ("torch", torch_modules)):
            layer = make(shape[1])

            def step(layer=layer):
                x.grad = None
                y = layer(x)
                y.backward(gy)
                return y.detach(), x.grad
            out = [t.clone() for t in step()]
            res[label] = (median_ms(step, repeats), out)
            tot[label] += res[label][0]
        diffs = [float((a - b).abs().max() / b.abs().max()) for a, b in zip(res["fused"][1], res["torch"][1])]
        tf, tc, tt = (res[k][0] for k in ("fused", "chained", "torch"))
        print(f"block {i + 1} {str(shape):22s} {tf:8.1f}  {tc:10.1f}  {tt:8.1f}   {tc / tf:9.2f}x  {tt / tf:7.2f}x   "
              + ", ".join(f"{d:.1e}" for d in diffs))
    tf, tc, tt = tot["fused"], tot["chained"], tot["torch"]
    print(f"{'all four blocks':30s} {tf:8.1f}  {tc:10.1f}  {tt:8.1f}   {tc / tf:9.2f}x  {tt / tf:7.2f}x")


def main() -> None:
    patches = [(rdcnn, "BNReLUPool2d", ChainedKernels)]
    run_kernel_benchmark(blocks, {"rdcnn": patches, "dddg": patches}, "chained")


if __name__ == "__main__":
    main()
