"""Tiny synthetic token FrameSets for the SCORE tests.

Tokens are random normal with a class-dependent shift (a fixed random direction per
fault, scaled by ``shift``) so that a directional readout has something to find; each
recording also gets its own small offset and a random number of valid peaks.
"""
from __future__ import annotations

import numpy as np
import pytest
from scorelm.frameset import FrameSet
from scorelm.methods.base import FitData
from scorelm.radar import TokenLayout

from methods_synth import windows_of

# single-chip-sized layout: 8 loops x (2 x 1 device) + 30 descriptors = 46 coordinates, 4 peaks
TINY_LAYOUT = TokenLayout(n_loops=8, n_devices=1, rx_per_device=4, max_peaks=4)
RECORDINGS = (("healthy", 0, 0), ("vibration1", 1, 1), ("vibration2", 1, 2), ("yaw1", 2, 1), ("yaw2", 2, 2),
              ("blockage1", 3, 1), ("blockage2", 3, 2), ("degradation1", 4, 1), ("degradation2", 4, 2))


def make_token_frames(layout: TokenLayout = TINY_LAYOUT, n_frames: int = 20, shift: float = 3.0, seed: int = 0,
                      recordings=RECORDINGS, min_peaks: int = 1) -> FrameSet:
    rng = np.random.default_rng(seed)
    w, p = layout.token_width, layout.max_peaks
    class_dir = np.random.default_rng(1234).standard_normal((5, w)).astype(np.float32)
    class_dir[0] = 0.0
    toks, masks, labels, sev, rec, idx = [], [], [], [], [], []
    for name, fault, severity in recordings:
        t = rng.standard_normal((n_frames, p, w)).astype(np.float32) * 2.0 + 5.0
        t += shift * class_dir[fault] + 0.2 * rng.standard_normal(w).astype(np.float32)
        counts = rng.integers(min_peaks, p + 1, size=n_frames)
        m = np.arange(p)[None, :] < counts[:, None]
        t[~m] = 0.0
        toks.append(t)
        masks.append(m)
        labels += [fault] * n_frames
        sev += [severity] * n_frames
        rec += [name] * n_frames
        idx += list(range(n_frames))
    f = len(labels)
    return FrameSet(tokens=np.concatenate(toks), mask=np.concatenate(masks), peaks=np.zeros((f, p, 2), np.int16),
                    rd_maps=np.zeros((f, 1, 2, 2), np.float32), labels=np.asarray(labels, np.int64),
                    severity=np.asarray(sev, np.int64), recording=np.asarray(rec, dtype=object),
                    index=np.asarray(idx, np.int64), time_s=np.asarray(idx, np.float64) * 0.3,
                    ego_speed=np.full(f, np.nan), quality=np.ones(f, bool),
                    meta={"layout": {"n_loops": layout.n_loops, "n_devices": layout.n_devices,
                                     "rx_per_device": layout.rx_per_device, "max_peaks": layout.max_peaks}})


def token_windows(frames: FrameSet, length: int = 5):
    """Non-overlapping ``length``-frame windows per recording, with labels (``methods_synth.windows_of``)."""
    return windows_of(frames, length)


@pytest.fixture
def token_frames():
    return make_token_frames


@pytest.fixture
def fit_split():
    """(FitData of source recordings, target FrameSet, target windows, target labels) for one held-out pair."""
    def build(seed: int = 0, n_frames: int = 20):
        frames = make_token_frames(n_frames=n_frames, seed=seed)
        target_names = {"vibration2", "yaw2", "blockage2", "degradation2"}
        is_target = np.isin(frames.recording.astype(str), list(target_names))
        src, tgt = frames.subset(~is_target), frames.subset(is_target)
        sw, sl = token_windows(src)
        tw, tl = token_windows(tgt)
        return FitData(frames=src, windows=sw, window_labels=sl), tgt, tw, tl
    return build
