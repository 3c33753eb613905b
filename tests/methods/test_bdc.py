import numpy as np
import pytest
import torch

import methods_checks as mc
from methods_synth import make_fitdata, make_frameset
from scorelm.methods import registry
from scorelm.methods.bdc import (BDCConfig, PAPER_INPUT, build_networks, coral_gram, coral_reference,
                                 cross_whitening_loss, supcon_loss)
from scorelm.errors import DataError
from scorelm.methods.windowed import training_windows

# 4 x 16 x 64 maps give 1,024-long sequences, upstream BDC's own input length (the shared
# 4 x 16 x 24 default is too short for five pooled stages and is rejected).
MAP = (4, 16, 64)


def fit_tiny(seed=0, **overrides):
    frames = make_frameset(map_shape=MAP)
    data = make_fitdata(frames)
    return registry.create("bdc", profile="ci", **overrides).fit(data, seed=seed), frames, data


def test_bdc_fits_and_scores_five_finite_columns():
    m, frames, data = fit_tiny()
    s = m.scores(frames, data.windows)
    assert s.shape == (len(data.windows), 5) and np.isfinite(s).all()
    assert tuple(m.classes) == (0, 1, 2, 3, 4)


def test_bdc_learns_separable_synthetic_problem():
    frames = make_frameset(n_frames=16, blob_db=12.0, map_shape=MAP)
    data = make_fitdata(frames)
    m = registry.create("bdc", profile="ci", epochs=3).fit(data, seed=0)
    acc = float(np.mean(m.predict(frames, data.windows) == data.window_labels))
    assert acc >= 0.8, f"window training accuracy {acc:.2f} (chance 0.2)"


def test_bdc_same_seed_gives_same_scores():
    a, frames, data = fit_tiny(seed=3)
    b, _, _ = fit_tiny(seed=3)
    np.testing.assert_array_equal(a.scores(frames, data.windows), b.scores(frames, data.windows))


def test_bdc_rejects_sequences_too_short_for_five_stages():
    frames = make_frameset(map_shape=(4, 16, 24))
    with pytest.raises(DataError, match="too short"):
        registry.create("bdc", profile="ci").fit(make_fitdata(frames), seed=0)


def test_bdc_deployed_params_match_paper_at_paper_input_size():
    assert PAPER_INPUT == (4, 64, 120)
    n = mc.check_param_count("bdc", 1_034_869)
    assert n == 1_034_869
    nets = build_networks(4, 64 * 120)
    assert nets.second.flat_dim == 128 * 58


def test_bdc_inference_ignores_the_perturbation():
    m, frames, data = fit_tiny()
    before = m.scores(frames, data.windows)
    with torch.no_grad():
        for p in m.nets.perturbation.parameters():
            p.add_(torch.randn(p.shape, generator=torch.Generator().manual_seed(0)) * 5.0)
    np.testing.assert_array_equal(m.scores(frames, data.windows), before)
    # ...while the training path of the second network does use it
    x = torch.from_numpy(m._inputs(frames)(data.windows[0]))
    with torch.no_grad():
        plain = m.nets.second(x)[0]
        perturbed = m.nets.second(x, m.nets.perturbation)[0]
    assert not torch.allclose(plain, perturbed)


def test_bdc_window_score_is_mean_of_frame_logits():
    m, frames, data = fit_tiny()
    s = m.scores(frames, data.windows[:3])
    x = torch.from_numpy(m._inputs(frames)(data.windows[2]))
    with torch.no_grad():
        ref = m.nets.logits(x).double().mean(0).numpy()
    np.testing.assert_allclose(s[2], ref, rtol=1e-5, atol=1e-6)


def test_bdc_gram_coral_equals_direct_coral():
    g = torch.Generator().manual_seed(1)
    x, y = torch.randn(7, 40, generator=g, dtype=torch.float64), 2 * torch.randn(7, 40, generator=g, dtype=torch.float64) + 1
    assert torch.allclose(coral_gram(x, y), coral_reference(x, y), rtol=1e-10)
    assert float(coral_gram(x, x)) == pytest.approx(0.0, abs=1e-15)


def test_bdc_cross_whitening_is_zero_for_unit_cross_correlation():
    t = 101
    a = torch.ones(2, 3, t)
    assert float(cross_whitening_loss(a, a, eps=0.0)) == pytest.approx((t / (t - 1) - 1) ** 2, rel=1e-5)
    assert float(cross_whitening_loss(a, torch.zeros_like(a), eps=0.0)) == pytest.approx(1.0)


def test_bdc_supcon_prefers_views_clustered_by_class():
    labels = torch.tensor([0, 0, 1, 1])
    good = torch.nn.functional.normalize(torch.tensor([[1., 0], [1, 0.1], [0, 1], [0.1, 1]]), dim=1)
    bad = good[[0, 2, 1, 3]]
    views_good = torch.stack([good, good], 1)
    views_bad = torch.stack([bad, bad], 1)
    assert supcon_loss(views_good, labels, 0.07) < supcon_loss(views_bad, labels, 0.07)


def test_bdc_trains_only_on_quality_frames_of_windows():
    frames = make_frameset(bad_quality_every=3, map_shape=MAP)
    tw = training_windows(make_fitdata(frames))
    used = tw.all_positions()
    assert frames.quality[used].all()
    m = registry.create("bdc", profile="ci").fit(make_fitdata(frames), seed=0)
    np.testing.assert_allclose(m.scaler.mean, frames.rd_maps[used].mean(axis=(0, 2, 3)), rtol=1e-5)


def test_bdc_config_profiles_and_validation():
    assert BDCConfig.for_profile("paper").epochs == 100
    assert BDCConfig.for_profile("paper").batch_windows == 16
    assert BDCConfig.for_profile("ci").epochs == 1
    with pytest.raises(ValueError):
        BDCConfig(epochs=0)
    with pytest.raises(ValueError):
        BDCConfig.for_profile("fast")


def test_bdc_coral_in_float32_keeps_its_accuracy_when_the_two_sets_nearly_agree():
    g = torch.Generator().manual_seed(3)
    x = torch.randn(40, 3000, generator=g)
    y = (x + 1e-3 * torch.randn(40, 3000, generator=g)).requires_grad_()
    ref = coral_reference(x.double(), y.detach().double())
    value = coral_gram(x, y)
    assert float(value.detach()) == pytest.approx(float(ref), rel=1e-4)
    value.backward()
    y64 = y.detach().double().requires_grad_()
    coral_reference(x.double(), y64).backward()
    assert float((y.grad.double() - y64.grad).norm() / y64.grad.norm()) < 1e-3
