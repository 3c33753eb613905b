import torch

import methods_checks as mc
from scorelm.methods.darm import (PrototypeHead, instance_instance_loss, pairwise_distance,
                                  prototype_separation_loss)


def test_darm_fits_and_scores_five_finite_columns():
    mc.check_scores_shape_and_finite("darm")


def test_darm_learns_separable_synthetic_problem():
    mc.check_learns_separable_problem("darm", epochs=8)


def test_darm_same_seed_gives_same_scores():
    mc.check_same_seed_same_scores("darm")


def test_darm_standardisation_fitted_on_training_frames_only():
    mc.check_scaler_uses_fit_frames_only("darm")


def test_darm_inference_params_within_ten_percent_of_paper():
    assert mc.check_param_count("darm", 75_152) == 75_162


def test_darm_logits_are_negative_distances_to_prototypes():
    m, frames, data = mc.fit_tiny("darm")
    x = torch.from_numpy(m.scaler.transform(frames.rd_maps[:6]))
    with torch.no_grad():
        z = m.model.embed(x)
        logits = m.model(x)
        ref = -torch.cdist(z, m.model.head.prototypes)
    torch.testing.assert_close(logits, ref, atol=1e-4, rtol=1e-4)
    assert (logits <= 0).all()


def test_darm_instance_loss_uses_cross_domain_positives_only():
    z = torch.tensor([[0.0, 0.0], [0.1, 0.0], [5.0, 5.0], [5.1, 5.0]])
    y = torch.tensor([0, 0, 1, 1])
    same_domain = torch.tensor([0, 0, 1, 1])
    assert float(instance_instance_loss(z, y, same_domain)) == 0.0   # no cross-domain positive
    cross = torch.tensor([0, 1, 0, 1])
    tight = float(instance_instance_loss(z, y, cross))
    far = float(instance_instance_loss(torch.tensor([[0.0, 0.0], [5.0, 5.0], [5.1, 5.0], [0.1, 0.0]]), y, cross))
    assert tight < far


def test_darm_prototype_term_falls_as_prototypes_separate():
    p = torch.randn(5, 8, generator=torch.Generator().manual_seed(0))
    assert float(prototype_separation_loss(3 * p)) < float(prototype_separation_loss(p))
    torch.testing.assert_close(pairwise_distance(p, p).diagonal(), torch.zeros(5), atol=1e-5, rtol=0)
    assert PrototypeHead(8, 5).prototypes.shape == (5, 8)
