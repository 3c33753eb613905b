"""Fit time per fold of BDC, DWCN and RadrNet-DS-CI at the paper's input sizes (CPU).

BDC / DWCN: ~1,600 synthetic source frames with (4, 64, 120) RD maps (nine
recordings, ten-frame windows); one epoch of the quick profile is timed, giving the
quick fit per fold (x quick epochs) and a paper estimate (x paper epochs x frames per
window used by the paper / by quick, since the update cost is proportional to frames).

RadrNet: one training step (batch of the profile's size) on random (64, 256, 192)
complex64 frames is timed for the quick and paper networks; the fit per fold is
steps per epoch x epochs x step time (IQ reading excluded). Ratios between methods in
the same run are the comparable numbers on shared CPUs.

    python benchmarks/sequence_competitor_fit_times.py [--frames 178] [--skip-paper-radrnet]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "methods"))
from methods_synth import make_fitdata, make_frameset  # noqa: E402

from scorelm.allocator import keep_freed_memory  # noqa: E402
from scorelm.methods import registry  # noqa: E402
from scorelm.methods.radrnet import RadrNet, RadrNetConfig  # noqa: E402
from scorelm.radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE  # noqa: E402


def time_sequence_method(name: str, data, frames) -> float:
    quick = registry.create(name, profile="quick").config
    paper = registry.create(name, profile="paper").config
    m = registry.create(name, profile="quick", epochs=1)
    t0 = time.perf_counter()
    m.fit(data, seed=0)
    epoch_s = time.perf_counter() - t0
    frames_paper = max(len(w) for w in data.windows)
    scale = frames_paper / (quick.max_frames_per_window or frames_paper)
    print(f"{name:8s} quick epoch {epoch_s:7.1f} s -> quick fit/fold ({quick.epochs} ep) {epoch_s * quick.epochs / 60:6.1f} min;"
          f" paper estimate ({paper.epochs} ep, {frames_paper} frames/window) {epoch_s * scale * paper.epochs / 3600:6.1f} h")
    return epoch_s


def time_radrnet_step(cfg: RadrNetConfig, n_source_frames: int) -> float:
    shape = DEFAULT_GEOMETRY.frame_shape(DEFAULT_PROFILE)
    torch.manual_seed(0)
    net = RadrNet(*shape, cfg)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    iq = torch.randn(cfg.batch_size, *shape, dtype=torch.complex64)
    y = torch.randint(0, 5, (cfg.batch_size,))
    times = []
    for _ in range(2):                       # first step includes kernel compilation
        t0 = time.perf_counter()
        f, s = net(iq)
        loss = torch.nn.functional.cross_entropy(f, y) + 0.5 * torch.nn.functional.cross_entropy(s, y % 3)
        opt.zero_grad()
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t0)
    step = times[-1]
    per_epoch = cfg.frames_per_epoch or n_source_frames
    steps = -(-per_epoch // cfg.batch_size)
    print(f"radrnet  d_model {cfg.d_model}, {net.n_tokens} tokens: step (batch {cfg.batch_size}) {step:6.1f} s -> "
          f"fit/fold ({cfg.epochs} ep x {steps} steps) {step * steps * cfg.epochs / 60:8.1f} min")
    return step


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=178, help="frames per recording (9 recordings)")
    ap.add_argument("--skip-paper-radrnet", action="store_true")
    args = ap.parse_args()
    keep_freed_memory()                     # as every scorelm command does (scorelm.allocator)
    frames = make_frameset(n_frames=args.frames, map_shape=(4, 64, 120))
    data = make_fitdata(frames, length=10)
    print(f"{len(frames)} frames, {len(data.windows)} ten-frame windows, maps {frames.rd_maps.shape[1:]}")
    bdc = time_sequence_method("bdc", data, frames)
    dwcn = time_sequence_method("dwcn", data, frames)
    print(f"ratio dwcn / bdc epoch time {dwcn / bdc:5.2f}")
    n_source = len(frames) * 8 // 9
    time_radrnet_step(RadrNetConfig.for_profile("quick"), n_source)
    if not args.skip_paper_radrnet:
        time_radrnet_step(RadrNetConfig.for_profile("paper"), n_source)


if __name__ == "__main__":
    main()
