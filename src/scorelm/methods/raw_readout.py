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

The group variants ``only_<group>`` (:data:`GROUP_VARIANTS`; beyond the ablations, run only when
``--variants`` names them) restrict it instead to one coordinate group of the token,
``TokenLayout.token_slices``: the loop IQ (``only_loop_iq``, the 512 coordinates of ``temporal_only``)
or one descriptor group (``only_device_amplitudes``, ``only_rx_phasors``, ...). Where a fault's evidence
lies, and whether it transfers from one severity to the other, can so be read group by group: a
group whose readout gets a held-out capture right carries a source-severity direction that the
other severity shares.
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


GROUP_PREFIX = "only_"
# one coordinate group of the MMWCAS token each (TokenLayout.token_slices; the spread descriptors, in stores
# that hold them, are groups too: only_rx_spread, only_tx_spread)
_EVERY_GROUP = TokenLayout.for_radar(DEFAULT_PROFILE, DEFAULT_GEOMETRY, rx_spread=True, tx_spread=True)
GROUP_VARIANTS: tuple[str, ...] = tuple(GROUP_PREFIX + g for g in _EVERY_GROUP.token_slices)


def group_columns(layout: TokenLayout, variant: str) -> np.ndarray:
    """Token columns of group variant ``only_<group>`` under ``layout``, ascending; DataError when the
    layout has no such group (a spread descriptor the token stores were extracted without)."""
    group = variant[len(GROUP_PREFIX):]
    slices = layout.token_slices
    if group not in slices:
        raise DataError("frames.tokens", f"raw_readout variant {variant!r}: these tokens have no {group!r} "
                                         f"coordinates; their groups are {', '.join(slices)}")
    return np.arange(slices[group].start, slices[group].stop)


@register("raw_readout")
class RawReadoutMethod(Method):
    classes = FAULT_CLASSES
    scores_source_windows = True          # the selective-prediction threshold, as for SCORE
    # the input sets of SCORE's ablations, then the single groups; no mixer to swap
    variants = tuple(v for v in PAPER_VARIANTS if v != "full") + GROUP_VARIANTS
    note = ("beyond the paper: SCORE's directional readout on the raw standardised tokens (its t-SNE \"before\" "
            "view), no encoder; what the encoder adds over the readout rule (deterministic)")

    @classmethod
    def variant_note(cls, variant: str) -> str | None:
        if variant in PAPER_VARIANTS and variant != "full":
            return f"beyond the paper: the raw readout on the input coordinates of SCORE's `{variant}` ablation, no encoder"
        if variant in GROUP_VARIANTS:
            return (f"beyond the paper: the raw readout on one coordinate group of the token, "
                    f"`{variant[len(GROUP_PREFIX):]}`, no encoder")
        return None

    def __init__(self, profile: str = "quick", variant: str = "full", **overrides):
        if variant not in PAPER_VARIANTS + GROUP_VARIANTS:
            raise ValueError(f"raw_readout: variant must be one of {PAPER_VARIANTS} (the input sets of SCORE's "
                             f"paper ablations) or {GROUP_VARIANTS} (one coordinate group); got {variant!r}")
        super().__init__(profile, **({"variant": variant} if variant != "full" else {}), **overrides)
        self.variant = variant
        self.standardiser: Optional[Standardiser] = None
        self.columns: Optional[np.ndarray] = None
        self.readout: Optional[DirectionalReadout] = None

    encoder_from_cache = False            # there is no encoder (what the sessions study records of a fold model)

    def embed(self, frames: FrameSet) -> np.ndarray:
        """(F, k) the frames' pooled standardised tokens over the variant's columns: what the readout's
        window means average (SCORE's frame embeddings z_f take this place in SCORE)."""
        if self.standardiser is None or self.columns is None:
            raise RuntimeError("RawReadoutMethod: call fit() before embedding")
        return self.standardiser.pooled(frames.tokens, frames.mask)[:, self.columns]

    def _window_inputs(self, frames: FrameSet, windows: list[np.ndarray]) -> np.ndarray:
        """(n_windows, k) window means of the pooled standardised tokens, the variant's columns."""
        return window_means(self.embed(frames), windows)

    def fit(self, data: FitData, seed: int) -> "RawReadoutMethod":
        frames = data.frames
        self.standardiser = Standardiser.fit(frames.tokens, frames.mask, ScoreConfig().std_floor)   # SCORE's floor
        layout = layout_of(frames, None)
        if layout.token_width != frames.tokens.shape[2]:
            raise DataError("frames.tokens", f"token width {frames.tokens.shape[2]} does not match the layout's "
                                             f"{layout.token_width} (loops x devices + descriptors)")
        self.columns = self.input_columns(layout)
        self.readout = DirectionalReadout.fit(self._window_inputs(frames, data.windows),
                                              np.asarray(data.window_labels), classes=self.classes)
        return self

    def input_columns(self, layout: TokenLayout) -> np.ndarray:
        """The token columns the variant reads under ``layout``, ascending."""
        if self.variant.startswith(GROUP_PREFIX):
            return group_columns(layout, self.variant)
        return EncoderConfig.from_layout(layout, variant=self.variant).input_index().numpy()

    def scores(self, frames: FrameSet, windows: list[np.ndarray]) -> np.ndarray:
        """(n_windows, 4) cosines r_{w,c} in ``classes`` order."""
        if self.standardiser is None or self.readout is None:
            raise RuntimeError("RawReadoutMethod: call fit() before scoring")
        return self.readout.scores(self._window_inputs(frames, windows))

    def n_inference_params(self) -> int:
        """The healthy centre and the four directions, 5 x k; before fitting, k of the MMWCAS layout (for a group
        variant, the group's width, spread groups included)."""
        if self.readout is None:
            # a group's width does not depend on which optional groups the layout holds
            grouped = self.variant.startswith(GROUP_PREFIX)
            layout = _EVERY_GROUP if grouped else TokenLayout.for_radar(DEFAULT_PROFILE, DEFAULT_GEOMETRY)
            return (1 + len(self.classes)) * len(self.input_columns(layout))
        return self.readout.n_coefficients
