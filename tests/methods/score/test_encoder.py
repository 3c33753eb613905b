import pytest
import torch
import torch.nn.functional as F
from scorelm.methods.score.encoder import (MIXERS, EncoderConfig, GRUMixer, ScoreEncoder, SelectiveSSM, TimeInvariantSSM,
                                           count_parameters, embed_frames)
from scorelm.methods.score.scan import causal_conv_silu
from scorelm.radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE, CascadeGeometry, TokenLayout


def test_full_encoder_has_the_papers_38880_parameters():
    assert count_parameters(ScoreEncoder(EncoderConfig())) == 38_880


def test_physical_only_encoder_has_the_papers_16256_parameters():
    assert count_parameters(ScoreEncoder(EncoderConfig(variant="physical_only"))) == 16_256


def test_default_widths_come_from_the_mmwcas_token_layout():
    layout = TokenLayout.for_radar(DEFAULT_PROFILE, DEFAULT_GEOMETRY)
    cfg = EncoderConfig()
    assert cfg.token_width == layout.token_width
    assert cfg.temporal_width == layout.temporal_width and cfg.descriptor_width == layout.descriptor_width


def test_variants_read_the_right_coordinates():
    cfg = EncoderConfig()
    assert EncoderConfig(variant="full").input_index().numel() == cfg.token_width
    phys = EncoderConfig(variant="physical_only").input_index()
    assert phys[0] == cfg.temporal_width and phys.numel() == cfg.descriptor_width
    temp = EncoderConfig(variant="temporal_only").input_index()
    assert temp.numel() == cfg.temporal_width and temp[-1] == cfg.temporal_width - 1
    nl = EncoderConfig(variant="no_legacy")
    assert nl.descriptor_inputs == cfg.descriptor_width - cfg.n_legacy
    assert nl.input_index().numel() == cfg.token_width - cfg.n_legacy


def test_no_legacy_encoder_ignores_the_legacy_coordinates():
    torch.manual_seed(0)
    enc = ScoreEncoder(EncoderConfig(variant="no_legacy")).eval()
    x = torch.randn(3, enc.cfg.token_width)
    x2 = x.clone()
    x2[:, -enc.cfg.n_legacy:] += 10.0
    torch.testing.assert_close(enc(x), enc(x2))


def test_single_chip_layout_builds_through_the_same_code_path():
    layout = TokenLayout.for_radar(DEFAULT_PROFILE, CascadeGeometry.single_chip(), max_peaks=4)
    enc = ScoreEncoder(EncoderConfig.from_layout(layout))
    assert enc(torch.randn(2, layout.token_width)).shape == (2, 128)


def test_alternative_mixers_have_the_documented_parameter_counts():
    assert count_parameters(ScoreEncoder(EncoderConfig(variant="non_selective"))) == 36_608
    assert count_parameters(ScoreEncoder(EncoderConfig(variant="gru"))) == 38_749


def test_gru_mixer_is_matched_to_the_selective_mixer_within_two_percent():
    cfg = EncoderConfig()
    selective = count_parameters(SelectiveSSM(cfg))
    gru = count_parameters(GRUMixer(cfg))
    assert selective == 9_920
    assert abs(gru - selective) / selective < 0.02
    wider = count_parameters(GRUMixer(EncoderConfig(gru_hidden=cfg.gru_hidden + 1)))
    assert abs(wider - selective) > abs(gru - selective)          # 39 is the closest width


def test_alternative_variants_swap_only_the_mixer():
    full = ScoreEncoder(EncoderConfig())
    for variant, cls in (("non_selective", TimeInvariantSSM), ("gru", GRUMixer)):
        enc = ScoreEncoder(EncoderConfig(variant=variant))
        assert isinstance(enc.temporal.mixer, cls)
        assert enc.cfg.input_index().tolist() == full.cfg.input_index().tolist()
        rest = {k: v.shape for k, v in enc.state_dict().items() if ".mixer." not in k}
        assert rest == {k: v.shape for k, v in full.state_dict().items() if ".mixer." not in k}
        assert {id(p) for p in enc.ssm_parameters()} == {id(p) for p in enc.temporal.mixer.parameters()}


@pytest.mark.parametrize("mixer", sorted(MIXERS))
def test_every_mixer_is_causal_over_loops(mixer):
    torch.manual_seed(0)
    block = MIXERS[mixer](EncoderConfig())
    h = torch.randn(2, 16, 32)
    h2 = h.clone()
    h2[:, 9] += 1.0
    y, y2 = block(h), block(h2)
    torch.testing.assert_close(y[:, :9], y2[:, :9])
    assert (y[:, 9:] - y2[:, 9:]).abs().max() > 1e-4


def test_non_selective_mixer_is_a_time_invariant_state_space_filter():
    """y_t = SiLU(z_t) * (D x_t + sum_{k<=t} K_{t-k} x_k), K_j[i] = Delta_i sum_n C_n B_n exp(j Delta_i A_in)."""
    torch.manual_seed(0)
    block = TimeInvariantSSM(EncoderConfig()).double()
    with torch.no_grad():
        block.B.uniform_(0.5, 1.5)
        block.A_log.add_(0.3 * torch.randn_like(block.A_log))
    h = torch.randn(3, 12, 32, dtype=torch.float64)
    d_in = block.d_inner
    w = block.in_proj.weight
    x = causal_conv_silu(F.linear(h, w[:d_in]), block.conv1d.weight, block.conv1d.bias)
    z = F.linear(h, w[d_in:])
    delta = F.softplus(block.dt_bias)                                   # (i,)
    A = -torch.exp(block.A_log)                                         # (i, n)
    lags = torch.arange(12, dtype=torch.float64)
    K = delta[:, None] * torch.einsum("n,jin->ij", block.C * block.B,
                                      torch.exp(lags[:, None, None] * delta[:, None] * A[None]))   # (i, lag)
    y = torch.zeros_like(x)
    for t in range(12):
        for k in range(t + 1):
            y[:, t] += K[:, t - k] * x[:, k]
    expected = block.out_proj((y + block.D * x) * F.silu(z))
    torch.testing.assert_close(block(h), expected)


def test_non_selective_mixer_trains_its_constant_delta_b_and_c():
    torch.manual_seed(0)
    block = TimeInvariantSSM(EncoderConfig())
    block(torch.randn(4, 16, 32)).square().mean().backward()
    for name in ("dt_bias", "B", "C", "A_log", "D"):
        assert getattr(block, name).grad.abs().max() > 0, name


def test_s4d_real_initialisation_of_state_rates():
    block = SelectiveSSM(EncoderConfig())
    A = -torch.exp(block.A_log)
    torch.testing.assert_close(A[5], -torch.arange(1, 17, dtype=torch.float32))
    delta = torch.nn.functional.softplus(block.dt_proj.bias)
    assert delta.min() >= 1e-3 * 0.999 and delta.max() <= 0.1 * 1.001


def test_frame_embedding_is_a_masked_mean_invariant_to_peak_order_and_padding():
    torch.manual_seed(0)
    cfg = EncoderConfig.from_layout(TokenLayout(n_loops=8, n_devices=1, rx_per_device=4, max_peaks=4))
    enc = ScoreEncoder(cfg).eval()
    tokens = torch.randn(3, 4, cfg.token_width)
    mask = torch.tensor([[1, 1, 1, 0], [1, 0, 0, 0], [0, 0, 0, 0]], dtype=torch.bool)
    with torch.no_grad():
        z = embed_frames(enc, tokens, mask)
        perm = tokens[:, [2, 1, 0, 3]]
        noisy_pad = tokens.clone()
        noisy_pad[~mask] = 99.0
        torch.testing.assert_close(embed_frames(enc, perm, mask[:, [2, 1, 0, 3]]), z)
        torch.testing.assert_close(embed_frames(enc, noisy_pad, mask), z)
        torch.testing.assert_close(z[0], enc(tokens[0, :3]).mean(0))
        torch.testing.assert_close(z[1], enc(tokens[1, :1])[0])
    assert torch.all(z[2] == 0)
