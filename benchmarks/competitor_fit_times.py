"""Fit time per fold of the RD-map competitors on synthetic data of the paper's size.

Builds ~1,600 source frames with (4, 64, 120) RD maps (nine recordings, windows of ten
frames), times ``epochs`` training epochs of each method, and prints the seconds per
epoch, the implied fit time per fold at the quick and paper profiles, and each
method's ratio to RD-CNN ERM measured in the same run (timings on shared CPUs are
noisy; the ratios are the comparable numbers).

    python benchmarks/competitor_fit_times.py [--epochs 1] [--frames 178] [--methods rdcnn,coral,...]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "methods"))
from methods_synth import make_fitdata, make_frameset  # noqa: E402

from scorelm.allocator import keep_freed_memory  # noqa: E402
from scorelm.methods import registry  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--epochs", type=int, default=1)
    ap.add_argument("--frames", type=int, default=178, help="frames per recording (9 recordings)")
    ap.add_argument("--methods", default="rdcnn,coral,mixstyle,darm,dddg")
    args = ap.parse_args()
    keep_freed_memory()                     # as every scorelm command does (scorelm.allocator)
    frames = make_frameset(n_frames=args.frames, map_shape=(4, 64, 120))
    data = make_fitdata(frames, length=10)
    print(f"{len(frames)} frames, {len(data.windows)} ten-frame windows, maps {frames.rd_maps.shape[1:]}")
    per_epoch = {}
    for name in args.methods.split(","):
        quick = registry.create(name, profile="quick").config.epochs
        paper = registry.create(name, profile="paper").config.epochs
        m = registry.create(name, profile="quick", epochs=args.epochs)
        t0 = time.perf_counter()
        m.fit(data, seed=0)
        fit_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        m.scores(frames, data.windows)
        score_s = time.perf_counter() - t0
        per_epoch[name] = fit_s / args.epochs
        ref = per_epoch.get("rdcnn", float("nan"))
        print(f"{name:9s} {per_epoch[name]:7.1f} s/epoch  quick ({quick} ep) ~{per_epoch[name] * quick / 60:6.1f} min"
              f"  paper ({paper} ep) ~{per_epoch[name] * paper / 60:6.1f} min  score {score_s:5.1f} s"
              f"  ratio to rdcnn {per_epoch[name] / ref:5.2f}")


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
