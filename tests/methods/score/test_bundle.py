import numpy as np
import pytest
from scorelm.errors import DataError
from scorelm.methods import registry
from scorelm.methods.score.bundle import load_bundle, save_bundle


def test_reloaded_bundle_gives_identical_scores(fit_split, tmp_path):
    data, tgt, tw, _ = fit_split()
    m = registry.create("score", profile="ci", epochs=1, batch_frames=16).fit(data, seed=1)
    save_bundle(m, tmp_path / "b")
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == ["config.json", "weights.safetensors"]
    r = load_bundle(tmp_path / "b")
    assert np.array_equal(r.scores(tgt, tw), m.scores(tgt, tw))
    assert r.n_inference_params() == m.n_inference_params() and r.seed == 1
    assert r.config == m.config


def test_loading_a_folder_without_a_bundle_names_the_missing_file(tmp_path):
    with pytest.raises(DataError, match="config.json"):
        load_bundle(tmp_path)
