"""DWCN (adapted): learnable discrete-wavelet convolution networks (paper, "Classifier competitors").

Upstream: JC952/DWCN-SDGFD (learning mechanism re-implemented, no code copied).
Radar adaptation: the four source-standardised per-device RD maps (F, D, L, R) dB are
flattened to D channels of length L*R (4 x 7,680 for MMWCAS); the first wavelet
layer has one filter pair per input channel.

Each of the two identical networks has five stages::

    x (B, C, N) -> wavelet conv (depthwise, stride 2, db4 low/high pair per channel,
                   learnable; outputs concatenated -> 2C channels, dropout 0.1)
                -> Conv1d(2C, C', 3) - BatchNorm - ReLU        C' = 16, 32, 64, 128, 256
    -> global average pooling (B, 256) -> Linear(256, 5)

The filters start from PyWavelets' db4 analysis filters (reversed, so that the
correlation computes the DWT's convolution) and zero padding, so that at initialisation a
wavelet layer computes exactly ``pywt.dwt(x, "db4", mode="zero")`` (tested). For 4 input channels the main network has
exactly the paper's 268,181 parameters.

The wavelet layers run as the fused kernel pair of ``pair_filter.py`` (5.4x faster than the
twin, zero padding + depthwise ``conv1d``, over the five layers of a paper-recipe update; a
paper-recipe epoch 1.3-1.5x faster). It gives the twin's values to rounding, not its bits, so a fit
repeated with the twin (as the archived DWCN records before it were computed) drifts apart over
training: after one paper-recipe epoch on synthetic data the window scores differed by up to 0.03.
The dropout after each wavelet layer is ``dropout.Dropout`` (a counter-based mask drawn inside
one fused pass: 7x faster than ``nn.Dropout`` at these sizes, a paper-recipe epoch 1.22x), whose
masks are other draws than PyTorch's for the same seed.

The auxiliary network adds a random-style perturbation after stage 1:
``h + gamma * IN(h) + beta`` with ``gamma = W1 z1``, ``beta = W2 z2``, ``z ~ N(0, I_16)``
and instance statistics detached (variance + 0.1), as upstream.

Losses per update (a batch of ``batch_windows`` windows):

* main step: mean of both CEs on window-mean logits + symmetric KL between the two
  networks' softened (T = 3) window-mean predictions + 0.5 x instance-similarity
  consistency (symmetric KL between rows of the two networks' per-frame cosine
  similarity matrices, temperature 0.05, self-similarity removed). Updates both networks.
* cross-contrast step: the perturbation maximises 0.05 x ||Gram_main - Gram_aux||_F of
  the per-frame stage-1 maps; updates only the perturbation.

Inference: the main (unperturbed) network, window-mean logits.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar, Optional

import numpy as np
import pywt
import torch
import torch.nn.functional as F
from torch import nn

from ..errors import DataError
from ..profiles import check_profile
from .base import FitData, check_non_negative
from .bdc import PAPER_INPUT
from .batch_norm import BatchNorm1d
from .common import N_CLASSES, RDStandardizer, count_params, seed_everything
from .dropout import Dropout
from .pair_filter import pair_filter
from .registry import register
from .windowed import RDSequenceMethod, training_windows, window_mean


# --------------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class DWCNConfig:
    # the networks' architecture and the memory-only scoring batch; the rest is the training recipe
    NOT_RECIPE: ClassVar[tuple[str, ...]] = ("wavelet", "channels", "kernel", "noise_dim", "score_batch")
    # Paper "Classifier competitors": Adam 0.01, zero weight decay, 100 epochs, FP32.
    epochs: int = 100
    lr: float = 0.01
    weight_decay: float = 0.0
    # Paper "Label budgets and component controls": batches of 16 windows, CE on window-mean logits.
    batch_windows: int = 16
    max_frames_per_window: Optional[int] = None     # None: all frames of a window
    # Upstream DWCN: db4, channels 16/32/64/128/256, kernel 3, dropout 0.1 after each wavelet layer,
    # 16-dim style noise, KL temperature 3, similarity temperature 0.05, weights 1 / 1 / 0.5 / 0.05.
    wavelet: str = "db4"
    channels: tuple[int, ...] = (16, 32, 64, 128, 256)
    kernel: int = 3
    wavelet_dropout: float = 0.1
    noise_dim: int = 16
    kl_temperature: float = 3.0
    sim_temperature: float = 0.05
    kl_weight: float = 1.0
    isl_weight: float = 0.5
    gram_weight: float = 0.05
    balanced: bool = True      # class-balanced window draws (shared competitor supervision)
    score_batch: int = 64

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_windows < 2:
            raise ValueError(f"DWCNConfig: need epochs >= 1 and batch_windows >= 2; got {self.epochs}, {self.batch_windows}")
        if self.max_frames_per_window is not None and self.max_frames_per_window < 1:
            raise ValueError(f"DWCNConfig.max_frames_per_window must be >= 1 or None; got {self.max_frames_per_window}")
        if self.wavelet not in pywt.wavelist(kind="discrete"):
            raise ValueError(f"DWCNConfig.wavelet must be a PyWavelets discrete wavelet; got {self.wavelet!r}")
        if self.lr <= 0 or self.kl_temperature <= 0 or self.sim_temperature <= 0:
            raise ValueError("DWCNConfig: lr and temperatures must be positive")
        check_non_negative(self, "weight_decay", "kl_weight", "isl_weight", "gram_weight")
        if not 0.0 <= self.wavelet_dropout < 1.0:
            raise ValueError(f"DWCNConfig.wavelet_dropout must lie in [0, 1); got {self.wavelet_dropout}")

    @classmethod
    def for_profile(cls, name: str) -> "DWCNConfig":
        check_profile(name)
        if name == "paper":
            return cls()
        if name == "quick":
            return cls(epochs=8, max_frames_per_window=2)    # CPU sweep in minutes
        return cls(epochs=1, batch_windows=4, max_frames_per_window=2)


# --------------------------------------------------------------------------- networks
class WaveletConv(nn.Module):
    """Learnable depthwise DWT analysis: x (B, C, N) -> (B, 2C, M), low-pass channels first.

    M = pywt.dwt_coeff_len(N, filter length, "zero"); filters initialised from ``wavelet``.
    """

    def __init__(self, channels: int, wavelet: str = "db4", dropout: float = 0.1):
        super().__init__()
        w = pywt.Wavelet(wavelet)
        lo = torch.tensor(w.dec_lo[::-1], dtype=torch.float32)
        hi = torch.tensor(w.dec_hi[::-1], dtype=torch.float32)
        self.channels = channels
        self.filter_len = len(lo)
        self.weight = nn.Parameter(torch.stack([lo, hi]).repeat(channels, 1).unsqueeze(1))  # (2C, 1, K)
        self.dropout = Dropout(dropout)            # fused CPU dropout (dropout.py)

    def out_length(self, n: int) -> int:
        return pywt.dwt_coeff_len(n, self.filter_len, mode="zero")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # pywt "zero" mode, as a fused kernel pair on CPU (pair_filter.py; twin: pad + depthwise conv1d)
        return self.dropout(pair_filter(x, self.weight))


class StylePerturbation(nn.Module):
    """h + gamma * IN(h) + beta, gamma = W1 z1 + b1, beta = W2 z2 + b2, z ~ N(0, I). h: (B, C, T)."""

    def __init__(self, channels: int, noise_dim: int):
        super().__init__()
        self.noise_dim = noise_dim
        self.to_gamma = nn.Linear(noise_dim, channels)
        self.to_beta = nn.Linear(noise_dim, channels)

    def forward(self, h: torch.Tensor, generator: Optional[torch.Generator] = None) -> torch.Tensor:
        mu = h.mean(dim=2, keepdim=True).detach()
        sig = (h.var(dim=2, keepdim=True) + 0.1).sqrt().detach()
        z1 = torch.randn(h.shape[0], self.noise_dim, generator=generator, dtype=h.dtype)
        z2 = torch.randn(h.shape[0], self.noise_dim, generator=generator, dtype=h.dtype)
        return h + self.to_gamma(z1).unsqueeze(-1) * (h - mu) / sig + self.to_beta(z2).unsqueeze(-1)


class DWCNNet(nn.Module):
    """Five wavelet stages + global pooling + linear head; x (B, C, N) -> logits (B, 5)."""

    def __init__(self, in_channels: int, cfg: DWCNConfig):
        super().__init__()
        self.wavelets = nn.ModuleList()
        self.convs = nn.ModuleList()
        c = in_channels
        for c_out in cfg.channels:
            self.wavelets.append(WaveletConv(c, cfg.wavelet, cfg.wavelet_dropout))
            # BatchNorm1d: the fused batch-statistics kernel of batch_norm.py (PyTorch's values to rounding)
            self.convs.append(nn.Sequential(nn.Conv1d(2 * c, c_out, cfg.kernel), BatchNorm1d(c_out), nn.ReLU()))
            c = c_out
        self.head = nn.Linear(c, N_CLASSES)
        self.kernel = cfg.kernel

    def check_length(self, n: int) -> None:
        t = n
        for i, w in enumerate(self.wavelets):
            t = w.out_length(t) - self.kernel + 1
            if t < 1:
                raise DataError("rd_maps", f"DWCN: sequence length {n} is too short for stage {i + 1}")

    def stage1(self, x: torch.Tensor) -> torch.Tensor:
        return self.convs[0](self.wavelets[0](x))

    def features(self, x: torch.Tensor, perturbation: Optional[StylePerturbation] = None,
                 generator: Optional[torch.Generator] = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Returns (pooled features (B, 256), stage-1 maps (B, 16, T1))."""
        h = self.stage1(x)
        if perturbation is not None:
            h = perturbation(h, generator)
        first = h
        for w, c in zip(list(self.wavelets)[1:], list(self.convs)[1:]):
            h = c(w(h))
        return h.mean(dim=-1), first

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x)[0])


class DWCNNetworks(nn.Module):
    def __init__(self, in_channels: int, cfg: DWCNConfig):
        super().__init__()
        self.main = DWCNNet(in_channels, cfg)
        self.aux = DWCNNet(in_channels, cfg)
        self.perturbation = StylePerturbation(cfg.channels[0], cfg.noise_dim)


# --------------------------------------------------------------------------- losses
def symmetric_kl(p_logits: torch.Tensor, q_logits: torch.Tensor, temperature: float) -> torch.Tensor:
    """Mean over elements of KL(q||p) and KL(p||q) on temperature-softened logits, halved (upstream form)."""
    lp = F.log_softmax(p_logits / temperature, dim=-1)
    lq = F.log_softmax(q_logits / temperature, dim=-1)
    return 0.5 * (F.kl_div(lp, lq, reduction="none", log_target=True).mean()
                  + F.kl_div(lq, lp, reduction="none", log_target=True).mean())


def similarity_logits(features: torch.Tensor, temperature: float) -> torch.Tensor:
    """(B, d) -> (B, B-1) cosine similarities to the other samples / temperature."""
    f = F.normalize(features, dim=1)
    s = f @ f.T
    b = s.shape[0]
    keep = ~torch.eye(b, dtype=torch.bool, device=s.device)
    return s[keep].view(b, b - 1) / temperature


def instance_similarity_loss(fa: torch.Tensor, fb: torch.Tensor, temperature: float) -> torch.Tensor:
    """Symmetric KL ('batchmean') between the rows of the two similarity matrices, halved."""
    sa, sb = similarity_logits(fa, temperature), similarity_logits(fb, temperature)
    la, lb = F.log_softmax(sa, dim=1), F.log_softmax(sb, dim=1)
    return 0.5 * (F.kl_div(la, lb, reduction="batchmean", log_target=True)
                  + F.kl_div(lb, la, reduction="batchmean", log_target=True))


def gram(h: torch.Tensor) -> torch.Tensor:
    """(B, C, T) -> (B, C, C) Gram matrices / (C T)."""
    return torch.bmm(h, h.transpose(1, 2)) / (h.shape[1] * h.shape[2])


# --------------------------------------------------------------------------- method
def inference_params_for(n_channels: int, cfg: Optional[DWCNConfig] = None) -> int:
    """Main-network parameters for ``n_channels`` input sequences (4 gives the paper's 268,181)."""
    return count_params(DWCNNet(n_channels, cfg or DWCNConfig()))


@register("dwcn")
class DWCN(RDSequenceMethod):
    """DWCN adapted to four-device RD sequences; native five-class window scores."""

    config_cls = DWCNConfig

    def fit(self, data: FitData, seed: int) -> "DWCN":
        cfg = self.config
        t0 = time.perf_counter()
        gen = seed_everything(seed)
        rng = np.random.default_rng(seed)
        tw = training_windows(data)
        self.scaler = RDStandardizer().fit(data.frames.rd_maps[tw.all_positions()])
        get = self._inputs(data.frames)
        _, d, l, r = data.frames.rd_maps.shape
        nets = DWCNNetworks(d, cfg)
        nets.main.check_length(l * r)

        def main_loss(x, y, owner, n_windows):
            fa, _ = nets.aux.features(x, nets.perturbation, gen)
            fm, _ = nets.main.features(x)
            la = window_mean(nets.aux.head(fa), owner, n_windows)
            lm = window_mean(nets.main.head(fm), owner, n_windows)
            ce = 0.5 * (F.cross_entropy(la, y) + F.cross_entropy(lm, y))
            kl = symmetric_kl(lm, la, cfg.kl_temperature)
            isl = instance_similarity_loss(fm, fa, cfg.sim_temperature)
            return ce + cfg.kl_weight * kl + cfg.isl_weight * isl, ce

        def stage1_gram_gap(x):
            # cross-contrast: the perturbation enlarges the per-frame stage-1 Gram difference
            with torch.no_grad():
                h_main = nets.main.stage1(x)
                h_aux = nets.aux.stage1(x)
            return torch.norm(gram(h_main) - gram(nets.perturbation(h_aux, gen)))

        return self._train_adversarially(nets, tw, get, rng, t0, main_loss=main_loss, perturbation_gap=stage1_gram_gap,
                                         gap_weight=cfg.gram_weight, gap_name="gram_gap", generators={"perturbation": gen})

    def _logit_fn(self):
        return self.nets.main

    def n_inference_params(self) -> int:
        """Main-network count (fitted, or at the paper's four input channels before ``fit``)."""
        if self.nets is None:
            return inference_params_for(PAPER_INPUT[0], self.config)
        return count_params(self.nets.main)
