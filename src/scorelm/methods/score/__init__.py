"""SCORE: scatterer-conditioned operator-response encoder (paper "SCORE Radar Representation").

Modules: ``scan`` (selective scan, eqs. 2-3, fast kernel + reference twin), ``encoder``
(shared peak encoder, 38,880 parameters), ``pretrain`` (standardiser, corruption,
reconstruction + split-set VICReg), ``readout`` (directional readout, 640 coefficients),
``method`` (the registered ``"score"`` method), ``fused`` (beyond the paper: SCORE with the raw readout
beside it, scored by the mean of both), ``bundle`` (safetensors + JSON save/load).
"""
from .bundle import load_bundle, save_bundle
from .fused import READOUTS, FusedScore
from .encoder import VARIANTS, EncoderConfig, ScoreEncoder, count_parameters, embed_frames
from .method import ScoreConfig, ScoreMethod
from .pretrain import PretrainConfig, Standardiser, pretrain
from .readout import DirectionalReadout, certified_radius, margins, window_means
from .scan import selective_scan, selective_scan_ref

__all__ = ["selective_scan", "selective_scan_ref", "EncoderConfig", "ScoreEncoder", "VARIANTS", "count_parameters",
           "embed_frames", "PretrainConfig", "Standardiser", "pretrain", "DirectionalReadout", "window_means",
           "margins", "certified_radius", "ScoreConfig", "ScoreMethod", "save_bundle", "load_bundle",
           "FusedScore", "READOUTS"]
