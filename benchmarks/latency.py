"""Shared latency protocol of the per-frame benchmarks (paper Table "timing").

Importing this module pins the numeric libraries to one thread (it must be imported before
NumPy and torch); :func:`timed` is the batch-one protocol: untimed warm-ups, then repeats timed
one by one with ``perf_counter``.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import time  # noqa: E402

import numpy as np  # noqa: E402


def timed(fn, warmups: int, repeats: int) -> np.ndarray:
    """(repeats,) milliseconds of ``fn()`` calls after ``warmups`` untimed calls."""
    for _ in range(warmups):
        fn()
    out = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t0
    return out * 1e3
