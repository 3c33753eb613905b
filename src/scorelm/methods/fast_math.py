"""Vectorisable float32 exponential and logarithm for the numba kernels (inlined; no libm calls).

numba compiles ``math.exp`` / ``math.log`` on float32 to scalar libm calls, which keep a loop from
vectorising; these are polynomial forms that LLVM turns into packed AVX2 / AVX-512 code.

* ``exp_f32(x)``: x = k ln2 + r, |r| <= ln2 / 2, exp(r) by a degree-6 polynomial, times 2^k built in
  the exponent bits. Relative error below 3e-7 for |x| <= 20 and below 5e-7 over its clamp range
  [-87, 88] (``tests/methods/score/test_scan.py``). Every integer step is kept int32: numba types
  int32 - int32 as int64, and int64 -> float32 has no packed AVX2 conversion, so one unwrapped step
  made LLVM convert lane by lane (2.7x slower, same bits; measured in the SCORE scan).
* ``log_f32(x)`` for positive normal float32 x: x = m 2^e with m in [sqrt(1/2), sqrt(2)), read from
  the bits; log m = 2 atanh(s), s = (m - 1) / (m + 1), |s| <= 0.172, by its odd series to s^9
  (truncation below 1e-9); e ln2 added in two parts. Relative error below 3e-7 where |log x| >= 0.1,
  absolute error below 3e-8 elsewhere (``tests/methods/test_fast_math.py``). Zero, negative,
  subnormal, infinite and NaN inputs give meaningless values: callers guarantee the domain.
* ``exp`` / ``log``: type-dispatched forms for kernels compiled for float32 and float64 alike
  (float32: the polynomials above; float64: libm).

Users: the SCORE and RadrNet scans (``score/scan.py``, ``score/gated_scan.py``), DDDG's recurrent
softmax (``recurrent_softmax.py``) and its Gumbel noise (``counter_random.py``). Those modules drop
their cached kernels when this file changes (``cpu_kernels.drop_stale_kernel_cache``), since numba
checks only a kernel's own module for staleness.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic, overload

__all__ = ["exp", "exp_f32", "f32_as_i32", "i32_as_f32", "log", "log_f32"]


@intrinsic
def i32_as_f32(typingctx, x):
    """Reinterpret the bits of an int32 as a float32 (LLVM bitcast; vectorises)."""
    sig = types.float32(types.int32)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.FloatType())

    return sig, codegen


@intrinsic
def f32_as_i32(typingctx, x):
    """Reinterpret the bits of a float32 as an int32 (LLVM bitcast; vectorises)."""
    sig = types.int32(types.float32)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(32))

    return sig, codegen


@nb.njit(inline="always", fastmath=True, error_model="numpy")
def exp_f32(x):
    """exp(x) in float32: x = k ln2 + r, |r| <= ln2/2, exp(r) by a degree-6 polynomial."""
    x = min(max(x, np.float32(-87.0)), np.float32(88.0))
    v = x * np.float32(1.4426950408889634) + np.float32(0.5)
    # truncation, then floor(v) = ki - (ki > v) (no libm call); integer steps kept int32 (see above)
    ki = np.int32(v)
    ki = np.int32(ki - np.int32(np.float32(ki) > v))
    k = np.float32(ki)
    r = x - k * np.float32(0.693145751953125) - k * np.float32(1.428606765330187e-06)
    p = np.float32(1.0 / 720.0)
    p = p * r + np.float32(1.0 / 120.0)
    p = p * r + np.float32(1.0 / 24.0)
    p = p * r + np.float32(1.0 / 6.0)
    p = p * r + np.float32(0.5)
    p = p * r + np.float32(1.0)
    p = p * r + np.float32(1.0)
    return p * i32_as_f32(np.int32(np.int32(ki + np.int32(127)) << np.int32(23)))


@nb.njit(inline="always", fastmath=True, error_model="numpy")
def log_f32(x):
    """log(x) in float32 for positive normal x: exponent from the bits, log of the mantissa by 2 atanh((m-1)/(m+1))."""
    bits = f32_as_i32(x)
    e = np.int32(np.int32(bits >> np.int32(23)) - np.int32(127))
    m = i32_as_f32(np.int32(np.int32(bits & np.int32(0x7FFFFF)) | np.int32(0x3F800000)))   # [1, 2)
    # halve m above sqrt(2) by arithmetic, not a branch (a conditional expression inlined into kernels
    # trips numba's SSA checks): m in [sqrt(1/2), sqrt(2)); both products are exact
    big = np.int32(m > np.float32(1.4142135))
    m = m * (np.float32(1.0) - np.float32(0.5) * np.float32(big))
    e = np.int32(e + big)
    s = (m - np.float32(1.0)) / (m + np.float32(1.0))
    s2 = s * s
    p = np.float32(2.0 / 9.0)
    p = p * s2 + np.float32(2.0 / 7.0)
    p = p * s2 + np.float32(2.0 / 5.0)
    p = p * s2 + np.float32(2.0 / 3.0)
    p = p * s2 + np.float32(2.0)
    k = np.float32(e)
    return k * np.float32(0.693145751953125) + (s * p + k * np.float32(1.428606765330187e-06))


def _float_dispatch(name: str, f32, libm, doc: str):
    """A function for kernels compiled in float32 and float64 alike: ``f32`` on float32 arguments, ``libm`` otherwise."""
    def fn(x):
        return libm(x)

    @overload(fn, inline="always")
    def _overload(x):
        if isinstance(x, types.Float) and x.bitwidth == 32:
            return lambda x: f32(x)
        return lambda x: libm(x)

    fn.__name__ = fn.__qualname__ = name
    fn.__doc__ = doc
    return fn


exp = _float_dispatch("exp", exp_f32, math.exp,
                      "Type-dispatched exponential for the kernels (float32: polynomial, float64: libm).")
log = _float_dispatch("log", log_f32, math.log,
                      "Type-dispatched logarithm for the kernels (float32: polynomial, positive normal x; float64: libm).")
