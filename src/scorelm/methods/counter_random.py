"""Counter-based random numbers for the fused CPU kernels: uniform and Gumbel draws in one vectorised pass.

Each call takes one 31-bit seed from PyTorch's global generator (so ``torch.manual_seed`` fixes
every draw); value j of row r draws h = mix32(mix32(seed + r 0x9E3779B9) + j), with ``mix32`` a 32-bit
integer hash (xor-shift and multiply finaliser), as GPU kernels draw their dropout masks. The draws
do not depend on the thread count or the order of work. They are other numbers than ``torch.rand``
would give for the same seed: the same distribution, not the same values.

* ``mix32``: the hash (inlined by ``dropout.py``'s kernel, which keeps its masks by it).
* ``uniform_open(shape, dtype)``: u = ((h >> 9) + 1/2) 2^-23, so u lies in (0, 1), never 0 or 1,
  on a 2^23-point grid that float32 holds exactly (float64 takes the same values).
* ``gumbel_noise(shape, dtype)``: -log(-log(u)) of the same u, Gumbel(0, 1), in the same pass (float32:
  ``fast_math.log_f32``; no clamp needed, since u is never 0 or 1).

Why: ``torch.rand`` on CPU costs about 5.8 ns per float32 value (45.6 ms for DDDG's masker noise,
256 x 80 x 384 values, drawn twice per paper-recipe update), the hash about 0.3 ns. The Gumbel draws
of one such call took 11.0 ms in one pass against 23.5 ms for the uniform pass followed by PyTorch's
in-place logs and negations (one AMD EPYC core, ``benchmarks/recurrent_softmax.py``). Tested: range,
moments, no correlation between neighbouring draws, determinism, thread independence, and the
Gumbel draws against -log(-log(u)) of the same uniforms.
"""
from __future__ import annotations

from pathlib import Path

import numba as nb
import numpy as np
import torch
from numba import types
from numba.extending import overload

from .cpu_kernels import KERNEL_DTYPES, drop_stale_kernel_cache, run_chunked
from .fast_math import log

__all__ = ["gumbel_noise", "mix32", "uniform_open", "unit_interval"]

# the Gumbel kernel inlines fast_math.py's logarithm (see cpu_kernels.drop_stale_kernel_cache)
drop_stale_kernel_cache(__file__, Path(__file__).with_name("fast_math.py"))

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


@nb.njit(inline="always")
def row_key(seed, r):
    """The counter key of row r: mix32(seed + r GOLDEN)."""
    return mix32(_U(_U(seed) + _U(r) * _U(GOLDEN)))


@nb.njit(inline="always")
def value_hash(key, j):
    """The 32-bit hash of value j of the row with ``key``: mix32(key + j) (uint32)."""
    return mix32(_U(key + _U(j)))


@nb.njit(inline="always")
def draw(key, j):
    """Value j of the row with ``key``: unit_interval(value_hash(key, j)) (float64)."""
    return unit_interval(value_hash(key, j))


@nb.njit(fastmath=True, cache=True, nogil=True)
def _uniform_range(seed, out, r0, r1):
    """out (R, M) <- draw(row_key(seed, r), j), rows [r0, r1)."""
    for r in range(r0, r1):
        key, o = row_key(seed, r), out[r]
        for j in range(out.shape[1]):
            o[j] = draw(key, j)


def uniform_open(shape: tuple, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Uniform draws in (0, 1) of ``shape`` (at least one axis; the last is the counter's j), float32/float64."""
    return _draw(_uniform_range, "uniform_open", shape, dtype)


def _in_dtype_of(x, arr):
    """x (float64) in ``arr``'s float type, inside kernels."""
    return x


@overload(_in_dtype_of, inline="always")
def _in_dtype_of_overload(x, arr):
    if arr.dtype == types.float32:
        return lambda x, arr: np.float32(x)
    return lambda x, arr: x


@nb.njit(fastmath=True, cache=True, nogil=True, error_model="numpy")
def _gumbel_range(seed, out, r0, r1):
    """out (R, M) <- -log(-log(u)), u = draw(row_key(seed, r), j) in out's float type, rows [r0, r1)."""
    for r in range(r0, r1):
        key, o = row_key(seed, r), out[r]
        for j in range(out.shape[1]):
            o[j] = -log(-log(_in_dtype_of(draw(key, j), out)))     # u exact in float32


def _draw(kernel, name: str, shape: tuple, dtype: torch.dtype) -> torch.Tensor:
    """Check ``shape`` and ``dtype``, take one seed from torch's generator, fill rows of the last axis by ``kernel``."""
    if dtype not in KERNEL_DTYPES:
        raise ValueError(f"{name}: dtype must be float32 or float64; got {dtype}")
    shape = tuple(int(s) for s in shape)
    if len(shape) < 1 or min(shape) < 0:
        raise ValueError(f"{name}: need a shape of at least one non-negative axis; got {shape}")
    seed = np.uint32(int(torch.randint(0, 2 ** 31 - 1, (1,))))
    out = np.empty((int(np.prod(shape[:-1], dtype=np.int64)), shape[-1]), dtype=np.float32 if dtype == torch.float32 else np.float64)
    if out.size:
        run_chunked(kernel, len(out), (seed, out))
    return torch.from_numpy(out).view(shape)


def gumbel_noise(shape: tuple, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Gumbel(0, 1) draws of ``shape``: -log(-log(u)) of the draws u that ``uniform_open`` gives for the same seed.

    One fused pass (float32: ``fast_math.log_f32``, so the values equal ``-log(-log(uniform_open))`` to rounding;
    float64: libm). u lies in [2^-24, 1 - 2^-24], so both logarithms see positive normal arguments.
    """
    return _draw(_gumbel_range, "gumbel_noise", shape, dtype)
