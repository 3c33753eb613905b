"""Tiny synthetic FrameSets for the method tests.

Every recording of fault class ``c`` gets a bright 3 x 3 blob at a class-specific
place of its RD maps over noise, so the classes are separable; each recording also
has its own offset in dB (a "domain" shift).
"""
from __future__ import annotations

import dataclasses

import numpy as np
from scorelm.frameset import FrameSet
from scorelm.methods.base import FitData
from scorelm.radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE, TokenLayout

LAYOUT = TokenLayout.for_radar(DEFAULT_PROFILE, DEFAULT_GEOMETRY)   # full-width tokens (566)
TOKEN_PEAKS = 3

# (recording name, fault id, severity): one healthy, two recordings per fault
TINY_RECORDINGS = (("healthy", 0, 0), ("vibration1", 1, 1), ("vibration2", 1, 2), ("yaw1", 2, 1), ("yaw2", 2, 2),
                   ("blockage1", 3, 1), ("blockage2", 3, 2), ("degradation1", 4, 1), ("degradation2", 4, 2))


def make_frameset(n_frames: int = 12, map_shape: tuple[int, int, int] = (4, 16, 24), seed: int = 0,
                  recordings=TINY_RECORDINGS, blob_db: float = 8.0, bad_quality_every: int = 0) -> FrameSet:
    """A FrameSet of ``len(recordings) * n_frames`` frames with rd_maps (F, *map_shape) in dB."""
    rng = np.random.default_rng(seed)
    d, l, r = map_shape
    maps, labels, sev, rec, idx = [], [], [], [], []
    for k, (name, fault, severity) in enumerate(recordings):
        m = rng.normal(20.0, 1.0, size=(n_frames, d, l, r)).astype(np.float32)
        m += rng.normal(0.0, 1.0)  # recording offset (domain shift)
        if fault > 0:
            li = (fault * l) // 5
            ri = ((5 - fault) * r) // 6
            m[:, :, li:li + 3, ri:ri + 3] += blob_db
        maps.append(m)
        labels += [fault] * n_frames
        sev += [severity] * n_frames
        rec += [name] * n_frames
        idx += list(range(n_frames))
    f = len(labels)
    quality = np.ones(f, bool)
    if bad_quality_every:
        quality[::bad_quality_every] = False
    return FrameSet(tokens=np.zeros((f, 2, 3), np.float32), mask=np.ones((f, 2), bool),
                    peaks=np.zeros((f, 2, 2), np.int16), rd_maps=np.concatenate(maps), labels=np.asarray(labels),
                    severity=np.asarray(sev), recording=np.asarray(rec, dtype=object),
                    index=np.asarray(idx, np.int64), time_s=np.asarray(idx, np.float64) * 0.1,
                    ego_speed=np.full(f, np.nan), quality=quality)


def windows_of(frames: FrameSet, length: int = 4) -> tuple[list[np.ndarray], np.ndarray]:
    """Non-overlapping windows of ``length`` consecutive frames inside each recording, with labels."""
    wins, labs = [], []
    for name in frames.recordings():
        pos = frames.of_recording(name)
        for s in range(0, len(pos) - length + 1, length):
            wins.append(pos[s:s + length])
            labs.append(int(frames.labels[pos[s]]))
    return wins, np.asarray(labs, np.int64)


def make_fitdata(frames: FrameSet, length: int = 4) -> FitData:
    wins, labs = windows_of(frames, length)
    return FitData(frames=frames, windows=wins, window_labels=labs)


def make_token_frameset(seed: int = 0, shift: float = 40.0, where: int = 0):
    """Small frames of full-width tokens that move along coordinate ``where + fault`` for fault
    recordings; the third peak is padding (masked, holding a large value that must not count)."""
    fs = make_frameset(n_frames=12, seed=seed)
    rng = np.random.default_rng(seed)
    tokens = rng.normal(0.0, 1.0, size=(len(fs), TOKEN_PEAKS, LAYOUT.token_width)).astype(np.float32)
    tokens *= rng.uniform(0.5, 3.0, size=LAYOUT.token_width).astype(np.float32)
    for f, fault in enumerate(fs.labels):
        if fault:
            tokens[f, :, where + fault] += shift
    mask = np.ones((len(fs), TOKEN_PEAKS), bool)
    mask[:, 2] = False
    tokens[:, 2] = 1e3
    return dataclasses.replace(fs, tokens=tokens.astype(np.float32), mask=mask,
                               peaks=np.zeros((len(fs), TOKEN_PEAKS, 2), np.int16))
