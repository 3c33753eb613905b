"""SCORE's directional readout on the raw standardised tokens, with no encoder: a control beyond the paper.

What SCORE's encoder adds over its readout rule. The inputs are exactly those of SCORE's t-SNE
"before" view (``Standardiser.pooled``, ``ScoreMethod.pooled_inputs``):

    x   = (tokens - mean) / scale          Standardiser fitted on the valid tokens of all source frames,
                                           as SCORE fits it     (F, P, W)
    p_f = masked mean of x over the frame's valid peaks                       (F, W)
    z_w = mean of p_f over the window's frames                                (n_windows, W)

and the readout is SCORE's (``score/readout.py``): the healthy centre and the four unit healthy-relative
fault directions from the labelled source windows, four cosines per window, no Healthy output. The
fitted coefficients are the centre and the directions, 5 x W (2,830 at the default W = 566); the
standardiser's statistics are excluded, as the paper's size count excludes scaler statistics. There
is nothing to train, so every seed gives the same decisions.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from ..frameset import FrameSet
from .base import FitData, Method
from .registry import register
from .score.method import ScoreConfig
from .score.pretrain import Standardiser
from .score.readout import FAULT_CLASSES, DirectionalReadout, window_means

@register("raw_readout")
class RawReadoutMethod(Method):
    classes = FAULT_CLASSES

    def __init__(self, profile: str = "quick", **overrides):
        super().__init__(profile, **overrides)
        self.standardiser: Optional[Standardiser] = None
        self.readout: Optional[DirectionalReadout] = None

    def fit(self, data: FitData, seed: int) -> "RawReadoutMethod":
        frames = data.frames
        self.standardiser = Standardiser.fit(frames.tokens, frames.mask, ScoreConfig().std_floor)   # SCORE's floor
        z = window_means(self.standardiser.pooled(frames.tokens, frames.mask), data.windows)
        self.readout = DirectionalReadout.fit(z, np.asarray(data.window_labels), classes=self.classes)
        return self

    def scores(self, frames: FrameSet, windows: list[np.ndarray]) -> np.ndarray:
        """(n_windows, 4) cosines r_{w,c} in ``classes`` order."""
        if self.standardiser is None or self.readout is None:
            raise RuntimeError("RawReadoutMethod: call fit() before scoring")
        return self.readout.scores(window_means(self.standardiser.pooled(frames.tokens, frames.mask), windows))

    def n_inference_params(self) -> int:
        if self.readout is None:
            raise RuntimeError("RawReadoutMethod: call fit() before counting coefficients")
        return self.readout.n_coefficients
