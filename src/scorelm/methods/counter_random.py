"""Counter-based random numbers for the fused CPU kernels: uniform and Gumbel draws in one vectorised pass.

Each call takes one 31-bit seed from PyTorch's global generator (so ``torch.manual_seed`` fixes
every draw); value j of row r draws h = mix32(mix32(seed + r 0x9E3779B9) + j), with ``mix32`` a 32-bit
integer hash (xor-shift and multiply finaliser), as GPU kernels draw their dropout masks. The draws
do not depend on the thread count or the order of work. They are other numbers than ``torch.rand``
would give for the same seed: the same distribution, not the same values.

* ``mix32``: the hash (inlined by ``dropout.py``'s kernel, which keeps its masks by it).
* ``uniform_open(shape, dtype)``: u = ((h >> 9) + 1/2) 2^-23, so u lies in (0, 1), never 0 or 1,
  on a 2^23-point grid that float32 holds exactly (float64 takes the same values).
* ``gumbel_noise(shape, dtype)``: -log(-log(u)), Gumbel(0, 1) (PyTorch's vectorised logs; no clamp
  needed, since u is never 0 or 1).

Why: ``torch.rand`` on CPU costs about 5.8 ns per float32 value (45.6 ms for DDDG's masker noise,
256 x 80 x 384 values, drawn twice per paper-recipe update), the hash about 0.3 ns. Tested: range,
moments, no correlation between neighbouring draws, determinism, thread independence.
"""
from __future__ import annotations

import numba as nb
import numpy as np
import torch

from .cpu_kernels import KERNEL_DTYPES, run_chunked

__all__ = ["gumbel_noise", "mix32", "uniform_open", "unit_interval"]

_U = np.uint32
GOLDEN = 0x9E3779B9          # row stride of the counter (2^32 / golden ratio)


@nb.njit(inline="always")
def mix32(h):
    """A 32-bit integer hash (xor-shift / multiply finaliser); every step kept uint32."""
    h = _U(h ^ (h >> _U(16)))
    h = _U(h * _U(0x7FEB352D))
    h = _U(h ^ (h >> _U(15)))
    h = _U(h * _U(0x846CA68B))
    return _U(h ^ (h >> _U(16)))


@nb.njit(inline="always")
def unit_interval(h):
    """A 32-bit draw h -> ((h >> 9) + 1/2) 2^-23 (float64): 2^23 points strictly inside (0, 1), each
    exact in float32 (from 24 bits, (h >> 8) + 1/2 would round up to 1 in float32 at the top)."""
    return ((h >> _U(9)) + 0.5) * 2.0 ** -23


@nb.njit(fastmath=True, cache=True, nogil=True)
def _uniform_range(seed, out, r0, r1):
    """out (R, M) <- unit_interval(h), h = mix32(mix32(seed + r GOLDEN) + j), rows [r0, r1)."""
    n = out.shape[1]
    for r in range(r0, r1):
        key = mix32(_U(_U(seed) + _U(r) * _U(GOLDEN)))
        o = out[r]
        for j in range(n):
            o[j] = unit_interval(mix32(_U(key + _U(j))))


def uniform_open(shape: tuple, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Uniform draws in (0, 1) of ``shape`` (at least one axis; the last is the counter's j), float32/float64."""
    if dtype not in KERNEL_DTYPES:
        raise ValueError(f"uniform_open: dtype must be float32 or float64; got {dtype}")
    shape = tuple(int(s) for s in shape)
    if len(shape) < 1 or min(shape) < 0:
        raise ValueError(f"uniform_open: need a shape of at least one non-negative axis; got {shape}")
    seed = np.uint32(int(torch.randint(0, 2 ** 31 - 1, (1,))))
    out = np.empty((int(np.prod(shape[:-1], dtype=np.int64)), shape[-1]), dtype=np.float32 if dtype == torch.float32 else np.float64)
    if out.size:
        run_chunked(_uniform_range, len(out), (seed, out))
    return torch.from_numpy(out).view(shape)


def gumbel_noise(shape: tuple, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Gumbel(0, 1) draws of ``shape``: -log(-log(u)) of ``uniform_open`` (computed in place)."""
    return uniform_open(shape, dtype).log_().neg_().log_().neg_()
