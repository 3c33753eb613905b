"""DDDG's recurrent Gumbel-softmax mask: the fused kernel pair and the counter-based noise against
PyTorch's loop and torch.rand, in one run.

1. The masker's recurrence at the paper's sizes (k = 256 samples, 80 rows = a batch of 40 frames and
   their RandMix copies, 384 features, temperature 0.1), median of ``--repeats``: without gradients
   (the first update's mask) and forward + backward (the mask update), with the largest relative
   difference of the output and the logit gradient.
   Then the noise of one masker call: ``counter_random.gumbel_noise`` (one pass) against torch.rand, clamp and
   the two logs, and against the counter-based uniforms followed by PyTorch's in-place logs (the earlier form).
2. With ``--fits``: one paper-recipe DDDG epoch on synthetic data of the paper's map size, with the
   fused pair and the counter-based noise, and with the twin and torch.rand's noise patched in (same
   seed; other noise draws, so other fits), and the largest window-score difference.

    python benchmarks/recurrent_softmax.py [--repeats 5] [--threads 1] [--fits] [--frames 36]
"""
from __future__ import annotations

import torch

from bench_common import median_ms, run_kernel_benchmark

from scorelm.methods import dddg
from scorelm.methods.counter_random import gumbel_noise, uniform_open
from scorelm.methods.recurrent_softmax import recurrent_gumbel_max, recurrent_gumbel_max_ref


def torch_gumbel(shape: tuple, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """The earlier noise: torch.rand, clamped, -log(-log(u)) in place."""
    return torch.rand(shape, dtype=dtype).clamp_(1e-10, 1.0).log_().neg_().log_().neg_()


def recurrence(repeats: int, batch: int) -> None:
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(batch, 384, generator=g).requires_grad_()
    noise = -torch.log(-torch.log(torch.rand((256, batch, 384), generator=g).clamp_(1e-10, 1.0)))
    gz = torch.randn(batch, 384, generator=g)
    print(f"recurrence (256, {batch}, 384)         fused ms   twin ms   ratio   max rel diff (z, d logits)")
    res = {}
    for label, fn in (("fused", recurrent_gumbel_max), ("twin", recurrent_gumbel_max_ref)):
        def no_grad(fn=fn):
            with torch.no_grad():
                return fn(logits, noise, 0.1)

        def with_grad(fn=fn):
            logits.grad = None
            z = fn(logits, noise, 0.1)
            z.backward(gz)
            return z.detach(), logits.grad
        out = [t.clone() for t in with_grad()]
        res[label] = (median_ms(no_grad, repeats), median_ms(with_grad, repeats), out)
    diffs = [float((a - b).abs().max() / b.abs().max()) for a, b in zip(res["fused"][2], res["twin"][2])]
    for i, name in enumerate(("without gradients", "forward + backward")):
        tf, tt = res["fused"][i], res["twin"][i]
        print(f"  {name:34s} {tf:8.1f}  {tt:8.1f}  {tt / tf:6.2f}x" + ("   " + ", ".join(f"{d:.1e}" for d in diffs) if i else ""))
    shape = (256, batch, 384)
    tf, tt = median_ms(lambda: gumbel_noise(shape), repeats), median_ms(lambda: torch_gumbel(shape), repeats)
    tu = median_ms(lambda: uniform_open(shape).log_().neg_().log_().neg_(), repeats)
    print(f"noise {shape}: counter-based, one pass {tf:.1f} ms; torch.rand {tt:.1f} ms ({tt / tf:.2f}x); "
          f"counter-based uniforms then PyTorch's logs {tu:.1f} ms ({tu / tf:.2f}x)")


def main() -> None:
    patches = [(dddg, "recurrent_gumbel_max", recurrent_gumbel_max_ref), (dddg, "gumbel_noise", torch_gumbel)]
    run_kernel_benchmark(recurrence, {"dddg": patches}, "twin + torch.rand", batch=80, warm_up="dddg",
                         note=" (other noise draws, so other fits)")


if __name__ == "__main__":
    main()
