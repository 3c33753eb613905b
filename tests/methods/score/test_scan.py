import os
import subprocess
import sys

import numpy as np
import pytest
import torch
from twin_checks import outputs_and_grads
from scorelm.methods.score.scan import selective_scan, selective_scan_ref


def make_inputs(batch, length, d_inner, d_state, dtype, seed=0):
    g = torch.Generator().manual_seed(seed)
    u = torch.randn(batch, length, d_inner, generator=g, dtype=dtype)
    delta = torch.nn.functional.softplus(torch.randn(batch, length, d_inner, generator=g, dtype=dtype) - 1.0)
    A = -torch.exp(torch.randn(d_inner, d_state, generator=g, dtype=dtype))
    B = torch.randn(batch, length, d_state, generator=g, dtype=dtype)
    C = torch.randn(batch, length, d_state, generator=g, dtype=dtype)
    D = torch.randn(d_inner, generator=g, dtype=dtype)
    return [t.requires_grad_() for t in (u, delta, A, B, C, D)]


def test_reference_matches_explicit_recurrence():
    u, delta, A, B, C, D = [t.detach() for t in make_inputs(2, 5, 3, 4, torch.float64)]
    y = selective_scan_ref(u, delta, A, B, C, D).numpy()
    un, dn, An, Bn, Cn, Dn = (t.numpy() for t in (u, delta, A, B, C, D))
    expected = np.zeros_like(y)
    for b in range(2):
        for i in range(3):
            s = np.zeros(4)
            for t in range(5):
                s = np.exp(dn[b, t, i] * An[i]) * s + dn[b, t, i] * Bn[b, t] * un[b, t, i]
                expected[b, t, i] = Cn[b, t] @ s + Dn[i] * un[b, t, i]
    np.testing.assert_allclose(y, expected, rtol=1e-12, atol=1e-12)


def test_fast_scan_float64_outputs_and_all_gradients_match_twin():
    inputs = make_inputs(3, 7, 5, 4, torch.float64)
    gy = torch.randn(3, 7, 5, dtype=torch.float64, generator=torch.Generator().manual_seed(9))
    y_fast, g_fast = outputs_and_grads(selective_scan, inputs, gy)
    y_ref, g_ref = outputs_and_grads(selective_scan_ref, inputs, gy)
    torch.testing.assert_close(y_fast, y_ref, rtol=1e-11, atol=1e-11)
    for name, a, b in zip(("u", "delta", "A", "B", "C", "D"), g_fast, g_ref):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-10, msg=f"gradient of {name} differs")


def test_fast_scan_passes_gradcheck_against_finite_differences():
    inputs = make_inputs(2, 4, 3, 2, torch.float64, seed=3)
    assert torch.autograd.gradcheck(selective_scan, inputs, eps=1e-6, atol=1e-7)


def test_fast_scan_float32_medium_matches_twin():
    inputs = make_inputs(6, 64, 64, 16, torch.float32, seed=1)
    gy = torch.randn(6, 64, 64, generator=torch.Generator().manual_seed(2))
    y_fast, g_fast = outputs_and_grads(selective_scan, inputs, gy)
    y_ref, g_ref = outputs_and_grads(selective_scan_ref, inputs, gy)
    torch.testing.assert_close(y_fast, y_ref, rtol=1e-4, atol=1e-4)
    for name, a, b in zip(("u", "delta", "A", "B", "C", "D"), g_fast, g_ref):
        scale = b.abs().max().item()
        assert (a - b).abs().max().item() <= 1e-4 * scale + 1e-5, f"gradient of {name} differs"


def test_fast_scan_handles_large_negative_decay_without_overflow():
    u, delta, A, B, C, D = [t.detach() for t in make_inputs(2, 6, 3, 4, torch.float32)]
    A = A * 1e4                                              # exp(Delta A) underflows to 0
    y = selective_scan(u, delta, A, B, C, D)
    y_ref = selective_scan_ref(u, delta, A, B, C, D)
    assert torch.isfinite(y).all()
    torch.testing.assert_close(y, y_ref, rtol=1e-4, atol=1e-5)


def test_fast_scan_rejects_mismatched_shapes():
    u, delta, A, B, C, D = [t.detach() for t in make_inputs(2, 6, 3, 4, torch.float32)]
    with pytest.raises(ValueError, match="`B` must have shape"):
        selective_scan(u, delta, A, B[:, :, :3], C, D)


def test_fast_causal_conv_silu_matches_torch_twin_with_all_gradients():
    from scorelm.methods.score.scan import causal_conv_silu, causal_conv_silu_ref
    for dtype, tol in ((torch.float64, 1e-10), (torch.float32, 1e-5)):
        g = torch.Generator().manual_seed(4)
        x = torch.randn(5, 9, 6, generator=g, dtype=dtype, requires_grad=True)
        w = torch.randn(6, 1, 4, generator=g, dtype=dtype, requires_grad=True)
        b = torch.randn(6, generator=g, dtype=dtype, requires_grad=True)
        gy = torch.randn(5, 9, 6, generator=g, dtype=dtype)
        outs = []
        for fn in (causal_conv_silu, causal_conv_silu_ref):
            for t in (x, w, b):
                t.grad = None
            y = fn(x, w, b)
            y.backward(gy)
            outs.append([y.detach().clone()] + [t.grad.clone() for t in (x, w, b)])
        for name, a, r in zip(("y", "x", "weight", "bias"), *outs):
            torch.testing.assert_close(a, r, rtol=tol, atol=tol, msg=f"{name} differs ({dtype})")


def test_causal_conv_silu_gradcheck():
    from scorelm.methods.score.scan import causal_conv_silu
    g = torch.Generator().manual_seed(5)
    args = [torch.randn(*s, generator=g, dtype=torch.float64, requires_grad=True) for s in ((2, 5, 3), (3, 1, 4), (3,))]
    assert torch.autograd.gradcheck(causal_conv_silu, args, eps=1e-6, atol=1e-7)


_FINGERPRINT = """
import hashlib, torch
from scorelm.methods.score.scan import causal_conv_silu, selective_scan
torch.set_num_threads(1)
digest = hashlib.sha1()
g = torch.Generator().manual_seed(3)
ins = [torch.randn(24, 64, 64, generator=g), torch.rand(24, 64, 64, generator=g) * 0.5 + 0.01,
       -torch.rand(64, 16, generator=g) * 3 - 0.1, torch.randn(24, 64, 16, generator=g),
       torch.randn(24, 64, 16, generator=g), torch.randn(64, generator=g)]
ins = [t.requires_grad_() for t in ins]
y = selective_scan(*ins)
y.backward(torch.randn(y.shape, generator=torch.Generator().manual_seed(4)))
g = torch.Generator().manual_seed(5)
x, w, b = (torch.randn(s, generator=g).requires_grad_() for s in ((24, 64, 64), (64, 1, 4), (64,)))
z = causal_conv_silu(x, w, b)
z.backward(torch.randn(z.shape, generator=g))
for t in (y, z, *(t.grad for t in (*ins, x, w, b))):
    digest.update(t.detach().numpy().tobytes())
print(digest.hexdigest())
"""


def test_fast_scan_and_conv_bits_do_not_depend_on_whether_numba_compiled_or_loaded_its_cache(tmp_path):
    """First compile into an empty cache, a run that loads that cache, and an uncached run agree bit for bit."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba"), "OMP_NUM_THREADS": "1"}
    runs = {}
    for mode in ("compile", "load", "uncached"):
        run_env = {**env, **({"NUMBA_DISABLE_CACHING": "1"} if mode == "uncached" else {})}
        out = subprocess.run([sys.executable, "-c", _FINGERPRINT], env=run_env, capture_output=True, text=True,
                             timeout=600)
        assert out.returncode == 0, out.stderr[-2000:]
        runs[mode] = out.stdout.strip()
    assert any((tmp_path / "numba").rglob("*.nbi")), "the first run should have written a cache"
    assert runs["compile"] == runs["load"] == runs["uncached"], runs
