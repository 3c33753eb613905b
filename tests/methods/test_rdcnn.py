import numpy as np
import pytest
import torch
from torch import nn

import methods_checks as mc
from methods_synth import make_fitdata, make_frameset
from scorelm.methods import registry
from scorelm.methods.rdcnn import ConvBlock, RDCNNConfig


def test_rdcnn_fits_and_scores_five_finite_columns():
    mc.check_scores_shape_and_finite("rdcnn")


def test_rdcnn_learns_separable_synthetic_problem():
    mc.check_learns_separable_problem("rdcnn", epochs=8)


def test_rdcnn_same_seed_gives_same_scores():
    mc.check_same_seed_same_scores("rdcnn")


def test_rdcnn_standardisation_fitted_on_training_frames_only():
    mc.check_scaler_uses_fit_frames_only("rdcnn")


def test_rdcnn_inference_params_within_ten_percent_of_paper():
    assert mc.check_param_count("rdcnn", 75_157) == 75_167


def test_rdcnn_trains_only_on_quality_frames_of_labelled_windows():
    mc.check_skips_bad_quality_frames("rdcnn")


def test_rdcnn_window_score_is_mean_of_frame_logits():
    m, frames, data = mc.fit_tiny("rdcnn")
    w = data.windows[:3]
    s = m.scores(frames, w)
    x = torch.from_numpy(m.scaler.transform(frames.rd_maps[w[1]]))
    with torch.no_grad():
        ref = m.model(x).double().mean(0).numpy()
    np.testing.assert_allclose(s[1], ref, rtol=1e-5, atol=1e-6)


def test_rdcnn_label_budget_trains_on_selected_windows_only():
    frames = make_frameset()
    data = make_fitdata(frames)
    sel = [0, 5, 9]
    sub = type(data)(frames=frames, windows=[data.windows[i] for i in sel], window_labels=data.window_labels[sel])
    m = registry.create("rdcnn", profile="ci").fit(sub, seed=0)
    assert sorted(m.examples.positions) == sorted(np.concatenate(sub.windows))


def test_rdcnn_config_rejects_bad_values():
    with pytest.raises(ValueError):
        RDCNNConfig(epochs=0)
    with pytest.raises(ValueError):
        RDCNNConfig.for_profile("fast")


def test_conv_block_is_conv_batchnorm_relu_maxpool_with_nns_state_dict():
    torch.manual_seed(0)
    ref = nn.Sequential(nn.Conv2d(3, 5, 3, padding=1), nn.BatchNorm2d(5), nn.ReLU(), nn.MaxPool2d(2))
    ours = ConvBlock(3, 5)
    ours.load_state_dict(ref.state_dict())
    x = torch.randn(6, 3, 8, 10)
    torch.testing.assert_close(ours(x), ref(x), rtol=2e-5, atol=2e-5)          # training: batch statistics
    torch.testing.assert_close(ours.state_dict()["1.running_var"], ref.state_dict()["1.running_var"])
    ours.eval()
    ref.eval()
    torch.testing.assert_close(ours(x), ref(x), rtol=2e-5, atol=2e-5)
