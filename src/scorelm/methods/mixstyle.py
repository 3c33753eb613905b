"""MixStyle: RD-map CNN with feature-statistics mixing during training.

Zhou et al. (ICLR 2021), random-pair variant. With probability p = 0.5 per batch,
the output of each of the first two CNN blocks is normalised per instance and
channel (spatial mean and standard deviation, statistics detached from the graph)
and re-styled with a mix of its own and a random partner's statistics,

    lam ~ Beta(0.1, 0.1) per instance,
    mu_mix = lam mu + (1 - lam) mu[perm],  sig_mix = lam sig + (1 - lam) sig[perm],
    out = sig_mix * (x - mu) / sig + mu_mix.

The layer is the identity in eval mode (inactive at inference) and has no
parameters, so the network keeps RD-CNN's 75,167 inference parameters. The rest
is the RD-CNN recipe (class-balanced sampling, Adam 1e-3, 60 epochs, final
checkpoint); the window decision is the mean of the frames' logits. Randomness
comes from torch's global generator, seeded by ``fit``.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from ..profiles import check_profile
from .rdcnn import RDCNNConfig, RDMapCNN, RDMapMethod
from .registry import register


class MixStyle(nn.Module):
    """x (B, C, H, W) -> (B, C, H, W); random-pair style mixing in train mode, identity in eval mode."""

    def __init__(self, p: float = 0.5, alpha: float = 0.1, eps: float = 1e-6):
        super().__init__()
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"MixStyle p must lie in [0, 1]; got {p}")
        if alpha <= 0:
            raise ValueError(f"MixStyle alpha must be > 0; got {alpha}")
        self.p, self.alpha, self.eps = p, alpha, eps
        self.beta = torch.distributions.Beta(torch.tensor(alpha), torch.tensor(alpha))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or len(x) < 2:
            return x
        if float(torch.rand(())) >= self.p:
            return x
        b = len(x)
        mu = x.mean(dim=(2, 3), keepdim=True).detach()
        sig = (x.var(dim=(2, 3), keepdim=True) + self.eps).sqrt().detach()
        x_norm = (x - mu) / sig
        lam = self.beta.sample((b, 1, 1, 1)).to(x)
        perm = torch.randperm(b)
        mu_mix = lam * mu + (1 - lam) * mu[perm]
        sig_mix = lam * sig + (1 - lam) * sig[perm]
        return x_norm * sig_mix + mu_mix


@dataclass(frozen=True)
class MixStyleConfig(RDCNNConfig):
    p: float = 0.5                      # paper: mixing probability 0.5
    alpha: float = 0.1                  # paper: Beta(0.1, 0.1)
    after_blocks: tuple[int, ...] = (0, 1)   # paper: the first two CNN blocks

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0.0 <= self.p <= 1.0:
            raise ValueError(f"p must lie in [0, 1]; got {self.p}")
        if self.alpha <= 0:
            raise ValueError(f"alpha must be > 0; got {self.alpha}")

    @classmethod
    def for_profile(cls, name: str, **overrides: Any) -> "MixStyleConfig":
        check_profile(name)
        base = RDCNNConfig.for_profile(name)
        return cls(**{**dataclasses.asdict(base), **overrides})


@register("mixstyle")
class MixStyleMethod(RDMapMethod):
    """MixStyle on blocks 1-2 of the RD-map CNN (training only); window score = mean frame logit."""

    config_cls = MixStyleConfig

    def build_model(self, in_channels: int) -> nn.Module:
        return RDMapCNN(in_channels, style=MixStyle(self.config.p, self.config.alpha),
                        style_after=tuple(self.config.after_blocks))
