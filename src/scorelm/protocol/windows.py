"""Observation windows (paper, "Observation units").

Non-overlapping decisions inside contiguous valid blocks. Windows never cross
recording boundaries, quality-excluded frames, or gaps (a jump in frame index,
including gaps injected by the frame-gap experiment). Leftover frames at the end
of a block that do not fill a window are dropped.
"""
from __future__ import annotations

import numpy as np

from ..frameset import FrameSet

HORIZONS: tuple[int, ...] = (1, 10, 50, 100)   # frames per decision (paper, Table "primary")
CENTRE_WINDOW = 10                              # source centres always use ten-frame windows


def consecutive_runs(indices: np.ndarray, positions: np.ndarray) -> list[np.ndarray]:
    """Runs of consecutive frame indices among ``positions`` of one recording (the array-level core).

    Args:
        indices: frame index of every position (indexable by ``positions``).
        positions: (n,) int positions of one recording's usable frames, in any order.
    Returns:
        list of non-empty int arrays of positions, each sorted by frame index with no index gap.
    """
    p = np.asarray(positions, dtype=np.int64)
    if p.size == 0:
        return []
    p = p[np.argsort(indices[p], kind="stable")]
    return np.split(p, np.flatnonzero(np.diff(indices[p]) != 1) + 1)


def split_windows(blocks: list[np.ndarray], length: int) -> list[np.ndarray]:
    """Non-overlapping ``length``-frame windows from the start of each block; leftovers are dropped."""
    if length < 1:
        raise ValueError(f"window length must be >= 1; got {length}")
    return [b[k * length:(k + 1) * length] for b in blocks for k in range(len(b) // length)]


def valid_blocks(frames: FrameSet, positions: np.ndarray | None = None,
                 use_quality: bool = True) -> list[np.ndarray]:
    """Contiguous runs of usable frames, per recording.

    Args:
        frames: the FrameSet.
        positions: (n,) candidate positions into ``frames`` (default: all). Frames left out
            (e.g. removed by a gap) break blocks because their index is missing.
        use_quality: drop frames whose ``quality`` is False (the paper's exclusion).
    Returns:
        list of int arrays of positions, each a run of consecutive frame indices of one recording.
    """
    pos = np.arange(len(frames)) if positions is None else np.asarray(positions, dtype=np.int64)
    if use_quality:
        pos = pos[frames.quality[pos]]
    blocks: list[np.ndarray] = []
    for rec in dict.fromkeys(frames.recording[pos].tolist()):
        blocks.extend(consecutive_runs(frames.index, pos[frames.recording[pos] == rec]))
    return blocks


def make_windows(frames: FrameSet, length: int, positions: np.ndarray | None = None,
                 use_quality: bool = True) -> list[np.ndarray]:
    """Non-overlapping windows of ``length`` frames inside valid blocks.

    Returns:
        list of (length,) int arrays of positions into ``frames``.
    """
    return split_windows(valid_blocks(frames, positions, use_quality), length)


def window_labels(frames: FrameSet, windows: list[np.ndarray]) -> np.ndarray:
    """(n_windows,) Fault id of each window (windows never cross recordings)."""
    return np.array([int(frames.labels[w[0]]) for w in windows], dtype=np.int64)


def window_recordings(frames: FrameSet, windows: list[np.ndarray]) -> np.ndarray:
    return np.array([str(frames.recording[w[0]]) for w in windows], dtype=object)


def remove_central_gap(frames: FrameSet, positions: np.ndarray, fraction: float) -> np.ndarray:
    """Drop the central ``fraction`` of each recording's frames (paper, "frame-gap removal").

    The remaining frames keep their indices, so windows rebuilt from them never bridge the gap.

    Args:
        positions: (n,) positions into ``frames``.
        fraction: share of each recording's frames removed from its middle, in [0, 1).
    """
    if not 0.0 <= fraction < 1.0:
        raise ValueError(f"gap fraction must be in [0, 1); got {fraction}")
    positions = np.asarray(positions, dtype=np.int64)
    if fraction == 0:
        return positions
    keep = []
    for rec in dict.fromkeys(frames.recording[positions].tolist()):
        p = positions[frames.recording[positions] == rec]
        p = p[np.argsort(frames.index[p], kind="stable")]
        n_gap = int(round(fraction * len(p)))
        start = (len(p) - n_gap) // 2
        keep.append(np.concatenate([p[:start], p[start + n_gap:]]))
    return np.concatenate(keep) if keep else positions[:0]
