"""DDDG (adapted): dual disentanglement with RandMix and a recurrent Gumbel mask.

After GuoweiaaZhang/DDDG, adapted from 1-D vibration signals to the four-device RD
maps (paper, "Classifier competitors"; spec/competitors.md). Pieces:

* **RandMix** (:class:`RandMix`, no learned weights): four branches, each a random
  depthwise k x k convolution per receiving device (k = 3, 5, 7, 9; upstream filters
  its single signal channel alike; weights redrawn for every batch), instance
  normalisation re-styled with a random affine (AdaIN with a random style), a random
  transposed convolution back to the map size and a ReLU; the branches and the input
  are mixed with weight 0.2 each. The mixed batch is re-standardised per channel
  (upstream min-max scales its augmented set).
* **Backbone** (:class:`DDDGBackbone`): two Conv-BN-ReLU-MaxPool blocks (16, 32
  channels); a learnable channel mask (softmax over two rows, temperature 0.01)
  splits their output into fault-invariant and domain-specific parts; the invariant
  part continues through two more blocks (64, 64) and a 2 x 3 adaptive pool to a
  384-wide feature.
* **Dual contrastive disentanglement**: a variational projector (conv + mean and
  log-variance heads, reparameterised samples) embeds both parts of the original and
  augmented views; L_DC = 10 x L1(invariant embeddings, original vs augmented, both
  directions) + 0.001 x CLUB(domain-specific, original -> augmented) + the negative
  log-likelihood of the augmented domain-specific embedding under the original's
  Gaussian.
* **Recurrent Gumbel mask**: a masker MLP on the (detached) features, sampled k times
  with Gumbel-softmax (temperature 0.1), each sample fed back as the next logits,
  keeping the running element-wise maximum m. Classifiers: on masked features
  f * m, on the complementary features f * (1 - m) (the **fault** classifier), and on
  the full features. On CPU the noise comes from the counter-based generator
  (``counter_random.gumbel_noise``: the same distribution as torch.rand's, other draws)
  and the k steps with gradients run as one fused kernel pair (``recurrent_softmax``).

Each batch (40 original frames + their RandMix view) runs three updates, as upstream:
(1) backbone, projector, masked and fault classifiers on 0.01 L_DC + CE(masked) +
CE(fault) (masks are all ones during the first 41 % of the epochs, upstream's warm-up
of 41 of 100 epochs); (2) the full-feature classifier on its CE; (3) masker and masked
classifier on -0.1 CE(masked) + CE(fault) + 0.1 KL(full || fault). Adam 5e-4, weight
decay 5e-5, 100 epochs, shuffled batches (no class balancing, as upstream), final
checkpoint.

Inference uses only the fault path: backbone (with its channel mask) -> fault
classifier on the full features, as the upstream evaluation does; the window
decision is the mean of the frames' logits. Inference graph 141,027 parameters
(paper 141,141); training graph 1,214,409 (paper 1,214,111).
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any, ClassVar, Optional

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ..frameset import FrameSet
from ..profiles import check_profile
from ..radar import CascadeGeometry
from .base import FitData, Method, check_non_negative
from .batch_norm import BatchNorm2d
from .common import (N_CLASSES, RDStandardizer, TrainingExamples, count_params, minibatches, seed_everything,
                     standardised_rd, standardised_training_frames, window_mean_logits)
from .counter_random import gumbel_noise
from .cpu_kernels import cpu_float
from .resume import TrainingState
from .rdcnn import ConvBlock
from .recurrent_softmax import recurrent_gumbel_max
from .registry import register

# Widths chosen to land on the paper's counts: 141,027 inference (141,141) and
# 1,214,409 training-graph parameters (1,214,111).
BACKBONE_CHANNELS: tuple[int, int, int, int] = (16, 32, 64, 64)
POOL_CELLS: tuple[int, int] = (2, 3)
FEATURE_DIM: int = BACKBONE_CHANNELS[-1] * POOL_CELLS[0] * POOL_CELLS[1]   # 384
CLASSIFIER_HIDDEN: int = 205
PROJECTOR_CELLS: tuple[int, int] = (4, 7)
PROJECTOR_DIM: int = 128
MASKER_HIDDEN: int = 378


class RandMix(nn.Module):
    """Random-convolution style augmentation without learned weights.

    forward(x, generator=None): x (B, D, L, R) -> (B, D, L, R) float32 (same shape),
    re-standardised per channel over the batch.
    """

    def __init__(self, kernel_sizes: tuple[int, ...] = (3, 5, 7, 9), noise_level: float = 1e-3):
        super().__init__()
        self.kernel_sizes = tuple(kernel_sizes)
        self.noise_level = noise_level
        self.weight = 1.0 / (len(self.kernel_sizes) + 1)   # 0.2 each for four branches + the input

    @torch.no_grad()
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, d, h, w = x.shape
        noisy = x + torch.randn_like(x) * self.noise_level
        mixed = self.weight * x
        for k in self.kernel_sizes:
            kk = k if min(h, w) >= k else max(1, min(h, w) - (1 - min(h, w) % 2))   # odd, fits the map
            w_down = torch.randn(d, 1, kk, kk) / kk
            w_up = torch.randn(d, 1, kk, kk) / kk
            down = F.conv2d(noisy, w_down, groups=d)
            down = F.instance_norm(down)
            gamma = torch.randn(b, d, 1, 1)
            beta = torch.randn(b, d, 1, 1)
            styled = (1 + gamma) * down + beta
            up = F.relu(F.conv_transpose2d(styled, w_up, groups=d))
            mixed = mixed + self.weight * up
        mean = mixed.mean(dim=(0, 2, 3), keepdim=True)
        std = mixed.std(dim=(0, 2, 3), keepdim=True).clamp_min(1e-6)
        return (mixed - mean) / std


class DDDGBackbone(nn.Module):
    """Radar CNN with a learnable channel mask after its second block.

    split(x): (B, D, L, R) -> (invariant, specific), each (B, 32, L/4, R/4)
    head(invariant) -> (B, FEATURE_DIM)
    forward(x): (B, D, L, R) -> (B, FEATURE_DIM) features of the invariant part.
    """

    def __init__(self, in_channels: int = CascadeGeometry().n_devices, tau: float = 0.01):
        super().__init__()
        c1, c2, c3, c4 = BACKBONE_CHANNELS
        self.block1 = ConvBlock(in_channels, c1)
        self.block2 = ConvBlock(c1, c2)
        self.channel_mask = nn.Parameter(torch.randn(2, c2))
        self.block3 = ConvBlock(c2, c3)
        self.block4 = ConvBlock(c3, c4)
        self.pool = nn.AdaptiveAvgPool2d(POOL_CELLS)
        self.tau = tau

    def split(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.block2(self.block1(x))
        wts = torch.softmax(self.channel_mask / self.tau, dim=0)
        return h * wts[0].view(1, -1, 1, 1), h * wts[1].view(1, -1, 1, 1)

    def head(self, inv: torch.Tensor) -> torch.Tensor:
        """invariant part (B, 32, L/4, R/4) -> features (B, FEATURE_DIM)."""
        return torch.flatten(self.pool(self.block4(self.block3(inv))), 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        inv, _ = self.split(x)
        return self.head(inv)


def make_classifier(in_dim: int = FEATURE_DIM, hidden: int = CLASSIFIER_HIDDEN, n_classes: int = N_CLASSES) -> nn.Module:
    """features (B, in_dim) -> (B, n_classes) logits."""
    return nn.Sequential(nn.Linear(in_dim, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, n_classes))


class VariationalProjector(nn.Module):
    """(B, 32, H, W) backbone part -> (embedding, mu, logvar), each (B, PROJECTOR_DIM).

    In train mode the embedding is the reparameterised sample mu + 0.2 sigma eps (upstream
    factor); in eval mode it is mu.
    """

    def __init__(self, in_channels: int = BACKBONE_CHANNELS[1], dim: int = PROJECTOR_DIM, factor: float = 0.2):
        super().__init__()
        self.conv = nn.Sequential(nn.Conv2d(in_channels, 64, 3), BatchNorm2d(64), nn.ReLU(inplace=True),
                                  nn.AdaptiveMaxPool2d(PROJECTOR_CELLS))
        flat = 64 * PROJECTOR_CELLS[0] * PROJECTOR_CELLS[1]
        self.mu = nn.Linear(flat, dim)
        self.logvar = nn.Linear(flat, dim)
        self.factor = factor

    def forward(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        if h.shape[-1] < 3 or h.shape[-2] < 3:
            h = F.pad(h, (1, 1, 1, 1))
        flat = torch.flatten(self.conv(h), 1)
        mu, logvar = self.mu(flat), self.logvar(flat)
        emb = mu + self.factor * torch.exp(0.5 * logvar) * torch.randn_like(mu) if self.training else mu
        return emb, mu, logvar


class RecurrentGumbelMasker(nn.Module):
    """features (B, K) -> mask (B, K) in [0, 1]: k recurrent Gumbel-softmax samples, running maximum."""

    def __init__(self, dim: int = FEATURE_DIM, hidden: int = MASKER_HIDDEN, k: int = 256, tau: float = 0.1):
        super().__init__()
        self.layers = nn.Sequential(
            nn.Dropout(0.5), nn.Linear(dim, hidden), nn.BatchNorm1d(hidden), nn.ReLU(inplace=True),
            nn.Dropout(0.5), nn.Linear(hidden, hidden), nn.BatchNorm1d(hidden), nn.ReLU(inplace=True),
            nn.Linear(hidden, dim))
        self.norm = nn.BatchNorm1d(dim, affine=False)
        self.k, self.tau = k, tau

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        logits = self.norm(self.layers(f))
        # Gumbel(0, 1) noise for all k samples at once, -log(-log(u)): u from the counter-based generator on
        # CPU (counter_random.py; torch.rand cost 5.8 ns a value, 46 ms per call at the paper's sizes)
        shape = (self.k,) + tuple(logits.shape)
        if cpu_float(logits):
            gumbel = gumbel_noise(shape, logits.dtype)
        else:
            gumbel = torch.rand(shape, dtype=logits.dtype, device=logits.device).clamp_(1e-10, 1.0).log_().neg_().log_().neg_()
        # each soft sample becomes the next sample's logits (recurrent); the running maximum, as one
        # fused kernel pair on CPU (recurrent_softmax.py; twin: the k steps as torch ops)
        return recurrent_gumbel_max(logits, gumbel, self.tau)


def gaussian_loglik(mu: torch.Tensor, logvar: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Mean (up to constants and a factor 2) Gaussian log-likelihood of y under N(mu, exp(logvar))."""
    return (-(mu - y) ** 2 / logvar.exp() - logvar).mean()


def club_bound(mu: torch.Tensor, logvar: torch.Tensor, y: torch.Tensor, perm: torch.Tensor) -> torch.Tensor:
    """CLUB mutual-information upper bound (Cheng et al. 2020) with shuffled negatives ``y[perm]``."""
    pos = -(mu - y) ** 2 / logvar.exp()
    neg = -(mu - y[perm]) ** 2 / logvar.exp()
    return (pos.sum(-1) - neg.sum(-1)).mean() / 2.0


@dataclass(frozen=True)
class DDDGConfig:
    NOT_RECIPE: ClassVar[tuple[str, ...]] = ("score_batch",)    # memory only
    epochs: int = 100             # spec/competitors.md, DDDG: 100 epochs
    lr: float = 5e-4              # upstream Adam 5e-4
    weight_decay: float = 5e-5    # upstream weight decay 5e-5
    batch_size: int = 40          # upstream batch 40 (plus as many augmented frames)
    warmup_fraction: float = 0.41 # upstream: no class masks while epoch <= 40 of 100
    gumbel_steps: int = 256       # upstream Masker k = 256 recurrent samples
    mask_tau: float = 0.01        # upstream channel-mask temperature
    dc_weight: float = 0.01       # upstream weight of L_DC in the first update
    score_batch: int = 256        # frames per forward at scoring time (memory only)

    def __post_init__(self) -> None:
        if self.epochs < 1:
            raise ValueError(f"epochs must be >= 1; got {self.epochs}")
        if not self.lr > 0 or self.weight_decay < 0:
            raise ValueError(f"need lr > 0 and weight_decay >= 0; got {self.lr}, {self.weight_decay}")
        if self.batch_size < 2:
            raise ValueError(f"batch_size must be >= 2 (BatchNorm); got {self.batch_size}")
        if not 0.0 <= self.warmup_fraction < 1.0:
            raise ValueError(f"warmup_fraction must lie in [0, 1); got {self.warmup_fraction}")
        if self.gumbel_steps < 1:
            raise ValueError(f"gumbel_steps must be >= 1; got {self.gumbel_steps}")
        if not self.mask_tau > 0:
            raise ValueError(f"mask_tau must be > 0; got {self.mask_tau}")
        check_non_negative(self, "dc_weight")

    @property
    def warmup_epochs(self) -> int:
        return int(self.warmup_fraction * self.epochs)

    def derived_settings(self) -> dict[str, Any]:
        """Settings that follow from the fields (the report prints them among a profile's deviations)."""
        return {"warmup_epochs": self.warmup_epochs}

    @classmethod
    def for_profile(cls, name: str, **overrides: Any) -> "DDDGConfig":
        """"paper": 100 epochs; "quick": 3 epochs, the fewest at which upstream's 41 % warm-up keeps a
        warm-up epoch (int(0.41 * 3) = 1, then two epochs with class masks; one DDDG epoch costs about
        seven RD-CNN epochs); "ci": 1 epoch, 8 Gumbel steps. Records of the earlier 2-epoch quick
        recipe, which had no warm-up epoch, keep it in their stored config (the report prints it)."""
        check_profile(name)
        base = {"paper": cls(), "quick": cls(epochs=3), "ci": cls(epochs=1, batch_size=16, gumbel_steps=8)}[name]
        return dataclasses.replace(base, **overrides)


class DDDGNetworks(nn.Module):
    """Every trained part; ``backbone`` + ``fault`` form the inference (fault) path."""

    def __init__(self, in_channels: int, cfg: DDDGConfig):
        super().__init__()
        self.backbone = DDDGBackbone(in_channels, cfg.mask_tau)
        self.fault = make_classifier()          # complementary (class-related) features; deployed
        self.masked = make_classifier()         # masked features (adversarial)
        self.full = make_classifier()           # full features
        self.projector = VariationalProjector()
        self.masker = RecurrentGumbelMasker(k=cfg.gumbel_steps)

    def fault_logits(self, x: torch.Tensor) -> torch.Tensor:
        """Inference path: (B, D, L, R) -> (B, 5)."""
        return self.fault(self.backbone(x))


@register("dddg")
class DDDG(Method):
    """DDDG (adapted); window score = mean over the window's frames of the fault-path logits."""

    config_cls = DDDGConfig
    classes = tuple(range(N_CLASSES))

    def __init__(self, profile: str = "quick", **overrides: Any):
        super().__init__(profile, **overrides)
        self.config = self.config_cls.for_profile(profile, **overrides)
        self.scaler: Optional[RDStandardizer] = None
        self.nets: Optional[DDDGNetworks] = None
        self.examples: Optional[TrainingExamples] = None
        self.fit_seconds: float = float("nan")
        self.loss_history: list[tuple[float, float, float]] = []

    # -- training -------------------------------------------------------------------------------
    def fit(self, data: FitData, seed: int) -> "DDDG":
        t0 = time.perf_counter()
        cfg = self.config
        ex, self.scaler, x_all, y_all = standardised_training_frames(data)
        self.examples = ex
        seed_everything(seed)
        rng = np.random.default_rng(seed)
        nets = DDDGNetworks(x_all.shape[1], cfg)
        self.nets = nets
        aug = RandMix()

        def adam(*mods: nn.Module) -> torch.optim.Optimizer:
            return torch.optim.Adam([p for m in mods for p in m.parameters()], lr=cfg.lr,
                                    weight_decay=cfg.weight_decay)

        opt_main = adam(nets.backbone, nets.projector, nets.masked, nets.fault)
        opt_full = adam(nets.full)
        opt_mask = adam(nets.masker, nets.masked)
        state = TrainingState(self.resume, modules={"nets": nets},
                              optimizers={"main": opt_main, "full": opt_full, "mask": opt_mask},
                              generators={"order": rng}, epochs=cfg.epochs, progress=self.epoch_progress)
        start, history = state.restore()
        self.loss_history = [tuple(h) for h in history]
        self.resumed = state.resumed
        for epoch in range(start, cfg.epochs):
            nets.train()
            use_masks = epoch >= cfg.warmup_epochs
            sums = np.zeros(3)
            n_steps = 0
            for batch in minibatches(rng.permutation(len(x_all)), cfg.batch_size):
                b = torch.from_numpy(batch)
                x, y = x_all[b], y_all[b]
                x_aug = aug(x)
                xx, yy = torch.cat([x, x_aug]), torch.cat([y, y])
                l1, l2, l3 = self._step(nets, opt_main, opt_full, opt_mask, x, x_aug, xx, yy, use_masks)
                sums += (l1, l2, l3)
                n_steps += 1
            self.loss_history.append(tuple(float(v) for v in sums / max(n_steps, 1)))
            state.epoch_done(epoch + 1, self.loss_history)
        state.finish()
        nets.eval()
        self.fit_seconds = time.perf_counter() - t0
        return self

    def _step(self, nets: DDDGNetworks, opt_main, opt_full, opt_mask, x, x_aug, xx, yy, use_masks: bool):
        cfg = self.config
        # (1) backbone, projector, masked and fault classifiers
        nets.zero_grad(set_to_none=True)
        n = len(x)
        inv_all, spec_all = nets.backbone.split(xx)          # xx = [x; x_aug]
        inv, inv_a, spec, spec_a = inv_all[:n], inv_all[n:], spec_all[:n], spec_all[n:]
        e_inv, _, _ = nets.projector(inv)
        e_inv_a, _, _ = nets.projector(inv_a)
        _, mu, logvar = nets.projector(spec)
        e_spec_a, _, _ = nets.projector(spec_a)
        nll = -gaussian_loglik(mu, logvar, e_spec_a)
        l1 = F.l1_loss(e_inv, e_inv_a) + F.l1_loss(e_inv_a, e_inv)
        club = club_bound(mu, logvar, e_spec_a, torch.randperm(len(mu)))
        l_dc = 10.0 * l1 + 0.001 * club + nll
        feats = nets.backbone.head(inv_all)
        if use_masks:
            with torch.no_grad():
                m = nets.masker(feats.detach())
            m_masked, m_fault = m, 1.0 - m
        else:
            m_masked = m_fault = torch.ones_like(feats)
        loss1 = (cfg.dc_weight * l_dc + F.cross_entropy(nets.masked(feats * m_masked), yy)
                 + F.cross_entropy(nets.fault(feats * m_fault), yy))
        self._finite(loss1, "first update")
        loss1.backward()
        opt_main.step()
        # (2) full-feature classifier, on features of the updated backbone
        with torch.no_grad():
            feats = nets.backbone(xx)
        nets.zero_grad(set_to_none=True)
        loss2 = F.cross_entropy(nets.full(feats), yy)
        self._finite(loss2, "second update")
        loss2.backward()
        opt_full.step()
        # (3) masker (and masked classifier): adversarial mask disentanglement
        nets.zero_grad(set_to_none=True)
        m = nets.masker(feats)
        s_masked = nets.masked(feats * m)
        s_fault = nets.fault(feats * (1.0 - m))
        with torch.no_grad():
            s_full = nets.full(feats)
        kl = F.kl_div(F.log_softmax(s_fault, dim=-1), F.softmax(s_full, dim=-1), reduction="batchmean")
        loss3 = -0.1 * F.cross_entropy(s_masked, yy) + F.cross_entropy(s_fault, yy) + 0.1 * kl
        self._finite(loss3, "mask update")
        loss3.backward()
        opt_mask.step()
        return float(loss1.detach()), float(loss2.detach()), float(loss3.detach())

    @staticmethod
    def _finite(loss: torch.Tensor, what: str) -> None:
        if not torch.isfinite(loss):
            raise FloatingPointError(f"dddg: non-finite loss in the {what}")

    # -- inference ------------------------------------------------------------------------------
    def scores(self, frames: FrameSet, windows: list[np.ndarray]) -> np.ndarray:
        """(n_windows, 5) mean over each window's frames of the fault-path logits."""
        if self.nets is None or self.scaler is None:
            raise RuntimeError("dddg: call fit before scores")
        self.nets.eval()
        return window_mean_logits(self.nets.fault_logits, standardised_rd(frames, self.scaler), windows,
                                  self.config.score_batch)

    def _nets(self) -> DDDGNetworks:
        if self.nets is None:
            self.nets = DDDGNetworks(CascadeGeometry().n_devices, self.config)
        return self.nets

    def n_inference_params(self) -> int:
        """Fault path only: backbone (with its channel mask) + fault classifier."""
        nets = self._nets()
        return count_params(nets.backbone, nets.fault)

    def n_training_params(self) -> int:
        """Every trained part (the training graph)."""
        return count_params(self._nets())

    def config_dict(self) -> dict:
        return {"name": self.name, "profile": self.profile, **dataclasses.asdict(self.config)}
