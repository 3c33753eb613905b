"""The fused batch/instance normalisation against PyTorch's modules, in one run.

1. Each normalisation layer of the CNN competitors at its paper-recipe size (training mode,
   forward + backward, median of ``--repeats``): RD-CNN's BatchNorm2d (batches of 64 frames),
   BDC's InstanceNorm1d and DWCN's BatchNorm1d (batches of 16 windows x 10 frames), with the
   largest relative difference of output and input gradient.
2. With ``--fits``: one paper-recipe epoch of BDC, DWCN and DDDG (its projector's BatchNorm2d) on
   synthetic data of the paper's map size, with the fused layers and with PyTorch's patched in
   (same seed), and the largest window-score difference that results. RD-CNN's blocks normalise
   inside the fused BatchNorm - ReLU - MaxPool pair, timed by ``benchmarks/bn_relu_pool.py``.

    python benchmarks/batch_norm.py [--repeats 5] [--threads 1] [--fits] [--frames 36]
"""
from __future__ import annotations


import torch
from torch import nn

from bench_common import median_ms, run_kernel_benchmark

from scorelm.methods import bdc, dddg, dwcn
from scorelm.methods.batch_norm import BatchNorm1d, BatchNorm2d, InstanceNorm1d



def layers(repeats: int) -> None:
    cases = [(f"RD-CNN BatchNorm2d {s}", BatchNorm2d, nn.BatchNorm2d, s)
             for s in [(64, 16, 64, 120), (64, 32, 32, 60), (64, 48, 16, 30)]]
    cases += [(f"BDC InstanceNorm1d {s}", InstanceNorm1d, nn.InstanceNorm1d, s)
              for s in [(160, 16, 7649), (160, 32, 3822), (160, 64, 1909)]]
    cases += [(f"DWCN BatchNorm1d {s}", BatchNorm1d, nn.BatchNorm1d, s)
              for s in [(160, 16, 3841), (160, 64, 962), (160, 256, 242)]]
    print("layer                                        fused ms   torch ms   ratio   max rel diff (y, dx)")
    tot = [0.0, 0.0]
    for name, ours, theirs, shape in cases:
        x = (3 * torch.randn(shape) + 1).requires_grad_()
        gy = torch.randn(shape)
        res = {}
        for label, cls in (("fused", ours), ("torch", theirs)):
            layer = cls(shape[1])

            def step(layer=layer):
                x.grad = None
                y = layer(x)
                y.backward(gy)
                return y.detach(), x.grad
            out = [t.clone() for t in step()]
            res[label] = (median_ms(step, repeats), out)
        diffs = [float((a - b).abs().max() / b.abs().max()) for a, b in zip(res["fused"][1], res["torch"][1])]
        tot[0] += res["fused"][0]
        tot[1] += res["torch"][0]
        print(f"{name:44s} {res['fused'][0]:8.1f}  {res['torch'][0]:8.1f}  {res['torch'][0] / res['fused'][0]:6.2f}x   "
              + ", ".join(f"{d:.1e}" for d in diffs))
    print(f"{'all layers':44s} {tot[0]:8.1f}  {tot[1]:8.1f}  {tot[1] / tot[0]:6.2f}x")


# the RD-map CNN blocks normalise inside the fused BatchNorm - ReLU - MaxPool pair (benchmarks/bn_relu_pool.py);
# DDDG's BatchNorm2d here is its projector's
PATCHES = {"bdc": [(bdc, "InstanceNorm1d", nn.InstanceNorm1d)], "dwcn": [(dwcn, "BatchNorm1d", nn.BatchNorm1d)],
           "dddg": [(dddg, "BatchNorm2d", nn.BatchNorm2d)]}


def main() -> None:
    run_kernel_benchmark(layers, PATCHES, "torch")


if __name__ == "__main__":
    main()
