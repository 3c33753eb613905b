import numba as nb
import numpy as np
import pytest
import torch
from twin_checks import outputs_and_grads
from scorelm.methods.cpu_kernels import CHUNK
from scorelm.methods.score.gated_scan import _softplus, gated_selective_scan, gated_selective_scan_ref
from scorelm.methods.score.scan import causal_conv_silu, selective_scan

NAMES = ("u", "dt_low", "dt_weight", "dt_bias", "A", "B", "C", "D", "z")


def make_inputs(batch, length, d_inner, d_state, rank, dtype, seed=0):
    g = torch.Generator().manual_seed(seed)

    def r(*shape):
        return torch.randn(*shape, generator=g, dtype=dtype)

    u, dt_low, w, bias = r(batch, length, d_inner), r(batch, length, rank), 0.7 * r(d_inner, rank), r(d_inner) - 2.0
    A = -torch.exp(r(d_inner, d_state))
    B, C, D, z = r(batch, length, d_state), r(batch, length, d_state), r(d_inner), r(batch, length, d_inner)
    return [t.requires_grad_() for t in (u, dt_low, w, bias, A, B, C, D, z)]


def test_gated_scan_float64_outputs_and_all_nine_gradients_match_twin():
    inputs = make_inputs(CHUNK + 5, 7, 5, 4, 2, torch.float64)           # two chunks, one partial
    gy = torch.randn(CHUNK + 5, 7, 5, dtype=torch.float64, generator=torch.Generator().manual_seed(9))
    y_fast, g_fast = outputs_and_grads(gated_selective_scan, inputs, gy)
    y_ref, g_ref = outputs_and_grads(gated_selective_scan_ref, inputs, gy)
    torch.testing.assert_close(y_fast, y_ref, rtol=1e-11, atol=1e-11)
    for name, a, b in zip(NAMES, g_fast, g_ref):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-10, msg=f"gradient of {name} differs")


def test_gated_scan_passes_gradcheck_against_finite_differences():
    inputs = make_inputs(2, 4, 3, 2, 2, torch.float64, seed=3)
    assert torch.autograd.gradcheck(gated_selective_scan, inputs, eps=1e-6, atol=1e-7)


def test_gated_scan_float32_paper_widths_match_twin():
    inputs = make_inputs(6, 64, 64, 16, 2, torch.float32, seed=1)
    gy = torch.randn(6, 64, 64, generator=torch.Generator().manual_seed(2))
    y_fast, g_fast = outputs_and_grads(gated_selective_scan, inputs, gy)
    y_ref, g_ref = outputs_and_grads(gated_selective_scan_ref, inputs, gy)
    torch.testing.assert_close(y_fast, y_ref, rtol=1e-4, atol=1e-4)
    for name, a, b in zip(NAMES, g_fast, g_ref):
        scale = float(b.abs().max())
        torch.testing.assert_close(a / scale, b / scale, rtol=1e-4, atol=1e-4, msg=f"gradient of {name} differs")


@nb.njit
def _softplus_many(x):
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i] = _softplus(x[i])
    return out


def test_float32_softplus_kernel_is_accurate_over_the_whole_range():
    x = np.concatenate([np.linspace(-60, 60, 20001), [-1e-6, 0.0, 1e-6]]).astype(np.float32)
    got = _softplus_many(x).astype(np.float64)
    want = np.logaddexp(0.0, x.astype(np.float64))
    np.testing.assert_allclose(got, want, rtol=5e-7, atol=0)


@pytest.mark.parametrize("op", ["gated", "scan", "conv"])
def test_cpu_kernels_give_identical_results_for_one_and_two_threads(op):
    torch.manual_seed(0)
    if op == "gated":
        inputs, fn = make_inputs(3 * CHUNK + 1, 8, 6, 3, 2, torch.float32), gated_selective_scan
    elif op == "scan":
        inputs, fn = make_inputs(3 * CHUNK + 1, 8, 6, 3, 2, torch.float32), selective_scan
        inputs = [inputs[0], torch.nn.functional.softplus(inputs[1][..., :1].expand(-1, -1, 6)).detach().requires_grad_(),
                  *inputs[4:8]]
    else:
        x = torch.randn(3 * CHUNK + 1, 8, 6, requires_grad=True)
        inputs, fn = [x, torch.randn(6, 1, 4, requires_grad=True), torch.randn(6, requires_grad=True)], causal_conv_silu
    gy = torch.randn_like(fn(*inputs))
    previous = torch.get_num_threads()
    try:
        results = []
        for threads in (1, 2):
            torch.set_num_threads(threads)
            results.append(outputs_and_grads(fn, inputs, gy))
    finally:
        torch.set_num_threads(previous)
    (y1, g1), (y2, g2) = results
    assert torch.equal(y1, y2)
    for a, b in zip(g1, g2):
        assert torch.equal(a, b)


@pytest.mark.parametrize("index, bad, message", [
    (1, torch.zeros(2, 5, 3), "dt_low"),
    (2, torch.zeros(4, 2), "dt_weight"),
    (8, torch.zeros(2, 5, 4), "z"),
])
def test_gated_scan_rejects_mismatched_shapes_by_name(index, bad, message):
    inputs = [t.detach() for t in make_inputs(2, 5, 3, 2, 2, torch.float32)]
    inputs[index] = bad
    with pytest.raises(ValueError, match=message):
        gated_selective_scan(*inputs)


def _mamba_contract(u, delta, A, B, C, D=None, z=None, delta_bias=None, delta_softplus=False):
    """mamba_ssm's documented ``selective_scan_fn`` on CPU: channels-first u, delta, z (b, d, L), B, C (b, n, L);
    delta + delta_bias, optional softplus, y + D u, optional * SiLU(z)."""
    from scorelm.methods.score.scan import selective_scan_ref

    assert u.dim() == 3 and B.shape[1] == A.shape[1] and B.shape[2] == u.shape[2], "channels-first layout expected"
    delta = delta + (delta_bias[None, :, None] if delta_bias is not None else 0)
    delta = torch.nn.functional.softplus(delta) if delta_softplus else delta
    cl = lambda t: t.transpose(1, 2)                       # noqa: E731  back to (b, L, .)
    y = selective_scan_ref(cl(u), cl(delta), A, cl(B), cl(C), D if D is not None else torch.zeros_like(A[:, 0]))
    y = cl(y)
    return y * torch.nn.functional.silu(z) if z is not None else y


def test_cuda_glue_hands_mamba_the_channels_first_layout_with_its_fused_gate_and_softplus(monkeypatch):
    import scorelm.methods.score.gated_scan as gs

    monkeypatch.setattr(gs, "_mamba_scan_fn", _mamba_contract)
    inputs = [t.detach() for t in make_inputs(3, 6, 5, 4, 2, torch.float64, seed=4)]
    torch.testing.assert_close(gs._mamba_cuda(*inputs), gated_selective_scan_ref(*inputs), rtol=1e-12, atol=1e-12)


def test_plain_scan_cuda_glue_matches_the_twin(monkeypatch):
    import scorelm.methods.score.scan as sc

    monkeypatch.setattr(sc, "_mamba_scan_fn", _mamba_contract)
    u, dt_low, w, bias, A, B, C, D, _ = [t.detach() for t in make_inputs(3, 6, 5, 4, 2, torch.float64, seed=5)]
    delta = torch.nn.functional.softplus(torch.nn.functional.linear(dt_low, w, bias))
    torch.testing.assert_close(sc._mamba_cuda(u, delta, A, B, C, D), sc.selective_scan_ref(u, delta, A, B, C, D),
                               rtol=1e-12, atol=1e-12)
