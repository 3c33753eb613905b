"""Helpers for comparing a fast kernel with its reference twin (outputs and input gradients)."""
from __future__ import annotations


def outputs_and_grads(fn, inputs, gy):
    """Run ``fn(*inputs)``, backpropagate ``gy``; returns (output, [gradient of each input]), detached copies."""
    for t in inputs:
        t.grad = None
    y = fn(*inputs)
    y.backward(gy)
    return y.detach().clone(), [t.grad.clone() for t in inputs]
