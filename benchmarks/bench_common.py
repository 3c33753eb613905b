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
