import numpy as np
import pytest
import torch
from scorelm.methods.score.encoder import EncoderConfig, ScoreEncoder
from scorelm.methods.score.pretrain import (PretrainConfig, ReconstructionHead, Standardiser, batch_loss, corrupt,
                                            make_optimizer, paired_embeddings, pretrain, reconstruction_loss,
                                            split_sets, vicreg_terms)
from scorelm.radar import TokenLayout

TINY = TokenLayout(n_loops=8, n_devices=2, rx_per_device=4, max_peaks=5)


def np_cov(z):
    zc = z - z.mean(0)
    return zc.T @ zc / (len(z) - 1)


def test_standardiser_uses_valid_tokens_only_and_floors_constant_coordinates():
    rng = np.random.default_rng(0)
    tok = rng.normal(3.0, 2.0, size=(30, 4, 6)).astype(np.float32)
    tok[..., 5] = 7.0                                           # constant coordinate
    mask = rng.random((30, 4)) < 0.7
    tok[~mask] = 1e6                                            # padding must not matter
    st = Standardiser.fit(tok, mask)
    x = st.transform(tok)[mask]
    np.testing.assert_allclose(x[:, :5].mean(0), 0.0, atol=1e-5)
    np.testing.assert_allclose(x[:, :5].std(0), 1.0, atol=1e-4)
    assert st.scale[5] == 1.0 and np.allclose(x[:, 5], 0.0)


def test_corruption_zeroes_the_stated_fractions_per_token():
    cfg = EncoderConfig.from_layout(TINY)
    pcfg = PretrainConfig()
    x = torch.ones(50, cfg.token_width)
    out = corrupt(x, cfg, pcfg, torch.Generator().manual_seed(0))
    q = out[:, :cfg.temporal_width].view(50, cfg.n_loops, cfg.seq_width)
    n_dev = cfg.seq_width // 2
    for j in range(50):
        dev_zero = [d for d in range(n_dev) if torch.all(q[j, :, 2 * d:2 * d + 2] == 0)]
        assert len(dev_zero) == 1                                # one whole device (re and im)
        others = [c for d in range(n_dev) if d not in dev_zero for c in (2 * d, 2 * d + 1)]
        zero_rows = (q[j][:, others] == 0).all(dim=1)
        assert int(zero_rows.sum()) == round(0.25 * cfg.n_loops)   # 25% of loop positions
        assert int((out[j, cfg.temporal_width:] == 0).sum()) == round(0.2 * cfg.descriptor_width)


def test_reconstruction_loss_divides_by_width_times_valid_tokens():
    rng = np.random.default_rng(1)
    p, t = rng.standard_normal((7, 11)), rng.standard_normal((7, 11))
    got = reconstruction_loss(torch.from_numpy(p), torch.from_numpy(t)).item()
    assert got == pytest.approx(((p - t) ** 2).sum() / (11 * 7))


def test_vicreg_terms_match_a_direct_numpy_computation():
    rng = np.random.default_rng(2)
    za, zb = rng.standard_normal((9, 6)) * 0.3, rng.standard_normal((9, 6)) * 2.0
    v = vicreg_terms(torch.from_numpy(za), torch.from_numpy(zb), eps=1e-4)
    n, d = za.shape
    inv = ((za - zb) ** 2).sum() / (n * d)

    def V(z):
        return np.mean(np.maximum(0.0, 1.0 - np.sqrt(np.diag(np_cov(z)) + 1e-4)))

    def K(z):
        c = np_cov(z)
        return ((c ** 2).sum() - (np.diag(c) ** 2).sum()) / d

    assert v["inv"].item() == pytest.approx(inv)
    assert v["var"].item() == pytest.approx(V(za) + V(zb))
    assert v["cov"].item() == pytest.approx(K(za) + K(zb))


def test_full_objective_combines_terms_with_the_papers_weights(monkeypatch):
    torch.manual_seed(0)
    cfg = EncoderConfig.from_layout(TINY)
    enc = ScoreEncoder(cfg)
    head = ReconstructionHead(128, 256, cfg.token_width)
    owner = torch.arange(6).repeat_interleave(4)
    x = torch.randn(24, cfg.token_width)
    loss, st = batch_loss(enc, head, x, owner, 6, PretrainConfig(), torch.Generator().manual_seed(0))
    assert st["pairs"] == 6
    assert loss.item() == pytest.approx(st["rec"] + 0.1 * (25 * st["inv"] + 25 * st["var"] + st["cov"]), rel=1e-5)


def test_split_sets_are_disjoint_halves_and_single_peak_frames_are_dropped():
    owner = torch.tensor([0, 0, 0, 0, 1, 2, 2, 2, 2, 2])
    side = split_sets(owner, 3, torch.Generator().manual_seed(0))
    assert side[owner == 0].sum() == 2 and side[owner == 2].sum() == 3   # B gets ceil(n / 2)
    e = torch.randn(10, 4)
    za, zb = paired_embeddings(e, owner, side, 3)
    assert za.shape == (2, 4)                                   # frame 1 (one peak) has an empty half
    torch.testing.assert_close(za[0], e[(owner == 0) & (side == 0)].mean(0))
    torch.testing.assert_close(zb[1], e[(owner == 2) & (side == 1)].mean(0))


def test_split_sets_are_random_across_draws():
    owner = torch.zeros(8, dtype=torch.long)
    g = torch.Generator().manual_seed(0)
    draws = {tuple(split_sets(owner, 1, g).tolist()) for _ in range(10)}
    assert len(draws) > 1


def test_fewer_than_two_pairs_give_zero_consistency_loss():
    z = torch.randn(1, 5, requires_grad=True)
    v = vicreg_terms(z, z * 2)
    assert all(t.item() == 0.0 for t in v.values())
    sum(v.values()).backward()                                  # still differentiable
    assert torch.all(z.grad == 0)


def test_optimizer_puts_the_ssm_mixer_in_its_own_group():
    enc = ScoreEncoder(EncoderConfig())
    head = ReconstructionHead(128, 256, 566)
    opt = make_optimizer(enc, head, PretrainConfig())
    ssm, other = opt.param_groups
    assert (ssm["lr"], ssm["weight_decay"], other["lr"], other["weight_decay"]) == (5e-4, 0.0, 1e-3, 1e-4)
    assert {id(p) for p in ssm["params"]} == {id(p) for p in enc.temporal.mixer.parameters()}
    n_all = sum(p.numel() for p in enc.parameters()) + sum(p.numel() for p in head.parameters())
    assert sum(p.numel() for g in opt.param_groups for p in g["params"]) == n_all


def test_profiles_set_the_epoch_budget():
    assert PretrainConfig.for_profile("paper").epochs == 60
    assert PretrainConfig.for_profile("ci").epochs <= 2
    assert PretrainConfig.for_profile("quick").epochs < 60
    with pytest.raises(ValueError):
        PretrainConfig(loop_mask_frac=1.5)


def _tiny_tokens(seed=0, n=12):
    rng = np.random.default_rng(seed)
    tok = rng.standard_normal((n, TINY.max_peaks, TINY.token_width)).astype(np.float32)
    mask = rng.random((n, TINY.max_peaks)) < 0.8
    mask[0] = False                                             # a frame without peaks
    return tok, mask


def test_pretraining_is_deterministic_for_a_seed_and_changes_with_it():
    tok, mask = _tiny_tokens()
    cfg = EncoderConfig.from_layout(TINY)
    pcfg = PretrainConfig(epochs=2, batch_frames=5)
    a, ha = pretrain(tok, mask, cfg, pcfg, seed=3)
    b, hb = pretrain(tok, mask, cfg, pcfg, seed=3)
    c, _ = pretrain(tok, mask, cfg, pcfg, seed=4)
    for (k, va), vb, vc in zip(a.state_dict().items(), b.state_dict().values(), c.state_dict().values()):
        assert torch.equal(va, vb), k
    assert any(not torch.equal(va, vc) for va, vc in zip(a.state_dict().values(), c.state_dict().values()))
    assert ha["history"] == hb["history"] and ha["steps"] == 2 * 3


def test_pretraining_reduces_the_loss():
    tok, mask = _tiny_tokens(n=16)
    cfg = EncoderConfig.from_layout(TINY)
    seen = []
    pretrain(tok, mask, cfg, PretrainConfig(epochs=6, batch_frames=8), seed=0,
             progress=lambda e, n, s: seen.append(s["loss"]))
    assert len(seen) == 6 and seen[-1] < seen[0]


class _Interrupt(Exception):
    pass


def _interrupt_after(epochs):
    def progress(epoch, n_epochs, stats):
        if epoch == epochs:
            raise _Interrupt
    return progress


def test_an_interrupted_pretraining_resumes_to_exactly_the_uninterrupted_weights(tmp_path):
    tok, mask = _tiny_tokens()
    cfg = EncoderConfig.from_layout(TINY)
    pcfg = PretrainConfig(epochs=4, batch_frames=5)
    whole, hw = pretrain(tok, mask, cfg, pcfg, seed=3)
    state = tmp_path / "fit.resume.pt"
    with pytest.raises(_Interrupt):
        pretrain(tok, mask, cfg, pcfg, seed=3, progress=_interrupt_after(2), resume=state)
    assert state.is_file() and not list(tmp_path.glob("*.part"))
    torch.manual_seed(123)                                      # the resumed fit must not depend on global RNG state
    resumed, hr = pretrain(tok, mask, cfg, pcfg, seed=3, resume=state)
    assert hr["resumed"].epochs == 2 and hw["resumed"].epochs == 0
    assert hr["history"] == hw["history"] and not state.exists()
    for (k, a), b in zip(whole.state_dict().items(), resumed.state_dict().values()):
        assert torch.equal(a, b), k


def test_a_resume_state_of_another_run_or_a_damaged_one_is_refused_by_file_name(tmp_path):
    from scorelm.errors import DataError

    tok, mask = _tiny_tokens()
    cfg = EncoderConfig.from_layout(TINY)
    pcfg = PretrainConfig(epochs=3, batch_frames=5)
    state = tmp_path / "fit.resume.pt"
    with pytest.raises(_Interrupt):
        pretrain(tok, mask, cfg, pcfg, seed=3, progress=_interrupt_after(1), resume=state)
    with pytest.raises(DataError, match="fit.resume.pt.*another fit.*delete it"):
        pretrain(tok, mask, cfg, pcfg, seed=4, resume=state)
    state.write_bytes(b"not a checkpoint")
    with pytest.raises(DataError, match="fit.resume.pt.*cannot read"):
        pretrain(tok, mask, cfg, pcfg, seed=3, resume=state)
