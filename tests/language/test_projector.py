import pytest
import torch

from scorelm.language.projector import ProjectorConfig, ScoreProjector, parameter_count, transform_scores


def test_mlp_for_qwen_width_has_the_papers_13384448_parameters():
    assert parameter_count(ScoreProjector(ProjectorConfig(2560))) == 13_384_448


def test_linear_projector_maps_four_scores_straight_to_five_tokens():
    assert parameter_count(ScoreProjector(ProjectorConfig(2560, kind="linear"))) == 4 * 12800 + 12800


def test_output_is_five_soft_tokens_of_model_width():
    p = ScoreProjector(ProjectorConfig(48))
    assert p(torch.zeros(3, 4)).shape == (3, 5, 48)


def test_transforms_softmax_sums_to_one_sigmoid_in_unit_interval_raw_identity():
    r = torch.tensor([[0.9, -0.2, 0.1, -1.0]])
    assert torch.allclose(transform_scores(r, "softmax").sum(-1), torch.ones(1))
    s = transform_scores(r, "sigmoid")
    assert bool(((s > 0) & (s < 1)).all())
    assert torch.equal(transform_scores(r, "raw"), r)


def test_bad_config_and_input_shape_are_rejected():
    with pytest.raises(ValueError, match="transform"):
        ProjectorConfig(8, transform="tanh")
    with pytest.raises(ValueError, match=r"\(B, 4\)"):
        ScoreProjector(ProjectorConfig(8))(torch.zeros(2, 5))


def test_standardised_transform_drops_the_common_level_and_keeps_each_windows_order():
    r = torch.tensor([[0.94, 0.86, 0.73, 0.63], [0.44, 0.36, 0.23, 0.13], [0.5, 0.5, 0.5, 0.5]])
    z = transform_scores(r, "standardised")
    assert torch.allclose(z[0], z[1], atol=1e-5)               # a common shift of all four scores is removed
    assert torch.equal(z[0].argsort(), r[0].argsort())         # monotone within the window
    assert torch.allclose(z.mean(-1), torch.zeros(3), atol=1e-6)
    assert torch.allclose(z[2], torch.zeros(4))                # tied scores stay at zero, not blown up
    assert 0.9 < float(z[0].pow(2).mean().sqrt()) < 1.0        # near unit spread (spread 0.12 against the 0.01 floor)
