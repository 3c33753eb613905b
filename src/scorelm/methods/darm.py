"""DARM (adapted): distance-aware risk minimisation on the RD-map CNN.

After mozhenling/doge-darm. The RD-map CNN trunk feeds a prototype head: one
learnable prototype per class in the 119-wide embedding space, logits are the
negative Euclidean distances to the prototypes (no bias, hence 75,162 inference
parameters against the paper's 75,152). Three losses, weight 1 each:

* instance-prototype: cross-entropy on the negative-distance logits;
* instance-instance: a supervised-contrastive term on negative pairwise distances
  between batch embeddings whose positives share the class but come from a
  different domain (here: a different source recording, the source capture
  identity); the denominator runs over all other batch examples; anchors without
  such a positive are skipped;
* prototype-prototype: log(1 + mean over prototypes of the sum of exp(-distance) to
  the other prototypes), pushing prototypes apart.

Upstream details kept: temperature 1; logits shifted by their row maximum
(detached) for stability. The rest is the RD-CNN recipe (class-balanced
sampling, Adam 1e-3, 60 epochs, final checkpoint); the window decision is the
mean of the frames' negative-distance logits.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from ..profiles import check_profile
from .common import N_CLASSES
from .rdcnn import EMBED_DIM, RDCNNConfig, RDMapCNN, RDMapMethod
from .registry import register


class PrototypeHead(nn.Module):
    """z (B, K) -> (B, C) logits = -||z - p_c||_2 for learnable prototypes p (C, K)."""

    def __init__(self, dim: int = EMBED_DIM, n_classes: int = N_CLASSES):
        super().__init__()
        self.prototypes = nn.Parameter(torch.empty(n_classes, dim))
        nn.init.kaiming_normal_(self.prototypes)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return -pairwise_distance(z, self.prototypes)


def pairwise_distance(a: torch.Tensor, b: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """Euclidean distances (n_a, n_b) between rows of a (n_a, K) and b (n_b, K); gradient-safe at 0."""
    diff = a[:, None, :] - b[None, :, :]
    return (diff * diff).sum(-1).add(eps).sqrt()


def instance_instance_loss(z: torch.Tensor, y: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
    """Contrastive term on negative distances; positives: same class, different domain.

    z (B, K) embeddings, y (B,) classes, d (B,) domains. Mean over anchors that have a positive;
    0 when none has.
    """
    b = len(z)
    not_self = ~torch.eye(b, dtype=torch.bool)
    logits = -pairwise_distance(z, z)
    logits = logits.masked_fill(~not_self, -1e9)
    logits = logits - logits.max(dim=1, keepdim=True).values.detach()
    pos = (y[:, None] == y[None, :]) & (d[:, None] != d[None, :]) & not_self
    log_denom = torch.logsumexp(logits.masked_fill(~not_self, float("-inf")), dim=1, keepdim=True)
    log_prob = logits - log_denom
    has = pos.any(1)
    if not bool(has.any()):
        return z.sum() * 0.0
    pos_f = pos.float()
    per_anchor = -(pos_f * log_prob).sum(1)[has] / pos_f.sum(1)[has]
    return per_anchor.mean()


def prototype_separation_loss(prototypes: torch.Tensor) -> torch.Tensor:
    """log(1 + mean_c sum_{c' != c} exp(-||p_c - p_c'||)) for prototypes (C, K)."""
    c = len(prototypes)
    off = ~torch.eye(c, dtype=torch.bool)
    sims = -pairwise_distance(prototypes, prototypes)
    # shift by the row maximum (the self comparison, 0 up to eps), as upstream
    sims = sims - sims.max(dim=1, keepdim=True).values.detach()
    return torch.log1p((torch.exp(sims) * off).sum(1).mean())


@dataclass(frozen=True)
class DARMConfig(RDCNNConfig):
    ip_weight: float = 1.0   # paper: three losses, weight 1 each
    ii_weight: float = 1.0
    pp_weight: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        for k in ("ip_weight", "ii_weight", "pp_weight"):
            if getattr(self, k) < 0:
                raise ValueError(f"{k} must be >= 0; got {getattr(self, k)}")

    @classmethod
    def for_profile(cls, name: str, **overrides: Any) -> "DARMConfig":
        check_profile(name)
        base = RDCNNConfig.for_profile(name)
        return cls(**{**dataclasses.asdict(base), **overrides})


@register("darm")
class DARM(RDMapMethod):
    """DARM: prototype head (logits = negative distances) + instance-prototype CE, cross-domain
    instance-instance contrast, prototype separation; window score = mean frame logit."""

    config_cls = DARMConfig

    def build_model(self, in_channels: int) -> nn.Module:
        return RDMapCNN(in_channels, head=PrototypeHead(EMBED_DIM, N_CLASSES))

    def loss(self, model: nn.Module, x: torch.Tensor, y: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        c = self.config
        z = model.embed(x)
        ip = F.cross_entropy(model.head(z), y)
        ii = instance_instance_loss(z, y, d)
        pp = prototype_separation_loss(model.head.prototypes)
        return c.ip_weight * ip + c.ii_weight * ii + c.pp_weight * pp
