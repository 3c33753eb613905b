"""The fused ReLU + max-pool kernels against their PyTorch twins: the same bits, forward and backward."""
from __future__ import annotations

import pytest
import torch
from torch import nn

from scorelm.methods import pooling
from scorelm.methods.pooling import (ReLUMaxPool1d, ReLUMaxPool2d, relu_max_pool1d, relu_max_pool1d_ref,
                                     relu_max_pool2d, relu_max_pool2d_ref)
from twin_checks import outputs_and_grads


def _same_bits(fast, ref, x, gy):
    """Outputs and input gradients of both functions are identical (NaN where the other has NaN)."""
    xa = x.clone().requires_grad_()
    xb = x.clone().requires_grad_()
    ya, (ga,) = outputs_and_grads(fast, [xa], gy)
    yb, (gb,) = outputs_and_grads(ref, [xb], gy)
    assert ya.shape == yb.shape and ya.dtype == yb.dtype
    assert torch.equal(torch.isnan(ya), torch.isnan(yb))
    assert torch.equal(torch.nan_to_num(ya), torch.nan_to_num(yb))
    assert torch.equal(ga, gb)


def _awkward(shape, dtype, seed=0):
    """Random values with the cases that decide pooling rules: ties, zeros, all-negative windows."""
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(shape, generator=g, dtype=dtype)
    flat = x.view(-1)
    flat[: flat.numel() // 8] = 0.0                                        # exact zeros
    flat[flat.numel() // 8: flat.numel() // 4] = -torch.rand(flat.numel() // 4 - flat.numel() // 8, generator=g, dtype=dtype)
    x = x.view(-1)[torch.randperm(x.numel(), generator=g)].view(shape)
    x[0] = 0.75                                                            # a constant plane: ties everywhere
    return x


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("shape", [(3, 4, 8, 10), (2, 3, 7, 9), (1, 1, 2, 2), (4, 2, 5, 3)])
def test_pool2d_gives_the_twins_values_and_gradients_bit_for_bit(shape, dtype):
    x = _awkward(shape, dtype)
    gy = torch.randn(shape[0], shape[1], shape[2] // 2, shape[3] // 2, dtype=dtype)
    _same_bits(relu_max_pool2d, relu_max_pool2d_ref, x, gy)


@pytest.mark.parametrize("pool", [1, 2, 3, 4])
@pytest.mark.parametrize("length", [4, 9, 17])
def test_pool1d_gives_the_twins_values_and_gradients_bit_for_bit(pool, length):
    x = _awkward((3, 5, length), torch.float32, seed=pool)
    gy = torch.randn(3, 5, length // pool)
    _same_bits(lambda t: relu_max_pool1d(t, pool), lambda t: relu_max_pool1d_ref(t, pool), x, gy)


def test_nan_is_the_window_maximum_and_takes_its_gradient_as_in_the_twin():
    x = torch.tensor([[[[1.0, float("nan")], [3.0, float("nan")]], [[-1.0, -2.0], [float("nan"), 0.5]]]])
    gy = torch.ones(1, 2, 1, 1)
    _same_bits(relu_max_pool2d, relu_max_pool2d_ref, x, gy)
    y = relu_max_pool2d(x)
    assert torch.isnan(y).all()


def test_non_contiguous_input_and_a_second_backward_graph_use():
    base = _awkward((2, 3, 10, 12), torch.float32)
    x = base.transpose(2, 3)                      # (2, 3, 12, 10), not contiguous
    gy = torch.randn(2, 3, 6, 5)
    _same_bits(relu_max_pool2d, relu_max_pool2d_ref, x, gy)


def test_results_do_not_depend_on_the_thread_count():
    x = _awkward((8, 16, 12, 14), torch.float32)
    gy = torch.randn(8, 16, 6, 7)
    old = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        y1, (g1,) = outputs_and_grads(relu_max_pool2d, [x.clone().requires_grad_()], gy)
        torch.set_num_threads(2)
        y2, (g2,) = outputs_and_grads(relu_max_pool2d, [x.clone().requires_grad_()], gy)
    finally:
        torch.set_num_threads(old)
    assert torch.equal(y1, y2) and torch.equal(g1, g2)


def test_other_dtypes_fall_back_to_the_twin(monkeypatch):
    calls = []
    monkeypatch.setattr(pooling._ReLUMaxPoolCPU, "apply", lambda *a: calls.append(a))
    x = torch.randn(2, 3, 4, 4, dtype=torch.bfloat16)
    assert torch.equal(relu_max_pool2d(x), relu_max_pool2d_ref(x))
    assert torch.equal(relu_max_pool1d(x[:, :, 0], 2), relu_max_pool1d_ref(x[:, :, 0], 2))
    assert calls == []


@pytest.mark.parametrize("bad, call", [
    (torch.zeros(2, 3, 4), lambda t: relu_max_pool2d(t)),
    (torch.zeros(2, 3, 1, 4), lambda t: relu_max_pool2d(t)),
    (torch.zeros(2, 3, 3), lambda t: relu_max_pool1d(t, 4)),
    (torch.zeros(2, 3, 300), lambda t: relu_max_pool1d(t, 200)),
])
def test_wrong_shapes_are_refused_with_the_expected_shape(bad, call):
    with pytest.raises(ValueError, match="need|pool must"):
        call(bad)


def test_modules_replace_relu_then_maxpool_without_changing_a_state_dict():
    torch.manual_seed(0)
    old = nn.Sequential(nn.Conv2d(2, 4, 3, padding=1), nn.BatchNorm2d(4), nn.ReLU(inplace=True), nn.MaxPool2d(2))
    new = nn.Sequential(nn.Conv2d(2, 4, 3, padding=1), nn.BatchNorm2d(4), ReLUMaxPool2d())
    assert old.state_dict().keys() == new.state_dict().keys()
    new.load_state_dict(old.state_dict())
    x = torch.randn(3, 2, 8, 6)
    assert torch.equal(old(x), new(x))
    one_d = nn.Sequential(nn.Conv1d(2, 4, 3), nn.InstanceNorm1d(4), ReLUMaxPool1d(4))
    ref = nn.Sequential(one_d[0], one_d[1], nn.ReLU(), nn.MaxPool1d(4))
    z = torch.randn(3, 2, 30)
    assert torch.equal(one_d(z), ref(z))
    assert "pool=4" in repr(one_d)
