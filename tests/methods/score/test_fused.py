"""SCORE with the raw readout beside it: the report's late fusion as a model (beyond the paper)."""
import json

import numpy as np
import pytest
from safetensors.numpy import load_file, save_file

from scorelm.errors import DataError
from scorelm.methods import registry
from scorelm.methods.score.bundle import load_bundle, save_bundle
from scorelm.methods.score.fused import FusedScore
from scorelm.methods.score.readout import DirectionalReadout


def _fitted(fit_split, **kw):
    data, tgt, tw, _ = fit_split()
    m = registry.create("score", profile="ci", epochs=1, batch_frames=16, **kw).fit(data, seed=0)
    return data, tgt, tw, m


@pytest.mark.parametrize("variant", ["full", "physical_only"])
def test_the_fused_scores_are_the_mean_of_score_and_the_raw_readout_on_the_same_coordinates(fit_split, variant):
    kw = {} if variant == "full" else {"variant": variant}
    data, tgt, tw, m = _fitted(fit_split, **kw)
    fused = FusedScore.fit(m, data)
    raw = registry.create("raw_readout", profile="ci", **kw).fit(data, seed=0)     # the report's second part
    s, r = fused.part_scores(tgt, tw)
    assert np.array_equal(s, m.scores(tgt, tw))
    np.testing.assert_allclose(r, raw.scores(tgt, tw), rtol=0, atol=1e-12)
    np.testing.assert_allclose(fused.scores(tgt, tw), (m.scores(tgt, tw) + raw.scores(tgt, tw)) / 2, atol=1e-12)
    assert fused.n_inference_params() == m.n_inference_params() + raw.n_inference_params()
    assert fused.raw.mu0.shape == (len(m.input_coordinates()),)


def test_a_fused_bundle_reloads_to_the_same_scores_and_an_older_bundle_reads_as_score_alone(fit_split, tmp_path):
    data, tgt, tw, m = _fitted(fit_split)
    fused = FusedScore.fit(m, data)
    save_bundle(fused, tmp_path / "f")
    assert json.loads((tmp_path / "f" / "config.json").read_text())["readout"] == "fused"
    back = load_bundle(tmp_path / "f")
    assert isinstance(back, FusedScore)
    assert np.array_equal(back.scores(tgt, tw), fused.scores(tgt, tw))
    save_bundle(m, tmp_path / "s")
    cfg = tmp_path / "s" / "config.json"
    meta = json.loads(cfg.read_text())
    assert meta["readout"] == "score"
    cfg.write_text(json.dumps({k: v for k, v in meta.items() if k != "readout"}))    # written before the key
    assert not isinstance(load_bundle(tmp_path / "s"), FusedScore)


def test_a_fused_bundle_without_its_raw_readout_or_with_an_unknown_readout_is_refused_by_file(fit_split, tmp_path):
    data, _, _, m = _fitted(fit_split)
    save_bundle(FusedScore.fit(m, data), tmp_path / "f")
    cfg, weights = tmp_path / "f" / "config.json", tmp_path / "f" / "weights.safetensors"
    good = load_file(str(weights))
    save_file({k: v for k, v in good.items() if k != "raw_readout.directions"}, str(weights))
    with pytest.raises(DataError, match=r"weights.safetensors: missing tensors \['raw_readout.directions'\]"):
        load_bundle(tmp_path / "f")
    save_file({**good, "raw_readout.mu0": good["raw_readout.mu0"][:5].copy(),
               "raw_readout.directions": good["raw_readout.directions"][:, :5].copy()}, str(weights))
    with pytest.raises(DataError, match="weights.safetensors: the raw readout does not fit the saved encoder"):
        load_bundle(tmp_path / "f")
    cfg.write_text(json.dumps({**json.loads(cfg.read_text()), "readout": "median"}))
    with pytest.raises(DataError, match="config.json: readout must be one of"):
        load_bundle(tmp_path / "f")


def test_a_raw_readout_of_other_classes_or_width_cannot_be_fused(fit_split):
    _, _, _, m = _fitted(fit_split)
    k = len(m.input_coordinates())
    with pytest.raises(ValueError, match="classes"):
        FusedScore(m, DirectionalReadout(np.zeros(k), np.ones((3, k)), (1, 2, 3)))
    with pytest.raises(ValueError, match="width"):
        FusedScore(m, DirectionalReadout(np.zeros(k + 1), np.ones((4, k + 1))))
    unfitted = registry.create("score", profile="ci")
    with pytest.raises(RuntimeError):
        FusedScore(unfitted, DirectionalReadout(np.zeros(k), np.ones((4, k))))
