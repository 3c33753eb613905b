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

__all__ = ["numerics", "numerics_note", "describe"]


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
    """What decides the rounding here: {"machine", "cpu", "numpy", "numpy_simd", "blas", "numba_cpu"}.

    ``numpy_simd`` lists numpy's dispatch targets this CPU supports (for example ``["X86_V3"]``);
    ``blas`` is the BLAS library and the kernel family it chose (for example ``"openblas Haswell"``);
    ``numba_cpu`` is the CPU name numba compiles for. Entries that cannot be read are ``"unknown"``.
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
        from llvmlite import binding

        out["numba_cpu"] = binding.get_host_cpu_name()
    except Exception:
        out["numba_cpu"] = "unknown"
    return out


def numerics_note(recorded: dict | None) -> str:
    """A sentence comparing the numerics a record or store carries with this machine's, for mismatch errors."""
    here = numerics()
    if not recorded:
        return (f"the other data carries no record of the machine that made it; this machine is {describe(here)}. "
                "The same campaign regenerated on a CPU of another SIMD level or BLAS kernel family differs "
                "in rounding and gets another data identity (see scorelm.numerics)")
    if all(recorded.get(k) == here.get(k) for k in ("numpy_simd", "blas", "numba_cpu")):
        return f"both were made with the same numerics ({describe(here)}), so the inputs themselves differ"
    return (f"they were made with other numerics ({describe(recorded)}; this machine: {describe(here)}), which alone "
            "changes the last bits of a regenerated campaign (see scorelm.numerics)")


def describe(n: dict | None) -> str:
    """One line naming the SIMD level, BLAS kernels and numba target of :func:`numerics`-style ``n``."""
    if not n:
        return "machine not recorded"
    simd = n.get("numpy_simd")
    simd = "+".join(simd) if isinstance(simd, list) else str(simd)
    return f"numpy {simd or 'baseline'}, {n.get('blas')}, numba {n.get('numba_cpu')}"
