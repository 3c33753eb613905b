import pytest

from scorelm.protocol.folds import make_folds
from scorelm.recordings import FAULT_RECORDINGS, other_severity


def test_eight_folds_hold_out_each_fault_recording_once():
    folds = make_folds()
    assert [f.target for f in folds] == list(FAULT_RECORDINGS)
    assert len(folds) == 8


def test_healthy_and_other_severity_stay_source():
    for f in make_folds():
        assert "healthy" in f.source
        assert other_severity(f.target) in f.source
        assert f.target not in f.source


def test_protocol_refuses_a_campaign_without_healthy():
    with pytest.raises(ValueError, match="healthy"):
        make_folds(["vibration1", "vibration2"])
