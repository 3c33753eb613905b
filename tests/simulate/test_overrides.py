"""Physics overrides of a campaign (sensitivity studies) and their round trip through the manifest."""
import json

import pytest

from scorelm.errors import DataError
from scorelm.pipeline import load_campaign, write_campaign
from scorelm.overrides import apply_overrides
from scorelm.simulate.campaign import CampaignConfig, SimulatedCampaign


def test_dotted_overrides_replace_nested_fields_and_parse_text_values():
    base = CampaignConfig.for_profile("ci")
    cfg = apply_overrides(base, {"scene.stop_prob": "1", "faults.zero_device_frames": "0", "shared_site": "false"})
    assert cfg.scene.stop_prob == 1.0 and isinstance(cfg.scene.stop_prob, float)
    assert cfg.faults.zero_device_frames == 0 and cfg.shared_site is False
    assert cfg.frames_per_recording == base.frames_per_recording and cfg.link == base.link


def test_unknown_fields_wrong_types_and_invalid_physics_are_refused_with_the_field_named():
    base = CampaignConfig.for_profile("ci")
    with pytest.raises(ValueError, match="no field 'stop_probability'"):
        apply_overrides(base, {"scene.stop_probability": 1.0})
    with pytest.raises(ValueError, match="no section 'weather'"):
        apply_overrides(base, {"weather.rain": 1.0})
    with pytest.raises(ValueError, match="expected a float"):
        apply_overrides(base, {"scene.stop_prob": "often"})
    with pytest.raises(ValueError, match="stop_prob"):
        apply_overrides(base, {"scene.stop_prob": 2.0})          # SceneConfig's own validation runs


def test_an_override_changes_the_frames_and_the_manifest_regenerates_the_same_campaign(tmp_path):
    out = write_campaign(tmp_path / "standstill", "ci", seed=0, recordings=["healthy"],
                         overrides={"scene.stop_prob": "1.0"})
    manifest = json.loads((out / "campaign.json").read_text())
    assert manifest["overrides"] == {"scene.stop_prob": "1.0"}
    camp = load_campaign(out)
    assert camp.config.scene.stop_prob == 1.0 and camp.identity() == manifest["identity"]
    default = SimulatedCampaign(CampaignConfig.for_profile("ci"), seed=0)
    assert camp.identity() != default.identity()
    still = SimulatedCampaign(apply_overrides(CampaignConfig.for_profile("ci"), manifest["overrides"]), seed=0)
    assert still.identity() == camp.identity()
    assert all(still.state(r).track.speed_m_s.max() == 0 for r in still.recordings())      # true ego speed, m/s
    assert any(default.state(r).track.speed_m_s.max() > 0 for r in default.recordings())


def test_a_manifest_with_a_bad_override_names_the_file(tmp_path):
    out = write_campaign(tmp_path / "c", "ci", seed=0, recordings=["healthy"])
    m = json.loads((out / "campaign.json").read_text())
    m["overrides"] = {"scene.nope": 1}
    (out / "campaign.json").write_text(json.dumps(m))
    with pytest.raises(DataError, match="campaign.json"):
        load_campaign(out)
