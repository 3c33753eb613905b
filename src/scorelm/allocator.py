"""Keep freed memory in the process: glibc's allocator set for large, short-lived tensors.

A training step allocates and frees tensors of tens of MB, step after step: RD-CNN's first
activations (64, 16, 64, 120) float32 are 31 MB, SCORE's loop projections (126,976, 64) 32 MB.
By default glibc serves requests above its mmap threshold (128 kB at start, raised adaptively to
at most 32 MB) with fresh pages from the kernel and gives freed heap tops back, so each step pays
the page faults that zero the same memory again. :func:`keep_freed_memory` turns off mmap for
allocations and the trimming of the heap, so freed blocks are reused.

Measured on one AMD EPYC core (two epochs of RD-CNN at the paper recipe on 1,602 synthetic frames,
two rounds each): 16.9-19.7 s by default, 15.0-15.6 s with freed memory kept; system time 3.5 s
against 1.4 s. The arithmetic is unchanged (torch aligns every tensor to 64 bytes either way;
only where its memory comes from changes). The cost: a process holds on to its peak heap until
it exits.

The command line calls it at start and every sweep job again (a spawned worker starts fresh);
``SCORELM_MALLOC=system`` keeps glibc's defaults. Without glibc (macOS, musl) nothing changes.
"""
from __future__ import annotations

import ctypes
import os
import platform

__all__ = ["keep_freed_memory"]

# mallopt parameters of glibc's malloc.h
_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4
_NEVER_TRIM = 2 ** 31 - 1          # bytes; mallopt takes an int


def keep_freed_memory() -> bool:
    """Set glibc to reuse freed memory (no mmap'd allocations, no heap trimming).

    Returns True when the settings took effect, False where they do not apply (not glibc, or
    ``SCORELM_MALLOC=system``). Idempotent.
    """
    if os.environ.get("SCORELM_MALLOC", "").strip().lower() == "system":
        return False
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return mallopt(_M_MMAP_MAX, 0) == 1 and mallopt(_M_TRIM_THRESHOLD, _NEVER_TRIM) == 1
