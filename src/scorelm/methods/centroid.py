"""Nearest class centre on peak-pooled raw tokens: a sanity baseline, not one of the paper's methods.

It fits in milliseconds, so it exercises the protocol (executors, resumption, reports) and gives a
floor that any learned method should beat. Window score: negative squared distance between the
window's mean standardised token (masked mean over valid peaks, then over frames) and each class's
source centre.
"""
from __future__ import annotations

import numpy as np

from ..frameset import FrameSet
from ..radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE, TokenLayout
from .base import FitData, Method
from .registry import register


def pooled_tokens(frames: FrameSet, positions: np.ndarray) -> np.ndarray:
    """(n, W) masked mean over valid peaks of each frame's tokens."""
    m = frames.mask[positions].astype(np.float32)[..., None]
    return (frames.tokens[positions] * m).sum(axis=1) / np.maximum(m.sum(axis=1), 1.0)


@register("centroid")
class CentroidMethod(Method):
    note = ("beyond the paper: a sanity floor, the nearest source class centre of the window's mean standardised "
            "raw token (no learned encoder; deterministic, so every seed gives the same decisions)")

    def fit(self, data: FitData, seed: int) -> "CentroidMethod":
        valid = np.flatnonzero(data.frames.quality)
        z = pooled_tokens(data.frames, valid)
        self.mean_, self.std_ = z.mean(axis=0), z.std(axis=0) + 1e-6
        pooled = np.stack([self._window(data.frames, w) for w in data.windows])
        present = [c for c in self.classes if np.any(data.window_labels == c)]
        self.classes = tuple(present)
        self.centres_ = np.stack([pooled[data.window_labels == c].mean(axis=0) for c in present])
        return self

    def _window(self, frames: FrameSet, w: np.ndarray) -> np.ndarray:
        return ((pooled_tokens(frames, w) - self.mean_) / self.std_).mean(axis=0)

    def scores(self, frames: FrameSet, windows: list[np.ndarray]) -> np.ndarray:
        z = np.stack([self._window(frames, w) for w in windows])
        return -((z[:, None, :] - self.centres_[None]) ** 2).sum(axis=-1)

    def n_inference_params(self) -> int:
        """The class centres, 5 x W; before fitting, W of the MMWCAS layout."""
        if not hasattr(self, "centres_"):
            return len(self.classes) * TokenLayout.for_radar(DEFAULT_PROFILE, DEFAULT_GEOMETRY).token_width
        return int(self.centres_.size)
