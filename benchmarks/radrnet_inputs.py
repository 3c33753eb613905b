"""RadrNet-DS-CI's two input encodings against their batched twins, same run, one thread.

Times ``capture_invariant_encoding`` (frame by frame, channel-first) against
``capture_invariant_encoding_ref`` (whole-batch passes through angle, sin, cos) and ``rd_image``
(frame-by-frame FFTs) against ``rd_image_ref`` (one batched FFT over the strided loop and
sample axes), on a batch of random frames of the paper's shape (64 loops x 256 samples x 192
virtual channels, complex64), with the quick profile's kept samples and RD size. Prints the
median of each and their ratio, and the largest difference between each pair.

    python benchmarks/radrnet_inputs.py [--batch 16] [--repeats 5]
"""
from __future__ import annotations

import argparse

from latency import timed

import numpy as np
import torch

from scorelm.methods.radrnet import (RadrNetConfig, capture_invariant_encoding, capture_invariant_encoding_ref,
                                     rd_image, rd_image_ref)
from scorelm.radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=16, help="frames per call (the recipes' batch)")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg = RadrNetConfig.for_profile("quick")
    shape = DEFAULT_GEOMETRY.frame_shape(DEFAULT_PROFILE)
    g = torch.Generator().manual_seed(0)
    iq = torch.complex(torch.randn(args.batch, *shape, generator=g), torch.randn(args.batch, *shape, generator=g))
    print(f"{args.batch} frames of {shape} complex64, kept samples {cfg.kept_samples}, RD size {cfg.rd_size}; "
          f"median of {args.repeats} calls, one thread")
    pairs = (("capture-invariant encoding", lambda: capture_invariant_encoding(iq, cfg.kept_samples),
              lambda: capture_invariant_encoding_ref(iq, cfg.kept_samples)),
             ("RD image", lambda: rd_image(iq, cfg.rd_size), lambda: rd_image_ref(iq, cfg.rd_size)))
    for name, fast, ref in pairs:
        diff = float((fast() - ref()).abs().max())
        t_fast = float(np.median(timed(fast, 1, args.repeats)))
        t_ref = float(np.median(timed(ref, 1, args.repeats)))
        print(f"{name:27s} frame by frame {t_fast:8.0f} ms   batched twin {t_ref:8.0f} ms   "
              f"({t_ref / t_fast:.1f}x)   max difference {diff:.1e}")


if __name__ == "__main__":
    main()
