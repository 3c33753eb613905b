import platform
import subprocess
import sys

import pytest

from scorelm.allocator import keep_freed_memory

GLIBC = platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"

# Allocates a 64 MB array (above glibc's largest mmap threshold) and prints how many of the
# allocator's blocks are mmap'd while it lives (glibc >= 2.33's mallinfo2).
_PROBE = """
import ctypes, os, sys
import numpy as np
from scorelm.allocator import keep_freed_memory
took = (keep_freed_memory() and keep_freed_memory()) if sys.argv[1] == "keep" else False   # twice: idempotent

class MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in
                ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]

libc = ctypes.CDLL(None)
libc.mallinfo2.restype = MallInfo2
before = libc.mallinfo2().hblks
a = np.ones(8 * 2 ** 20)
print(took, libc.mallinfo2().hblks - before)
"""


def _probe(mode: str) -> tuple[str, int]:
    out = subprocess.run([sys.executable, "-c", _PROBE, mode], capture_output=True, text=True, check=True).stdout.split()
    return out[0], int(out[1])


@pytest.mark.skipif(not GLIBC, reason="glibc's allocator only")
def test_keep_freed_memory_serves_large_arrays_from_the_heap_instead_of_fresh_mmaps_and_repeats_safely():
    try:
        assert _probe("default") == ("False", 1)          # glibc's default: a 64 MB block is mmap'd
    except subprocess.CalledProcessError as exc:
        if "mallinfo2" in exc.stderr:
            pytest.skip("glibc older than 2.33 (no mallinfo2)")
        raise
    assert _probe("keep") == ("True", 0)


def test_scorelm_malloc_system_keeps_the_allocator_defaults(monkeypatch):
    monkeypatch.setenv("SCORELM_MALLOC", "system")
    assert keep_freed_memory() is False
