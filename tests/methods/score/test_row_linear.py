"""row_linear: F.linear computed in row blocks gives F.linear's values and gradients bit for bit."""
from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from scorelm.methods.score import encoder as enc_mod
from scorelm.methods.score.encoder import EncoderConfig, ScoreEncoder
from scorelm.methods.score.pretrain import PretrainConfig, ReconstructionHead, batch_loss, make_optimizer
from scorelm.methods.score.row_linear import ROW_BLOCK, _blocks, row_linear
from scorelm.radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE, TokenLayout


def test_row_blocks_cover_every_row_once_and_none_is_smaller_than_a_block():
    for n in (2 * ROW_BLOCK, 2 * ROW_BLOCK + 1, 3 * ROW_BLOCK - 1, 131_072, 127_999):
        blocks = _blocks(n)
        assert blocks[0][0] == 0 and blocks[-1][1] == n
        assert all(a[1] == b[0] for a, b in zip(blocks, blocks[1:]))
        assert all(ROW_BLOCK <= j - i < 2 * ROW_BLOCK for i, j in blocks)


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("n, k, n_out", [(130, 32, 64), (131, 64, 32), (140, 64, 34), (200, 32, 64)])
def test_values_and_gradients_equal_f_linear_bit_for_bit(n, k, n_out, threads):
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        g = torch.Generator().manual_seed(n + k)
        x = torch.randn(n, 64, k, generator=g, requires_grad=True)
        w = torch.randn(2 * n_out, k, generator=g, requires_grad=True)   # a row block of a weight, as in_proj's
        grad = torch.randn(n, 64, n_out, generator=g)
        ref = F.linear(x, w[:n_out])
        ref.backward(grad)
        ref_gx, ref_gw = x.grad.clone(), w.grad.clone()
        x.grad = w.grad = None
        got = row_linear(x, w[:n_out])
        got.backward(grad)
        assert n * 64 >= 2 * ROW_BLOCK                                   # the blocked path ran
        assert torch.equal(got, ref) and torch.equal(x.grad, ref_gx) and torch.equal(w.grad, ref_gw)
    finally:
        torch.set_num_threads(before)


def test_small_or_non_contiguous_inputs_take_f_linear_itself():
    x = torch.randn(4, 64, 32)
    w = torch.randn(64, 32)
    assert torch.equal(row_linear(x, w), F.linear(x, w))
    xt = torch.randn(130, 32, 64).transpose(1, 2)                        # non-contiguous, above the block size
    assert torch.equal(row_linear(xt, w), F.linear(xt, w))


@pytest.mark.parametrize("variant", ["full", "non_selective", "gru"])
def test_pretraining_steps_give_the_same_weights_as_with_f_linear(variant, monkeypatch):
    layout = TokenLayout.for_radar(DEFAULT_PROFILE, DEFAULT_GEOMETRY)
    rng = np.random.default_rng(0)
    x = torch.from_numpy(rng.standard_normal((90, layout.token_width)).astype(np.float32))  # 2 x 90 x 64 rows
    owner = torch.from_numpy(np.sort(rng.integers(0, 8, len(x))))

    def fit(linear) -> list[torch.Tensor]:
        monkeypatch.setattr(enc_mod, "row_linear", linear)
        cfg = EncoderConfig.from_layout(layout, variant=variant)
        torch.manual_seed(0)
        enc, pcfg = ScoreEncoder(cfg), PretrainConfig.for_profile("paper")
        head = ReconstructionHead(cfg.embed_dim, 256, len(cfg.input_index()))
        opt = make_optimizer(enc, head, pcfg)
        gen = torch.Generator().manual_seed(0)
        for _ in range(2):
            opt.zero_grad()
            loss, _ = batch_loss(enc, head, x, owner, 8, pcfg, gen)
            loss.backward()
            opt.step()
        return [p.detach().clone() for p in enc.parameters()]

    assert 2 * len(x) * layout.n_loops >= 2 * ROW_BLOCK
    blocked, plain = fit(row_linear), fit(lambda t, w: F.linear(t, w))
    assert all(torch.equal(a, b) for a, b in zip(blocked, plain))
