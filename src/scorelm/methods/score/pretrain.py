"""Source-only self-supervised pretraining of the SCORE encoder (paper "Source-only pretraining").

Per batch of frames (standardised tokens, valid peaks only):

* reconstruction: corrupt each valid token (zero 25% of its loop rows of Q, all loops of
  one receiving device, 20% of its descriptor coordinates), encode, and predict the
  uncorrupted standardised token with a training-only head 128 -> 256 -> W (Linear, GELU,
  Linear); L_rec = sum of squared errors / (W * N_v), W = coordinates the variant reads.
* split-set VICReg: the valid peaks of each frame are randomly split into two disjoint
  halves; the uncorrupted tokens are encoded (the "second path") and set-averaged into
  z_A, z_B; frames with an empty half are left out; fewer than two pairs give zero.

    L = L_rec + 0.1 (25 L_inv + 25 (V(Z_A) + V(Z_B)) + K(Z_A) + K(Z_B))

AdamW with two groups (selective-SSM mixer parameters: lr 5e-4, no weight decay; the rest:
lr 1e-3, weight decay 1e-4), cosine schedule over all steps, batch 64 frames, the final
checkpoint is kept. Deterministic for a seed on CPU: the initialisation draws from
``torch.manual_seed(seed)`` and every shuffle, corruption and split from one
``torch.Generator`` seeded from ``seed``.

Resumable: given a ``resume`` path, the whole training state (encoder, head, optimiser,
schedule, the generator and the global RNG states, the history so far; ``methods/resume.py``)
is written there atomically after every epoch (about 1 MB; milliseconds against an epoch's
seconds), and a later call with the same path continues from the last finished epoch, with
exactly the final weights of an uninterrupted fit. The file is removed when the fit completes.

Measured alternative (64 frames x 16 peaks per step, 2 threads, this project's 2-core AMX-capable
Xeon): bfloat16 autocast over the encoder and head projections ran the GEMMs ~3x faster (121 -> 42
ms per step in a profile), but the casts to and from the float32 scan kernels cost ~110 ms per step,
and the whole step gained 1.19x (497 -> 416 ms median); not adopted, the recipe stays float32.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Optional, Union

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ...errors import DataError
from ...profiles import check_profile
from ..fit_device import fit_device
from ..resume import ResumeFile, TrainingState
from .encoder import EncoderConfig, ScoreEncoder, set_mean


# ----------------------------------------------------------------------------------------
# Standardisation
# ----------------------------------------------------------------------------------------
class Standardiser:
    """Per-coordinate mean and scale over valid source tokens.

    mean, scale: (W,) float32. Coordinates whose standard deviation is below ``std_floor``
    (constant over the source, e.g. a coordinate that the self-referencing pins) get scale
    1, so they are centred but never amplified.
    """

    def __init__(self, mean: np.ndarray, scale: np.ndarray):
        self.mean = np.asarray(mean, np.float32)
        self.scale = np.asarray(scale, np.float32)
        if self.mean.shape != self.scale.shape or self.mean.ndim != 1:
            raise ValueError(f"Standardiser: mean {self.mean.shape} and scale {self.scale.shape} must be equal (W,)")
        if not (np.all(np.isfinite(self.mean)) and np.all(self.scale > 0)):
            raise ValueError("Standardiser: mean must be finite and scale positive")

    @classmethod
    def fit(cls, tokens: np.ndarray, mask: np.ndarray, std_floor: float = 1e-6) -> "Standardiser":
        """tokens (F, P, W) unstandardised, mask (F, P) bool; statistics in float64 over valid peaks."""
        if tokens.ndim != 3 or mask.shape != tokens.shape[:2]:
            raise DataError("tokens/mask", f"need tokens (F, P, W) and mask (F, P); got {tokens.shape} and {mask.shape}")
        valid = np.asarray(tokens)[np.asarray(mask, bool)].astype(np.float64)
        if len(valid) < 2:
            raise DataError("tokens", f"need at least 2 valid source tokens to standardise; got {len(valid)}")
        if not np.all(np.isfinite(valid)):
            raise DataError("tokens", f"valid tokens hold {int((~np.isfinite(valid)).sum())} NaN/Inf values")
        mean = valid.mean(axis=0)
        std = valid.std(axis=0)
        scale = np.where(std > std_floor, std, 1.0)
        return cls(mean, scale)

    @property
    def width(self) -> int:
        return int(self.mean.shape[0])

    def transform(self, tokens: np.ndarray) -> np.ndarray:
        """(..., W) -> standardised float32 (..., W)."""
        if tokens.shape[-1] != self.width:
            raise DataError("tokens", f"last axis must be the token width {self.width}; got {tokens.shape[-1]}")
        return ((np.asarray(tokens, np.float32) - self.mean) / self.scale).astype(np.float32)

    def pooled(self, tokens: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """tokens (F, P, W), mask (F, P) -> (F, W): standardised tokens, masked mean over each frame's
        valid peaks (0 for a frame with none); SCORE's inputs before encoding."""
        x = self.transform(tokens)
        m = np.asarray(mask).astype(np.float32)[..., None]
        return (x * m).sum(axis=1) / np.maximum(m.sum(axis=1), 1.0)


# ----------------------------------------------------------------------------------------
# Configuration
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PretrainConfig:
    """Pretraining recipe; defaults are the paper's (Sec. "Source-only pretraining")."""

    epochs: int = 60                  # "Training uses 60 epochs"
    batch_frames: int = 64            # "batch size 64" (frames)
    lr_ssm: float = 5e-4              # "SSM parameters use learning rate 5e-4 and zero weight decay"
    wd_ssm: float = 0.0
    lr_other: float = 1e-3            # "other parameters use 1e-3 and weight decay 1e-4"
    wd_other: float = 1e-4
    loop_mask_frac: float = 0.25      # "masks 25% of loop positions"
    n_masked_devices: int = 1         # "one device"
    descriptor_mask_frac: float = 0.20  # "20% of descriptor coordinates"
    recon_hidden: int = 256           # "128 -> 256 -> 566 reconstruction head"
    ssl_weight: float = 0.1           # L = L_rec + 0.1 (25 L_inv + 25 L_var + L_cov)
    inv_weight: float = 25.0
    var_weight: float = 25.0
    cov_weight: float = 1.0
    var_eps: float = 1e-4             # sqrt(C_jj + 1e-4)

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_frames < 1:
            raise ValueError(f"PretrainConfig: epochs and batch_frames must be >= 1; got {self.epochs}, {self.batch_frames}")
        for name in ("loop_mask_frac", "descriptor_mask_frac"):
            v = getattr(self, name)
            if not 0.0 <= v < 1.0:
                raise ValueError(f"PretrainConfig.{name} must be in [0, 1); got {v}")
        for name in ("lr_ssm", "lr_other"):
            if not getattr(self, name) > 0:
                raise ValueError(f"PretrainConfig.{name} must be positive; got {getattr(self, name)}")
        for name in ("wd_ssm", "wd_other", "ssl_weight", "inv_weight", "var_weight", "cov_weight", "var_eps"):
            if getattr(self, name) < 0:
                raise ValueError(f"PretrainConfig.{name} must be >= 0; got {getattr(self, name)}")
        if self.n_masked_devices < 0 or self.recon_hidden < 1:
            raise ValueError("PretrainConfig: n_masked_devices must be >= 0 and recon_hidden >= 1")

    @classmethod
    def for_profile(cls, name: str, **kw) -> "PretrainConfig":
        """ci: 2 epochs (seconds); quick: 10 epochs (keeps the demo's eight folds within minutes on 2 cores); paper: 60 epochs."""
        check_profile(name)
        epochs = {"ci": 2, "quick": 10, "paper": 60}[name]
        return cls(**{"epochs": epochs, **kw})

    def to_dict(self) -> dict:
        return asdict(self)


# ----------------------------------------------------------------------------------------
# Corruption and splits
# ----------------------------------------------------------------------------------------
def _random_subset_mask(n: int, size: int, k: int, gen: torch.Generator) -> torch.Tensor:
    """(n, size) bool with exactly k True per row, uniformly at random."""
    if k <= 0:
        return torch.zeros(n, size, dtype=torch.bool)
    order = torch.rand(n, size, generator=gen).argsort(dim=1)
    out = torch.zeros(n, size, dtype=torch.bool)
    out.scatter_(1, order[:, :k], True)
    return out


def corrupt(x: torch.Tensor, cfg: EncoderConfig, pcfg: PretrainConfig, gen: torch.Generator) -> torch.Tensor:
    """M(x): standardised tokens (n, W) -> corrupted copy (n, W).

    Each token independently loses round(25% * n_loops) loop rows of Q, every loop of
    ``n_masked_devices`` receiving devices (its re/im columns 2d, 2d+1 of each loop row),
    and round(20% * descriptor_width) descriptor coordinates; lost coordinates are zeroed
    (the standardised mean).
    """
    n = x.shape[0]
    n_dev = cfg.seq_width // 2
    keep = torch.ones(n, cfg.token_width, dtype=torch.bool)
    q_keep = keep[:, :cfg.temporal_width].view(n, cfg.n_loops, cfg.seq_width)
    loops = _random_subset_mask(n, cfg.n_loops, int(round(pcfg.loop_mask_frac * cfg.n_loops)), gen)
    q_keep &= ~loops[:, :, None]
    devs = _random_subset_mask(n, n_dev, min(pcfg.n_masked_devices, n_dev), gen)
    dev_cols = devs.repeat_interleave(2, dim=1)                       # (n, seq_width): re/im interleaved
    q_keep &= ~dev_cols[:, None, :]
    n_desc = int(round(pcfg.descriptor_mask_frac * cfg.descriptor_width))
    desc = _random_subset_mask(n, cfg.descriptor_width, n_desc, gen)
    keep[:, cfg.temporal_width:] &= ~desc
    return x * keep.to(x.dtype)


def split_sets(owner: torch.Tensor, n_frames: int, gen: torch.Generator) -> torch.Tensor:
    """Random disjoint halves of every frame's valid peaks.

    owner (n,) frame of each valid token, grouped (non-decreasing). Returns (n,) int64 in
    {0, 1}: a uniformly random permutation of each frame's peaks puts the first
    floor(count / 2) in subset A (0) and the rest in B (1); a one-peak frame therefore has
    an empty A and is dropped by :func:`paired_embeddings`.
    """
    n = owner.numel()
    if n == 0:
        return torch.zeros(0, dtype=torch.long)
    key = owner.to(torch.float64) + torch.rand(n, generator=gen, dtype=torch.float64) * 0.5
    order = torch.argsort(key)                                          # random order within each frame
    counts = torch.bincount(owner, minlength=n_frames)
    starts = torch.cumsum(counts, 0) - counts
    rank = torch.empty(n, dtype=torch.long)
    rank[order] = torch.arange(n) - starts[owner[order]]
    return (rank >= counts[owner] // 2).long()


def paired_embeddings(e: torch.Tensor, owner: torch.Tensor, side: torch.Tensor, n_frames: int):
    """Set means of the two halves, for frames where both are non-empty: (N, d), (N, d)."""
    za = set_mean(e[side == 0], owner[side == 0], n_frames)
    zb = set_mean(e[side == 1], owner[side == 1], n_frames)
    ca = torch.bincount(owner[side == 0], minlength=n_frames)
    cb = torch.bincount(owner[side == 1], minlength=n_frames)
    keep = (ca > 0) & (cb > 0)
    return za[keep], zb[keep]


# ----------------------------------------------------------------------------------------
# Loss terms
# ----------------------------------------------------------------------------------------
def covariance(z: torch.Tensor) -> torch.Tensor:
    """C(Z) = Zc^T Zc / (N - 1) for Z (N, d)."""
    zc = z - z.mean(dim=0, keepdim=True)
    return zc.T @ zc / (z.shape[0] - 1)


def variance_term(z: torch.Tensor, eps: float = 1e-4) -> torch.Tensor:
    """V(Z) = mean_j relu(1 - sqrt(C_jj + eps))."""
    var = z.var(dim=0, unbiased=True)
    return F.relu(1.0 - torch.sqrt(var + eps)).mean()


def covariance_term(z: torch.Tensor) -> torch.Tensor:
    """K(Z) = (1/d) sum_{i != j} C_ij^2."""
    c = covariance(z)
    off = c - torch.diag(torch.diagonal(c))
    return off.pow(2).sum() / z.shape[1]


def invariance_term(za: torch.Tensor, zb: torch.Tensor) -> torch.Tensor:
    """L_inv = ||Z_A - Z_B||_F^2 / (N d)."""
    return (za - zb).pow(2).sum() / za.numel()


def vicreg_terms(za: torch.Tensor, zb: torch.Tensor, eps: float = 1e-4) -> dict[str, torch.Tensor]:
    """inv, var (V(Z_A) + V(Z_B)) and cov (K(Z_A) + K(Z_B)); all zero when N < 2 pairs."""
    if za.shape[0] < 2:
        zero = za.sum() * 0.0
        return {"inv": zero, "var": zero, "cov": zero}
    return {"inv": invariance_term(za, zb),
            "var": variance_term(za, eps) + variance_term(zb, eps),
            "cov": covariance_term(za) + covariance_term(zb)}


def reconstruction_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """L_rec = sum ||pred - target||^2 / (W N_v) for pred, target (N_v, W)."""
    return (pred - target).pow(2).sum() / max(1, target.numel())


class ReconstructionHead(nn.Module):
    """R_omega: e (n, 128) -> (n, W_target); training only, not counted in the encoder."""

    def __init__(self, embed_dim: int, hidden: int, out: int):
        super().__init__()
        self.fc1 = nn.Linear(embed_dim, hidden)
        self.fc2 = nn.Linear(hidden, out)

    def forward(self, e: torch.Tensor) -> torch.Tensor:
        return self.fc2(F.gelu(self.fc1(e)))


def batch_loss(encoder: ScoreEncoder, head: ReconstructionHead, x: torch.Tensor, owner: torch.Tensor,
               n_frames: int, pcfg: PretrainConfig, gen: torch.Generator) -> tuple[torch.Tensor, dict[str, float]]:
    """L_SSL for one batch: x (N_v, W) standardised valid tokens, owner (N_v,) their frame in the batch.

    x and owner are CPU tensors; the loss is computed on the encoder's device.
    """
    cfg = encoder.cfg
    n_v = x.shape[0]
    dev = encoder.input_index.device            # masks and splits are drawn on the CPU, then moved
    corrupted = corrupt(x, cfg, pcfg, gen).to(dev)
    side = split_sets(owner, n_frames, gen).to(dev)
    x, owner = x.to(dev), owner.to(dev)
    e = encoder(torch.cat([corrupted, x], dim=0))                     # both paths in one pass
    e_corrupt, e_clean = e[:n_v], e[n_v:]
    target = x.index_select(1, encoder.input_index)
    rec = reconstruction_loss(head(e_corrupt), target)
    za, zb = paired_embeddings(e_clean, owner, side, n_frames)
    v = vicreg_terms(za, zb, pcfg.var_eps)
    ssl = pcfg.inv_weight * v["inv"] + pcfg.var_weight * v["var"] + pcfg.cov_weight * v["cov"]
    loss = rec + pcfg.ssl_weight * ssl
    stats = {"loss": float(loss.detach()), "rec": float(rec.detach()), "inv": float(v["inv"].detach()),
             "var": float(v["var"].detach()), "cov": float(v["cov"].detach()), "pairs": int(za.shape[0])}
    return loss, stats


# ----------------------------------------------------------------------------------------
# Training loop
# ----------------------------------------------------------------------------------------
def make_optimizer(encoder: ScoreEncoder, head: nn.Module, pcfg: PretrainConfig) -> torch.optim.AdamW:
    """Two AdamW groups: the selective-SSM mixer's parameters, and everything else (incl. the head)."""
    ssm = encoder.ssm_parameters()
    ssm_ids = {id(p) for p in ssm}
    other = [p for p in list(encoder.parameters()) + list(head.parameters()) if id(p) not in ssm_ids]
    groups = [{"params": other, "lr": pcfg.lr_other, "weight_decay": pcfg.wd_other}]
    if ssm:
        groups.insert(0, {"params": ssm, "lr": pcfg.lr_ssm, "weight_decay": pcfg.wd_ssm})
    return torch.optim.AdamW(groups)


ProgressFn = Callable[[int, int, dict], None]


def _resume_fingerprint(tokens: np.ndarray, enc_cfg: EncoderConfig, pcfg: PretrainConfig, seed: int) -> dict:
    """What a resume state must match: the fit it continues (token shape, recipe, seed)."""
    return {"fit": "score-pretraining", "tokens_shape": list(tokens.shape), "encoder": asdict(enc_cfg),
            "pretrain": asdict(pcfg), "seed": int(seed)}


def _resume_file(resume: Union[Path, ResumeFile, None], fingerprint: dict) -> Optional[ResumeFile]:
    """The pretraining's resume file: ``resume``'s place, its fingerprint (if any) plus this fit's."""
    if resume is None:
        return None
    if isinstance(resume, ResumeFile):
        return ResumeFile(resume.path, {**resume.fingerprint, **fingerprint})
    return ResumeFile(resume, fingerprint)


def pretrain(tokens: np.ndarray, mask: np.ndarray, enc_cfg: EncoderConfig, pcfg: PretrainConfig, seed: int,
             progress: Optional[ProgressFn] = None,
             resume: Union[Path, ResumeFile, None] = None) -> tuple[ScoreEncoder, dict]:
    """Train a fresh encoder on standardised source tokens; returns (encoder in eval mode, history).

    The fit runs on ``fit_device()`` (``SCORELM_DEVICE``, default cpu); the encoder is returned on the CPU.

    tokens (F, P, W) float32 standardised, mask (F, P) bool. ``progress(epoch, n_epochs,
    mean_stats)`` is called after each epoch. The final checkpoint is returned (no selection).
    ``resume``: a file (a path, or a caller's ``ResumeFile`` whose fingerprint is extended by
    this fit's) for the training state after each epoch; when it exists, the fit continues from
    it (same final weights as an uninterrupted fit), and it is removed at the end. ``history``
    then also holds the epochs run before the interruption; ``resumed`` (a ``Resumed``) says how
    many epochs the file held and what the earlier sittings spent (``Resumed()`` for a fresh fit).
    """
    if tokens.ndim != 3 or tokens.shape[2] != enc_cfg.token_width or mask.shape != tokens.shape[:2]:
        raise DataError("tokens", f"need standardised tokens (F, P, {enc_cfg.token_width}) and mask (F, P); "
                                  f"got {tokens.shape} and {mask.shape}")
    device = fit_device()
    torch.manual_seed(seed)
    encoder = ScoreEncoder(enc_cfg)
    head = ReconstructionHead(enc_cfg.embed_dim, pcfg.recon_hidden, int(encoder.input_index.numel()))
    encoder.to(device)                      # initialised on the CPU, so every device starts from the same weights
    head.to(device)
    gen = torch.Generator().manual_seed(int(seed) + 7919)
    opt = make_optimizer(encoder, head, pcfg)
    n_frames = tokens.shape[0]
    steps_per_epoch = max(1, math.ceil(n_frames / pcfg.batch_frames))
    total = pcfg.epochs * steps_per_epoch
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda step: 0.5 * (1.0 + math.cos(math.pi * min(step, total) / total)))
    tok = torch.from_numpy(np.ascontiguousarray(tokens, np.float32))
    msk = torch.from_numpy(np.ascontiguousarray(mask, bool))
    state = TrainingState(_resume_file(resume, _resume_fingerprint(tokens, enc_cfg, pcfg, seed)),
                          modules={"encoder": encoder, "head": head}, optimizers={"adamw": opt},
                          schedulers={"cosine": sched}, generators={"pretraining": gen}, epochs=pcfg.epochs)
    start, history = state.restore()
    encoder.train()
    head.train()
    for epoch in range(start, pcfg.epochs):
        perm = torch.randperm(n_frames, generator=gen)
        sums: dict[str, float] = {}
        n_steps = 0
        for s in range(steps_per_epoch):
            idx = perm[s * pcfg.batch_frames:(s + 1) * pcfg.batch_frames]
            bmask = msk[idx]
            owner, peak = torch.nonzero(bmask, as_tuple=True)
            if owner.numel() > 0:
                x = tok[idx[owner], peak]
                loss, stats = batch_loss(encoder, head, x, owner, len(idx), pcfg, gen)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                for k, v in stats.items():
                    sums[k] = sums.get(k, 0.0) + v
                n_steps += 1
            sched.step()                   # the schedule counts every step, even an empty batch
        mean_stats = {k: v / max(1, n_steps) for k, v in sums.items()}
        mean_stats["epoch"] = epoch + 1
        history.append(mean_stats)
        state.epoch_done(epoch + 1, history)
        if progress is not None:
            progress(epoch + 1, pcfg.epochs, mean_stats)
    encoder.eval()
    state.finish()
    return encoder.cpu(), {"history": history, "steps": total, "resumed": state.resumed, "device": str(device)}
