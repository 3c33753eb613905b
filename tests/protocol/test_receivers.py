"""The evidence-channel study on the simulated ci campaign: truth, resumption and refused inputs."""
import json

import numpy as np
import pytest

import scorelm.pipeline as pipeline
from scorelm.errors import DataError
from scorelm.pipeline import load_campaign
from scorelm.protocol.receivers import healthy_reference, quality_windows, run_receiver_study

FRAMES = 12          # first frames per recording: the healthy half is 6 frames, windows of 5


@pytest.fixture(scope="module")
def result(ci_campaign, tmp_path_factory):
    out = tmp_path_factory.mktemp("receivers")
    res = run_receiver_study(load_campaign(ci_campaign), "ci", out, window=5, max_frames=FRAMES)
    return out, res


def test_the_foil_and_the_blockage_layer_are_found_on_their_receivers_and_nothing_elsewhere(result):
    _, res = result
    rows = res["recordings"]
    for name in ("degradation1", "blockage1", "blockage2"):
        assert rows[name]["truth_rx"] and rows[name]["recall"] == 1.0 and rows[name]["precision"] == 1.0, name
    assert rows["degradation1"]["truth_deficit_db"] > 15.0            # foil: 20-30 dB
    for name in ("healthy", "vibration1", "vibration2", "misalignment1"):
        assert rows[name]["truth_rx"] == [] and rows[name]["false_flags_per_window"] == 0.0, name
        assert rows[name]["exact"] == 1.0


def test_healthy_windows_come_only_from_frames_the_reference_did_not_fit(result):
    _, res = result
    assert res["reference_frames"] == FRAMES // 2
    assert res["recordings"]["healthy"]["windows"] == 1               # frames 6..11 -> one window of 5


def test_the_summary_and_section_are_written_and_a_rerun_reads_the_level_caches(result, ci_campaign, monkeypatch):
    out, res = result
    assert json.loads((out / "receivers.json").read_text())["recordings"].keys() == res["recordings"].keys()
    assert "degradation1" in (out / "receivers.section.md").read_text()

    def boom(*a, **k):
        raise AssertionError("levels recomputed")
    monkeypatch.setattr("scorelm.pipeline.receiver_levels_of", boom)
    again = run_receiver_study(load_campaign(ci_campaign), "ci", out, window=5, max_frames=FRAMES)
    assert again["recordings"] == res["recordings"]


def test_a_cache_of_another_input_is_refused_by_name(result, ci_campaign):
    out, _ = result
    with pytest.raises(DataError, match=r"healthy\.npz.*another input"):
        run_receiver_study(load_campaign(ci_campaign), "another", out, window=5, max_frames=FRAMES)


def test_a_source_without_a_healthy_recording_is_refused(ci_campaign, tmp_path):
    camp = load_campaign(ci_campaign)

    class NoHealthy:
        def recordings(self):
            return [r for r in camp.recordings() if r != "healthy"]

        def frame_infos(self, rec):
            return camp.frame_infos(rec)

        def read(self, rec, i):
            return camp.read(rec, i)
    with pytest.raises(DataError, match="needs a 'healthy' recording"):
        run_receiver_study(NoHealthy(), "x", tmp_path)
    assert not (tmp_path / "receivers.json").exists()


def test_quality_windows_never_cross_an_excluded_frame_or_an_index_gap():
    idx = np.array([0, 1, 2, 3, 4, 5, 8, 9, 10, 11])
    q = np.array([True, True, False, True, True, True, True, True, True, True])
    wins = quality_windows(idx, q, 2)
    assert [list(idx[w]) for w in wins] == [[0, 1], [3, 4], [8, 9], [10, 11]]


def test_the_bundle_reference_uses_only_healthy_recordings(ci_campaign, monkeypatch):
    seen = []
    orig = pipeline.receiver_levels_of

    def spy(source, rec, *a, **k):
        seen.append(rec)
        return orig(source, rec, *a, **k)
    monkeypatch.setattr(pipeline, "receiver_levels_of", spy)
    ref = healthy_reference(load_campaign(ci_campaign))
    assert seen == ["healthy"] and ref.n_rx == 16 and ref.n_frames == 24
