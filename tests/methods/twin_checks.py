"""Helpers for comparing a fast kernel with its reference twin (outputs and input gradients)."""
from __future__ import annotations


def outputs_and_grads(fn, inputs, gy):
    """Run ``fn(*inputs)``, backpropagate ``gy``; returns (output, [gradient of each input]), detached copies."""
    for t in inputs:
        t.grad = None
    y = fn(*inputs)
    y.backward(gy)
    return y.detach().clone(), [t.grad.clone() for t in inputs]


def check_trains_and_evaluates_like(ours, ref, ref_norm, in_shape, out_shape, eval_shape, tol) -> None:
    """A fused batch-statistics module ``ours`` against the PyTorch chain ``ref`` whose normalisation layer is ``ref_norm``.

    Loads ``ref_norm``'s (randomised) affine parameters into ``ours`` (same state-dict keys), then three
    training steps on inputs of ``in_shape`` with shifting mean and scale (upstream gradients of
    ``out_shape``): outputs, input gradients,
    running statistics and the weight gradient agree within ``tol``; then evaluation-mode outputs on
    ``eval_shape``.
    """
    import torch

    with torch.no_grad():
        ref_norm.weight.uniform_(0.5, 1.5)
        ref_norm.bias.normal_()
    ours.load_state_dict(ref_norm.state_dict())
    assert ours.state_dict().keys() == ref_norm.state_dict().keys()
    for step in range(3):
        x = torch.randn(*in_shape) * (step + 1) + step
        gy = torch.randn(*out_shape)
        ya, ga = outputs_and_grads(ours, [x.clone().requires_grad_()], gy)
        yb, gb = outputs_and_grads(ref, [x.clone().requires_grad_()], gy)
        torch.testing.assert_close(ya, yb, **tol)
        torch.testing.assert_close(ga[0], gb[0], **tol)
    for name in ("running_mean", "running_var", "num_batches_tracked"):
        torch.testing.assert_close(getattr(ours, name), getattr(ref_norm, name), **tol)
    torch.testing.assert_close(ours.weight.grad, ref_norm.weight.grad, **tol)
    ours.eval()
    ref.eval()
    x = torch.randn(*eval_shape)
    torch.testing.assert_close(ours(x), ref(x), **tol)
