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


@pytest.mark.parametrize("shape, dtype", [((), torch.float32), ((3, -1), torch.float32), ((3, 4), torch.int32)])
def test_bad_shapes_and_dtypes_are_refused(shape, dtype):
    with pytest.raises(ValueError, match="uniform_open"):
        uniform_open(shape, dtype)


def test_empty_shapes_give_empty_tensors():
    assert uniform_open((0, 5)).shape == (0, 5) and uniform_open((4, 0)).shape == (4, 0)
