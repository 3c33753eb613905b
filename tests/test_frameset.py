"""FrameSet: aligned per-frame arrays, subsets, concatenation and raw-IQ access."""
import numpy as np
import pytest

from scorelm.frameset import FrameSet


def make(n, recording, start=0):
    return FrameSet(tokens=np.zeros((n, 2, 3), np.float32), mask=np.ones((n, 2), bool), peaks=np.zeros((n, 2, 2), np.int16),
                    rd_maps=np.zeros((n, 1, 2, 2), np.float32), labels=np.full(n, 3), severity=np.full(n, 1),
                    recording=np.array([recording] * n, object), index=np.arange(start, start + n),
                    time_s=np.arange(n) * 0.1, ego_speed=np.full(n, np.nan), quality=np.ones(n, bool))


def test_a_field_with_the_wrong_frame_count_is_named():
    fs = make(3, "blockage1")
    with pytest.raises(ValueError, match="FrameSet.quality has 2 frames; expected 3"):
        FrameSet(**{**{k: getattr(fs, k) for k in FrameSet._ARRAY_FIELDS}, "quality": np.ones(2, bool)})


def test_concat_keeps_recording_order_and_subset_keeps_every_field_aligned():
    fs = FrameSet.concat([make(3, "blockage1"), make(2, "healthy", start=10)])
    assert len(fs) == 5 and fs.recordings() == ["blockage1", "healthy"]
    assert fs.of_recording("healthy").tolist() == [3, 4]
    sub = fs.subset(fs.recording == "healthy")
    assert sub.index.tolist() == [10, 11] and sub.tokens.shape == (2, 2, 3) and sub.recordings() == ["healthy"]
    with pytest.raises(ValueError, match="at least one"):
        FrameSet.concat([])


def test_iq_goes_through_the_reader_with_recording_and_store_index():
    fs = make(2, "vibration1", start=5)
    with pytest.raises(RuntimeError, match="no raw-IQ reader"):
        fs.iq(0)
    fs.iq_reader = lambda rec, i: (rec, i)
    assert fs.subset([1]).iq(0) == ("vibration1", 6)


def test_antenna_levels_follow_subsets_and_survive_concat_only_when_every_part_has_them_alike():
    d = {"n_bins": 16, "n_rx": 2, "range_window": "hann-periodic", "levels_version": 3}

    def with_levels(n, rec, start=0, definition=d):
        fs = make(n, rec, start)
        fs.antenna_levels = np.arange(n * 3, dtype=float).reshape(n, 3) + start
        fs.meta = {"antenna_levels": definition}
        return fs

    both = FrameSet.concat([with_levels(3, "blockage1"), with_levels(2, "healthy", 10)])
    assert both.antenna_levels.shape == (5, 3) and both.meta["antenna_levels"] == d
    assert both.subset(both.recording == "healthy").antenna_levels.tolist() == [[10, 11, 12], [13, 14, 15]]
    assert FrameSet.concat([with_levels(3, "blockage1"), make(2, "healthy")]).antenna_levels is None
    other = FrameSet.concat([with_levels(3, "blockage1"), with_levels(2, "healthy", 10, {**d, "n_bins": 8})])
    assert other.antenna_levels is None and "antenna_levels" not in other.meta
    with pytest.raises(ValueError, match="antenna_levels must be"):
        FrameSet(**{k: getattr(both, k) for k in FrameSet._ARRAY_FIELDS}, antenna_levels=np.zeros((4, 3)))
