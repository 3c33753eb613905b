"""The counter-based uniform and Gumbel draws: range, moments, independence, determinism, thread independence."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from scorelm.methods.counter_random import gumbel_noise, uniform_open, unit_interval


def test_the_extreme_draws_map_strictly_inside_the_unit_interval_in_float32():
    lo, hi = (np.float32(unit_interval.py_func(np.uint32(h))) for h in (0, 0xFFFFFFFF))
    assert 0.0 < lo < 1e-6 and 1.0 - 1e-6 < hi < 1.0
    assert np.isfinite(-np.log(-np.log(np.array([lo, hi], np.float32)))).all()


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_uniform_draws_lie_strictly_inside_the_unit_interval_with_uniform_moments(dtype):
    torch.manual_seed(0)
    u = uniform_open((64, 3, 1000), dtype)
    assert u.shape == (64, 3, 1000) and u.dtype == dtype
    assert float(u.min()) > 0.0 and float(u.max()) < 1.0
    v = u.double().flatten()
    assert abs(float(v.mean()) - 0.5) < 3e-3 and abs(float(v.var()) - 1 / 12) < 2e-3
    hist = np.histogram(v.numpy(), bins=20, range=(0, 1))[0] / len(v)
    assert np.abs(hist - 0.05).max() < 0.003


def test_neighbouring_values_and_rows_are_uncorrelated():
    torch.manual_seed(1)
    u = uniform_open((200, 2000)).double() - 0.5
    along = float((u[:, 1:] * u[:, :-1]).mean() / u.var())
    across = float((u[1:] * u[:-1]).mean() / u.var())
    assert abs(along) < 0.01 and abs(across) < 0.01


def test_draws_follow_torch_manual_seed_and_not_the_thread_count():
    old = torch.get_num_threads()
    try:
        torch.manual_seed(5)
        torch.set_num_threads(1)
        a = uniform_open((100, 50))
        torch.manual_seed(5)
        torch.set_num_threads(2)
        b = uniform_open((100, 50))
    finally:
        torch.set_num_threads(old)
    assert torch.equal(a, b)
    assert not torch.equal(uniform_open((100, 50)), uniform_open((100, 50)))


def test_gumbel_noise_has_the_gumbel_mean_and_variance_and_is_finite():
    torch.manual_seed(2)
    g = gumbel_noise((50, 20000)).double()
    assert bool(torch.isfinite(g).all())
    assert abs(float(g.mean()) - 0.5772156649) < 0.02
    assert abs(float(g.var()) - math.pi ** 2 / 6) < 0.03


@pytest.mark.parametrize("dtype, tol", [(torch.float32, 2e-6), (torch.float64, 1e-13)])
def test_gumbel_draws_are_minus_log_minus_log_of_the_same_seeds_uniforms_extremes_included(dtype, tol):
    torch.manual_seed(4)
    g = gumbel_noise((40, 3000), dtype)
    torch.manual_seed(4)
    u = uniform_open((40, 3000), dtype).double()
    assert g.dtype == dtype
    torch.testing.assert_close(g.double(), -torch.log(-torch.log(u)), rtol=tol, atol=tol)
    extremes = np.float32([unit_interval.py_func(np.uint32(h)) for h in (0, 0xFFFFFFFF)])   # the grid's two ends
    exact = -np.log(-np.log(extremes.astype(np.float64)))
    np.testing.assert_allclose(_minus_log_minus_log(extremes), exact, rtol=2e-6)


def _minus_log_minus_log(u: np.ndarray) -> np.ndarray:
    """The Gumbel transform as the kernels compute it (fast_math.log_f32 twice), for float32 u."""
    import numba as nb

    from scorelm.methods.fast_math import log_f32

    @nb.njit(fastmath=True, error_model="numpy")
    def apply(x, out):
        for i in range(x.shape[0]):
            out[i] = -log_f32(-log_f32(x[i]))

    out = np.empty_like(u)
    apply(u, out)
    return out


@pytest.mark.parametrize("draw", [uniform_open, gumbel_noise])
@pytest.mark.parametrize("shape, dtype", [((), torch.float32), ((3, -1), torch.float32), ((3, 4), torch.int32)])
def test_bad_shapes_and_dtypes_are_refused(draw, shape, dtype):
    with pytest.raises(ValueError, match=draw.__name__):
        draw(shape, dtype)


def test_empty_shapes_give_empty_tensors():
    assert uniform_open((0, 5)).shape == (0, 5) and uniform_open((4, 0)).shape == (4, 0)
    assert gumbel_noise((0, 5)).shape == (0, 5) and gumbel_noise((4, 0)).shape == (4, 0)
