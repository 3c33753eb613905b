"""The fused dropout: the keep rate and scale of dropout, its gradient, seeded masks, and PyTorch's path elsewhere."""
from __future__ import annotations

import pytest
import torch
from torch import nn

from scorelm.methods import dropout as dm
from scorelm.methods.dropout import Dropout, fused_dropout


def test_kept_values_are_scaled_and_the_keep_rate_is_one_minus_p():
    torch.manual_seed(0)
    x = torch.rand(64, 3, 500) + 0.5                         # no zeros in x
    y = fused_dropout(x, 0.1)
    kept = y != 0
    torch.testing.assert_close(y[kept], x[kept] / 0.9)
    rate = kept.double().mean().item()                        # 96,000 draws: SD of the rate ~ 0.001
    assert abs(rate - 0.9) < 0.005
    per_row = kept.double().mean(dim=(1, 2))                  # every sample draws its own mask
    assert per_row.min() > 0.85 and per_row.max() < 0.95


def test_neighbouring_draws_and_samples_are_uncorrelated():
    torch.manual_seed(2)
    kept = (fused_dropout(torch.ones(200, 5000), 0.5) != 0).double()
    a, b = kept[:, :-1].reshape(-1), kept[:, 1:].reshape(-1)      # neighbours within a sample
    assert abs(torch.corrcoef(torch.stack([a, b]))[0, 1].item()) < 0.01   # 10^6 pairs: SD of r ~ 0.001
    c, d = kept[:-1].reshape(-1), kept[1:].reshape(-1)            # the same value of successive samples
    assert abs(torch.corrcoef(torch.stack([c, d]))[0, 1].item()) < 0.01


def test_the_gradient_is_the_mask_times_the_scale():
    torch.manual_seed(1)
    x = (torch.rand(20, 7, dtype=torch.float64) + 0.5).requires_grad_()
    y = fused_dropout(x, 0.3)
    gy = torch.randn(20, 7, dtype=torch.float64)
    y.backward(gy)
    torch.testing.assert_close(x.grad, gy * (y != 0) / 0.7)


def test_masks_follow_torch_manual_seed_and_not_the_thread_count():
    x = torch.rand(40, 300) + 0.5
    old = torch.get_num_threads()
    masks = []
    try:
        for threads, seed in ((1, 5), (2, 5), (1, 6)):
            torch.set_num_threads(threads)
            torch.manual_seed(seed)
            masks.append(fused_dropout(x, 0.5) != 0)
    finally:
        torch.set_num_threads(old)
    assert torch.equal(masks[0], masks[1])                    # same seed, one or two threads
    assert not torch.equal(masks[0], masks[2])                # another seed, other masks
    torch.manual_seed(5)
    first = fused_dropout(x, 0.5) != 0
    assert not torch.equal(first, fused_dropout(x, 0.5) != 0)  # successive calls draw new masks


def test_the_module_is_pytorchs_dropout_outside_cpu_float_training(monkeypatch):
    monkeypatch.setattr(dm._DropoutCPU, "apply", lambda *a: pytest.fail("fused path taken"))
    x = torch.rand(4, 10) + 0.5
    layer = Dropout(0.2)
    layer.eval()
    assert torch.equal(layer(x), x)
    layer.train()
    torch.manual_seed(0)
    y = Dropout(0.2)(x.to(torch.bfloat16))
    torch.manual_seed(0)
    assert torch.equal(y, nn.Dropout(0.2)(x.to(torch.bfloat16)))
    assert torch.equal(Dropout(0.0)(x), x) and torch.equal(Dropout(1.0)(x), torch.zeros_like(x))
    assert Dropout(0.1).state_dict() == {} and "p=0.1" in repr(Dropout(0.1))


@pytest.mark.parametrize("p", [0.0, 1.0, -0.1])
def test_fused_dropout_refuses_a_p_outside_the_open_interval(p):
    with pytest.raises(ValueError, match="p must be in"):
        fused_dropout(torch.ones(2, 2), p)
