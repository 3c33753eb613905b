import numpy as np
import pytest
import torch

import methods_checks as mc
from scorelm.methods import registry
from scorelm.methods.dddg import RandMix, RecurrentGumbelMasker, club_bound


def test_dddg_fits_and_scores_five_finite_columns():
    mc.check_scores_shape_and_finite("dddg")


def test_dddg_learns_separable_synthetic_problem():
    mc.check_learns_separable_problem("dddg", epochs=3)


def test_dddg_same_seed_gives_same_scores():
    mc.check_same_seed_same_scores("dddg")


def test_dddg_standardisation_fitted_on_training_frames_only():
    mc.check_scaler_uses_fit_frames_only("dddg")


def test_dddg_inference_and_training_graph_params_near_paper():
    m = registry.create("dddg", profile="paper")
    n_inf, n_train = m.n_inference_params(), m.n_training_params()
    assert abs(n_inf - 141_141) <= 0.10 * 141_141, n_inf
    assert abs(n_train - 1_214_111) <= 0.10 * 1_214_111, n_train
    assert (n_inf, n_train) == (141_027, 1_214_409)


def test_dddg_inference_uses_only_the_fault_path():
    m, frames, data = mc.fit_tiny("dddg")
    w = data.windows[:4]
    before = m.scores(frames, w)
    # scrambling every training-only part leaves the scores unchanged
    with torch.no_grad():
        for part in (m.nets.masker, m.nets.masked, m.nets.full, m.nets.projector):
            for p in part.parameters():
                p.normal_()
    np.testing.assert_array_equal(m.scores(frames, w), before)
    # ...while the fault classifier does matter
    with torch.no_grad():
        m.nets.fault[-1].bias.add_(torch.arange(5.0))
    assert not np.allclose(m.scores(frames, w), before)


def test_randmix_keeps_shape_and_changes_the_maps():
    torch.manual_seed(0)
    x = torch.randn(6, 4, 16, 24)
    y = RandMix()(x)
    assert y.shape == x.shape and torch.isfinite(y).all()
    assert not torch.allclose(y, x)
    torch.testing.assert_close(y.mean(dim=(0, 2, 3)), torch.zeros(4), atol=1e-5, rtol=0)


def test_recurrent_gumbel_mask_is_a_running_maximum_in_unit_interval():
    torch.manual_seed(0)
    masker = RecurrentGumbelMasker(dim=10, hidden=8, k=1).eval()
    torch.manual_seed(0)
    one = masker(torch.randn(4, 10))
    masker.k = 6
    torch.manual_seed(0)
    six = masker(torch.randn(4, 10))
    assert ((six >= 0) & (six <= 1)).all()
    assert (six >= one - 1e-7).all()                 # more samples only raise the running maximum
    torch.testing.assert_close(one.sum(1), torch.ones(4))   # one Gumbel-softmax sample sums to one


def test_club_bound_is_zero_for_identical_negatives():
    mu, logvar, y = torch.randn(5, 3), torch.zeros(5, 3), torch.randn(5, 3)
    assert float(club_bound(mu, logvar, y, torch.arange(5))) == pytest.approx(0.0)
