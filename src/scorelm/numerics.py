"""The floating-point make-up of this machine: what sets the last bits of simulated and extracted data.

The same code, seed and library versions give results that agree to rounding, not to the bit,
on different CPUs:

* numpy dispatches its float32 loops (``sin``, ``cos``, ``exp``) by the CPU's SIMD level
  (``X86_V3`` is AVX2/FMA, ``X86_V4`` AVX-512);
* OpenBLAS picks its matrix kernels by CPU family (``Haswell``, ``SkylakeX``, ...), which sets
  the order of the sums in the simulator's scatterer product;
* numba compiles the front end's and the scan's kernels for the host CPU.

The simulator quantises to ADC counts, so a rounding difference changes an IQ sample only where
the value lies within rounding of a half count: regenerating the paper campaign's first frames
of ``vibration1`` with numpy held to ``X86_V2`` instead of ``X86_V3`` changed 1.9e-5 of the IQ
values by one count (measured on one AMD EPYC machine). That is far below the simulated
receiver noise (8 counts RMS per I and Q component) but changes the token checksum, so the
campaign gets another data identity and runs on it are kept apart from archives of the other one
(``protocol.sweep``, ``protocol.archive``). :func:`numerics` is recorded with token stores and job
records so that such a mismatch can be traced to the machine.
"""
from __future__ import annotations

import platform
from functools import lru_cache

__all__ = ["numerics", "numerics_note", "describe", "avx2_environment"]


@lru_cache(maxsize=1)
def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


@lru_cache(maxsize=1)
def numerics() -> dict:
    """What decides the rounding here: {"machine", "cpu", "numpy", "numpy_simd", "blas", "numba_cpu", "numba_avx512"}.

    ``numpy_simd`` lists numpy's dispatch targets this CPU supports and has not been told to skip
    (for example ``["X86_V3"]``); ``blas`` is the BLAS library and the kernel family it chose (for
    example ``"openblas Haswell"``); ``numba_cpu`` is the CPU name numba compiles for and
    ``numba_avx512`` whether its target features include AVX-512 (both follow ``NUMBA_CPU_NAME`` /
    ``NUMBA_CPU_FEATURES``, see :func:`avx2_environment`; records older than the field lack it).
    Entries that cannot be read are ``"unknown"``.
    """
    import numpy as np

    out = {"machine": platform.machine(), "cpu": _cpu_model(), "numpy": np.__version__}
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

        out["numpy_simd"] = [t for t in __cpu_dispatch__ if __cpu_features__.get(t)]
    except ImportError:                                     # other numpy layouts
        out["numpy_simd"] = "unknown"
    try:
        import threadpoolctl

        blas = [i for i in threadpoolctl.threadpool_info() if i.get("user_api") == "blas"]
        out["blas"] = " ".join(str(blas[0].get(k)) for k in ("internal_api", "architecture")) if blas else "unknown"
    except Exception:                                       # threadpoolctl absent or a library it cannot read
        out["blas"] = "unknown"
    try:
        out["numba_cpu"], features = _numba_target()
        out["numba_avx512"] = "+avx512f" in features.split(",")
    except Exception:
        out["numba_cpu"] = "unknown"
    return out


def _numba_target() -> tuple[str, str]:
    """(CPU name, feature string) numba compiles for: the host's unless NUMBA_CPU_NAME / NUMBA_CPU_FEATURES set them."""
    from llvmlite import binding
    from numba import config

    name = config.CPU_NAME or binding.get_host_cpu_name()
    features = config.CPU_FEATURES if config.CPU_FEATURES is not None else binding.get_host_cpu_features().flatten()
    return name, features


# numpy's dispatch targets that use AVX-512 (numpy 2.x names; older names are ignored where absent)
_NUMPY_AVX512 = ("X86_V4", "AVX512_ICL", "AVX512_SPR", "AVX512F", "AVX512_SKX", "AVX512_CLX", "AVX512_CNL")
# LLVM feature prefixes of the 512-bit and later vector extensions
_LLVM_AVX512 = ("avx512", "amx", "avx10", "avxvnni", "avxifma", "avxneconvert", "avxvnniint")
# numba CPU names with AVX-512, and the nearest target of the same family without it
_NUMBA_AVX2_TARGET = {"znver4": "znver3", "znver5": "znver3"}


def avx2_environment() -> dict[str, str]:
    """Environment that holds an AVX-512 machine to the AVX2 numerics (empty on a machine without AVX-512).

    numpy's AVX-512 dispatch targets off (``NPY_DISABLE_CPU_FEATURES``), OpenBLAS's ``Haswell`` kernels
    (``OPENBLAS_CORETYPE``), numba compiling for an AVX2 target with the host's AVX-512 features off
    (``NUMBA_CPU_NAME``, ``NUMBA_CPU_FEATURES``). Set it before Python starts (numpy and OpenBLAS read it
    at import). On an AMD EPYC with AVX-512 (numba ``znver4``) these settings made ``simulate --profile
    paper --seed 0`` + ``extract`` give ``paper_regen/``'s data identity ``a42ce3d19cac99ee``; with the
    host's numerics that machine gave ``7b5e9767f0dfd814``, and with numpy and OpenBLAS held but numba
    still using AVX-512 ``07e21550c981a94a`` (the front end's kernels round differently in 512-bit lanes).
    """
    from llvmlite import binding
    from numpy._core._multiarray_umath import __cpu_dispatch__

    host = binding.get_host_cpu_features().flatten().split(",")
    if "+avx512f" not in host:
        return {}
    held = [("-" + f[1:]) if f[1:].startswith(_LLVM_AVX512) else f for f in host if f]
    name = binding.get_host_cpu_name()
    return {"NPY_DISABLE_CPU_FEATURES": " ".join(t for t in __cpu_dispatch__ if t in _NUMPY_AVX512),
            "OPENBLAS_CORETYPE": "Haswell",
            "NUMBA_CPU_NAME": _NUMBA_AVX2_TARGET.get(name, "haswell"),
            "NUMBA_CPU_FEATURES": ",".join(held)}


def numerics_note(recorded: dict | None) -> str:
    """A sentence comparing the numerics a record or store carries with this machine's, for mismatch errors."""
    here = numerics()
    if not recorded:
        return (f"the other data carries no record of the machine that made it; this machine is {describe(here)}. "
                "The same campaign regenerated on a CPU of another SIMD level or BLAS kernel family differs "
                "in rounding and gets another data identity (see scorelm.numerics)")
    keys = ("numpy_simd", "blas", "numba_cpu") + (("numba_avx512",) if "numba_avx512" in recorded else ())
    if all(recorded.get(k) == here.get(k) for k in keys):
        return f"both were made with the same numerics ({describe(here)}), so the inputs themselves differ"
    return (f"they were made with other numerics ({describe(recorded)}; this machine: {describe(here)}), which alone "
            "changes the last bits of a regenerated campaign (see scorelm.numerics)")


def describe(n: dict | None) -> str:
    """One line naming the SIMD level, BLAS kernels and numba target of :func:`numerics`-style ``n``."""
    if not n:
        return "machine not recorded"
    simd = n.get("numpy_simd")
    simd = "+".join(simd) if isinstance(simd, list) else str(simd)
    avx512 = {True: " (AVX-512)", False: " (no AVX-512)"}.get(n.get("numba_avx512"), "")
    return f"numpy {simd or 'baseline'}, {n.get('blas')}, numba {n.get('numba_cpu')}{avx512}"
