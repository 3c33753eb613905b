import torch

import methods_checks as mc
from scorelm.methods.coral import coral_distance, coral_penalty


def test_coral_fits_and_scores_five_finite_columns():
    mc.check_scores_shape_and_finite("coral")


def test_coral_learns_separable_synthetic_problem():
    mc.check_learns_separable_problem("coral", epochs=8)


def test_coral_same_seed_gives_same_scores():
    mc.check_same_seed_same_scores("coral")


def test_coral_standardisation_fitted_on_training_frames_only():
    mc.check_scaler_uses_fit_frames_only("coral")


def test_coral_inference_params_within_ten_percent_of_paper():
    assert mc.check_param_count("coral", 75_157) == 75_167


def test_coral_distance_matches_mean_and_covariance_formula():
    g = torch.Generator().manual_seed(0)
    a, b = torch.randn(30, 4, generator=g), torch.randn(20, 4, generator=g) * 2 + 1
    ref = ((a.mean(0) - b.mean(0)) ** 2).mean() + ((torch.cov(a.T) - torch.cov(b.T)) ** 2).mean()
    torch.testing.assert_close(coral_distance(a, b), ref)
    assert float(coral_distance(a, a)) == 0.0


def test_coral_penalty_ignores_healthy_frames_and_averages_domain_pairs():
    g = torch.Generator().manual_seed(1)
    f = torch.randn(12, 3, generator=g)
    y = torch.tensor([0] * 4 + [1] * 4 + [2] * 4)
    d = torch.tensor([0] * 4 + [1] * 4 + [2] * 4)
    # domain 0 is Healthy: only the pair (1, 2) counts
    torch.testing.assert_close(coral_penalty(f, y, d), coral_distance(f[4:8], f[8:]))
    f2 = f.clone()
    f2[:4] += 100.0
    torch.testing.assert_close(coral_penalty(f2, y, d), coral_penalty(f, y, d))
    # three fault domains: the mean of the three pair distances
    y3 = torch.tensor([1] * 4 + [1] * 4 + [2] * 4)
    pairs = [coral_distance(f[:4], f[4:8]), coral_distance(f[:4], f[8:]), coral_distance(f[4:8], f[8:])]
    torch.testing.assert_close(coral_penalty(f, y3, d), sum(pairs) / 3)
