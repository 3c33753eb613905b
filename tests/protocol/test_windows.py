import numpy as np
import pytest

from scorelm.protocol.windows import (consecutive_runs, make_windows, remove_central_gap, split_windows, valid_blocks,
                                     window_labels)


def test_windows_never_cross_recordings_or_excluded_frames(frames):
    wins = make_windows(frames, 10)
    for w in wins:
        assert len(set(frames.recording[w])) == 1
        assert frames.quality[w].all()
        assert np.all(np.diff(frames.index[w]) == 1)


def test_excluded_run_splits_blocks_and_costs_decisions(frames):
    # blockage1 has frames 15..19 excluded: blocks 0..14 and 20..39 -> one + two ten-frame windows
    b = frames.subset(frames.of_recording("blockage1"))
    assert [len(x) for x in valid_blocks(b)] == [15, 20]
    assert len(make_windows(b, 10)) == 3
    assert len(make_windows(b, 1)) == 35


def test_windows_are_non_overlapping(frames):
    wins = make_windows(frames, 10)
    flat = np.concatenate(wins)
    assert len(flat) == len(set(flat.tolist()))


def test_window_labels_follow_the_recording(frames):
    wins = make_windows(frames, 10)
    labels = window_labels(frames, wins)
    assert all(labels[i] == frames.labels[w[0]] for i, w in enumerate(wins))


def test_central_gap_is_not_bridged(frames):
    v = frames.subset(frames.of_recording("vibration1"))
    kept = remove_central_gap(v, np.arange(len(v)), 0.25)
    assert len(kept) == 30
    wins = make_windows(v, 10, kept)
    # 40 frames, 10 removed from the middle (15..24): blocks of 15 and 15 -> 2 windows, none spanning the gap
    assert len(wins) == 2
    for w in wins:
        assert np.all(np.diff(v.index[w]) == 1)


def test_consecutive_runs_split_at_index_gaps_and_sort_by_index():
    indices = np.array([5, 3, 4, 9, 10, 7])
    runs = consecutive_runs(indices, np.arange(6))
    assert [indices[r].tolist() for r in runs] == [[3, 4, 5], [7], [9, 10]]
    assert consecutive_runs(indices, np.array([], dtype=np.int64)) == []


def test_split_windows_drops_leftovers_and_rejects_empty_length():
    blocks = [np.arange(7), np.arange(10, 13)]
    assert [w.tolist() for w in split_windows(blocks, 3)] == [[0, 1, 2], [3, 4, 5], [10, 11, 12]]
    with pytest.raises(ValueError, match="window length"):
        split_windows(blocks, 0)
