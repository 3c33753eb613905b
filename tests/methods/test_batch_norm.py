"""The fused batch/instance normalisation against PyTorch: values, gradients and running statistics to rounding."""
from __future__ import annotations

import pytest
import torch
from torch import nn

from scorelm.methods import batch_norm as bnm
from scorelm.methods.batch_norm import BatchNorm1d, BatchNorm2d, InstanceNorm1d, batch_norm_train, batch_norm_train_ref
from twin_checks import check_trains_and_evaluates_like, outputs_and_grads

TOL = {torch.float32: dict(rtol=2e-5, atol=2e-5), torch.float64: dict(rtol=1e-10, atol=1e-10)}


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("shape", [(8, 3, 5, 7), (4, 2, 33), (16, 5), (1, 4, 3, 3)])
def test_values_and_gradients_of_x_w_b_match_pytorch(shape, dtype):
    g = torch.Generator().manual_seed(sum(shape))
    x = (3 * torch.randn(shape, generator=g, dtype=dtype) + 2).requires_grad_()
    w = (torch.rand(shape[1], generator=g, dtype=dtype) + 0.5).requires_grad_()
    b = torch.randn(shape[1], generator=g, dtype=dtype).requires_grad_()
    gy = torch.randn(shape, generator=g, dtype=dtype)
    ya, ga = outputs_and_grads(lambda *a: batch_norm_train(*a, 1e-5)[0], [x, w, b], gy)
    yb, gb = outputs_and_grads(lambda *a: batch_norm_train_ref(*a, 1e-5)[0], [x, w, b], gy)
    torch.testing.assert_close(ya, yb, **TOL[dtype])
    for a, r in zip(ga, gb):
        torch.testing.assert_close(a, r, **TOL[dtype])
    _, mean, var = batch_norm_train(x, w, b, 1e-5)
    _, mean_r, var_r = batch_norm_train_ref(x, w, b, 1e-5)
    torch.testing.assert_close(mean.to(dtype), mean_r, **TOL[dtype])
    torch.testing.assert_close(var.to(dtype), var_r, **TOL[dtype])


@pytest.mark.parametrize("momentum", [0.1, None])
def test_batchnorm2d_trains_and_evaluates_like_pytorchs(momentum):
    torch.manual_seed(0)
    ours, ref = BatchNorm2d(4, momentum=momentum), nn.BatchNorm2d(4, momentum=momentum)
    check_trains_and_evaluates_like(ours, ref, ref, (6, 4, 5, 9), (6, 4, 5, 9), (2, 4, 3, 3), TOL[torch.float32])


def test_batchnorm1d_on_features_and_sequences_and_without_affine():
    for shape in [(10, 6), (5, 6, 11)]:
        ours, ref = BatchNorm1d(6, affine=False), nn.BatchNorm1d(6, affine=False)
        x = torch.randn(shape)
        torch.testing.assert_close(ours(x), ref(x), **TOL[torch.float32])
        torch.testing.assert_close(ours.running_var, ref.running_var, **TOL[torch.float32])


def test_instancenorm1d_matches_pytorchs_in_training_and_evaluation():
    ours, ref = InstanceNorm1d(5), nn.InstanceNorm1d(5)
    x = torch.randn(3, 5, 40) * 4 - 1
    gy = torch.randn(3, 5, 40)
    ya, ga = outputs_and_grads(ours, [x.clone().requires_grad_()], gy)
    yb, gb = outputs_and_grads(ref, [x.clone().requires_grad_()], gy)
    torch.testing.assert_close(ya, yb, **TOL[torch.float32])
    torch.testing.assert_close(ga[0], gb[0], **TOL[torch.float32])
    ours.eval()
    ref.eval()
    torch.testing.assert_close(ours(x), ref(x), **TOL[torch.float32])
    affine = InstanceNorm1d(5, affine=True)
    ref_affine = nn.InstanceNorm1d(5, affine=True)
    with torch.no_grad():
        affine.weight.uniform_(0.5, 2.0)
        affine.bias.normal_()
    ref_affine.load_state_dict(affine.state_dict())
    torch.testing.assert_close(affine(x), ref_affine(x), **TOL[torch.float32])


def test_results_do_not_depend_on_the_thread_count():
    x = torch.randn(4, 40, 50)
    w, b = torch.rand(40) + 0.5, torch.randn(40)
    gy = torch.randn(4, 40, 50)
    old = torch.get_num_threads()
    outs = []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            outs.append(outputs_and_grads(lambda t: batch_norm_train(t, w, b, 1e-5)[0], [x.clone().requires_grad_()], gy))
    finally:
        torch.set_num_threads(old)
    assert torch.equal(outs[0][0], outs[1][0]) and torch.equal(outs[0][1][0], outs[1][1][0])


def test_pytorchs_own_path_where_the_fused_one_does_not_apply(monkeypatch):
    monkeypatch.setattr(bnm._BatchNormCPU, "apply", lambda *a: pytest.fail("fused path taken"))
    bn = BatchNorm2d(3).to(torch.bfloat16)
    x = torch.randn(4, 3, 2, 2, dtype=torch.bfloat16)
    assert torch.equal(bn(x), nn.BatchNorm2d(3).to(torch.bfloat16)(x))
    one = BatchNorm1d(3)
    with pytest.raises(ValueError, match="more than 1 value per channel"):
        one(torch.randn(1, 3))                                 # PyTorch's own refusal
    assert InstanceNorm1d(3)(torch.randn(3, 8)).shape == (3, 8)   # unbatched input
