import numpy as np
import pytest
from scorelm.errors import DataError
from scorelm.methods import registry
from scorelm.dsp.frontend import FrontEndConfig
from scorelm.methods.score.bundle import bundle_frontend, load_bundle, save_bundle


def test_reloaded_bundle_gives_identical_scores(fit_split, tmp_path):
    data, tgt, tw, _ = fit_split()
    m = registry.create("score", profile="ci", epochs=1, batch_frames=16).fit(data, seed=1)
    save_bundle(m, tmp_path / "b")
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == ["config.json", "weights.safetensors"]
    r = load_bundle(tmp_path / "b")
    assert np.array_equal(r.scores(tgt, tw), m.scores(tgt, tw))
    assert r.n_inference_params() == m.n_inference_params() and r.seed == 1
    assert r.config == m.config and r.fitted_on == m.fitted_on == "cpu"     # the device that pretrained it
    assert bundle_frontend(tmp_path / "b") == FrontEndConfig()          # the paper's settings by default


def test_a_bundle_records_its_front_end_and_an_older_or_damaged_record_is_handled(fit_split, tmp_path):
    import json

    data, _, _, _ = fit_split()
    m = registry.create("score", profile="ci", epochs=1, batch_frames=16).fit(data, seed=0)
    save_bundle(m, tmp_path / "b", frontend=FrontEndConfig(device_order="fixed", threshold_db=15.0))
    assert bundle_frontend(tmp_path / "b") == FrontEndConfig(device_order="fixed", threshold_db=15.0)
    cfg = tmp_path / "b" / "config.json"
    meta = json.loads(cfg.read_text())
    cfg.write_text(json.dumps({k: v for k, v in meta.items() if k != "frontend"}))
    assert bundle_frontend(tmp_path / "b") == FrontEndConfig()          # written before the field: the paper's
    cfg.write_text(json.dumps({**meta, "frontend": {"device_order": "upside-down"}}))
    with pytest.raises(DataError, match="config.json.*device_order"):
        bundle_frontend(tmp_path / "b")


def test_loading_a_folder_without_a_bundle_names_the_missing_file(tmp_path):
    with pytest.raises(DataError, match="config.json"):
        load_bundle(tmp_path)
