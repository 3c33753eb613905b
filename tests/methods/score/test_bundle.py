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


def test_a_damaged_bundle_is_named_with_the_file_and_what_it_lacks(fit_split, tmp_path):
    import json

    from safetensors.numpy import load_file, save_file

    data, _, _, _ = fit_split()
    m = registry.create("score", profile="ci", epochs=1, batch_frames=16).fit(data, seed=0)
    save_bundle(m, tmp_path / "b")
    cfg, weights = tmp_path / "b" / "config.json", tmp_path / "b" / "weights.safetensors"
    good_cfg, good_weights = cfg.read_text(), load_file(str(weights))
    cfg.write_text("{")
    with pytest.raises(DataError, match="config.json: not readable JSON"):
        load_bundle(tmp_path / "b")
    cfg.write_text(json.dumps({k: v for k, v in json.loads(good_cfg).items() if k != "encoder_config"}))
    with pytest.raises(DataError, match=r"config.json: missing keys \['encoder_config'\]"):
        load_bundle(tmp_path / "b")
    cfg.write_text(good_cfg)
    weights.write_bytes(weights.read_bytes()[:100])                   # truncated
    with pytest.raises(DataError, match="weights.safetensors: not readable as safetensors"):
        load_bundle(tmp_path / "b")
    save_file({k: v for k, v in good_weights.items() if k != "readout.mu0"}, str(weights))
    with pytest.raises(DataError, match=r"weights.safetensors: missing tensors \['readout.mu0'\]"):
        load_bundle(tmp_path / "b")
