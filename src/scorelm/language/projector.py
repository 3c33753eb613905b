"""Score projector P(r): four SCORE cosine scores -> five soft tokens in the LM embedding space.

Paper Sec. "Interface and trainable modules":
``P(r) = W3 GELU(W2 GELU(W1 r + b1) + b2) + b3`` with widths 4 -> 256 -> 1024 -> 5*d_model,
reshaped into five d_model soft tokens; for Qwen3.5-4B (d_model 2560) this has 13,384,448 parameters.
The projector study (Table "projector") also compares score transforms (raw, softmax, sigmoid)
and a linear projector 4 -> 5*d_model.

Beyond the paper, the ``standardised`` transform removes each window's common score level and
scales by its spread, ``(r - mean(r)) / (std(r) + 0.01)``. SCORE's four cosines share a large common
part (a fault window points partly along every fault direction, so all four are often 0.6-0.95) and
differ by a few hundredths at the decision; a freshly initialised MLP fed raw scores then sees
almost the same input for every class. The transform keeps the order and relative gaps of the
scores (it is monotone per window) and drops only the common level and scale. The 0.01 floor
(cosine units) keeps a window whose scores tie from being blown up to unit spread.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from scorelm.recordings import FAULT_NAMES

TRANSFORMS = ("raw", "softmax", "sigmoid", "standardised")   # the paper's three, then one beyond it
STANDARDISE_FLOOR = 0.01     # cosine units added to the per-window spread of the standardised transform
KINDS = ("mlp", "linear")


@dataclass(frozen=True)
class ProjectorConfig:
    d_model: int                       # backbone embedding width (2560 for Qwen3.5-4B, 576 for SmolLM2)
    kind: str = "mlp"                  # the selected interface is the full MLP (Table "projector")
    transform: str = "raw"             # raw cosine similarities are fed directly (Sec. "Interface ...")
    n_scores: int = len(FAULT_NAMES)   # r_w has one entry per fault, in Fault order
    n_tokens: int = 5                  # five soft tokens (Sec. "Interface ...")
    hidden: tuple[int, int] = (256, 1024)  # widths 4 -> 256 -> 1024 -> 5*d_model

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"ProjectorConfig.kind must be one of {KINDS}; got {self.kind!r}")
        if self.transform not in TRANSFORMS:
            raise ValueError(f"ProjectorConfig.transform must be one of {TRANSFORMS}; got {self.transform!r}")
        if self.d_model <= 0 or self.n_tokens <= 0 or self.n_scores <= 0:
            raise ValueError(f"ProjectorConfig sizes must be positive; got d_model={self.d_model}, "
                             f"n_tokens={self.n_tokens}, n_scores={self.n_scores}")
        if len(self.hidden) != 2 or min(self.hidden) <= 0:
            raise ValueError(f"ProjectorConfig.hidden must be two positive widths; got {self.hidden}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "ProjectorConfig":
        d = dict(d)
        d["hidden"] = tuple(d.get("hidden", (256, 1024)))
        return cls(**d)


def transform_scores(r: torch.Tensor, transform: str) -> torch.Tensor:
    """Apply the score transform to r (B, 4) cosine similarities in [-1, 1]; returns (B, 4)."""
    if transform == "raw":
        return r
    if transform == "softmax":
        return torch.softmax(r, dim=-1)
    if transform == "sigmoid":
        return torch.sigmoid(r)
    if transform == "standardised":
        centred = r - r.mean(dim=-1, keepdim=True)
        return centred / (centred.pow(2).mean(dim=-1, keepdim=True).sqrt() + STANDARDISE_FLOOR)
    raise ValueError(f"unknown score transform {transform!r}; choose one of {TRANSFORMS}")


class ScoreProjector(nn.Module):
    """r (B, 4) -> soft tokens (B, n_tokens, d_model)."""

    def __init__(self, config: ProjectorConfig):
        super().__init__()
        self.config = config
        out = config.n_tokens * config.d_model
        if config.kind == "mlp":
            h1, h2 = config.hidden
            self.net = nn.Sequential(nn.Linear(config.n_scores, h1), nn.GELU(), nn.Linear(h1, h2), nn.GELU(),
                                     nn.Linear(h2, out))
        else:
            self.net = nn.Sequential(nn.Linear(config.n_scores, out))

    def forward(self, r: torch.Tensor) -> torch.Tensor:
        if r.ndim != 2 or r.shape[1] != self.config.n_scores:
            raise ValueError(f"projector input r must have shape (B, {self.config.n_scores}); got {tuple(r.shape)}")
        x = transform_scores(r.to(self.net[0].weight.dtype), self.config.transform)
        return self.net(x).view(r.shape[0], self.config.n_tokens, self.config.d_model)


def parameter_count(module: nn.Module, trainable_only: bool = True) -> int:
    return int(sum(p.numel() for p in module.parameters() if p.requires_grad or not trainable_only))
