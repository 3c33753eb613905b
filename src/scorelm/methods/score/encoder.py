"""SCORE's shared peak encoder (paper "Shared encoder").

A standardised peak token ``x = [vec(Q); p]`` (``TokenLayout.token_width`` wide; Q is
``n_loops x seq_width`` stored loop-major, so ``Q[t, :]`` is coordinates
``t*seq_width ... (t+1)*seq_width - 1``; re/im interleaved per device) is encoded by

    temporal branch T:   Q --Linear(8, 32)--> x;  x + Mixer(LayerNorm(x));
                         [mean_t x ; x_L] --Linear(64, 64)--> (64,)
    descriptor branch F: p --Linear(54, 64)--GELU--Linear(64, 64)--> (64,)
    fusion G:            [T; F] --Linear(128, 128)--GELU--LayerNorm--> e (128,)

and frames are masked uniform means of their peaks' e (eq. 5). The Mixer is the
Mamba-style selective-SSM block: in_proj 32 -> 2*64 (content x, gate z; no bias),
causal depthwise Conv1d(width 4, bias) on x, SiLU, x_proj 64 -> dt_rank + 2*d_state
(no bias), dt_proj dt_rank -> 64 (bias), Delta = softplus, A = -exp(A_log) with
S4D-real init, D skip, y * SiLU(z), out_proj 64 -> 32 (no bias).

Parameter count at the MMWCAS layout (all Linear layers with bias unless stated, both
LayerNorms affine):

    input Linear 8->32            288     descriptor Linear 54->64   3,520
    block LayerNorm(32)            64     descriptor Linear 64->64   4,160
    in_proj 32->128 (no bias)   4,096     fusion Linear 128->128    16,512
    conv1d 64 x 4 + bias          320     fusion LayerNorm(128)        256
    x_proj 64->34 (no bias)     2,176
    dt_proj 2->64 + bias          192
    A_log 64 x 16               1,024
    D                              64
    out_proj 64->32 (no bias)   2,048
    pooling Linear 64->64       4,160
    temporal total             14,432     descriptor 7,680, fusion 16,768  -> 38,880

which is the paper's 38,880 exactly; the physical-only variant (descriptor branch +
Linear 64->128 + LayerNorm) has 7,680 + 8,320 + 256 = 16,256, also as reported.
The training-only reconstruction head is not part of the encoder.

Beyond the paper (its Discussion: "a matched alternative temporal encoder would be needed to
isolate the selective-SSM architecture itself"), two variants swap only the Mixer and keep
every other layer, the losses and the optimiser groups (the swapped mixer takes the SSM
group's learning rate and zero weight decay):

* ``non_selective``: the same block with selectivity removed. Delta, B and C are learned
  constants (Delta = softplus(b) per inner channel; B, C (d_state,) shared over channels as
  in the selective block) instead of projections of the input, so x_proj and dt_proj go:
  mixer 9,920 -> 9,920 - 2,176 - 192 + 64 + 32 = 7,648; encoder 36,608. The scan is then a
  linear time-invariant (S4D-real) filter per channel, followed by the same SiLU(z) gate.
* ``gru``: a gated recurrent mixer of matched size, GRU(32 -> h) + Linear(h -> 32, no bias),
  h = 39: 3 (39*32 + 39*39 + 2*39) + 39*32 = 8,541 + 1,248 = 9,789 (the selective mixer has
  9,920; h = 40 would give 10,160); encoder 38,749.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from ...radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE, TokenLayout
from .gated_scan import gated_selective_scan
from .row_linear import row_linear
from .scan import causal_conv_silu

PAPER_VARIANTS: tuple[str, ...] = ("full", "physical_only", "temporal_only", "no_legacy")   # Table "ablation"
MIXER_VARIANTS: tuple[str, ...] = ("non_selective", "gru")     # beyond the paper: alternative temporal mixers
VARIANTS: tuple[str, ...] = PAPER_VARIANTS + MIXER_VARIANTS

_DEFAULT_LAYOUT = TokenLayout.for_radar(DEFAULT_PROFILE, DEFAULT_GEOMETRY)


@dataclass(frozen=True)
class EncoderConfig:
    """Widths of the shared encoder; defaults follow the paper's "Shared encoder" paragraph."""

    variant: str = "full"        # one of VARIANTS: the paper's ablations, then the alternative mixers
    n_loops: int = _DEFAULT_LAYOUT.n_loops              # Q rows: 64 radar loops
    seq_width: int = _DEFAULT_LAYOUT.seq_width          # Q columns: re/im of 4 devices = 8
    descriptor_width: int = _DEFAULT_LAYOUT.descriptor_width   # p: 54 coordinates
    n_legacy: int = _DEFAULT_LAYOUT.n_legacy            # last 3 descriptor coordinates (legacy geometry)
    d_model: int = 32            # "projected from width eight to width 32"
    expand: int = 2              # "the block expands to width 64"
    d_state: int = 16            # "16 state coordinates per inner channel"
    d_conv: int = 4              # "causal depthwise convolution of width four"
    dt_rank: int = 2             # ceil(d_model / 16), Mamba's default rank for Delta
    temporal_dim: int = 64       # "projected to a 64-dimensional temporal embedding"
    descriptor_hidden: int = 64  # "54 -> 64 -> 64 MLP"
    descriptor_dim: int = 64
    embed_dim: int = 128         # "128 -> 128 projection", z_f in R^128
    dt_min: float = 1e-3         # Mamba's Delta initialisation range
    dt_max: float = 1e-1
    gru_hidden: int = 39         # the ``gru`` mixer's width, matched to the selective mixer's 9,920 parameters

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"EncoderConfig.variant must be one of {VARIANTS}; got {self.variant!r}")
        for name in ("n_loops", "seq_width", "descriptor_width", "d_model", "expand", "d_state", "d_conv",
                     "dt_rank", "temporal_dim", "descriptor_hidden", "descriptor_dim", "embed_dim", "gru_hidden"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"EncoderConfig.{name} must be >= 1; got {getattr(self, name)!r}")
        if not 0 <= self.n_legacy < self.descriptor_width:
            raise ValueError(f"EncoderConfig.n_legacy must be in [0, {self.descriptor_width}); got {self.n_legacy}")
        if not 0 < self.dt_min <= self.dt_max:
            raise ValueError(f"EncoderConfig: need 0 < dt_min <= dt_max; got {self.dt_min}, {self.dt_max}")

    @classmethod
    def from_layout(cls, layout: TokenLayout, variant: str = "full", **kw) -> "EncoderConfig":
        return cls(variant=variant, n_loops=layout.n_loops, seq_width=layout.seq_width,
                   descriptor_width=layout.descriptor_width, n_legacy=layout.n_legacy, **kw)

    # --- derived -----------------------------------------------------------------------
    @property
    def d_inner(self) -> int:
        return self.expand * self.d_model

    @property
    def temporal_width(self) -> int:
        return self.n_loops * self.seq_width

    @property
    def token_width(self) -> int:
        return self.temporal_width + self.descriptor_width

    @property
    def mixer(self) -> str:
        """The temporal block's mixer: "selective" (the paper's), "non_selective" or "gru"."""
        return self.variant if self.variant in MIXER_VARIANTS else "selective"

    @property
    def uses_temporal(self) -> bool:
        return self.variant != "physical_only"

    @property
    def uses_descriptor(self) -> bool:
        return self.variant != "temporal_only"

    @property
    def descriptor_inputs(self) -> int:
        return self.descriptor_width - (self.n_legacy if self.variant == "no_legacy" else 0)

    def input_index(self) -> torch.Tensor:
        """Token coordinates the variant reads (and reconstructs), ascending."""
        idx = []
        if self.uses_temporal:
            idx.extend(range(self.temporal_width))
        if self.uses_descriptor:
            idx.extend(range(self.temporal_width, self.temporal_width + self.descriptor_inputs))
        return torch.tensor(idx, dtype=torch.long)

    def to_dict(self) -> dict:
        return asdict(self)


def count_parameters(model: nn.Module) -> int:
    """Number of learned (trainable) scalar parameters of ``model``."""
    return int(sum(p.numel() for p in model.parameters() if p.requires_grad))


def content_and_gate(h: torch.Tensor, in_proj: nn.Linear, conv1d: nn.Conv1d, d_inner: int):
    """The SSM blocks' input stage: h (n, L, d_model) -> content x = SiLU(causal conv(W_x h)), gate z = W_z h.

    Both (n, L, d_inner). in_proj is applied through the row blocks of its weight, which gives
    contiguous x and z directly (same parameters and result as splitting one output).
    """
    w_in = in_proj.weight
    x = causal_conv_silu(row_linear(h, w_in[:d_inner]), conv1d.weight, conv1d.bias)
    return x, row_linear(h, w_in[d_inner:])


class SelectiveSSM(nn.Module):
    """Mamba-style mixer over one sequence of loops: (n, L, d_model) -> (n, L, d_model)."""

    def __init__(self, cfg: EncoderConfig):
        super().__init__()
        d_in, n = cfg.d_inner, cfg.d_state
        self.d_inner, self.d_state, self.dt_rank = d_in, n, cfg.dt_rank
        self.in_proj = nn.Linear(cfg.d_model, 2 * d_in, bias=False)
        self.conv1d = nn.Conv1d(d_in, d_in, kernel_size=cfg.d_conv, groups=d_in, padding=cfg.d_conv - 1, bias=True)
        self.x_proj = nn.Linear(d_in, cfg.dt_rank + 2 * n, bias=False)
        self.dt_proj = nn.Linear(cfg.dt_rank, d_in, bias=True)
        # S4D-real: A_{i,n} = -(n + 1) for every channel
        self.A_log = nn.Parameter(torch.log(torch.arange(1, n + 1, dtype=torch.float32)).repeat(d_in, 1))
        self.D = nn.Parameter(torch.ones(d_in))
        self.out_proj = nn.Linear(d_in, cfg.d_model, bias=False)
        # Mamba's Delta initialisation: weights U(+-rank^-1/2), softplus(bias) log-uniform in [dt_min, dt_max]
        with torch.no_grad():
            std = cfg.dt_rank ** -0.5
            self.dt_proj.weight.uniform_(-std, std)
        _init_dt_bias(self.dt_proj.bias, cfg)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        x, z = content_and_gate(h, self.in_proj, self.conv1d, self.d_inner)
        dt, B, C = torch.split(row_linear(x, self.x_proj.weight), [self.dt_rank, self.d_state, self.d_state], dim=-1)
        A = -torch.exp(self.A_log)
        # Delta = softplus(dt_proj(dt)), the scan and the y * SiLU(z) gate in one fused operation
        y = gated_selective_scan(x, dt.contiguous(), self.dt_proj.weight, self.dt_proj.bias, A,
                                 B.contiguous(), C.contiguous(), self.D, z)
        return row_linear(y, self.out_proj.weight)


def _init_dt_bias(bias: torch.Tensor, cfg: EncoderConfig) -> None:
    """Mamba's Delta initialisation: softplus(bias) log-uniform in [dt_min, dt_max] (in place)."""
    with torch.no_grad():
        dt = torch.exp(torch.rand(bias.shape[0]) * (math.log(cfg.dt_max) - math.log(cfg.dt_min)) + math.log(cfg.dt_min))
        dt = dt.clamp(min=1e-4)
        bias.copy_(dt + torch.log(-torch.expm1(-dt)))   # inverse softplus


class TimeInvariantSSM(nn.Module):
    """The selective block without selectivity: (n, L, d_model) -> (n, L, d_model).

    Identical to :class:`SelectiveSSM` except that Delta = softplus(dt_bias) (d_inner,), B and
    C (d_state,) are learned constants rather than projections of the content stream, so each
    inner channel is a linear time-invariant diagonal state-space filter (S4D-real rates).
    The scan runs through the same fused kernel (a zero-rank Delta projection).
    """

    def __init__(self, cfg: EncoderConfig):
        super().__init__()
        d_in, n = cfg.d_inner, cfg.d_state
        self.d_inner, self.d_state = d_in, n
        self.in_proj = nn.Linear(cfg.d_model, 2 * d_in, bias=False)
        self.conv1d = nn.Conv1d(d_in, d_in, kernel_size=cfg.d_conv, groups=d_in, padding=cfg.d_conv - 1, bias=True)
        self.dt_bias = nn.Parameter(torch.empty(d_in))
        self.B = nn.Parameter(torch.ones(n))
        self.C = nn.Parameter(torch.randn(n) * n ** -0.5)
        self.A_log = nn.Parameter(torch.log(torch.arange(1, n + 1, dtype=torch.float32)).repeat(d_in, 1))
        self.D = nn.Parameter(torch.ones(d_in))
        self.out_proj = nn.Linear(d_in, cfg.d_model, bias=False)
        self.register_buffer("_no_dt_weight", torch.zeros(d_in, 1), persistent=False)
        _init_dt_bias(self.dt_bias, cfg)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        x, z = content_and_gate(h, self.in_proj, self.conv1d, self.d_inner)
        n, length = x.shape[:2]
        B = self.B.expand(n, length, self.d_state).contiguous()
        C = self.C.expand(n, length, self.d_state).contiguous()
        no_dt = x.new_zeros(n, length, 1)
        y = gated_selective_scan(x, no_dt, self._no_dt_weight.to(x.dtype), self.dt_bias, -torch.exp(self.A_log),
                                 B, C, self.D, z)
        return row_linear(y, self.out_proj.weight)


class GRUMixer(nn.Module):
    """A gated recurrent mixer of matched size: GRU(d_model -> gru_hidden) then Linear(gru_hidden -> d_model).

    (n, L, d_model) -> (n, L, d_model); causal over loops (a forward-only recurrence).
    """

    def __init__(self, cfg: EncoderConfig):
        super().__init__()
        self.gru = nn.GRU(cfg.d_model, cfg.gru_hidden, batch_first=True)
        self.out_proj = nn.Linear(cfg.gru_hidden, cfg.d_model, bias=False)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        y, _ = self.gru(h)
        return row_linear(y, self.out_proj.weight)


MIXERS = {"selective": SelectiveSSM, "non_selective": TimeInvariantSSM, "gru": GRUMixer}


class TemporalBranch(nn.Module):
    """T_eta: Q (n, n_loops, seq_width) -> (n, temporal_dim)."""

    def __init__(self, cfg: EncoderConfig):
        super().__init__()
        self.inp = nn.Linear(cfg.seq_width, cfg.d_model)
        self.norm = nn.LayerNorm(cfg.d_model)
        self.mixer = MIXERS[cfg.mixer](cfg)
        self.pool = nn.Linear(2 * cfg.d_model, cfg.temporal_dim)

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        x = self.inp(q)
        x = x + self.mixer(self.norm(x))                      # pre-normalised residual block
        return self.pool(torch.cat([x.mean(dim=1), x[:, -1]], dim=-1))   # mean and final loop state


class DescriptorBranch(nn.Module):
    """F_eta: p (n, descriptor_inputs) -> (n, descriptor_dim)."""

    def __init__(self, cfg: EncoderConfig):
        super().__init__()
        self.fc1 = nn.Linear(cfg.descriptor_inputs, cfg.descriptor_hidden)
        self.fc2 = nn.Linear(cfg.descriptor_hidden, cfg.descriptor_dim)

    def forward(self, p: torch.Tensor) -> torch.Tensor:
        return self.fc2(F.gelu(self.fc1(p)))


class ScoreEncoder(nn.Module):
    """E_eta: standardised tokens (n, token_width) -> peak embeddings e (n, embed_dim)."""

    def __init__(self, cfg: EncoderConfig | None = None):
        super().__init__()
        self.cfg = cfg = cfg or EncoderConfig()
        self.temporal = TemporalBranch(cfg) if cfg.uses_temporal else None
        self.descriptor = DescriptorBranch(cfg) if cfg.uses_descriptor else None
        fused = (cfg.temporal_dim if cfg.uses_temporal else 0) + (cfg.descriptor_dim if cfg.uses_descriptor else 0)
        self.fuse = nn.Linear(fused, cfg.embed_dim)
        self.fuse_norm = nn.LayerNorm(cfg.embed_dim)
        self.register_buffer("input_index", cfg.input_index(), persistent=False)

    @property
    def embed_dim(self) -> int:
        return self.cfg.embed_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        cfg = self.cfg
        if x.dim() != 2 or x.shape[1] != cfg.token_width:
            raise ValueError(f"ScoreEncoder: tokens must be (n, {cfg.token_width}); got {tuple(x.shape)}")
        parts = []
        if self.temporal is not None:
            q = x[:, :cfg.temporal_width].reshape(-1, cfg.n_loops, cfg.seq_width)
            parts.append(self.temporal(q))
        if self.descriptor is not None:
            start = cfg.temporal_width
            parts.append(self.descriptor(x[:, start:start + cfg.descriptor_inputs]))
        h = parts[0] if len(parts) == 1 else torch.cat(parts, dim=-1)
        return self.fuse_norm(F.gelu(self.fuse(h)))

    def ssm_parameters(self) -> list[nn.Parameter]:
        """Parameters of the temporal block's mixer (selective: in_proj, conv1d, x_proj, dt_proj, A_log, D, out_proj;
        the alternative mixers' parameters take the same optimiser group)."""
        return [] if self.temporal is None else list(self.temporal.mixer.parameters())


def set_mean(e: torch.Tensor, owner: torch.Tensor, n_sets: int) -> torch.Tensor:
    """Masked uniform mean (eq. 5): e (n, d) rows belonging to set ``owner`` (n,) -> (n_sets, d).

    The denominator is max(1, count), so an empty set gives the zero vector.
    """
    count = torch.bincount(owner, minlength=n_sets).clamp(min=1).to(e.dtype)
    weights = torch.zeros(n_sets, e.shape[0], dtype=e.dtype, device=e.device)
    weights[owner, torch.arange(e.shape[0], device=e.device)] = 1.0 / count[owner]
    return weights @ e                              # a small dense product: fast and deterministic


def embed_frames(encoder: ScoreEncoder, tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """z_f: standardised tokens (F, P, W) and mask (F, P) bool -> (F, embed_dim); frames without peaks give 0."""
    n_frames = tokens.shape[0]
    frame_of, peak_of = torch.nonzero(mask, as_tuple=True)
    if frame_of.numel() == 0:
        return tokens.new_zeros(n_frames, encoder.embed_dim)
    e = encoder(tokens[frame_of, peak_of])
    return set_mean(e, frame_of, n_frames)
