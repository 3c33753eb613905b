"""The fused batch/instance normalisation against PyTorch's modules, in one run.

1. Each normalisation layer of the CNN competitors at its paper-recipe size (training mode,
   forward + backward, median of ``--repeats``): RD-CNN's BatchNorm2d (batches of 64 frames),
   BDC's InstanceNorm1d and DWCN's BatchNorm1d (batches of 16 windows x 10 frames), with the
   largest relative difference of output and input gradient.
2. With ``--fits``: one paper-recipe epoch of RD-CNN, BDC, DWCN and DDDG on synthetic data of
   the paper's map size, with the fused layers and with PyTorch's patched in (same seed), and
   the largest window-score difference that results.

    python benchmarks/batch_norm.py [--repeats 5] [--threads 1] [--fits] [--frames 36]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from torch import nn

from bench_common import median_ms, paper_sized_fit_data

from scorelm.allocator import keep_freed_memory
from scorelm.methods import bdc, dddg, dwcn, rdcnn, registry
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


PATCHES = {"rdcnn": (rdcnn, "BatchNorm2d", nn.BatchNorm2d), "bdc": (bdc, "InstanceNorm1d", nn.InstanceNorm1d),
           "dwcn": (dwcn, "BatchNorm1d", nn.BatchNorm1d), "dddg": ((rdcnn, dddg), "BatchNorm2d", nn.BatchNorm2d)}


def fits(n_frames: int) -> None:
    frames, data = paper_sized_fit_data(n_frames)
    windows = data.windows[:8]
    print(f"one paper-recipe epoch, {len(frames)} frames ({len(data.windows)} ten-frame windows):")
    registry.create("rdcnn", profile="paper", epochs=1).fit(data, seed=0)     # warm-up: kernels, allocator
    for name, (modules, attr, torch_cls) in PATCHES.items():
        modules = modules if isinstance(modules, tuple) else (modules,)
        out = {}
        for label in ("fused", "torch"):
            saved = [getattr(m, attr) for m in modules]
            if label == "torch":
                for m in modules:
                    setattr(m, attr, torch_cls)
            try:
                m = registry.create(name, profile="paper", epochs=1)
                t0 = time.perf_counter()
                m.fit(data, seed=0)
                out[label] = (time.perf_counter() - t0, np.asarray(m.scores(frames, windows)))
            finally:
                for mod, s in zip(modules, saved):
                    setattr(mod, attr, s)
        diff = float(np.abs(out["fused"][1] - out["torch"][1]).max())
        print(f"  {name:6s} fused {out['fused'][0]:6.1f} s   torch {out['torch'][0]:6.1f} s   "
              f"{out['torch'][0] / out['fused'][0]:5.2f}x   largest window-score difference {diff:.1e}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--fits", action="store_true")
    ap.add_argument("--frames", type=int, default=36, help="frames per recording for --fits (9 recordings)")
    args = ap.parse_args()
    keep_freed_memory()
    torch.set_num_threads(args.threads)
    layers(args.repeats)
    if args.fits:
        fits(args.frames)


if __name__ == "__main__":
    main()
