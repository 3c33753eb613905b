"""Synthetic FrameSets with known labels for protocol tests."""
from __future__ import annotations

import numpy as np
import pytest

from scorelm.frameset import FrameSet
from scorelm.recordings import RECORDINGS


def _make_frameset(n_frames: int = 40, bad: tuple[str, int, int] | None = ("blockage1", 15, 5),
                  width: int = 6, peaks: int = 3, seed: int = 0) -> FrameSet:
    """Nine recordings of ``n_frames`` frames; tokens carry a class-dependent offset."""
    rng = np.random.default_rng(seed)
    parts = []
    for spec in RECORDINGS:
        f = n_frames
        tokens = rng.normal(size=(f, peaks, width)).astype(np.float32)
        tokens[..., int(spec.fault) % width] += 3.0
        quality = np.ones(f, bool)
        if bad and spec.name == bad[0]:
            quality[bad[1]:bad[1] + bad[2]] = False
        parts.append(FrameSet(
            tokens=tokens, mask=np.ones((f, peaks), bool), peaks=np.zeros((f, peaks, 2), np.int16),
            rd_maps=rng.normal(size=(f, 2, 4, 5)).astype(np.float32),
            labels=np.full(f, int(spec.fault)), severity=np.full(f, spec.severity),
            recording=np.array([spec.name] * f, dtype=object), index=np.arange(f),
            time_s=np.arange(f) * 0.3, ego_speed=np.zeros(f), quality=quality))
    return FrameSet.concat(parts)


@pytest.fixture
def frames() -> FrameSet:
    return _make_frameset()


@pytest.fixture
def make_frameset():
    return _make_frameset


@pytest.fixture
def ctx(tmp_path, make_frameset):
    """A sweep context whose token folder is the synthetic FrameSet (held in the sweep's frame cache)."""
    from scorelm.protocol import sweep

    c = sweep.SweepContext(token_dir=tmp_path / "tokens", out_dir=tmp_path / "run", horizons=(1, 10))
    sweep._FRAMES_CACHE[str(c.token_dir.resolve())] = make_frameset()
    return c
