"""Plumbing shared by the project's fused CPU kernels (numba), so each kernel module keeps only its maths.

* ``cpu_float(x, *others)``: the fast-path test every kernel module applies before it hands a
  tensor to numba: a non-empty CPU float32/float64 tensor, and the other tensors (parameters;
  ``None`` allowed) of the same dtype. Anything else goes to the module's PyTorch twin.
* ``as_array(t)``: a C-contiguous numpy view (or copy) of a CPU tensor, detached.
* ``run_chunked(kernel, n, args)``: calls ``kernel(*args, b0, b1)`` over contiguous runs of whole
  ``CHUNK``-sized chunks of the leading axis, spread over up to ``torch.get_num_threads()``
  Python threads (the kernels release the GIL; numba's own threading layer would reset torch's
  OpenMP thread count).
* ``chunk_partials`` / ``sum_partials``: parameter-gradient sums kept per chunk and added in chunk
  order (float64 accumulation), so a kernel's result is the same for every thread count.
* ``drop_stale_kernel_cache(module, *helpers)``: numba keys a cached kernel on the source stamp
  of its own module only; a kernel that inlines helpers from, or reads a global constant of,
  another module (``CHUNK`` here, the exponential of ``score/scan.py``) would keep stale machine
  code after an edit there. Removing the kernel module's cache indexes that are older than a
  helper makes those kernels compile afresh.

Users: the selective scans of SCORE and RadrNet-DS-CI (``score/scan.py``, ``score/gated_scan.py``)
and the competitors' fused layers (``pooling.py``, ``batch_norm.py``, ``bn_relu_pool.py``,
``pair_filter.py``, ``dropout.py``, ``recurrent_softmax.py``, ``counter_random.py``). Their float32
exponential and logarithm live in ``fast_math.py``.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable, Optional

import numpy as np
import torch

__all__ = ["CHUNK", "as_array", "chunk_partials", "cpu_float", "drop_stale_kernel_cache", "run_chunked", "sum_partials"]

CHUNK = 16   # rows (sequences, samples) per work item; partial sums are kept per chunk and added in chunk order

KERNEL_DTYPES = (torch.float32, torch.float64)


def cpu_float(x: torch.Tensor, *others: Optional[torch.Tensor]) -> bool:
    """True when ``x`` is a non-empty CPU float32/float64 tensor and every non-None tensor of ``others``
    has its dtype: what the numba kernels take."""
    return (x.device.type == "cpu" and x.dtype in KERNEL_DTYPES and x.numel() > 0
            and all(t is None or t.dtype == x.dtype for t in others))


def as_array(t: torch.Tensor) -> np.ndarray:
    """C-contiguous numpy array of a CPU tensor's values (a view where the tensor already is contiguous)."""
    return np.ascontiguousarray(t.detach().cpu().numpy())


def run_chunked(kernel: Callable, n: int, args: tuple) -> None:
    """Call ``kernel(*args, b0, b1)`` over contiguous runs of whole CHUNKs of the n rows.

    Runs are spread over up to ``torch.get_num_threads()`` threads (the kernels release the
    GIL). Kernels keep parameter-gradient partial sums per chunk, so the result is the same
    for every thread count.
    """
    n_chunks = -(-n // CHUNK)
    threads = max(1, min(torch.get_num_threads(), n_chunks))
    if threads == 1:
        kernel(*args, 0, n)
        return
    edges = [round(k * n_chunks / threads) * CHUNK for k in range(threads + 1)]
    with ThreadPoolExecutor(threads) as pool:
        futures = [pool.submit(kernel, *args, lo, min(hi, n)) for lo, hi in zip(edges[:-1], edges[1:])]
        for f in futures:
            f.result()


def chunk_partials(n: int, shape: tuple, dtype) -> np.ndarray:
    """Zeroed per-chunk partial-sum buffer (n_chunks, *shape) for n rows."""
    return np.zeros((-(-n // CHUNK),) + tuple(shape), dtype)


def sum_partials(partials: np.ndarray, dtype: torch.dtype) -> torch.Tensor:
    """Add per-chunk partials in chunk order (float64 accumulation) -> tensor of ``dtype``."""
    return torch.from_numpy(partials.sum(axis=0, dtype=np.float64)).to(dtype)


def drop_stale_kernel_cache(module_file: str | Path, *helper_files: str | Path) -> list[Path]:
    """Delete the numba cache indexes of ``module_file``'s kernels that are older than any helper file.

    Without its index a kernel compiles afresh and caches again. Only the default cache folder
    (``__pycache__`` beside the module) is checked, not a ``NUMBA_CACHE_DIR``. Missing helpers
    are ignored. Returns the removed index files.
    """
    module_file = Path(module_file)
    stamps = []
    for helper in helper_files:
        try:
            stamps.append(Path(helper).stat().st_mtime)
        except OSError:
            pass
    if not stamps:
        return []
    newest = max(stamps)
    removed = []
    try:
        for index in (module_file.parent / "__pycache__").glob(f"{module_file.stem}.*.nbi"):
            if index.stat().st_mtime < newest:
                index.unlink()
                removed.append(index)
    except OSError:             # a read-only or missing cache folder: numba itself then compiles uncached
        pass
    return removed
