import numpy as np
import pytest
import pywt
import torch

import methods_checks as mc
from methods_synth import make_fitdata, make_frameset
from scorelm.methods import registry
from scorelm.methods.dwcn import DWCNConfig, WaveletConv, instance_similarity_loss, symmetric_kl
from scorelm.methods.windowed import training_windows


def test_dwcn_fits_and_scores_five_finite_columns():
    mc.check_scores_shape_and_finite("dwcn")


def test_dwcn_learns_separable_synthetic_problem():
    mc.check_learns_separable_problem("dwcn", epochs=4)


def test_dwcn_same_seed_gives_same_scores():
    mc.check_same_seed_same_scores("dwcn")


def test_dwcn_standardisation_fitted_on_training_frames_only():
    mc.check_scaler_uses_fit_frames_only("dwcn")


def test_dwcn_main_network_params_match_paper():
    assert mc.check_param_count("dwcn", 268_181) == 268_181


def test_dwcn_wavelet_layer_starts_as_the_db4_transform():
    x = np.random.default_rng(0).normal(size=(2, 3, 101))
    layer = WaveletConv(3, "db4", dropout=0.0).double()
    for sig in (x, x[..., :100]):
        with torch.no_grad():
            y = layer(torch.from_numpy(np.ascontiguousarray(sig))).numpy()
        lo, hi = pywt.dwt(sig, "db4", mode="zero", axis=-1)
        np.testing.assert_allclose(y[:, :3], lo, atol=1e-6)
        np.testing.assert_allclose(y[:, 3:], hi, atol=1e-6)


def test_dwcn_inference_ignores_the_perturbation_and_auxiliary_network():
    m, frames, data = mc.fit_tiny("dwcn")
    before = m.scores(frames, data.windows)
    with torch.no_grad():
        for p in list(m.nets.perturbation.parameters()) + list(m.nets.aux.parameters()):
            p.mul_(-3.0).add_(1.0)
    np.testing.assert_array_equal(m.scores(frames, data.windows), before)


def test_dwcn_window_score_is_mean_of_frame_logits():
    m, frames, data = mc.fit_tiny("dwcn")
    s = m.scores(frames, data.windows[:3])
    x = torch.from_numpy(m._inputs(frames)(data.windows[1]))
    with torch.no_grad():
        ref = m.nets.main(x).double().mean(0).numpy()
    np.testing.assert_allclose(s[1], ref, rtol=1e-5, atol=1e-6)


def test_dwcn_consistency_losses_vanish_for_identical_views_only():
    g = torch.Generator().manual_seed(0)
    a, b = torch.randn(6, 5, generator=g), torch.randn(6, 5, generator=g)
    assert float(symmetric_kl(a, a, 3.0)) == pytest.approx(0.0, abs=1e-7)
    assert float(symmetric_kl(a, b, 3.0)) > 1e-4
    fa, fb = torch.randn(8, 16, generator=g), torch.randn(8, 16, generator=g)
    assert float(instance_similarity_loss(fa, fa, 0.05)) == pytest.approx(0.0, abs=1e-6)
    assert float(instance_similarity_loss(fa, fb, 0.05)) > 1e-3


def test_dwcn_trains_only_on_quality_frames_of_windows():
    frames = make_frameset(bad_quality_every=3)
    data = make_fitdata(frames)
    used = training_windows(data).all_positions()
    assert frames.quality[used].all()
    m = registry.create("dwcn", profile="ci").fit(data, seed=0)
    np.testing.assert_allclose(m.scaler.mean, frames.rd_maps[used].mean(axis=(0, 2, 3)), rtol=1e-5)


def test_dwcn_config_profiles_and_validation():
    assert DWCNConfig.for_profile("paper").lr == 0.01 and DWCNConfig.for_profile("paper").epochs == 100
    with pytest.raises(ValueError):
        DWCNConfig(wavelet="nope")
    with pytest.raises(ValueError):
        DWCNConfig(batch_windows=1)
