"""The shared plumbing of the fused CPU kernels: chunked threading, chunk-ordered partial sums,
the fast-path predicate and the numba cache-staleness guard."""
from __future__ import annotations

import os

import numpy as np
import pytest
import torch

from scorelm.methods.cpu_kernels import (CHUNK, as_array, chunk_partials, cpu_float, drop_stale_kernel_cache, run_chunked,
                                         sum_partials)


@pytest.mark.parametrize("threads", [1, 2, 3])
@pytest.mark.parametrize("n", [1, CHUNK - 1, CHUNK, 3 * CHUNK + 5])
def test_every_row_is_visited_once_in_runs_of_whole_chunks(n, threads):
    seen = np.zeros(n, np.int64)
    calls = []

    def kernel(out, b0, b1):
        calls.append((b0, b1))
        out[b0:b1] += 1

    old = torch.get_num_threads()
    try:
        torch.set_num_threads(threads)
        run_chunked(kernel, n, (seen,))
    finally:
        torch.set_num_threads(old)
    assert (seen == 1).all()
    assert len(calls) == min(threads, -(-n // CHUNK))
    assert all(b0 % CHUNK == 0 for b0, _ in calls)


def test_a_kernel_error_reaches_the_caller():
    def kernel(b0, b1):
        raise RuntimeError(f"rows {b0}-{b1}")

    old = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        with pytest.raises(RuntimeError, match="rows"):
            run_chunked(kernel, 4 * CHUNK, ())
    finally:
        torch.set_num_threads(old)


def test_partials_are_per_chunk_and_summed_in_float64():
    p = chunk_partials(2 * CHUNK + 1, (2, 3), np.float32)
    assert p.shape == (3, 2, 3) and p.dtype == np.float32 and not p.any()
    p[:, 0, 0] = [1e8, 1.0, -1e8]                    # float32 addition in this order would lose the 1
    total = sum_partials(p, torch.float32)
    assert total.dtype == torch.float32 and total[0, 0].item() == 1.0


def test_cpu_float_takes_non_empty_cpu_float32_and_float64_with_matching_parameters():
    x = torch.zeros(2, 3)
    assert cpu_float(x) and cpu_float(x.double(), None, torch.zeros(3, dtype=torch.float64))
    assert not cpu_float(x, torch.zeros(3, dtype=torch.float64))
    assert not cpu_float(x.to(torch.bfloat16)) and not cpu_float(torch.zeros(0, 3))
    assert not cpu_float(torch.zeros(2, 3, dtype=torch.int64))


def test_as_array_is_contiguous_and_detached():
    t = torch.arange(6.0, requires_grad=True).view(2, 3).t()
    a = as_array(t)
    assert a.flags.c_contiguous and a.shape == (3, 2)
    np.testing.assert_array_equal(a, t.detach().numpy())


def test_kernel_cache_indexes_older_than_any_helper_module_are_dropped_and_newer_ones_kept(tmp_path):
    module, helper, other_helper = tmp_path / "gated_scan.py", tmp_path / "scan.py", tmp_path / "cpu_kernels.py"
    for f in (module, helper, other_helper):
        f.write_text("")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    stale, fresh = cache / "gated_scan._forward_range-1.py311.nbi", cache / "gated_scan._backward_range-2.py311.nbi"
    between = cache / "gated_scan._conv-4.py311.nbi"
    other = cache / "scan._forward_range-3.py311.nbi"
    for p in (stale, fresh, between, other):
        p.write_text("")
    os.utime(stale, (1_000, 1_000))
    os.utime(helper, (2_000, 2_000))
    os.utime(between, (2_500, 2_500))
    os.utime(other_helper, (2_800, 2_800))
    os.utime(fresh, (3_000, 3_000))
    os.utime(other, (1_000, 1_000))
    assert drop_stale_kernel_cache(module, helper) == [stale]
    assert sorted(drop_stale_kernel_cache(module, helper, other_helper)) == [between]
    assert fresh.exists() and other.exists()
    assert drop_stale_kernel_cache(module, tmp_path / "missing.py") == []


def _module_kernels():
    """Every numba dispatcher defined at module level anywhere in scorelm: (qualified name, dispatcher)."""
    import importlib
    import pkgutil

    import scorelm
    from numba.core.registry import CPUDispatcher

    found = []
    for info in pkgutil.walk_packages(scorelm.__path__, "scorelm."):
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == module.__name__:
                found.append((f"{module.__name__}.{name}", obj))
    return found


def test_every_cached_numba_kernel_is_a_gil_free_entry_point_and_every_other_one_is_inlined():
    """A helper compiled and cached on its own made the caller's bits depend on whether numba compiled
    or loaded its cache (the plain scan's backward did); helpers are inlined into the cached kernels."""
    from numba.core.caching import NullCache

    kernels = _module_kernels()
    assert len(kernels) > 20
    for name, kernel in kernels:
        cached = not isinstance(kernel._cache, NullCache)
        if cached:
            assert kernel.targetoptions.get("nogil"), f"{name}: a cached kernel should be a nogil entry point"
            assert kernel.targetoptions.get("inline", "never") == "never", name
        else:
            assert kernel.targetoptions.get("inline") == "always", f"{name}: an uncached helper should be inline='always'"
