import numpy as np
import torch

import methods_checks as mc
from scorelm.methods.mixstyle import MixStyle


def test_mixstyle_fits_and_scores_five_finite_columns():
    mc.check_scores_shape_and_finite("mixstyle")


def test_mixstyle_learns_separable_synthetic_problem():
    mc.check_learns_separable_problem("mixstyle", epochs=8)


def test_mixstyle_same_seed_gives_same_scores():
    mc.check_same_seed_same_scores("mixstyle")


def test_mixstyle_standardisation_fitted_on_training_frames_only():
    mc.check_scaler_uses_fit_frames_only("mixstyle")


def test_mixstyle_inference_params_within_ten_percent_of_paper():
    assert mc.check_param_count("mixstyle", 75_157) == 75_167


def test_mixstyle_layer_is_identity_in_eval_mode():
    layer = MixStyle(p=1.0).eval()
    x = torch.randn(8, 3, 5, 6, generator=torch.Generator().manual_seed(0))
    assert torch.equal(layer(x), x)


def test_mixstyle_layer_restyles_in_train_mode_keeping_normalised_content():
    torch.manual_seed(0)
    layer = MixStyle(p=1.0).train()
    x = torch.randn(8, 3, 5, 6) * torch.arange(1, 9).view(8, 1, 1, 1) + 3.0
    y = layer(x)
    assert not torch.allclose(y, x)
    norm = lambda t: (t - t.mean((2, 3), keepdim=True)) / t.std((2, 3), keepdim=True)
    torch.testing.assert_close(norm(y), norm(x), atol=1e-4, rtol=1e-4)


def test_mixstyle_fitted_model_scores_do_not_depend_on_random_state():
    m, frames, data = mc.fit_tiny("mixstyle")
    torch.manual_seed(123)
    a = m.scores(frames, data.windows)
    torch.manual_seed(456)
    b = m.scores(frames, data.windows)
    np.testing.assert_array_equal(a, b)
    assert m.model.style is not None and m.model.style_after == (0, 1)
