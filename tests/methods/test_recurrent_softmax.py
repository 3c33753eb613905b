"""DDDG's recurrent Gumbel-softmax maximum as a fused kernel pair against its PyTorch twin: values and
logit gradients to rounding, torch.maximum's split of the gradient at ties included."""
from __future__ import annotations

import pytest
import torch

from scorelm.methods import recurrent_softmax as rs
from scorelm.methods.recurrent_softmax import recurrent_gumbel_max, recurrent_gumbel_max_ref
from twin_checks import outputs_and_grads


def _case(b, n, k, dtype, seed):
    g = torch.Generator().manual_seed(seed)
    logits = torch.randn(b, n, generator=g, dtype=dtype).requires_grad_()
    u = torch.rand((k, b, n), generator=g, dtype=dtype).clamp_(1e-10, 1.0)
    gz = torch.randn(b, n, generator=g, dtype=dtype)
    return logits, -torch.log(-torch.log(u)), gz


@pytest.mark.parametrize("k, tau", [(1, 1.0), (6, 1.0), (32, 0.1)])
def test_values_and_logit_gradients_match_the_twin_in_float64(k, tau):
    logits, noise, gz = _case(5, 13, k, torch.float64, seed=k)
    za, ga = outputs_and_grads(lambda t: recurrent_gumbel_max(t, noise, tau), [logits], gz)
    zb, gb = outputs_and_grads(lambda t: recurrent_gumbel_max_ref(t, noise, tau), [logits], gz)
    torch.testing.assert_close(za, zb, rtol=1e-12, atol=1e-13)
    torch.testing.assert_close(ga[0], gb[0], rtol=1e-9, atol=1e-12)


def test_float32_at_dddgs_sizes_matches_the_twin_to_rounding():
    logits, noise, gz = _case(20, 384, 256, torch.float32, seed=1)
    za, ga = outputs_and_grads(lambda t: recurrent_gumbel_max(t, noise, 0.1), [logits], gz)
    zb, gb = outputs_and_grads(lambda t: recurrent_gumbel_max_ref(t, noise, 0.1), [logits], gz)
    torch.testing.assert_close(za, zb, rtol=1e-5, atol=1e-5)
    # a few elements of tiny gradient differ more: a near-tie that rounding decides either way
    torch.testing.assert_close(ga[0], gb[0], rtol=1e-4, atol=1e-5 * float(gb[0].abs().max()))


def test_ties_split_the_gradient_in_halves_as_torch_maximum_does():
    logits = torch.zeros(3, 8, dtype=torch.float64, requires_grad=True)   # every sample exactly 1 / 8: ties at each step
    noise = torch.zeros(5, 3, 8, dtype=torch.float64)
    gz = torch.randn(3, 8, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    za, ga = outputs_and_grads(lambda t: recurrent_gumbel_max(t, noise, 0.5), [logits], gz)
    zb, gb = outputs_and_grads(lambda t: recurrent_gumbel_max_ref(t, noise, 0.5), [logits], gz)
    assert torch.equal(za, zb) and bool((za == 0.125).all())
    torch.testing.assert_close(ga[0], gb[0], rtol=1e-12, atol=1e-15)
    assert ga[0].abs().max() > 0


def test_results_do_not_depend_on_the_thread_count():
    logits, noise, gz = _case(40, 30, 16, torch.float32, seed=2)
    old = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        z1, g1 = outputs_and_grads(lambda t: recurrent_gumbel_max(t, noise, 0.1), [logits], gz)
        torch.set_num_threads(2)
        z2, g2 = outputs_and_grads(lambda t: recurrent_gumbel_max(t, noise, 0.1), [logits], gz)
    finally:
        torch.set_num_threads(old)
    assert torch.equal(z1, z2) and torch.equal(g1[0], g2[0])


def test_other_dtypes_and_calls_without_gradients_use_the_twin(monkeypatch):
    monkeypatch.setattr(rs._RecurrentMaxCPU, "apply", lambda *a: pytest.fail("fused path taken"))
    logits, noise = torch.randn(2, 5, dtype=torch.bfloat16), torch.randn(3, 2, 5, dtype=torch.bfloat16)
    assert torch.equal(recurrent_gumbel_max(logits, noise, 0.1), recurrent_gumbel_max_ref(logits, noise, 0.1))
    logits, noise = torch.randn(2, 5, requires_grad=True), torch.randn(3, 2, 5)
    with torch.no_grad():
        assert torch.equal(recurrent_gumbel_max(logits, noise, 0.1), recurrent_gumbel_max_ref(logits, noise, 0.1))
    assert torch.equal(recurrent_gumbel_max(logits.detach(), noise, 0.1), recurrent_gumbel_max_ref(logits.detach(), noise, 0.1))


@pytest.mark.parametrize("logits, noise, tau", [
    (torch.zeros(2, 5), torch.zeros(3, 2, 4), 0.1),
    (torch.zeros(2, 5), torch.zeros(0, 2, 5), 0.1),
    (torch.zeros(5), torch.zeros(3, 5), 0.1),
])
def test_wrong_shapes_are_refused_naming_both_shapes(logits, noise, tau):
    with pytest.raises(ValueError, match="need logits"):
        recurrent_gumbel_max(logits, noise, tau)


def test_a_temperature_that_is_not_positive_is_refused():
    with pytest.raises(ValueError, match="tau must be > 0"):
        recurrent_gumbel_max(torch.zeros(2, 5), torch.zeros(3, 2, 5), 0.0)
