"""SCORE's directional readout on the raw standardised tokens, with no encoder: a control beyond the paper.

What SCORE's encoder adds over its readout rule. The inputs are exactly those of SCORE's t-SNE
"before" view (``Standardiser.pooled``, ``ScoreMethod.pooled_inputs``):

    x   = (tokens - mean) / scale          Standardiser fitted on the valid tokens of all
                                           source frames, as SCORE fits it    (F, P, W)
    p_f = masked mean of x over the frame's valid peaks                       (F, W)
    z_w = mean of p_f over the window's frames                                (n_windows, W)

and the readout is SCORE's (``score/readout.py``): the healthy centre and the four unit healthy-relative
fault directions from the labelled source windows, four cosines per window, no Healthy output. The
fitted coefficients are the centre and the directions, 5 x W (2,830 at the default W = 566); the
standardiser's statistics are excluded, as the paper's size count excludes scaler statistics. There
is nothing to train, so every seed gives the same decisions.

``variant`` (an override, as for SCORE; ``evaluate --experiments ablations`` sets it) restricts the
readout to the input coordinates of one of SCORE's paper ablations: ``physical_only`` the 54
descriptor coordinates, ``temporal_only`` the 512 loop coordinates, ``no_legacy`` all but the three
legacy-geometry coordinates (``EncoderConfig.input_index``). Standardisation is per coordinate, so this
is the full readout's pooled inputs restricted to those columns; 5 x k coefficients.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from ..errors import DataError
from ..frameset import FrameSet
from ..radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE, TokenLayout
from .base import FitData, Method
from .registry import register
from .score.encoder import PAPER_VARIANTS, EncoderConfig
from .score.method import ScoreConfig, layout_of
from .score.pretrain import Standardiser
from .score.readout import FAULT_CLASSES, DirectionalReadout, window_means


@register("raw_readout")
class RawReadoutMethod(Method):
    classes = FAULT_CLASSES
    scores_source_windows = True          # the selective-prediction threshold, as for SCORE
    variants = tuple(v for v in PAPER_VARIANTS if v != "full")   # the input sets; no mixer to swap

    def __init__(self, profile: str = "quick", variant: str = "full", **overrides):
        if variant not in PAPER_VARIANTS:
            raise ValueError(f"raw_readout: variant must be one of {PAPER_VARIANTS} (the input sets of SCORE's "
                             f"paper ablations); got {variant!r}")
        super().__init__(profile, **({"variant": variant} if variant != "full" else {}), **overrides)
        self.variant = variant
        self.standardiser: Optional[Standardiser] = None
        self.columns: Optional[np.ndarray] = None
        self.readout: Optional[DirectionalReadout] = None

    def _window_inputs(self, frames: FrameSet, windows: list[np.ndarray]) -> np.ndarray:
        """(n_windows, k) window means of the pooled standardised tokens, the variant's columns."""
        return window_means(self.standardiser.pooled(frames.tokens, frames.mask)[:, self.columns], windows)

    def fit(self, data: FitData, seed: int) -> "RawReadoutMethod":
        frames = data.frames
        self.standardiser = Standardiser.fit(frames.tokens, frames.mask, ScoreConfig().std_floor)   # SCORE's floor
        layout = layout_of(frames, None)
        if layout.token_width != frames.tokens.shape[2]:
            raise DataError("frames.tokens", f"token width {frames.tokens.shape[2]} does not match the layout's "
                                             f"{layout.token_width} (loops x devices + descriptors)")
        self.columns = EncoderConfig.from_layout(layout, variant=self.variant).input_index().numpy()
        self.readout = DirectionalReadout.fit(self._window_inputs(frames, data.windows),
                                              np.asarray(data.window_labels), classes=self.classes)
        return self

    def scores(self, frames: FrameSet, windows: list[np.ndarray]) -> np.ndarray:
        """(n_windows, 4) cosines r_{w,c} in ``classes`` order."""
        if self.standardiser is None or self.readout is None:
            raise RuntimeError("RawReadoutMethod: call fit() before scoring")
        return self.readout.scores(self._window_inputs(frames, windows))

    def n_inference_params(self) -> int:
        """The healthy centre and the four directions, 5 x k; before fitting, k of the MMWCAS layout."""
        if self.readout is None:
            layout = TokenLayout.for_radar(DEFAULT_PROFILE, DEFAULT_GEOMETRY)
            k = len(EncoderConfig.from_layout(layout, variant=self.variant).input_index())
            return (1 + len(self.classes)) * k
        return self.readout.n_coefficients
