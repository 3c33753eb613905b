"""RD-CNN ERM: a plain supervised CNN on the four per-device RD maps.

Paper, "Classifier competitors": RD-CNN ERM, adapted CORAL and MixStyle share an
independent four-device RD-map CNN with 75,157 parameters; DARM swaps its linear
head for a prototype head (75,152). The primary RD recipe trains 60 epochs with
class-balanced supervision and keeps the final checkpoint.

This module also holds what the four RD-map methods share: the network
(:class:`RDMapCNN`), the configuration (:class:`RDCNNConfig`) and the training /
scoring skeleton (:class:`RDMapMethod`); ``coral``, ``mixstyle`` and ``darm``
override only the model or the loss.

Recipe (all four methods):

* input: ``FrameSet.rd_maps`` (F, D, L, R) dB, standardised per device channel with
  statistics of the training frames only (``common.RDStandardizer``);
* training examples: the frames of the labelled source windows ``FitData.windows``
  (every eligible ten-frame window in the primary protocol; only the selected windows
  under a label budget), each with its window label, quality-excluded frames skipped;
* class balance: a class-balanced sampler (every class equally likely per draw;
  ``common.balanced_order``) rather than a class-weighted loss, so that every batch
  holds all classes (which CORAL's and DARM's batch-level terms need);
* optimiser: Adam, learning rate 1e-3, no weight decay, batches of 64 frames, fixed
  number of epochs, final checkpoint only;
* window decision: the mean of the frames' logits over the window.

Architecture (counts at any map size, since the head follows an adaptive pool):
four blocks Conv3x3-BatchNorm-ReLU-MaxPool2 with 16/32/48/48 channels, adaptive
average pooling to 2 x 3 cells (a coarse Doppler x range layout), a 288 -> 119
ReLU embedding and a 119 -> 5 linear head: 75,167 parameters (paper 75,157).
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
from .base import FitData, Method
from .bn_relu_pool import BNReLUPool2d
from .common import (N_CLASSES, RDStandardizer, TrainingExamples, balanced_order, count_params, seed_everything,
                     standardised_rd, standardised_training_frames, train_epochs, window_mean_logits)
from .registry import register
from .resume import TrainingState

# Width choices: 16/32/48/48 channels, 2 x 3 pooled cells and a 119-wide embedding
# put the network at 75,167 parameters, 0.01 % from the paper's 75,157.
CHANNELS: tuple[int, ...] = (16, 32, 48, 48)
POOL_CELLS: tuple[int, int] = (2, 3)
EMBED_DIM: int = 119


class ConvBlock(nn.Sequential):
    """Conv3x3 (padding 1) - BatchNorm - ReLU - MaxPool2: (B, c_in, H, W) -> (B, c_out, H//2, W//2).

    BatchNorm, ReLU and pooling run as one fused kernel pair in training (``bn_relu_pool.BNReLUPool2d``,
    a ``BatchNorm2d`` with nn's parameters, buffers and state-dict keys; PyTorch's values to rounding),
    and as BatchNorm then ``pooling.relu_max_pool2d`` in evaluation.
    """

    def __init__(self, c_in: int, c_out: int):
        super().__init__(nn.Conv2d(c_in, c_out, 3, padding=1), BNReLUPool2d(c_out))


class RDMapCNN(nn.Module):
    """Four-device RD-map CNN.

    forward(x): x (B, D, L, R) standardised RD maps -> (B, 5) logits.
    embed(x):   (B, D, L, R) -> (B, EMBED_DIM) penultimate features (after ReLU).

    ``style``: optional module applied to the outputs of the blocks listed in
    ``style_after`` (MixStyle uses blocks 0 and 1; it is the identity in eval mode).
    ``head``: the classifier on the embedding (a linear layer unless given).
    """

    def __init__(self, in_channels: int = CascadeGeometry().n_devices, n_classes: int = N_CLASSES, channels: tuple[int, ...] = CHANNELS,
                 embed_dim: int = EMBED_DIM, style: Optional[nn.Module] = None, style_after: tuple[int, ...] = (),
                 head: Optional[nn.Module] = None):
        super().__init__()
        chans = (in_channels,) + tuple(channels)
        self.blocks = nn.ModuleList(ConvBlock(a, b) for a, b in zip(chans[:-1], chans[1:]))
        self.pool = nn.AdaptiveAvgPool2d(POOL_CELLS)
        self.fc = nn.Linear(chans[-1] * POOL_CELLS[0] * POOL_CELLS[1], embed_dim)
        self.head = head if head is not None else nn.Linear(embed_dim, n_classes)
        self.style = style
        self.style_after = tuple(style_after)

    def embed(self, x: torch.Tensor) -> torch.Tensor:
        for i, block in enumerate(self.blocks):
            x = block(x)
            if self.style is not None and i in self.style_after:
                x = self.style(x)
        return F.relu(self.fc(torch.flatten(self.pool(x), 1)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.embed(x))


@dataclass(frozen=True)
class RDCNNConfig:
    """Training recipe of the RD-map CNN family."""

    NOT_RECIPE: ClassVar[tuple[str, ...]] = ("score_batch",)    # memory only (the CNN itself has no settings)
    epochs: int = 60            # paper, "Classifier competitors": primary RD recipe, 60 epochs
    lr: float = 1e-3            # Adam default step; the paper names no rate for the RD recipe
    weight_decay: float = 0.0   # plain ERM recipe: no weight decay
    batch_size: int = 64        # frames per update; large enough that every class and most source
                                # recordings appear in each batch (CORAL / DARM batch terms)
    score_batch: int = 256      # frames per forward pass at scoring time (memory only)

    def __post_init__(self) -> None:
        if self.epochs < 1:
            raise ValueError(f"epochs must be >= 1; got {self.epochs}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0; got {self.lr}")
        if self.weight_decay < 0:
            raise ValueError(f"weight_decay must be >= 0; got {self.weight_decay}")
        if self.batch_size < 2:
            raise ValueError(f"batch_size must be >= 2 (BatchNorm); got {self.batch_size}")
        if self.score_batch < 1:
            raise ValueError(f"score_batch must be >= 1; got {self.score_batch}")

    @classmethod
    def for_profile(cls, name: str, **overrides: Any) -> "RDCNNConfig":
        """"paper": 60 epochs; "quick": 6 epochs (an 8-fold sweep of one seed in minutes on CPU);
        "ci": 1 epoch."""
        check_profile(name)
        base = {"paper": cls(), "quick": cls(epochs=6), "ci": cls(epochs=1, batch_size=16)}[name]
        return dataclasses.replace(base, **overrides)


class RDMapMethod(Method):
    """Training and scoring skeleton shared by RD-CNN ERM, CORAL, MixStyle and DARM.

    Subclasses override :meth:`build_model` and/or :meth:`loss`. After ``fit``:
    ``scaler`` (source-only standardisation), ``model`` (final checkpoint, eval mode),
    ``examples`` (the training frames), ``fit_seconds`` and ``loss_history``.
    """

    config_cls = RDCNNConfig
    classes = tuple(range(N_CLASSES))

    def __init__(self, profile: str = "quick", **overrides: Any):
        super().__init__(profile, **overrides)
        self.config = self.config_cls.for_profile(profile, **overrides)
        self.scaler: Optional[RDStandardizer] = None
        self.model: Optional[nn.Module] = None
        self.examples: Optional[TrainingExamples] = None
        self.fit_seconds: float = float("nan")
        self.loss_history: list[float] = []

    # -- hooks ----------------------------------------------------------------------------------
    def build_model(self, in_channels: int) -> nn.Module:
        return RDMapCNN(in_channels)

    def loss(self, model: nn.Module, x: torch.Tensor, y: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        """x (B, D, L, R) standardised maps, y (B,) class ids, d (B,) domain ids -> scalar loss."""
        return F.cross_entropy(model(x), y)

    def inference_modules(self) -> list[nn.Module]:
        return [self.model]

    # -- contract -------------------------------------------------------------------------------
    def fit(self, data: FitData, seed: int) -> "RDMapMethod":
        t0 = time.perf_counter()
        ex, self.scaler, x_all, y_all = standardised_training_frames(data)
        self.examples = ex
        d_all = torch.from_numpy(ex.domains)
        seed_everything(seed)
        rng = np.random.default_rng(seed)
        model = self.build_model(x_all.shape[1])
        self.model = model
        opt = self.make_optimizer(model)

        def step(batch: np.ndarray) -> torch.Tensor:
            b = torch.from_numpy(batch)
            return self.loss(model, x_all[b], y_all[b], d_all[b])

        state = TrainingState(self.resume, modules={"model": model}, optimizers={"optimizer": opt},
                              generators={"order": rng}, epochs=self.config.epochs, progress=self.epoch_progress)
        self.loss_history = train_epochs(model, opt, self.config.epochs, lambda _e: balanced_order(ex.labels, rng),
                                         self.config.batch_size, step, state=state)
        self.resumed = state.resumed
        model.eval()
        self.fit_seconds = time.perf_counter() - t0
        return self

    def make_optimizer(self, model: nn.Module) -> torch.optim.Optimizer:
        return torch.optim.Adam(model.parameters(), lr=self.config.lr, weight_decay=self.config.weight_decay)

    def _check_fitted(self) -> None:
        if self.model is None or self.scaler is None:
            raise RuntimeError(f"{self.name}: call fit before scores")

    def scores(self, frames: FrameSet, windows: list[np.ndarray]) -> np.ndarray:
        """(n_windows, 5) mean over each window's frames of the model's logits."""
        self._check_fitted()
        self.model.eval()
        return window_mean_logits(self.model, standardised_rd(frames, self.scaler), windows,
                                  self.config.score_batch)

    def n_inference_params(self) -> int:
        """Inference weights (buffers and training-only parts excluded). Before ``fit`` the model
        is instantiated for the MMWCAS geometry (one channel per receiving device)."""
        if self.model is None:
            self.model = self.build_model(CascadeGeometry().n_devices)
        return count_params(*self.inference_modules())

    def config_dict(self) -> dict:
        return {"name": self.name, "profile": self.profile, **dataclasses.asdict(self.config)}


@register("rdcnn")
class RDCNN(RDMapMethod):
    """RD-CNN ERM: class-balanced cross-entropy on frame logits; window score = mean frame logit."""
