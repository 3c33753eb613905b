"""The fused dropout against nn.Dropout, in one run.

1. DWCN's ten dropout layers of a paper-recipe update (after each wavelet layer of both
   networks; batches of 16 windows x 10 frames, p = 0.1): forward + backward time of each
   size, median of ``--repeats``, and the measured keep rate.
2. With ``--fit``: one paper-recipe DWCN epoch on synthetic data of the paper's map size with
   the fused dropout and with nn.Dropout patched in, interleaved rounds (same seed; the masks
   differ, so do the fits).

    python benchmarks/dropout.py [--repeats 5] [--threads 1] [--fit] [--frames 36]
"""
from __future__ import annotations

import argparse
import time

import torch
from torch import nn

from bench_common import median_ms, paper_sized_fit_data
from scorelm.allocator import keep_freed_memory
from scorelm.methods import dwcn, registry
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


def fit(n_frames: int, rounds: int = 2) -> None:
    frames, data = paper_sized_fit_data(n_frames)
    registry.create("dwcn", profile="ci").fit(data, seed=0)                      # warm-up
    out = {"fused": [], "torch": []}
    for _ in range(rounds):                                                      # interleaved: drift hits both
        for label in ("torch", "fused"):
            dwcn.Dropout = Dropout if label == "fused" else nn.Dropout
            try:
                m = registry.create("dwcn", profile="paper", epochs=1)
                t0 = time.perf_counter()
                m.fit(data, seed=0)
                out[label].append(time.perf_counter() - t0)
            finally:
                dwcn.Dropout = Dropout
    best = {k: min(v) for k, v in out.items()}
    print(f"one paper-recipe DWCN epoch, {len(frames)} frames, best of {rounds} interleaved rounds: fused "
          f"{best['fused']:.1f} s, nn.Dropout {best['torch']:.1f} s ({best['torch'] / best['fused']:.2f}x)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batch", type=int, default=160)
    ap.add_argument("--fit", action="store_true")
    ap.add_argument("--frames", type=int, default=36, help="frames per recording for --fit (9 recordings)")
    args = ap.parse_args()
    keep_freed_memory()
    torch.set_num_threads(args.threads)
    layers(args.repeats, args.batch)
    if args.fit:
        fit(args.frames)


if __name__ == "__main__":
    main()
