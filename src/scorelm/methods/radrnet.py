"""RadrNet-DS-CI: raw-IQ Mamba branch + RD branch with adaptive fusion (paper, "Classifier competitors").

From the Rad-R paper (no public code). One canonical frame (L loops, S samples, C
channels) complex64 enters twice:

IQ branch (capture-invariant encoding)::

    x[l, s, c] -> |x| standardised over the frame (mean, std of all L S C values)
               -> sin, cos of the wrapped chirp-to-chirp phase difference
                  angle(x[l, s, c] conj(x[l-1, s, c])) (loop 0: difference 0)
    -> (3C, L*S') with S' kept samples (S' = S in the paper), channels [mag | sin | cos]
    -> Conv1d(3C, d, patch, stride patch) over the flattened chirp x sample axis
       -> N = L*S'/patch tokens of width d (2,048 x 256 in the paper), + learned
          position embedding (N, d); token n = (chirp l, range patch p), P = S'/patch
    -> stage 1: blocks over the joint scan of all N tokens (range x slow time)
       stage 2: blocks per range patch along chirps      (B*P sequences of L)
       stage 3: blocks across range patches per chirp    (B*L sequences of P)
       block = x + Dropout(Mamba(LayerNorm(x)))  (d_state 16, conv 4, expand 2, dropout 0.3)
    -> token means of the three stage outputs, mixed by softmax attention over stages -> z_IQ (d)

RD branch::

    Hann windows over samples and loops, 2-D FFT, channel-mean power in dB (Doppler
    centred), min-max to [0, 1] per frame, bilinear resize to 224 x 224
    -> four Conv2d(3x3, stride 2)-BN-ReLU (32/64/128/256) -> global average -> z_RD (d)

Fusion: g = softmax(W [LN z_RD; LN z_IQ]) in R^2, z = g0 LN z_RD + g1 LN z_IQ; heads
Linear(d, 5) fault and Linear(d, 3) severity; loss CE_fault + 0.5 CE_severity;
AdamW 1e-4, weight decay 1e-4, cosine schedule, gradient clipping 1, batch 16, 20 epochs.

The Mamba mixer follows mamba-ssm's ``Mamba`` layout (in_proj, depthwise causal conv1d,
x_proj, dt_proj, A_log, D, out_proj) so the counts agree; its selective scan is
``scorelm.methods.score.scan.selective_scan`` (mamba-ssm's CUDA ``selective_scan_fn``
on a GPU when importable, a numba CPU kernel otherwise; a plain loop if that module is
absent). The paper's position encoding is not specified; a learned (N, d) embedding
is used, which puts the fault graph at 4,726,216 parameters (paper 4,731,850, -0.12 %).
Training: frames of the labelled source windows (quality-excluded frames skipped),
frame-level losses; window scores average the frames' fault logits. The fit trains on
``fit_device()`` (``SCORELM_DEVICE``: cpu by default, or a CUDA device), and the model scores
on the device it was fitted on.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, ClassVar, Optional

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ..errors import DataError
from ..frameset import FrameSet
from ..profiles import check_profile
from ..radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE
from .base import FitData, Method, check_non_negative
from .common import N_CLASSES, balanced_order, count_params, seed_everything, training_examples
from .fit_device import fit_device
from .resume import TrainingState
from .registry import register

try:  # the shared fast scan (numba CPU kernel; CUDA mamba-ssm kernel on a GPU)
    from .score.scan import selective_scan as _fast_scan
except ImportError:  # pragma: no cover - only while the SCORE scan module is absent
    _fast_scan = None

N_SEVERITY = 3          # severity 0 (healthy), 1, 2 (label table)


# --------------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class RadrNetConfig:
    # the architecture (token and model sizes, RD branch) and the memory-only scoring batch
    NOT_RECIPE: ClassVar[tuple[str, ...]] = ("d_model", "patch", "kept_samples", "blocks_per_stage", "d_state",
                                             "d_conv", "expand", "position_embedding", "rd_size", "rd_channels",
                                             "score_batch")
    # Rad-R / SCORE paper "Classifier competitors": patch 8 -> 2,048 tokens of width 256.
    d_model: int = 256
    patch: int = 8
    kept_samples: Optional[int] = None    # None: all S samples per chirp (paper)
    # Three stages of two pre-norm residual Mamba blocks, d_state 16, conv 4, expand 2, dropout 0.3.
    blocks_per_stage: int = 2
    d_state: int = 16
    d_conv: int = 4
    expand: int = 2
    dropout: float = 0.3
    position_embedding: bool = True       # not specified by Rad-R; see module docstring
    # RD branch: resize to 224, four strided convs 32/64/128/256 (last = d_model for the gate).
    rd_size: int = 224
    rd_channels: tuple[int, ...] = (32, 64, 128, 256)
    # Loss CE_fault + 0.5 CE_severity; AdamW 1e-4, wd 1e-4, cosine, clip 1, batch 16, 20 epochs.
    severity_weight: float = 0.5
    lr: float = 1e-4
    weight_decay: float = 1e-4
    clip: float = 1.0
    batch_size: int = 16
    epochs: int = 20
    frames_per_epoch: Optional[int] = None    # None: every training frame once per epoch
    balanced: bool = True                     # class-balanced frame draws (shared competitor recipe)
    score_batch: int = 16

    def __post_init__(self) -> None:
        pos = ("d_model", "patch", "blocks_per_stage", "d_state", "d_conv", "expand", "rd_size", "batch_size", "epochs")
        for name in pos:
            if getattr(self, name) < 1:
                raise ValueError(f"RadrNetConfig.{name} must be >= 1; got {getattr(self, name)}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"RadrNetConfig.dropout must lie in [0, 1); got {self.dropout}")
        if not self.rd_channels or self.rd_channels[-1] != self.d_model:
            raise ValueError(f"RadrNetConfig: the last RD channel count must equal d_model ({self.d_model}) "
                             f"for the fusion gate; got rd_channels={self.rd_channels}")
        if self.kept_samples is not None and self.kept_samples < self.patch:
            raise ValueError(f"RadrNetConfig.kept_samples must be >= patch; got {self.kept_samples} < {self.patch}")
        if self.frames_per_epoch is not None and self.frames_per_epoch < 2:
            raise ValueError("RadrNetConfig.frames_per_epoch must be >= 2 or None")
        if self.lr <= 0 or self.clip <= 0:
            raise ValueError("RadrNetConfig: lr and clip must be positive")
        check_non_negative(self, "weight_decay", "severity_weight")

    @classmethod
    def for_profile(cls, name: str) -> "RadrNetConfig":
        check_profile(name)
        if name == "paper":
            return cls()
        if name == "quick":
            # CPU sweep in minutes: first half of each chirp's samples (the kept range bins
            # 8..127 live in the lower half of the IF band), patch 32 -> 64 x 4 = 256 tokens,
            # width 64, one block per stage, RD map 64 x 64, 3 epochs of at most 192 frames.
            return cls(d_model=64, patch=32, kept_samples=DEFAULT_PROFILE.n_samples // 2, blocks_per_stage=1,
                       rd_size=64, rd_channels=(16, 32, 64, 64), epochs=3, frames_per_epoch=192)
        return cls(d_model=16, patch=8, blocks_per_stage=1, rd_size=16, rd_channels=(8, 16), epochs=1,
                   batch_size=8, frames_per_epoch=32, lr=1e-3)

    def deviations(self) -> list[str]:
        """One sentence per setting that differs from the paper recipe."""
        paper = RadrNetConfig()
        out = []
        for f in fields(self):
            a, b = getattr(self, f.name), getattr(paper, f.name)
            if a != b:
                out.append(f"{f.name}: {a!r} instead of the paper's {b!r}")
        return out


# --------------------------------------------------------------------------- encodings
def _encode_frame(frame: torch.Tensor, out: torch.Tensor) -> None:
    """One frame (L, S', C) complex64 -> out (3, C, L, S') float32, in place (see below)."""
    x = frame.permute(2, 0, 1)                                            # (C, L, S') view
    mag = x.abs()
    torch.sub(mag, mag.mean(), out=out[0]).div_(mag.std().clamp_min(1e-6))
    z = x[:, 1:] * x[:, :-1].conj()                                       # x[l] conj(x[l-1])
    r = z.abs()
    moved = r > 0                                                         # angle(0) = 0: sin 0, cos 1
    r = torch.where(moved, r, torch.ones_like(r))
    out[1, :, 0] = 0.0                                                    # dphi[0] = 0: sin 0, cos 1
    out[2, :, 0] = 1.0
    torch.where(moved, z.imag / r, torch.zeros_like(r), out=out[1, :, 1:])
    torch.where(moved, z.real / r, torch.ones_like(r), out=out[2, :, 1:])


def capture_invariant_encoding(iq: torch.Tensor, kept_samples: Optional[int] = None) -> torch.Tensor:
    """iq (B, L, S, C) complex64 -> (B, 3C, L*S') float32: [standardised |x| ; sin dphi ; cos dphi].

    |x| is standardised over each frame (mean, std of its L S' C values). dphi[l] = angle(x[l]
    conj(x[l-1])) wrapped to (-pi, pi], dphi[0] = 0; S' = kept_samples or S. sin and cos of dphi
    are Im and Re of x[l] conj(x[l-1]) over its modulus (no angle, sin, cos passes; equal to
    those within 2e-7); a zero product (a dead loop) gives sin 0, cos 1, where angle() gave 0 or
    pi by the sign of the zero. Frame by frame, so that one frame's 25 MB (paper shape) stays in cache:
    2.4x faster than whole-batch passes (:func:`capture_invariant_encoding_ref`) at batch 16 on one core.
    """
    if kept_samples is not None:
        iq = iq[:, :, :kept_samples]
    b, l, s, c = iq.shape
    out = torch.empty(b, 3, c, l, s, device=iq.device)
    for i in range(b):
        _encode_frame(iq[i], out[i])
    return out.view(b, 3 * c, l * s)


def _rd_power(frame: torch.Tensor, window: torch.Tensor) -> torch.Tensor:
    """One frame (L, S, C) complex64 -> channel-mean power (L, S) of its windowed 2-D FFT."""
    spec = torch.fft.fft2(frame.permute(2, 0, 1) * window, dim=(1, 2))   # (C, L, S), contiguous
    return spec.real.square().add(spec.imag.square()).mean(dim=0)


def rd_image(iq: torch.Tensor, size: int) -> torch.Tensor:
    """iq (B, L, S, C) complex64 -> (B, 1, size, size) float32 in [0, 1]:
    Hann-windowed 2-D FFT, channel-mean power in dB (Doppler centred), min-max per frame, bilinear resize.

    The FFT runs frame by frame on channel-first copies (the same values as one batched FFT over
    the strided loop and sample axes, bit for bit here; 2x to 3.4x faster at batch 16 on one core,
    ``benchmarks/radrnet_inputs.py`` against :func:`rd_image_ref`).
    """
    b, l, s, c = iq.shape
    w = (torch.hann_window(l, periodic=False, device=iq.device)[:, None]
         * torch.hann_window(s, periodic=False, device=iq.device)[None, :]).to(iq.dtype)
    return _power_image(torch.stack([_rd_power(iq[i], w) for i in range(b)]), size)


def _power_image(power: torch.Tensor, size: int) -> torch.Tensor:
    """Channel-mean power (B, L, S) -> (B, 1, size, size): dB, Doppler centred, min-max per frame, bilinear resize."""
    db = torch.fft.fftshift(10.0 * torch.log10(power + 1e-12), dim=1)
    lo = db.amin(dim=(1, 2), keepdim=True)
    hi = db.amax(dim=(1, 2), keepdim=True)
    img = ((db - lo) / (hi - lo).clamp_min(1e-6)).unsqueeze(1).float()
    return F.interpolate(img, size=(size, size), mode="bilinear", align_corners=False)


def capture_invariant_encoding_ref(iq: torch.Tensor, kept_samples: Optional[int] = None) -> torch.Tensor:
    """Plain twin of capture_invariant_encoding: whole-batch passes, the phase step through angle, sin, cos."""
    if kept_samples is not None:
        iq = iq[:, :, :kept_samples]
    b, l, s, c = iq.shape
    mag = iq.abs()
    mag = (mag - mag.mean(dim=(1, 2, 3), keepdim=True)) / mag.std(dim=(1, 2, 3), keepdim=True).clamp_min(1e-6)
    dphi = torch.angle(iq[:, 1:] * iq[:, :-1].conj())
    dphi = torch.cat([torch.zeros_like(dphi[:, :1]), dphi], dim=1)
    x = torch.stack([mag, torch.sin(dphi), torch.cos(dphi)], dim=1)
    return x.permute(0, 1, 4, 2, 3).reshape(b, 3 * c, l * s).float()


def rd_image_ref(iq: torch.Tensor, size: int) -> torch.Tensor:
    """Plain twin of rd_image: one batched FFT over the strided loop and sample axes."""
    b, l, s, c = iq.shape
    w = (torch.hann_window(l, periodic=False, device=iq.device)[:, None]
         * torch.hann_window(s, periodic=False, device=iq.device)[None, :])
    spec = torch.fft.fft2(iq * w[None, :, :, None].to(iq.dtype), dim=(1, 2))
    return _power_image(spec.real.square().add(spec.imag.square()).mean(dim=-1), size)


# --------------------------------------------------------------------------- Mamba
def selective_scan_plain(u, delta, A, B, C, D):
    """Reference recurrence (shapes as ``score.scan``): u, delta (b, L, di); A (di, n); B, C (b, L, n)."""
    h = u.new_zeros(u.shape[0], u.shape[2], A.shape[1])
    ys = []
    for t in range(u.shape[1]):
        h = torch.exp(delta[:, t, :, None] * A) * h + (delta[:, t] * u[:, t])[:, :, None] * B[:, t, None, :]
        ys.append((h * C[:, t, None, :]).sum(-1))
    return torch.stack(ys, 1) + u * D


def selective_scan(u, delta, A, B, C, D):
    if _fast_scan is not None:
        return _fast_scan(u, delta, A, B, C, D)
    return selective_scan_plain(u, delta, A, B, C, D)


class MambaMixer(nn.Module):
    """Mamba (S6) mixer, mamba-ssm ``Mamba`` layout: x (b, L, d) -> (b, L, d)."""

    def __init__(self, d_model: int, d_state: int = 16, d_conv: int = 4, expand: int = 2,
                 dt_min: float = 1e-3, dt_max: float = 0.1):
        super().__init__()
        d_inner = expand * d_model
        self.d_inner, self.d_state = d_inner, d_state
        self.dt_rank = math.ceil(d_model / 16)
        self.in_proj = nn.Linear(d_model, 2 * d_inner, bias=False)
        self.conv1d = nn.Conv1d(d_inner, d_inner, d_conv, groups=d_inner, padding=d_conv - 1)
        self.x_proj = nn.Linear(d_inner, self.dt_rank + 2 * d_state, bias=False)
        self.dt_proj = nn.Linear(self.dt_rank, d_inner)
        nn.init.uniform_(self.dt_proj.weight, -self.dt_rank ** -0.5, self.dt_rank ** -0.5)
        with torch.no_grad():  # Mamba's dt initialisation: softplus(bias) log-uniform in [dt_min, dt_max]
            dt = torch.exp(torch.rand(d_inner) * (math.log(dt_max) - math.log(dt_min)) + math.log(dt_min))
            self.dt_proj.bias.copy_(dt + torch.log(-torch.expm1(-dt)))
        self.A_log = nn.Parameter(torch.log(torch.arange(1, d_state + 1, dtype=torch.float32)).repeat(d_inner, 1))
        self.D = nn.Parameter(torch.ones(d_inner))
        self.out_proj = nn.Linear(d_inner, d_model, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        length = x.shape[1]
        u, z = self.in_proj(x).chunk(2, dim=-1)
        u = F.silu(self.conv1d(u.transpose(1, 2))[..., :length].transpose(1, 2))
        dt, B, C = self.x_proj(u).split([self.dt_rank, self.d_state, self.d_state], dim=-1)
        delta = F.softplus(self.dt_proj(dt))
        A = -torch.exp(self.A_log.float())
        y = selective_scan(u.contiguous(), delta.contiguous(), A, B.contiguous(), C.contiguous(), self.D)
        return self.out_proj(y * F.silu(z))


class MambaBlock(nn.Module):
    """Pre-norm residual block: x + Dropout(Mamba(LayerNorm(x)))."""

    def __init__(self, cfg: RadrNetConfig):
        super().__init__()
        self.norm = nn.LayerNorm(cfg.d_model)
        self.mixer = MambaMixer(cfg.d_model, cfg.d_state, cfg.d_conv, cfg.expand)
        self.drop = nn.Dropout(cfg.dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.drop(self.mixer(self.norm(x)))


# --------------------------------------------------------------------------- network
class RadrNet(nn.Module):
    """iq (B, L, S, C) complex64 -> (fault logits (B, 5), severity logits (B, 3))."""

    def __init__(self, n_loops: int, n_samples: int, n_channels: int, cfg: RadrNetConfig):
        super().__init__()
        kept = cfg.kept_samples or n_samples
        if kept > n_samples or kept % cfg.patch:
            raise DataError("iq", f"RadrNet: kept samples {kept} must be <= {n_samples} and divisible by patch {cfg.patch}")
        self.cfg = cfg
        self.n_loops, self.n_patches = n_loops, kept // cfg.patch
        self.n_tokens = n_loops * self.n_patches
        d = cfg.d_model
        self.patch_embed = nn.Conv1d(3 * n_channels, d, cfg.patch, stride=cfg.patch)
        self.pos = nn.Parameter(torch.zeros(self.n_tokens, d)) if cfg.position_embedding else None
        if self.pos is not None:
            nn.init.trunc_normal_(self.pos, std=0.02)
        self.stages = nn.ModuleList(nn.ModuleList(MambaBlock(cfg) for _ in range(cfg.blocks_per_stage))
                                    for _ in range(3))
        self.stage_score = nn.Linear(d, 1)
        convs, c_in = [], 1
        for c in cfg.rd_channels:
            convs += [nn.Conv2d(c_in, c, 3, stride=2, padding=1), nn.BatchNorm2d(c), nn.ReLU()]
            c_in = c
        self.rd_cnn = nn.Sequential(*convs)
        self.norm_rd = nn.LayerNorm(d)
        self.norm_iq = nn.LayerNorm(d)
        self.gate = nn.Linear(2 * d, 2)
        self.fault_head = nn.Linear(d, N_CLASSES)
        self.severity_head = nn.Linear(d, N_SEVERITY)

    @staticmethod
    def _run(blocks: nn.ModuleList, x: torch.Tensor) -> torch.Tensor:
        for blk in blocks:
            x = blk(x)
        return x

    def iq_embedding(self, iq: torch.Tensor) -> torch.Tensor:
        """(B, L, S, C) complex -> z_IQ (B, d)."""
        x = capture_invariant_encoding(iq, self.cfg.kept_samples)
        tok = self.patch_embed(x).transpose(1, 2)                        # (B, N, d), n = l * P + p
        if self.pos is not None:
            tok = tok + self.pos
        b, n, d = tok.shape
        l, p = self.n_loops, self.n_patches
        h1 = self._run(self.stages[0], tok)                               # joint range x slow-time scan
        h2 = self._run(self.stages[1], h1.view(b, l, p, d).transpose(1, 2).reshape(b * p, l, d))  # along chirps
        h2 = h2.view(b, p, l, d).transpose(1, 2)                          # (B, L, P, d)
        h3 = self._run(self.stages[2], h2.reshape(b * l, p, d)).view(b, l, p, d)  # across range patches
        means = torch.stack([h1.mean(1), h2.mean((1, 2)), h3.mean((1, 2))], dim=1)  # (B, 3, d)
        att = torch.softmax(self.stage_score(means), dim=1)
        return (att * means).sum(1)

    def rd_embedding(self, iq: torch.Tensor) -> torch.Tensor:
        return self.rd_cnn(rd_image(iq, self.cfg.rd_size)).mean(dim=(2, 3))

    def fused(self, iq: torch.Tensor) -> torch.Tensor:
        zr, zi = self.norm_rd(self.rd_embedding(iq)), self.norm_iq(self.iq_embedding(iq))
        g = torch.softmax(self.gate(torch.cat([zr, zi], dim=1)), dim=1)
        return g[:, :1] * zr + g[:, 1:] * zi

    def forward(self, iq: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z = self.fused(iq)
        return self.fault_head(z), self.severity_head(z)

    def fault_logits(self, iq: torch.Tensor) -> torch.Tensor:
        return self.fault_head(self.fused(iq))

    def n_fault_params(self) -> int:
        """Parameters of the fault prediction (everything but the severity head)."""
        return count_params(self) - count_params(self.severity_head)


def fault_params_for(n_loops: int, n_samples: int, n_channels: int, cfg: Optional[RadrNetConfig] = None) -> int:
    """Fault-graph parameter count for (L, S, C) frames, without training."""
    return RadrNet(n_loops, n_samples, n_channels, cfg or RadrNetConfig()).n_fault_params()


# --------------------------------------------------------------------------- method
def read_iq(frames: FrameSet, positions: np.ndarray) -> torch.Tensor:
    """(M,) positions -> (M, L, S, C) complex64 tensor through ``frames.iq``."""
    arrs = [np.asarray(frames.iq(int(p))) for p in positions]
    shapes = {a.shape for a in arrs}
    if len(shapes) != 1 or len(next(iter(shapes))) != 3:
        raise DataError("FrameSet.iq", f"frames must all have one (loops, samples, channels) shape; got {sorted(shapes)}")
    return torch.from_numpy(np.stack(arrs).astype(np.complex64, copy=False))


@register("radrnet")
class RadrNetDSCI(Method):
    """RadrNet-DS-CI on raw IQ frames; native five-class window scores (severity head for training only)."""

    config_cls = RadrNetConfig
    trains_on_fit_device = True
    reads_raw_iq = True

    def __init__(self, profile: str = "quick", **overrides: Any):
        super().__init__(profile, **overrides)
        self.config = replace(self.config_cls.for_profile(profile), **overrides)
        self.model: Optional[RadrNet] = None
        self.history: list[float] = []
        self.fit_seconds: float = 0.0

    def config_dict(self) -> dict:
        return {"name": self.name, "profile": self.profile, **asdict(self.config)}

    def deviations(self) -> list[str]:
        """Differences of the effective recipe from the paper's (empty for the paper profile trained on CUDA)."""
        out = self.config.deviations()
        if fit_device().type != "cuda":
            out.append("runs on CPU: selective scan through the numba kernel of score.scan instead of "
                       "mamba-ssm's CUDA kernel (same recurrence; SCORELM_DEVICE=cuda trains on a GPU)")
        return out

    def fit(self, data: FitData, seed: int) -> "RadrNetDSCI":
        cfg = self.config
        t0 = time.perf_counter()
        seed_everything(seed)
        rng = np.random.default_rng(seed)
        ex = training_examples(data)
        frames = data.frames
        severity = np.asarray(frames.severity)[ex.positions].astype(np.int64)
        if severity.min() < 0 or severity.max() >= N_SEVERITY:
            raise DataError("FrameSet.severity", f"severity must lie in 0..{N_SEVERITY - 1}; found {sorted(set(severity))}")
        first = np.asarray(frames.iq(int(ex.positions[0])))
        device = fit_device()
        self.fitted_on = str(device)
        model = RadrNet(*first.shape, cfg).to(device)      # initialised on the CPU: the same weights on every device
        opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        per_epoch = cfg.frames_per_epoch or len(ex)
        steps_per_epoch = max(1, sum(1 for s in range(0, per_epoch, cfg.batch_size) if per_epoch - s >= 2))
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.epochs * steps_per_epoch)
        state = TrainingState(self.resume, modules={"model": model}, optimizers={"adamw": opt},
                              schedulers={"cosine": sched}, generators={"order": rng}, epochs=cfg.epochs,
                              progress=self.epoch_progress)
        start, self.history = state.restore()
        self.resumed = state.resumed
        for epoch in range(start, cfg.epochs):
            model.train()
            if cfg.balanced:
                order = balanced_order(ex.labels, rng, per_epoch)
            else:
                order = rng.permutation(len(ex))[:per_epoch]
            total, count = 0.0, 0
            for s in range(0, len(order), cfg.batch_size):
                b = order[s:s + cfg.batch_size]
                if len(b) < 2:
                    continue
                iq = read_iq(frames, ex.positions[b]).to(device)
                fault, sev = model(iq)
                loss = F.cross_entropy(fault, torch.from_numpy(ex.labels[b]).to(device)) + \
                    cfg.severity_weight * F.cross_entropy(sev, torch.from_numpy(severity[b]).to(device))
                if not torch.isfinite(loss):
                    raise FloatingPointError(f"RadrNet: non-finite loss at epoch {epoch}")
                opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.clip)
                opt.step()
                sched.step()
                total += float(loss.detach()) * len(b)
                count += len(b)
            self.history.append(total / max(count, 1))
            state.epoch_done(epoch + 1, self.history)
        state.finish()
        model.eval()
        self.model = model
        self.fit_seconds = time.perf_counter() - t0
        return self

    @torch.no_grad()
    def frame_logits(self, frames: FrameSet, positions: np.ndarray) -> np.ndarray:
        """(M,) positions -> (M, 5) float64 fault logits (on the device the model was fitted on)."""
        self.model.eval()
        device = next(self.model.parameters()).device
        out = [self.model.fault_logits(read_iq(frames, positions[s:s + self.config.score_batch]).to(device)).double()
               for s in range(0, len(positions), self.config.score_batch)]
        return torch.cat(out).cpu().numpy()

    def scores(self, frames: FrameSet, windows: list[np.ndarray]) -> np.ndarray:
        if self.model is None:
            raise RuntimeError("RadrNet.scores called before fit")
        if len(windows) == 0:
            return np.zeros((0, N_CLASSES))
        flat = [np.asarray(w, dtype=np.int64).ravel() for w in windows]
        if any(len(w) == 0 for w in flat):
            raise DataError("windows", "a window holds no frames")
        used = np.unique(np.concatenate(flat))
        lg = self.frame_logits(frames, used)
        return np.stack([lg[np.searchsorted(used, w)].mean(axis=0) for w in flat])

    def n_inference_params(self) -> int:
        """Fault-graph count (severity head excluded): fitted model, or the paper's frame shape before fit."""
        if self.model is not None:
            return self.model.n_fault_params()
        return fault_params_for(*DEFAULT_GEOMETRY.frame_shape(DEFAULT_PROFILE), self.config)
