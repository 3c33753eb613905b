"""The antenna evidence study on the simulated ci campaign: truth, resumption and refused inputs."""
import json

import numpy as np
import pytest

from scorelm.errors import DataError
from scorelm.pipeline import load_campaign
from scorelm.protocol.antennas import (extent_ordering, headline, quality_windows, reference_from_frames,
                                      run_antenna_study)

FRAMES = 12          # first frames per recording: the healthy half is 6 frames, windows of 5


@pytest.fixture(scope="module")
def result(ci_campaign, tmp_path_factory):
    out = tmp_path_factory.mktemp("antennas")
    res = run_antenna_study(load_campaign(ci_campaign), "ci", out, window=5, max_frames=FRAMES)
    return out, res


def test_the_foil_and_the_blockage_layer_are_found_on_their_receivers_and_nothing_elsewhere(result):
    _, res = result
    rows = res["recordings"]
    for name in ("degradation1", "blockage1", "blockage2"):
        rx = rows[name]["rx"]
        assert rows[name]["truth"]["rx"] and rx["recall"] == 1.0 and rx["precision"] == 1.0, name
    assert rows["degradation1"]["rx"]["truth_deficit_db"] > 15.0      # foil: 20-30 dB
    assert rows["degradation1"]["truth"]["tx"] == [] and rows["degradation1"]["tx"]["false_flags_per_window"] == 0.0
    for name in ("healthy", "vibration1", "vibration2", "misalignment1"):
        assert rows[name]["truth"] == {"rx": [], "tx": []}, name
        assert rows[name]["rx"]["false_flags_per_window"] == rows[name]["tx"]["false_flags_per_window"] == 0.0
        assert rows[name]["exact"] == 1.0


def test_the_transmitters_under_the_wider_blockage_are_found(result):
    rows = result[1]["recordings"]
    # the strip reaches the transmitters only at the 60 % setting
    assert rows["blockage1"]["truth"]["tx"] == [] and rows["blockage2"]["truth"]["tx"] == [4, 5, 6]
    assert rows["blockage2"]["tx"]["recall"] == 1.0 and rows["blockage2"]["tx"]["precision"] == 1.0
    assert rows["blockage1"]["tx"]["false_flags_per_window"] == 0.0


def test_extent_ordering_compares_the_flagged_counts_of_the_two_captures():
    rows = {"blockage1": {"mean_flagged": 8.0}, "blockage2": {"mean_flagged": 11.0},
            "degradation1": {"mean_flagged": 6.0}, "degradation2": {"mean_flagged": 5.0}, "vibration1": {}}
    ext = extent_ordering(rows)
    assert ext["blockage"]["ordered"] and not ext["degradation"]["ordered"] and set(ext) == {"blockage", "degradation"}


def test_healthy_windows_come_only_from_frames_the_reference_did_not_fit(result):
    _, res = result
    assert res["reference_frames"] == FRAMES // 2
    assert res["recordings"]["healthy"]["windows"] == 1               # frames 6..11 -> one window of 5


def test_the_summary_and_section_are_written_and_a_rerun_reads_the_level_caches(result, ci_campaign, monkeypatch):
    out, res = result
    assert json.loads((out / "antennas.json").read_text())["recordings"].keys() == res["recordings"].keys()
    assert "degradation1" in (out / "antennas.section.md").read_text()

    def boom(*a, **k):
        raise AssertionError("levels recomputed")
    monkeypatch.setattr("scorelm.pipeline.antenna_levels_of", boom)
    again = run_antenna_study(load_campaign(ci_campaign), "ci", out, window=5, max_frames=FRAMES)
    assert again["recordings"] == res["recordings"]


def test_a_cache_of_another_input_is_refused_by_name(result, ci_campaign):
    out, _ = result
    with pytest.raises(DataError, match=r"healthy\.npz.*another input"):
        run_antenna_study(load_campaign(ci_campaign), "another", out, window=5, max_frames=FRAMES)


def test_a_cache_of_an_earlier_level_definition_is_refused_with_its_version(result, ci_campaign, tmp_path):
    import shutil

    out, _ = result
    stale = tmp_path / "stale"
    shutil.copytree(out / "levels", stale / "levels")
    path = stale / "levels" / "healthy.npz"
    with np.load(path) as z:
        kept = {k: z[k] for k in z.files if k != "levels_version"}     # as written before the version field
    with open(path, "wb") as fh:
        np.savez(fh, **kept)
    with pytest.raises(DataError, match=r"healthy\.npz.*level definition \(version 2; this is 3"):
        run_antenna_study(load_campaign(ci_campaign), "ci", stale, window=5, max_frames=FRAMES)


def test_a_frame_with_an_all_zero_device_leaves_the_windows_like_in_the_protocol(ci_campaign, tmp_path):
    camp = load_campaign(ci_campaign)

    class ZeroDevice:                      # healthy and degradation1, frame 7 of degradation1 loses a device
        geometry = camp.geometry

        def recordings(self):
            return ["healthy", "degradation1"]

        def frame_infos(self, rec):
            return camp.frame_infos(rec)

        def read(self, rec, i):
            f = camp.read(rec, i)
            if rec == "degradation1" and i == 7:
                f = f.copy()
                f[:, :, camp.geometry.device_channels(3)] = 0
            return f
    res = run_antenna_study(ZeroDevice(), "zero", tmp_path, window=5, max_frames=FRAMES)
    assert res["recordings"]["degradation1"]["windows"] == 1        # frames 0..4; 5, 6 and 8..11 are too short
    with np.load(tmp_path / "levels" / "degradation1.npz") as z:
        assert np.flatnonzero(~z["quality"]).tolist() == [7]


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
        run_antenna_study(NoHealthy(), "x", tmp_path)
    assert not (tmp_path / "antennas.json").exists()


def test_quality_windows_never_cross_an_excluded_frame_or_an_index_gap():
    idx = np.array([0, 1, 2, 3, 4, 5, 8, 9, 10, 11])
    q = np.array([True, True, False, True, True, True, True, True, True, True])
    wins = quality_windows(idx, q, 2)
    assert [list(idx[w]) for w in wins] == [[0, 1], [3, 4], [8, 9], [10, 11]]


def test_the_bundle_reference_uses_only_the_healthy_quality_frames_and_names_frames_without_levels(ci_tokens):
    from scorelm.io.stores import load_frameset

    frames = load_frameset(ci_tokens)
    ref = reference_from_frames(frames)
    healthy = (frames.labels == 0) & frames.quality
    assert (ref.n_rx, ref.n_tx, ref.n_frames) == (16, 12, int(healthy.sum()))
    frames.antenna_levels[~healthy] = np.nan                 # nothing but healthy quality frames may enter
    assert reference_from_frames(frames) == ref
    assert reference_from_frames(frames.subset(frames.labels != 0)) is None
    frames.antenna_levels = None
    with pytest.raises(DataError, match="tokens/: the frames carry no per-antenna levels.*extract"):
        reference_from_frames(frames, where="tokens/")


def test_the_headline_states_recall_per_side_and_the_false_flags_of_clean_recordings(result):
    line = headline(result[1])
    assert "covered receivers found in 100.0 %" in line and "covered transmitters found in 100.0 %" in line
    assert "0.00 false flags per window on 4 recordings" in line


def test_the_study_reads_the_token_stores_levels_when_given_and_agrees_with_the_raw_frames(result, ci_campaign,
                                                                                            ci_tokens, tmp_path,
                                                                                            monkeypatch):
    from scorelm.io.stores import load_frameset

    _, res = result

    def boom(*a, **k):
        raise AssertionError("raw frames read for the levels")
    monkeypatch.setattr("scorelm.pipeline.antenna_levels_of", boom)
    frames = load_frameset(ci_tokens)
    again = run_antenna_study(load_campaign(ci_campaign), "ci", tmp_path / "st", window=5, max_frames=FRAMES,
                              frames=frames)
    assert again["recordings"] == res["recordings"] and not (tmp_path / "st" / "levels").exists()
    with pytest.raises(DataError, match="not this source's frames"):
        run_antenna_study(load_campaign(ci_campaign), "ci", tmp_path / "st2", window=5, max_frames=FRAMES,
                          frames=frames.subset(frames.index != 2))
