"""SCORE processing cost: per-frame inference latency and the pretraining fit time.

1. Inference (paper Table "timing" protocol): one frame of 16 valid peaks, batch one,
   one CPU thread, 20 warm-ups and 200 repeats; standardisation + shared encoder + peak
   mean + directional readout, with architecture-equivalent random weights and random
   centres (as the paper's timing does). Prints median and p99 (target <= 3 ms).
2. Fit: one source-only pretraining epoch over ~1,600 synthetic frames x 16 peaks (batch
   64 frames), extrapolated to the paper's 60 epochs (target <= 5 min) and the quick
   profile's epochs. In the same run, the same training step is timed over a few batches with
   the mixer's projections as one ``F.linear`` call each (``row_linear``'s twin) and with the
   plain PyTorch scan twin, and their ratios printed.

    python benchmarks/score_inference.py [--frames 1600] [--threads 1] [--skip-fit] [--skip-inference]

``--threads`` sets the fit's threads (torch intra-op and the chunked scan kernels);
inference is always timed on one thread. The fit trains on ``SCORELM_DEVICE`` (default cpu;
``SCORELM_DEVICE=cuda`` times a GPU fit, see ``benchmarks/device_checks.sh``).
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch
import torch.nn.functional as F

from scorelm.allocator import keep_freed_memory
from scorelm.methods.fit_device import fit_device
from scorelm.methods.score import encoder as enc_mod
from scorelm.methods.score.encoder import EncoderConfig, ScoreEncoder, count_parameters, embed_frames
from scorelm.methods.score.pretrain import (PretrainConfig, ReconstructionHead, Standardiser, batch_loss,
                                            make_optimizer, pretrain)
from scorelm.methods.score.readout import DirectionalReadout
from scorelm.methods.score.gated_scan import gated_selective_scan_ref
from scorelm.radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE, TokenLayout


def synthetic_tokens(n_frames: int, layout: TokenLayout, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    tokens = rng.standard_normal((n_frames, layout.max_peaks, layout.token_width)).astype(np.float32)
    return tokens, np.ones((n_frames, layout.max_peaks), bool)


def inference(layout: TokenLayout, warmups: int, repeats: int) -> None:
    torch.manual_seed(0)
    encoder = ScoreEncoder(EncoderConfig.from_layout(layout)).eval()
    tokens, mask = synthetic_tokens(64, layout)
    st = Standardiser.fit(tokens, mask)
    rng = np.random.default_rng(1)
    readout = DirectionalReadout(rng.standard_normal(128), rng.standard_normal((4, 128)))
    frame, fmask = tokens[:1], torch.from_numpy(mask[:1])

    def run() -> np.ndarray:
        with torch.no_grad():
            z = embed_frames(encoder, torch.from_numpy(st.transform(frame)), fmask)
        return readout.scores(z.numpy().astype(np.float64))

    for _ in range(warmups):
        run()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    t = np.asarray(times) * 1e3
    print(f"inference: {count_parameters(encoder) + readout.n_coefficients} coefficients; batch one, "
          f"{torch.get_num_threads()} thread, {warmups} warm-ups, {repeats} repeats: "
          f"median {np.median(t):.3f} ms, p99 {np.percentile(t, 99):.3f} ms (target <= 3 ms)")


def fit_epoch(layout: TokenLayout, n_frames: int, ref_batches: int) -> None:
    tokens, mask = synthetic_tokens(n_frames, layout, seed=2)
    cfg = EncoderConfig.from_layout(layout)
    pcfg = PretrainConfig(epochs=1)
    pretrain(tokens[:8], mask[:8], cfg, PretrainConfig(epochs=1, batch_frames=4), seed=0)   # compile kernels
    t0 = time.perf_counter()
    pretrain(tokens, mask, cfg, pcfg, seed=0)
    epoch_s = time.perf_counter() - t0
    steps = -(-n_frames // pcfg.batch_frames)
    print(f"fit ({fit_device()}, {torch.get_num_threads()} thread(s)): one pretraining epoch over {n_frames} frames x {layout.max_peaks} peaks ({steps} steps of "
          f"{pcfg.batch_frames} frames): {epoch_s:.1f} s = {epoch_s / steps * 1e3:.0f} ms/step")
    for name in ("quick", "paper"):
        e = PretrainConfig.for_profile(name).epochs
        print(f"     extrapolated {name} fit ({e} epochs): {e * epoch_s / 60:.1f} min"
              + ("  (target <= 5 min)" if name == "paper" else ""))
    if ref_batches <= 0:
        return
    # same training step with the reference scan twin, for a ratio measured in the same run
    torch.manual_seed(0)
    encoder = ScoreEncoder(cfg)
    head = ReconstructionHead(cfg.embed_dim, pcfg.recon_hidden, cfg.token_width)
    opt = make_optimizer(encoder, head, pcfg)
    gen = torch.Generator().manual_seed(0)
    x_all = torch.from_numpy(tokens[:pcfg.batch_frames].reshape(-1, cfg.token_width))
    owner = torch.arange(pcfg.batch_frames).repeat_interleave(layout.max_peaks)
    fast_scan, fast_linear = enc_mod.gated_selective_scan, enc_mod.row_linear
    out = {}
    # the mixer's projections as plain F.linear (row_linear's twin: the same bits, one BLAS call over all rows)
    for label, scan, linear in (("fast", fast_scan, fast_linear), ("F.linear", fast_scan, F.linear),
                                ("reference", gated_selective_scan_ref, fast_linear)):
        enc_mod.gated_selective_scan, enc_mod.row_linear = scan, linear
        try:
            t0 = time.perf_counter()
            for _ in range(ref_batches):
                loss, _ = batch_loss(encoder, head, x_all, owner, pcfg.batch_frames, pcfg, gen)
                opt.zero_grad()
                loss.backward()
                opt.step()
            out[label] = (time.perf_counter() - t0) / ref_batches
        finally:
            enc_mod.gated_selective_scan, enc_mod.row_linear = fast_scan, fast_linear
    print(f"     training step: fast {out['fast'] * 1e3:.0f} ms; with the projections as one F.linear call "
          f"{out['F.linear'] * 1e3:.0f} ms ({out['F.linear'] / out['fast']:.2f}x); with the reference scan "
          f"{out['reference'] * 1e3:.0f} ms ({out['reference'] / out['fast']:.1f}x)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=1600)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--warmups", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--ref-batches", type=int, default=1, help="training steps timed with the reference scan")
    ap.add_argument("--skip-fit", action="store_true")
    ap.add_argument("--skip-inference", action="store_true")
    args = ap.parse_args()
    print(f"freed memory kept in the process (as the command line does; SCORELM_MALLOC=system for glibc's "
          f"defaults): {keep_freed_memory()}")
    layout = TokenLayout.for_radar(DEFAULT_PROFILE, DEFAULT_GEOMETRY)
    if not args.skip_inference:
        torch.set_num_threads(1)                   # the timing protocol: batch one, one thread
        inference(layout, args.warmups, args.repeats)
    torch.set_num_threads(args.threads)
    if not args.skip_fit:
        fit_epoch(layout, args.frames, args.ref_batches)


if __name__ == "__main__":
    main()
