"""The fused dropout against nn.Dropout, in one run.

1. DWCN's ten dropout layers of a paper-recipe update (after each wavelet layer of both
   networks; batches of 16 windows x 10 frames, p = 0.1): forward + backward time of each
   size, median of ``--repeats``, and the measured keep rate.
2. With ``--fits``: one paper-recipe DWCN epoch on synthetic data of the paper's map size with
   the fused dropout and with nn.Dropout patched in, interleaved rounds (same seed; the masks
   differ, so do the fits).

    python benchmarks/dropout.py [--repeats 5] [--threads 1] [--fits] [--frames 36]
"""
from __future__ import annotations


import torch
from torch import nn

from bench_common import median_ms, run_kernel_benchmark
from scorelm.methods import dwcn
from scorelm.methods.dropout import Dropout


def layers(repeats: int, batch: int) -> None:
    shapes = [(batch, 8, 3843), (batch, 32, 1922), (batch, 64, 962), (batch, 128, 482), (batch, 256, 242)]
    print("dropout input (B, C, N)        fused ms   torch ms   ratio   keep rate")
    tot = [0.0, 0.0]
    for shape in shapes:
        x = (torch.rand(shape) + 0.5).requires_grad_()
        gy = torch.randn(shape)
        res = {}
        for label, layer in (("fused", Dropout(0.1)), ("torch", nn.Dropout(0.1))):
            def step(layer=layer):
                x.grad = None
                y = layer(x)
                y.backward(gy)
                return y
            rate = float((step() != 0).double().mean())
            res[label] = (median_ms(step, repeats), rate)
        tot[0] += res["fused"][0]
        tot[1] += res["torch"][0]
        print(f"{str(shape):28s} {res['fused'][0]:8.1f}  {res['torch'][0]:8.1f}  {res['torch'][0] / res['fused'][0]:6.2f}x   "
              f"{res['fused'][1]:.4f} / {res['torch'][1]:.4f}")
    print(f"{'five sizes (x 2 networks per update)':28s} {tot[0]:8.1f}  {tot[1]:8.1f}  {tot[1] / tot[0]:6.2f}x")


def main() -> None:
    run_kernel_benchmark(layers, {"dwcn": [(dwcn, "Dropout", nn.Dropout)]}, "nn.Dropout", batch=160,
                         note=" (the masks differ, so do the fits)", warm_up="dwcn")


if __name__ == "__main__":
    main()
