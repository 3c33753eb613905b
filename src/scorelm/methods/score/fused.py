"""Beyond the paper: SCORE with the encoder-free raw readout beside it, scored by the mean of both.

The report's late fusion (``protocol/fusion.py``) evaluates, from stored records, a window scored by
the mean of SCORE's four cosines and those of the raw readout (``methods/raw_readout.py``: SCORE's
directional readout on the standardised tokens pooled over peaks, no encoder). :class:`FusedScore` is
the same rule as a model to take home (``scorelm train --readout fused``), so that ``diagnose`` and
``ask`` can use it:

    s_score (n, 4)   SCORE's cosines r_{w,c} (eq. 5) on the encoder's window means (128-d)
    s_raw   (n, 4)   the same readout rule on the window means of the pooled standardised tokens,
                     restricted to the coordinates the encoder reads (all W for full SCORE, the 54
                     descriptors for physical-only): SCORE's own standardiser, so exactly the raw
                     readout of that input set
    s       (n, 4)   (s_score + s_raw) / 2, decided by argmax; no Healthy output

Equal weights by construction: nothing is fitted beyond the two readouts' centres and directions,
both from the same labelled source windows. Every value of ``s`` is a cosine mean in [-1, 1].

Certification: each part is d_c . v with unit directions, so perturbing each part's unit query
vector by at most delta moves every part's cosine, and hence their mean, by at most delta; a fused
top-two margin above 2 delta keeps the argmax, and ``readout.certified_radius`` (margin / 2) bounds
a perturbation of both query vectors at once.

On the main simulated session this rule scored 85.58 % 10-frame recall over five seeds against
68.69 % for SCORE alone; on four independent sessions it helped less or not at all
(``results/README.md``). It is an option, not the default.
"""
from __future__ import annotations

import numpy as np

from ...frameset import FrameSet
from ..base import FitData
from .method import ScoreMethod
from .readout import DirectionalReadout, window_means

__all__ = ["READOUTS", "FusedScore"]

#: the readouts a bundle can carry: SCORE's own (the paper's), or its late fusion with the raw readout
READOUTS = ("score", "fused")


class FusedScore:
    """A fitted :class:`ScoreMethod` and the raw readout on its input coordinates; scores are their mean."""

    readout_name = "fused"

    def __init__(self, score: ScoreMethod, raw: DirectionalReadout):
        score._check_fitted()
        if tuple(raw.classes) != tuple(score.readout.classes):
            raise ValueError(f"FusedScore: the raw readout's classes {raw.classes} differ from SCORE's "
                             f"{score.readout.classes}")
        width = len(score.input_coordinates())
        if raw.mu0.shape[0] != width:
            raise ValueError(f"FusedScore: the raw readout has width {raw.mu0.shape[0]}; SCORE's "
                             f"{score.config.variant} encoder reads {width} coordinates")
        self.score = score
        self.raw = raw

    @classmethod
    def fit(cls, score: ScoreMethod, data: FitData) -> "FusedScore":
        """The raw readout from ``data``'s labelled source windows, beside an already fitted ``score``."""
        z = window_means(score.pooled_variant_inputs(data.frames), data.windows)
        raw = DirectionalReadout.fit(z, np.asarray(data.window_labels), classes=score.readout.classes)
        return cls(score, raw)

    @property
    def classes(self) -> tuple[int, ...]:
        return self.score.classes

    @property
    def seed(self):
        return self.score.seed

    def part_scores(self, frames: FrameSet, windows: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """(SCORE's cosines, the raw readout's cosines), each (n_windows, 4) in ``classes`` order."""
        s = self.score.scores(frames, windows)          # checks the windows and the token width first
        if len(windows) == 0:
            return s, s.copy()
        return s, self.raw.scores(window_means(self.score.pooled_variant_inputs(frames), windows))

    @staticmethod
    def combine(score_part: np.ndarray, raw_part: np.ndarray) -> np.ndarray:
        """The fused scores of two parts' cosines (n, 4) each: their mean."""
        return 0.5 * (np.asarray(score_part) + np.asarray(raw_part))

    def scores(self, frames: FrameSet, windows: list[np.ndarray]) -> np.ndarray:
        """(n_windows, 4) the mean of the two parts' cosines."""
        return self.combine(*self.part_scores(frames, windows))

    def n_inference_params(self) -> int:
        """SCORE's inference coefficients plus the raw readout's centre and directions (5 x k)."""
        return self.score.n_inference_params() + self.raw.n_coefficients
