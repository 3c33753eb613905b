"""Helpers shared by the kernel benchmarks: a median timer and synthetic fit data of the paper's map size.

Importable from the scripts of this folder (``python benchmarks/<script>.py`` puts it on the path).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "methods"))
from methods_synth import make_fitdata, make_frameset  # noqa: E402


def median_ms(fn, repeats: int) -> float:
    """Median wall time of ``fn()`` over ``repeats`` calls after one warm-up call, in ms."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e3


def paper_sized_fit_data(n_frames: int):
    """(frames, fit data) of nine synthetic recordings x ``n_frames`` with (4, 64, 120) RD maps, ten-frame windows."""
    frames = make_frameset(n_frames=n_frames, map_shape=(4, 64, 120))
    return frames, make_fitdata(frames, length=10)


def kernel_benchmark_args(repeats: int = 5, batch: int = 0):
    """Parse the kernel benchmarks' shared options and set the process up as a scorelm command does.

    --repeats, --threads (torch and the kernels' chunk threads), --fits (also time whole
    paper-recipe epochs), --frames (frames per synthetic recording for --fits) and, with ``batch``,
    --batch (rows per update of the layer timings, default ``batch``). Keeps freed memory
    (``scorelm.allocator``).
    """
    import argparse

    import torch

    from scorelm.allocator import keep_freed_memory

    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=repeats)
    ap.add_argument("--threads", type=int, default=1)
    if batch:
        ap.add_argument("--batch", type=int, default=batch)
    ap.add_argument("--fits", action="store_true", help="also time whole paper-recipe epochs")
    ap.add_argument("--frames", type=int, default=36, help="frames per recording for --fits (9 recordings)")
    args = ap.parse_args()
    keep_freed_memory()
    torch.set_num_threads(args.threads)
    return args


def compare_fits(method: str, frames, data, patches, rounds: int = 2) -> dict:
    """One paper-recipe epoch of ``method`` with the fast kernels and with ``patches`` applied.

    patches: [(module, attribute, reference value)], set for the reference fits and restored
    after. Rounds interleave the two (fast, reference, fast, ...) so that drift hits both; same
    seed. Returns {"fast": (best seconds, scores of the last fit's first 8 windows), "reference": ...}.
    """
    import time

    from scorelm.methods import registry

    windows = data.windows[:8]
    out: dict = {"fast": [], "reference": []}
    scores = {}
    for _ in range(rounds):
        for label in ("fast", "reference"):
            saved = [getattr(mod, attr) for mod, attr, _ in patches]
            if label == "reference":
                for mod, attr, ref in patches:
                    setattr(mod, attr, ref)
            try:
                m = registry.create(method, profile="paper", epochs=1)
                t0 = time.perf_counter()
                m.fit(data, seed=0)
                out[label].append(time.perf_counter() - t0)
                scores[label] = np.asarray(m.scores(frames, windows))
            finally:
                for (mod, attr, _), value in zip(patches, saved):
                    setattr(mod, attr, value)
    return {k: (min(v), scores[k]) for k, v in out.items()}


def print_fit_comparison(method: str, result: dict, reference_name: str) -> None:
    """One line: best epoch time of each, their ratio, and whether / how far the fitted scores differ."""
    (tf, sf), (tr, sr) = result["fast"], result["reference"]
    diff = float(np.abs(sf - sr).max())
    print(f"  {method:6s} fused {tf:6.1f} s   {reference_name} {tr:6.1f} s   {tr / tf:5.2f}x   "
          + ("scores identical" if diff == 0 else f"largest window-score difference {diff:.1e}"))


def print_epoch_comparisons(n_frames: int, patches_by_method: dict, reference_name: str, note: str = "",
                            warm_up: str = "rdcnn") -> None:
    """For each method, one paper-recipe epoch with the fast kernels against one with its ``patches``
    (``compare_fits``), on nine synthetic recordings x ``n_frames``; ``warm_up`` (a ci-profile fit) compiles
    the kernels and fills the allocator first."""
    from scorelm.methods import registry

    frames, data = paper_sized_fit_data(n_frames)
    print(f"one paper-recipe epoch, {len(frames)} frames ({len(data.windows)} ten-frame windows), best of 2 rounds{note}:")
    registry.create(warm_up, profile="ci").fit(data, seed=0)
    for name, patches in patches_by_method.items():
        print_fit_comparison(name, compare_fits(name, frames, data, patches), reference_name)


def run_kernel_benchmark(timings, patches_by_method: dict, reference_name: str, repeats: int = 5,
                         batch: int = 0, note: str = "", warm_up: str = "rdcnn") -> None:
    """A kernel benchmark's main: parse the shared options, print ``timings(repeats[, batch])`` (the
    layer-by-layer comparison; with ``batch`` > 0 a --batch option of that default), and with --fits
    the epoch comparisons of ``print_epoch_comparisons``."""
    args = kernel_benchmark_args(repeats=repeats, batch=batch)
    if batch:
        timings(args.repeats, args.batch)
    else:
        timings(args.repeats)
    if args.fits:
        print_epoch_comparisons(args.frames, patches_by_method, reference_name, note, warm_up)
