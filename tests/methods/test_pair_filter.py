"""DWCN's fused wavelet-pair kernel against its PyTorch twin: values and gradients of x and w to rounding."""
from __future__ import annotations

import numpy as np
import pytest
import pywt
import torch

from scorelm.methods import pair_filter as pf
from scorelm.methods.pair_filter import pair_filter, pair_filter_length, pair_filter_ref
from twin_checks import outputs_and_grads


def _case(b, c, n, taps, dtype, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(b, c, n, generator=g, dtype=dtype, requires_grad=True)
    w = torch.randn(2 * c, 1, taps, generator=g, dtype=dtype, requires_grad=True)
    gy = torch.randn(b, 2 * c, pair_filter_length(n, taps), generator=g, dtype=dtype)
    return x, w, gy


@pytest.mark.parametrize("taps", [2, 4, 8])
@pytest.mark.parametrize("n", [1, 2, 9, 64, 101])
def test_outputs_and_gradients_of_x_and_w_match_the_twin_in_float64(n, taps):
    x, w, gy = _case(3, 2, n, taps, torch.float64, seed=n + taps)
    ya, ga = outputs_and_grads(pair_filter, [x, w], gy)
    yb, gb = outputs_and_grads(pair_filter_ref, [x, w], gy)
    assert ya.shape == yb.shape == (3, 4, pair_filter_length(n, taps))
    torch.testing.assert_close(ya, yb, rtol=1e-12, atol=1e-12)
    for a, b in zip(ga, gb):
        torch.testing.assert_close(a, b, rtol=1e-11, atol=1e-11)


def test_float32_at_a_dwcn_stage_size_matches_the_twin_to_rounding():
    x, w, gy = _case(20, 16, 1934, 8, torch.float32)         # more samples than one chunk
    ya, ga = outputs_and_grads(pair_filter, [x, w], gy)
    yb, gb = outputs_and_grads(pair_filter_ref, [x, w], gy)
    torch.testing.assert_close(ya, yb, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(ga[0], gb[0], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(ga[1], gb[1], rtol=1e-4, atol=1e-3)   # sums over 20 x 967 products


def test_reversed_db4_filters_give_one_pywt_dwt_step():
    sig = np.random.default_rng(0).normal(size=(2, 3, 101))
    wav = pywt.Wavelet("db4")
    w = torch.tensor(np.stack([wav.dec_lo[::-1], wav.dec_hi[::-1]] * 3)[:, None, :])
    y = pair_filter(torch.from_numpy(sig), w).numpy()
    lo, hi = pywt.dwt(sig, "db4", mode="zero", axis=-1)
    np.testing.assert_allclose(y[:, :3], lo, atol=1e-12)
    np.testing.assert_allclose(y[:, 3:], hi, atol=1e-12)


def test_an_input_without_gradient_gets_the_twins_filter_gradient_and_no_input_gradient():
    x, w, gy = _case(20, 4, 301, 8, torch.float64, seed=3)
    x = x.detach()                                          # the first layer: its input is the data
    pair_filter(x, w).backward(gy)
    fast_w = w.grad.clone()
    w.grad = None
    pair_filter_ref(x, w).backward(gy)
    assert x.grad is None
    torch.testing.assert_close(fast_w, w.grad, rtol=1e-11, atol=1e-11)


def test_results_do_not_depend_on_the_thread_count():
    x, w, gy = _case(40, 3, 77, 8, torch.float32)
    old = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        y1, g1 = outputs_and_grads(pair_filter, [x, w], gy)
        torch.set_num_threads(2)
        y2, g2 = outputs_and_grads(pair_filter, [x, w], gy)
    finally:
        torch.set_num_threads(old)
    assert torch.equal(y1, y2) and all(torch.equal(a, b) for a, b in zip(g1, g2))


def test_other_dtypes_use_the_twin(monkeypatch):
    monkeypatch.setattr(pf._PairFilterCPU, "apply", lambda *a: pytest.fail("fast path taken"))
    x = torch.randn(2, 3, 20, dtype=torch.bfloat16)
    w = torch.randn(6, 1, 8, dtype=torch.bfloat16)
    assert torch.equal(pair_filter(x, w), pair_filter_ref(x, w))


@pytest.mark.parametrize("x, w", [
    (torch.zeros(2, 3), torch.zeros(6, 1, 8)),
    (torch.zeros(2, 3, 10), torch.zeros(5, 1, 8)),
    (torch.zeros(2, 3, 10), torch.zeros(6, 2, 8)),
    (torch.zeros(2, 3, 10), torch.zeros(6, 1, 1)),
])
def test_wrong_shapes_are_refused_naming_both_shapes(x, w):
    with pytest.raises(ValueError, match="need x"):
        pair_filter(x, w)
