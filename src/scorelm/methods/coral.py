"""CORAL (adapted): RD-map CNN + correlation alignment across source recordings.

Sun & Saenko (2016), in DomainBed's multi-domain form: the loss is the
cross-entropy plus, with weight 1, the mean over pairs of source domains of

    mean((mu_i - mu_j)^2) + mean((C_i - C_j)^2)

where mu and C are the mean and (unbiased) covariance of the penultimate features
(the 119-wide embedding of :class:`~scorelm.methods.rdcnn.RDMapCNN`) of the batch
examples of each domain. Adaptation to the radar protocol (paper, "Classifier
competitors"): the domains are the source recordings (one per fault severity
group), and Healthy frames are excluded from the alignment (they still enter the
cross-entropy). Domains with fewer than two examples in a batch are skipped.

Everything else is the RD-CNN recipe (same network, 75,167 inference parameters,
class-balanced sampling, Adam 1e-3, 60 epochs, final checkpoint); the window
decision is the mean of the frames' logits.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from ..profiles import check_profile
from ..recordings import Fault
from .rdcnn import RDCNNConfig, RDMapMethod
from .registry import register


@dataclass(frozen=True)
class CoralConfig(RDCNNConfig):
    coral_weight: float = 1.0   # DomainBed CORAL penalty weight (mmd_gamma = 1)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.coral_weight < 0:
            raise ValueError(f"coral_weight must be >= 0; got {self.coral_weight}")

    @classmethod
    def for_profile(cls, name: str, **overrides: Any) -> "CoralConfig":
        check_profile(name)
        base = RDCNNConfig.for_profile(name)
        return cls(**{**dataclasses.asdict(base), **overrides})


def coral_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """DomainBed CORAL distance of two feature sets a (n_a, K), b (n_b, K), n >= 2:
    mean squared difference of means + mean squared difference of covariances."""
    mean_a, mean_b = a.mean(0, keepdim=True), b.mean(0, keepdim=True)
    ca, cb = a - mean_a, b - mean_b
    cov_a = ca.t() @ ca / (len(a) - 1)
    cov_b = cb.t() @ cb / (len(b) - 1)
    return (mean_a - mean_b).pow(2).mean() + (cov_a - cov_b).pow(2).mean()


def coral_penalty(features: torch.Tensor, labels: torch.Tensor, domains: torch.Tensor,
                  exclude_class: int = int(Fault.HEALTHY)) -> torch.Tensor:
    """Mean CORAL distance over pairs of domains present (>= 2 examples) in the batch.

    features (B, K), labels (B,), domains (B,). Examples of ``exclude_class`` take no part.
    Returns 0 when fewer than two domains qualify.
    """
    keep = labels != exclude_class
    f, d = features[keep], domains[keep]
    groups = [f[d == g] for g in torch.unique(d)]
    groups = [g for g in groups if len(g) >= 2]
    if len(groups) < 2:
        return features.sum() * 0.0
    total, n = features.new_zeros(()), 0
    for i in range(len(groups)):
        for j in range(i + 1, len(groups)):
            total = total + coral_distance(groups[i], groups[j])
            n += 1
    return total / n


@register("coral")
class Coral(RDMapMethod):
    """Adapted CORAL: CE + weight x mean pairwise CORAL distance between source recordings
    (Healthy excluded) of the penultimate features; window score = mean frame logit."""

    config_cls = CoralConfig

    def loss(self, model: nn.Module, x: torch.Tensor, y: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        z = model.embed(x)
        ce = F.cross_entropy(model.head(z), y)
        return ce + self.config.coral_weight * coral_penalty(z, y, d)
