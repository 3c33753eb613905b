"""The one label table: nine recordings, their Rad-R aliases, severities and the frame table."""
import math

import pytest

from scorelm.recordings import (FAULT_NAMES, FAULT_RECORDINGS, RECORDINGS, Fault, FrameInfo, canonical_name,
                                frame_table, infos_from_table, other_severity, recording_spec)


def test_nine_recordings_one_healthy_and_two_severities_of_each_fault():
    assert len(RECORDINGS) == 9 and len(FAULT_RECORDINGS) == 8
    for fault in FAULT_NAMES:
        assert sorted(r.severity for r in RECORDINGS if r.fault.label == fault) == [1, 2]
    assert [r.fault for r in RECORDINGS if r.severity == 0] == [Fault.HEALTHY]


@pytest.mark.parametrize("alias, name", [("yaw0", "misalignment1"), ("YAW2", "misalignment2"), ("degrade0", "degradation1"),
                                         ("degrade1", "degradation2"), (" vib2 ", "vibration2"), ("normal", "healthy")])
def test_rad_r_spellings_map_to_canonical_names(alias, name):
    assert canonical_name(alias) == name


def test_unknown_recording_error_lists_the_known_names():
    with pytest.raises(KeyError, match="unknown recording 'yaw9'; known names: healthy, vibration1"):
        recording_spec("yaw9")


def test_other_severity_pairs_the_two_captures_of_a_fault_and_healthy_has_none():
    for r in FAULT_RECORDINGS:
        o = other_severity(r)
        assert o != r and recording_spec(o).fault == recording_spec(r).fault and other_severity(o) == r
    with pytest.raises(ValueError, match="healthy"):
        other_severity("healthy")


def test_frame_table_round_trips_frame_infos_including_nan_speed_and_quality():
    infos = [FrameInfo("blockage2", 0, 0.0, float("nan"), 3, 2, True), FrameInfo("blockage2", 1, 0.1, 1.25, 3, 2, False)]
    back = infos_from_table("blockage2", frame_table(infos))
    assert math.isnan(back[0].ego_speed_m_s)
    assert back[1] == infos[1] and back[0].quality_ok and not back[1].quality_ok
