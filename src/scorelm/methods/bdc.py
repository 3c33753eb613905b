"""BDC (adapted): two 1-D CNNs with a learned adversarial perturbation (paper, "Classifier competitors").

Upstream: GuoweiaaZhang/BDC (learning mechanism re-implemented, no code copied).
Radar adaptation: the four source-standardised per-device RD maps (F, D, L, R) dB are
flattened to D channels of length L*R (4 x 7,680 for MMWCAS), and the
length-dependent classifier input follows from that length.

Networks (both identical, five stages of Conv1d-InstanceNorm-ReLU-MaxPool, channels
16/32/64/128/128, kernels 32 then 3, pools 2/2/4/4/2 as upstream)::

    x (B, D, L*R) -> stage1 -> [perturbation, second network only] -> stage2..5
                  -> flatten (B, 128 * T5) -> Linear(., 128) -> Linear(128, 5)

For length 7,680, T5 = 58, so the flattened width is 7,424 (upstream's 768 = 128 x 6
belongs to its 1,024-point inputs); with that layer the deployed graph (second
network + its classifier, perturbation off) has exactly the paper's 1,034,869
parameters. The perturbation (upstream "LSP") maps each stage-1 channel's response
(length T1) to a scale and shift, ``(1 + gamma) * h + beta``.

Losses per update (a batch of ``batch_windows`` windows; frames of a window share its label):

* main step: CE(first) + CE(second) on window-mean logits
  + 10 * L1(per-frame stage-3 covariances of the two networks)
  + 1 * cross-whitening (per frame: diagonal of the stage-3 cross-correlation -> 1)
  + 0.1 * supervised contrastive (T = 0.07) on the L2-normalised window-mean logits of
  the two networks as two views. Updates both networks and classifiers (not the perturbation).
* perturbation step: maximise 0.1 * CORAL(stage-1 maps of the two networks, frames as
  samples); updates only the perturbation.

Inference: the second network without its perturbation, window-mean logits.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar, Optional

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ..errors import DataError
from ..profiles import check_profile
from ..radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE
from .base import FitData, check_non_negative
from .batch_norm import InstanceNorm1d
from .common import N_CLASSES, RDStandardizer, count_params, seed_everything
from .pooling import ReLUMaxPool1d
from .registry import register
from .windowed import RDSequenceMethod, TrainingWindows, training_windows, window_mean


# Paper input size: one map per receiving device, all loops, range bins 8..127 of the
# n_samples-point range FFT ("Scatterer-conditioned tokens"): 4 x 64 x 120 for MMWCAS.
PAPER_INPUT = (DEFAULT_GEOMETRY.n_devices, DEFAULT_PROFILE.n_loops, DEFAULT_PROFILE.n_samples // 2 - 8)


# --------------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class BDCConfig:
    # the encoders' architecture and the memory-only scoring batch; the rest is the training recipe
    NOT_RECIPE: ClassVar[tuple[str, ...]] = ("channels", "first_kernel", "kernel", "pools", "hidden", "cov_stage",
                                             "score_batch")
    # Paper "Classifier competitors": Adam 5e-4, weight decay 5e-5, 100 epochs, FP32.
    epochs: int = 100
    lr: float = 5e-4
    weight_decay: float = 5e-5
    # Paper "Label budgets and component controls": batches of 16 windows, CE on window-mean logits.
    batch_windows: int = 16
    # Frames drawn per window and update (None: all ten). Reduced profiles subsample for CPU time.
    max_frames_per_window: Optional[int] = None
    # Upstream BDC loss weights (competitors page): 10 x covariance L1, 1 x cross-whitening,
    # 0.1 x supervised contrastive at temperature 0.07, perturbation CORAL weight 0.1.
    cov_weight: float = 10.0
    whiten_weight: float = 1.0
    supcon_weight: float = 0.1
    supcon_temperature: float = 0.07
    coral_weight: float = 0.1
    # Upstream architecture: channels 16/32/64/128/128, first kernel 32 then 3, pools 2/2/4/4/2,
    # 128-wide hidden layer; covariance/whitening on stage-3 maps, perturbation after stage 1.
    channels: tuple[int, ...] = (16, 32, 64, 128, 128)
    first_kernel: int = 32
    kernel: int = 3
    pools: tuple[int, ...] = (2, 2, 4, 4, 2)
    hidden: int = 128
    cov_stage: int = 3
    # Class-balanced window draws, as every competitor's source supervision ("Classifier competitors").
    balanced: bool = True
    score_batch: int = 64

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_windows < 2:
            raise ValueError(f"BDCConfig: need epochs >= 1 and batch_windows >= 2; got {self.epochs}, {self.batch_windows}")
        if self.max_frames_per_window is not None and self.max_frames_per_window < 1:
            raise ValueError(f"BDCConfig.max_frames_per_window must be >= 1 or None; got {self.max_frames_per_window}")
        if len(self.channels) != len(self.pools) or not 1 <= self.cov_stage <= len(self.channels):
            raise ValueError("BDCConfig: channels and pools must have equal length and cov_stage must name a stage")
        if self.lr <= 0 or self.supcon_temperature <= 0:
            raise ValueError("BDCConfig: lr and supcon_temperature must be positive")
        check_non_negative(self, "weight_decay", "cov_weight", "whiten_weight", "supcon_weight", "coral_weight")

    @classmethod
    def for_profile(cls, name: str) -> "BDCConfig":
        check_profile(name)
        if name == "paper":
            return cls()
        if name == "quick":
            # CPU sweep in minutes: fewer epochs, two frames per window per update.
            return cls(epochs=8, max_frames_per_window=2)
        return cls(epochs=1, batch_windows=4, max_frames_per_window=2)


# --------------------------------------------------------------------------- networks
class LearnedPerturbation(nn.Module):
    """Per-channel affine from the features: (1 + gamma(h)) * h + beta(h).

    h: (B, C, T) stage-1 maps; gamma, beta: (B, C, 1) from linear maps of each channel's T values.
    """

    def __init__(self, length: int):
        super().__init__()
        self.to_gamma = nn.Linear(length, 1)
        self.to_beta = nn.Linear(length, 1)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return (1.0 + self.to_gamma(h)) * h + self.to_beta(h)


class BDCEncoder(nn.Module):
    """Five-stage 1-D CNN; x (B, D, N) -> flat features (B, channels[-1] * T5)."""

    def __init__(self, in_channels: int, length: int, cfg: BDCConfig):
        super().__init__()
        stages, c_in, t = [], in_channels, length
        self.lengths: list[int] = []
        for i, (c, p) in enumerate(zip(cfg.channels, cfg.pools)):
            k = cfg.first_kernel if i == 0 else cfg.kernel
            conv_len = t - k + 1
            if conv_len < 2 * p:
                # instance norm over fewer than 2 pooled values makes the stage's output constant
                raise DataError("rd_maps", f"BDC: sequence length {length} is too short: stage {i + 1} convolution "
                                f"gives {conv_len} samples; need at least {2 * p} (loops x range bins >= about 1,000)")
            t = conv_len // p
            # fused kernels: InstanceNorm1d (batch_norm.py, PyTorch's values to rounding) and
            # ReLU - MaxPool1d(p) (pooling.py, the same bits)
            stages.append(nn.Sequential(nn.Conv1d(c_in, c, k), InstanceNorm1d(c), ReLUMaxPool1d(p)))
            self.lengths.append(t)
            c_in = c
        self.stages = nn.ModuleList(stages)
        self.flat_dim = c_in * t
        self.cov_stage = cfg.cov_stage

    def forward(self, x: torch.Tensor, perturbation: Optional[nn.Module] = None):
        """Returns (flat features (B, flat_dim), stage-1 maps (B, C1, T1), stage-``cov_stage`` maps)."""
        h = self.stages[0](x)
        if perturbation is not None:
            h = perturbation(h)
        first, mid = h, h if self.cov_stage == 1 else None
        for i, st in enumerate(self.stages[1:], start=2):
            h = st(h)
            if i == self.cov_stage:
                mid = h
        return h.flatten(1), first, mid


def classifier_head(flat_dim: int, hidden: int) -> nn.Sequential:
    """Upstream's two linear layers (no nonlinearity between them): flat -> hidden -> 5."""
    return nn.Sequential(nn.Linear(flat_dim, hidden), nn.Linear(hidden, N_CLASSES))


class BDCNetworks(nn.Module):
    """Both networks, both heads and the perturbation; ``logits`` is the deployed path."""

    def __init__(self, in_channels: int, length: int, cfg: BDCConfig):
        super().__init__()
        self.first = BDCEncoder(in_channels, length, cfg)
        self.second = BDCEncoder(in_channels, length, cfg)
        self.head_first = classifier_head(self.first.flat_dim, cfg.hidden)
        self.head_second = classifier_head(self.second.flat_dim, cfg.hidden)
        self.perturbation = LearnedPerturbation(self.second.lengths[0])

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        """Deployed graph: second network, perturbation off. x (B, D, N) -> (B, 5)."""
        return self.head_second(self.second(x)[0])

    def deployed_modules(self) -> tuple[nn.Module, ...]:
        return (self.second, self.head_second)


def build_networks(in_channels: int, length: int, cfg: Optional[BDCConfig] = None) -> BDCNetworks:
    return BDCNetworks(in_channels, length, cfg or BDCConfig())


# --------------------------------------------------------------------------- losses
def feature_covariance(h: torch.Tensor, eps: float = 1e-5) -> torch.Tensor:
    """Per-sample (uncentred, as upstream) channel covariance: h (B, C, T) -> (B, C, C)."""
    t = h.shape[-1]
    eye = torch.eye(h.shape[1], dtype=h.dtype, device=h.device)
    return torch.bmm(h, h.transpose(1, 2)) / max(t - 1, 1) + eps * eye


def cross_whitening_loss(a: torch.Tensor, b: torch.Tensor, eps: float = 1e-5) -> torch.Tensor:
    """Mean over samples of MSE(diag(a b^T / (T-1)) + eps, 1); a, b (B, C, T)."""
    t = a.shape[-1]
    diag = (a * b).sum(-1) / max(t - 1, 1) + eps
    return ((diag - 1.0) ** 2).mean(dim=1).mean()


def supcon_loss(views: torch.Tensor, labels: torch.Tensor, temperature: float) -> torch.Tensor:
    """Supervised contrastive loss (all anchors), views (B, V, d) L2-normalised, labels (B,)."""
    b, v, _ = views.shape
    z = views.transpose(0, 1).reshape(b * v, -1)
    lab = labels.repeat(v)
    sim = z @ z.T / temperature
    sim = sim - sim.max(dim=1, keepdim=True).values.detach()
    not_self = ~torch.eye(b * v, dtype=torch.bool, device=z.device)
    pos = (lab[:, None] == lab[None, :]) & not_self
    exp = torch.exp(sim) * not_self
    log_prob = sim - torch.log(exp.sum(1, keepdim=True))
    mean_pos = (pos * log_prob).sum(1) / pos.sum(1).clamp_min(1)
    return -mean_pos.mean()


def coral_reference(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """CORAL between sample sets x, y (n, d): ||C_x - C_y||_F^2 / (4 d^4) with unnormalised
    scatter matrices, as upstream (mean over d^2 entries, divided by 4 d^2). Builds d x d matrices."""
    d = x.shape[1]
    xm = x - x.mean(0, keepdim=True)
    ym = y - y.mean(0, keepdim=True)
    diff = xm.T @ xm - ym.T @ ym
    return (diff ** 2).mean() / (4 * d * d)


def coral_gram(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Same value as :func:`coral_reference` through n x n Gram matrices (d can be 10^5), in x's dtype.

    With X, Y the centred sets and D = X - Y, X^T X - Y^T Y = Y^T D + D^T Y + D^T D, so

        ||X^T X - Y^T Y||_F^2 = 2 tr((D Y^T)^2) + 2 <D D^T, Y Y^T> + 4 tr(D D^T D Y^T) + ||D D^T||^2,

    every term of the size of the difference. The direct expansion ||X X^T||^2 + ||Y Y^T||^2 -
    2 ||X Y^T||^2 cancels terms of the size of ||X||^4 and needed float64; this form is as accurate
    in float32 (relative 1e-7 to 2e-3 from perturbations 1 to 1e-6, as the float64 expansion of the
    same float32 inputs) and 1.4x faster at BDC's stage-1 size (160 x 122,384, forward + backward).
    """
    d = x.shape[1]
    xm = x - x.mean(0, keepdim=True)
    ym = y - y.mean(0, keepdim=True)
    dm = xm - ym
    g_dd, g_dy, g_yy = dm @ dm.T, dm @ ym.T, ym @ ym.T
    s = 2 * (g_dy * g_dy.T).sum() + 2 * (g_dd * g_yy).sum() + 4 * (g_dd * g_dy.T).sum() + g_dd.pow(2).sum()
    return s / (4.0 * float(d) ** 4)


# --------------------------------------------------------------------------- method
@register("bdc")
class BDC(RDSequenceMethod):
    """BDC adapted to four-device RD sequences; native five-class window scores."""

    config_cls = BDCConfig

    def fit(self, data: FitData, seed: int) -> "BDC":
        cfg = self.config
        t0 = time.perf_counter()
        seed_everything(seed)
        rng = np.random.default_rng(seed)
        tw: TrainingWindows = training_windows(data)
        self.scaler = RDStandardizer().fit(data.frames.rd_maps[tw.all_positions()])
        get = self._inputs(data.frames)
        _, d, l, r = data.frames.rd_maps.shape
        nets = build_networks(d, l * r, cfg)

        def main_loss(x, y, owner, n_windows):
            # classification on window-mean logits, per-frame covariance and whitening terms
            f1, _, m1 = nets.first(x)
            f2, _, m2 = nets.second(x, nets.perturbation)
            lg1 = window_mean(nets.head_first(f1), owner, n_windows)
            lg2 = window_mean(nets.head_second(f2), owner, n_windows)
            ce = F.cross_entropy(lg1, y) + F.cross_entropy(lg2, y)
            cov = F.l1_loss(feature_covariance(m1), feature_covariance(m2))
            white = cross_whitening_loss(m1, m2)
            con = supcon_loss(torch.stack([F.normalize(lg1, dim=1), F.normalize(lg2, dim=1)], 1), y,
                              cfg.supcon_temperature)
            return ce + cfg.cov_weight * cov + cfg.whiten_weight * white + cfg.supcon_weight * con, ce

        def stage1_coral(x):
            # the perturbation enlarges the stage-1 CORAL discrepancy (only the perturbation moves)
            with torch.no_grad():
                h1 = nets.first.stages[0](x)
                h2 = nets.second.stages[0](x)
            return coral_gram(h1.flatten(1), nets.perturbation(h2).flatten(1))

        return self._train_adversarially(nets, tw, get, rng, t0, main_loss=main_loss, perturbation_gap=stage1_coral,
                                         gap_weight=cfg.coral_weight, gap_name="coral")

    def _logit_fn(self):
        return self.nets.logits

    def n_inference_params(self) -> int:
        """Deployed count of the fitted graph; before ``fit``, of the graph at the paper's input size."""
        if self.nets is None:
            return inference_params_for(*PAPER_INPUT, self.config)
        return count_params(*self.nets.deployed_modules())


def inference_params_for(n_devices: int, n_loops: int, n_range_bins: int, cfg: Optional[BDCConfig] = None) -> int:
    """Deployed parameter count for D x (L*R) inputs, without training
    (4 devices x 64 loops x 120 kept range bins gives the paper's 1,034,869)."""
    return count_params(*build_networks(n_devices, n_loops * n_range_bins, cfg).deployed_modules())
