"""BatchNorm - ReLU - MaxPool2d(2) as one fused kernel pair against the chained twins: values, gradients
and running statistics to rounding; the forward's values are the chained fused kernels' own."""
from __future__ import annotations

import pytest
import torch
from torch import nn

from scorelm.methods import bn_relu_pool as bnp
from scorelm.methods.batch_norm import BatchNorm2d, batch_norm_train
from scorelm.methods.bn_relu_pool import BNReLUPool2d, bn_relu_pool2d, bn_relu_pool2d_ref
from scorelm.methods.pooling import relu_max_pool2d
from twin_checks import check_trains_and_evaluates_like, outputs_and_grads

TOL = {torch.float32: dict(rtol=2e-5, atol=2e-5), torch.float64: dict(rtol=1e-10, atol=1e-10)}


def _case(shape, dtype, seed):
    g = torch.Generator().manual_seed(seed)
    x = (3 * torch.randn(shape, generator=g, dtype=dtype) + 1).requires_grad_()
    w = (torch.rand(shape[1], generator=g, dtype=dtype) + 0.5).requires_grad_()
    b = torch.randn(shape[1], generator=g, dtype=dtype).requires_grad_()
    gy = torch.randn(shape[0], shape[1], shape[2] // 2, shape[3] // 2, generator=g, dtype=dtype)
    return x, w, b, gy


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("shape", [(8, 3, 6, 8), (5, 2, 9, 11), (3, 4, 2, 2), (1, 2, 7, 34), (4, 3, 16, 120)])
def test_values_gradients_and_statistics_match_the_chained_twins(shape, dtype):
    x, w, b, gy = _case(shape, dtype, seed=sum(shape))
    ya, ga = outputs_and_grads(lambda *a: bn_relu_pool2d(*a, 1e-5)[0], [x, w, b], gy)
    yb, gb = outputs_and_grads(lambda *a: bn_relu_pool2d_ref(*a, 1e-5)[0], [x, w, b], gy)
    assert ya.shape == yb.shape == gy.shape
    torch.testing.assert_close(ya, yb, **TOL[dtype])
    for a, r in zip(ga, gb):
        torch.testing.assert_close(a, r, **TOL[dtype])
    _, mean, var = bn_relu_pool2d(x, w, b, 1e-5)
    _, mean_r, var_r = bn_relu_pool2d_ref(x, w, b, 1e-5)
    torch.testing.assert_close(mean.to(dtype), mean_r, **TOL[dtype])
    torch.testing.assert_close(var.to(dtype), var_r, **TOL[dtype])


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_the_forward_gives_the_bits_of_batch_norm_then_relu_max_pool(dtype):
    x, w, b, _ = _case((6, 5, 12, 30), dtype, seed=1)
    y, mean, var = bn_relu_pool2d(x, w, b, 1e-5)
    y_bn, mean_bn, var_bn = batch_norm_train(x, w, b, 1e-5)
    assert torch.equal(y, relu_max_pool2d(y_bn)) and torch.equal(mean, mean_bn) and torch.equal(var, var_bn)


def test_ties_give_the_gradient_to_the_first_maximum_of_the_window_as_the_twin_does():
    base = torch.tensor([[1.0, 1.0], [1.0, 0.5]]).repeat(3, 4)               # every window: three equal maxima
    x = torch.stack([base, -base, base * 2]).view(1, 3, 6, 8).repeat(2, 1, 1, 1).requires_grad_()
    w, b = torch.ones(3, requires_grad=True), torch.zeros(3, requires_grad=True)
    gy = torch.randn(2, 3, 3, 4)
    ya, ga = outputs_and_grads(lambda *a: bn_relu_pool2d(*a, 1e-5)[0], [x, w, b], gy)
    yb, gb = outputs_and_grads(lambda *a: bn_relu_pool2d_ref(*a, 1e-5)[0], [x, w, b], gy)
    torch.testing.assert_close(ya, yb)
    for a, r in zip(ga, gb):
        torch.testing.assert_close(a, r, rtol=2e-5, atol=2e-5)


def test_results_do_not_depend_on_the_thread_count():
    x, w, b, gy = _case((6, 5, 8, 10), torch.float32, seed=2)
    old = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        y1, g1 = outputs_and_grads(lambda *a: bn_relu_pool2d(*a, 1e-5)[0], [x, w, b], gy)
        torch.set_num_threads(2)
        y2, g2 = outputs_and_grads(lambda *a: bn_relu_pool2d(*a, 1e-5)[0], [x, w, b], gy)
    finally:
        torch.set_num_threads(old)
    assert torch.equal(y1, y2) and all(torch.equal(a, c) for a, c in zip(g1, g2))


@pytest.mark.parametrize("momentum", [0.1, None])
def test_the_module_trains_and_evaluates_like_batchnorm2d_relu_maxpool2d(momentum):
    torch.manual_seed(0)
    ours, ref_bn = BNReLUPool2d(4, momentum=momentum), nn.BatchNorm2d(4, momentum=momentum)
    ref = nn.Sequential(ref_bn, nn.ReLU(), nn.MaxPool2d(2))
    check_trains_and_evaluates_like(ours, ref, ref_bn, (6, 4, 6, 9), (6, 4, 3, 4), (2, 4, 4, 4), TOL[torch.float32])


def test_other_dtypes_and_evaluation_take_the_unfused_path(monkeypatch):
    monkeypatch.setattr(bnp._BNReLUPoolCPU, "apply", lambda *a: pytest.fail("fused path taken"))
    x = torch.randn(4, 2, 6, 6, dtype=torch.bfloat16)
    y, _, _ = bn_relu_pool2d(x, None, None, 1e-5)
    assert torch.equal(y, bn_relu_pool2d_ref(x, None, None, 1e-5)[0])
    m = BNReLUPool2d(2).eval()
    assert m(torch.randn(3, 2, 4, 4)).shape == (3, 2, 2, 2)
    assert isinstance(m, BatchNorm2d)


@pytest.mark.parametrize("bad", [torch.zeros(2, 3, 5), torch.zeros(2, 3, 1, 6), torch.zeros(2, 3, 6, 1)])
def test_wrong_shapes_are_refused_with_the_expected_shape(bad):
    with pytest.raises(ValueError, match=r"need \(N, C, H, W\) with H, W >= 2"):
        bn_relu_pool2d(bad, None, None, 1e-5)
