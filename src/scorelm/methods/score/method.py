"""SCORE as a registered diagnosis method (``registry.create("score")``).

fit(data, seed):
  1. Standardiser on the valid tokens of ALL source frames, quality-excluded frames
     included (paper, branch-removal paragraph: "Source-frame selection and normalization
     match original SCORE pretraining, including frames excluded later by the readout
     quality mask").
  2. Source-only self-supervised pretraining on those same frames (pretrain.py).
  3. Frame embeddings z_f of the source frames; window means of ``data.windows``;
     directional centres from ``data.window_labels`` (readout.py). The labelled windows
     are the only place labels enter.

scores(frames, windows) -> (n_windows, 4) cosine similarities r_{w,c}, columns in
``classes = (1, 2, 3, 4)`` (vibration, misalignment, blockage, degradation); there is no
Healthy column, at any window length.

Fitted parts for the language stage: ``standardiser``, ``encoder``, ``readout``, and
``embed(frames)`` / ``window_scores(frame_z, windows)``.
"""
from __future__ import annotations

import hashlib
import json
import os
from collections import OrderedDict
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np
import torch

from ...errors import DataError
from ...frameset import FrameSet
from ...profiles import check_profile
from ...radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE, TokenLayout
from ..base import ENCODER_CACHE_ENV, FitData, Method
from ..registry import register
from ..resume import Resumed
from .encoder import VARIANTS, EncoderConfig, ScoreEncoder, count_parameters, embed_frames
from .pretrain import PretrainConfig, ProgressFn, Standardiser, pretrain
from .readout import FAULT_CLASSES, DirectionalReadout, window_means

_PRETRAIN_FIELDS = set(PretrainConfig.__dataclass_fields__)


@dataclass(frozen=True)
class ScoreConfig:
    """Everything that defines one SCORE fit."""

    variant: str = "full"                 # encoder.VARIANTS: Table "ablation" (full, physical_only, temporal_only, no_legacy), then the mixer swaps
    pretrain: PretrainConfig = field(default_factory=PretrainConfig)
    std_floor: float = 1e-6               # standardiser: coordinates with smaller std are only centred
    embed_batch_frames: int = 256         # frames per no-grad embedding batch (memory only; no effect on results)

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"ScoreConfig.variant must be one of {VARIANTS}; got {self.variant!r}")
        if self.std_floor < 0 or self.embed_batch_frames < 1:
            raise ValueError("ScoreConfig: std_floor must be >= 0 and embed_batch_frames >= 1")

    @classmethod
    def for_profile(cls, name: str, **overrides: Any) -> "ScoreConfig":
        check_profile(name)
        pre_kw = {k: v for k, v in overrides.items() if k in _PRETRAIN_FIELDS}
        own = {k: v for k, v in overrides.items() if k not in _PRETRAIN_FIELDS}
        unknown = set(own) - set(cls.__dataclass_fields__) - {"layout"}
        if unknown:
            raise ValueError(f"ScoreConfig: unknown options {sorted(unknown)}")
        own.pop("layout", None)
        return cls(pretrain=PretrainConfig.for_profile(name, **pre_kw), **own)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["pretrain"] = self.pretrain.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "ScoreConfig":
        d = dict(d)
        return cls(pretrain=PretrainConfig(**d.pop("pretrain")), **d)


def layout_of(frames: FrameSet, override: Any) -> TokenLayout:
    """Token layout of ``frames``: an explicit override, the store's meta, or the MMWCAS default."""
    if isinstance(override, TokenLayout):
        return override
    if isinstance(override, dict):
        return TokenLayout(**override)
    meta = frames.meta.get("layout") if isinstance(frames.meta, dict) else None
    if isinstance(meta, dict):
        try:
            return TokenLayout(**{k: v for k, v in meta.items() if k in TokenLayout.__dataclass_fields__})
        except TypeError:
            pass
    return TokenLayout.for_radar(DEFAULT_PROFILE, DEFAULT_GEOMETRY, max_peaks=frames.tokens.shape[1])


# --------------------------------------------------------------------------- pretraining cache
# Pretraining sees no labels, so every label budget of one (fold, seed) shares the same encoder
# (paper, "Label-efficiency experiments change only the selected source windows used to fit those
# centers"). When SCORELM_ENCODER_CACHE names a folder, a fit stores its standardiser and encoder
# there under a key of (source tokens, seed, configuration) and later fits with the same key reuse
# them instead of pretraining again (the variable's name: ``ENCODER_CACHE_ENV`` of methods/base.py).


def _cache_key(method: "ScoreMethod", frames: FrameSet) -> str:
    """Key of one pretraining: sha256 of the source tokens and mask, the seed and the configuration."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(frames.tokens).tobytes())
    h.update(np.ascontiguousarray(frames.mask).tobytes())
    h.update(json.dumps({"seed": method.seed, "config": method.config.to_dict()}, sort_keys=True, default=str).encode())
    return h.hexdigest()[:24]


@dataclass(frozen=True)
class EncoderCache:
    """One fit's place in the encoder cache: the folder (``ENCODER_CACHE_ENV``) and the fit's key.

    The key hashes the fold's source tokens (tens of MB at the paper profile), so a fit builds
    this once (:meth:`for_fit`) and passes it on. ``root`` None: no cache folder is set, and
    nothing is loaded, stored or resumed here.
    """

    root: Optional[Path]
    key: str

    @classmethod
    def for_fit(cls, method: "ScoreMethod", frames: FrameSet) -> "EncoderCache":
        root = os.environ.get(ENCODER_CACHE_ENV)
        return cls(Path(root) if root else None, _cache_key(method, frames))

    @property
    def weights_path(self) -> Optional[Path]:
        return None if self.root is None else self.root / f"{self.key}.safetensors"

    @property
    def resume_path(self) -> Optional[Path]:
        """Where an interrupted pretraining of this key keeps its state when the caller names no other place."""
        return None if self.root is None else self.root / f"{self.key}.resume.pt"

    def load(self, enc_cfg: EncoderConfig) -> Optional[tuple[ScoreEncoder, Standardiser, Optional[str]]]:
        """The stored (encoder in eval mode, standardiser, device that pretrained it) of this key, or None.
        The device is None for an encoder stored before the cache recorded it."""
        path = self.weights_path
        if path is None or not path.is_file():
            return None
        from safetensors import SafetensorError, safe_open
        from safetensors.numpy import load_file

        from ...errors import DataError

        damaged = "a damaged encoder-cache entry (the cache writes atomically); delete it and the fold is pretrained again"
        try:
            t = load_file(str(path))
            with safe_open(str(path), framework="np") as f:
                fitted_on = (f.metadata() or {}).get("fit_device")
        except (OSError, SafetensorError) as exc:
            raise DataError(path, f"{damaged} ({type(exc).__name__}: {exc})") from None
        enc = ScoreEncoder(enc_cfg)
        try:
            enc.load_state_dict({k[len("encoder."):]: torch.from_numpy(v) for k, v in t.items()
                                 if k.startswith("encoder.")})
            standardiser = Standardiser(t["standardiser.mean"], t["standardiser.scale"])
        except (RuntimeError, KeyError) as exc:
            raise DataError(path, f"{damaged} ({type(exc).__name__}: {exc})") from None
        enc.eval()
        return enc, standardiser, fitted_on

    def store(self, encoder: ScoreEncoder, standardiser: Standardiser, fitted_on: str) -> bool:
        """Store a fitted standardiser and encoder, and the device that pretrained it, under this key
        (atomic); False when no folder is set."""
        if self.root is None:
            return False
        from safetensors.numpy import save_file

        from ...atomic import atomic_path

        self.root.mkdir(parents=True, exist_ok=True)
        tensors = {f"encoder.{k}": v.detach().cpu().numpy().copy() for k, v in encoder.state_dict().items()}
        tensors["standardiser.mean"] = np.ascontiguousarray(standardiser.mean)
        tensors["standardiser.scale"] = np.ascontiguousarray(standardiser.scale)
        with atomic_path(self.weights_path, ".part") as tmp:
            save_file(tensors, str(tmp), metadata={"fit_device": fitted_on})
        return True


# --------------------------------------------------------------------------- embedding memo
# Label-budget jobs of one (fold, seed) load the same cached encoder and embed the same source
# frames and the same target windows again and again (26 jobs per fold; about 90 % of a job's
# time). Encoders whose weights are identified by their cache key memoise their no-grad
# embeddings here, keyed by (cache key, digest of the exact standardised inputs and mask): a hit
# returns what the same computation on the same inputs returned, so records stay bit-identical.
# Bounded by EMBED_MEMO_BYTES (least recently used out first); in-process only.
EMBED_MEMO_BYTES = 256 * 2 ** 20
_EMBED_MEMO: "OrderedDict[tuple[str, str], np.ndarray]" = OrderedDict()


def _inputs_digest(x: np.ndarray, mask: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in (x, np.asarray(mask, bool)):
        h.update(str((a.dtype, a.shape)).encode())
        h.update(np.ascontiguousarray(a).data)
    return h.hexdigest()


def _memo_put(key: tuple[str, str], z: np.ndarray) -> None:
    _EMBED_MEMO[key] = z
    _EMBED_MEMO.move_to_end(key)
    while sum(v.nbytes for v in _EMBED_MEMO.values()) > EMBED_MEMO_BYTES and len(_EMBED_MEMO) > 1:
        _EMBED_MEMO.popitem(last=False)


VARIANT_NOTES = {
    "physical_only": "the paper's ablation: descriptor branch only, no IQ/SSM path",
    "temporal_only": "the paper's ablation: IQ/SSM branch only, no descriptor MLP",
    "no_legacy": "the paper's ablation: the three legacy-geometry descriptor coordinates removed",
    "non_selective": "beyond the paper: the selective scan with Delta, B and C as learned constants (a "
                     "time-invariant SSM), every other layer unchanged",
    "gru": "beyond the paper: the selective-SSM mixer replaced by a GRU of matched size, every other layer unchanged",
}


@register("score")
class ScoreMethod(Method):
    """SCORE: shared peak encoder + source-only SSL + directional readout."""

    classes = FAULT_CLASSES
    trains_on_fit_device = True
    scores_source_windows = True          # selective prediction and the language interface read them
    variants = tuple(v for v in VARIANTS if v != "full")   # the paper's ablations, then the mixer swaps

    @classmethod
    def variant_note(cls, variant: str) -> str | None:
        return VARIANT_NOTES.get(variant)

    @classmethod
    def recipe_fields(cls) -> dict[str, object]:
        """The pretraining recipe (``PretrainConfig``: epochs, learning rates, corruption, loss weights) and
        the standardiser's floor, at the paper's values."""
        paper = PretrainConfig.for_profile("paper")
        return {**{f: getattr(paper, f) for f in PretrainConfig.__dataclass_fields__},
                "std_floor": ScoreConfig.__dataclass_fields__["std_floor"].default}

    def __init__(self, profile: str = "quick", **overrides: Any):
        super().__init__(profile, **overrides)
        self.config = ScoreConfig.for_profile(profile, **overrides)
        self._layout_override = overrides.get("layout")
        self.encoder: Optional[ScoreEncoder] = None
        self.standardiser: Optional[Standardiser] = None
        self.readout: Optional[DirectionalReadout] = None
        self.history: list[dict] = []
        self.seed: Optional[int] = None
        self.progress: Optional[ProgressFn] = None
        self.encoder_from_cache = False   # True when the last fit loaded its pretrained encoder from the cache
        self._weights_key: Optional[str] = None   # encoder-cache key of the fitted weights (embedding memo)
        self._weights_of: tuple[int, int] = (0, 0)  # ids of the encoder and standardiser that key names

    # --- fitting -----------------------------------------------------------------------
    def encoder_config(self, frames: FrameSet) -> EncoderConfig:
        layout = self.token_layout(frames)
        cfg = EncoderConfig.from_layout(layout, variant=self.config.variant)
        if frames.tokens.shape[2] != cfg.token_width:
            raise DataError("frames.tokens", f"token width must be {cfg.token_width} for layout {layout}; "
                                             f"got {frames.tokens.shape[2]}")
        return cfg

    def _pretrain_progress(self) -> Optional[ProgressFn]:
        """The per-epoch callback of pretraining: ``progress`` (with the loss terms) and ``epoch_progress``."""
        stats_cb, epoch_cb = self.progress, self.epoch_progress
        if stats_cb is None and epoch_cb is None:
            return None

        def both(epoch: int, n_epochs: int, stats: dict) -> None:
            if stats_cb is not None:
                stats_cb(epoch, n_epochs, stats)
            if epoch_cb is not None:
                epoch_cb(epoch, n_epochs)
        return both

    def fit(self, data: FitData, seed: int) -> "ScoreMethod":
        frames = data.frames
        enc_cfg = self.encoder_config(frames)
        self.seed = int(seed)
        self._weights_key = None
        cache = EncoderCache.for_fit(self, frames)
        cached = cache.load(enc_cfg)
        self.encoder_from_cache = cached is not None
        self.resumed = Resumed()
        if cached is None:
            self.standardiser = Standardiser.fit(frames.tokens, frames.mask, self.config.std_floor)
            x = self.standardiser.transform(frames.tokens)
            # One resume mechanism for every method: the caller's place (the sweep's), else the cache's,
            # so studies that share the cache (sessions, severity, label jobs) resume too.
            resume = self.resume if self.resume is not None else cache.resume_path
            self.encoder, info = pretrain(x, frames.mask, enc_cfg, self.config.pretrain, seed, self._pretrain_progress(),
                                          resume=resume)
            self.history = info["history"]
            self.resumed = info["resumed"]
            self.fitted_on = info["device"]
            if cache.store(self.encoder, self.standardiser, self.fitted_on):
                self._weights_key = cache.key
        else:
            self.encoder, self.standardiser, self.fitted_on = cached
            self.history = []
            self._weights_key = cache.key
            x = self.standardiser.transform(frames.tokens)
        self._weights_of = (id(self.encoder), id(self.standardiser))
        z = self._embed_standardised(x, frames.mask)
        self.readout = DirectionalReadout.fit(window_means(z, data.windows), np.asarray(data.window_labels),
                                              classes=self.classes)
        return self

    def shared_fit_cached(self, data: FitData, seed: int) -> bool:
        """Whether the encoder cache holds the pretraining of ``data``'s source frames at ``seed`` under this
        configuration (the key :meth:`fit` would look up); False when no cache folder is set."""
        self.seed = int(seed)
        path = EncoderCache.for_fit(self, data.frames).weights_path
        return path is not None and path.is_file()

    def _check_fitted(self) -> None:
        if self.encoder is None or self.standardiser is None or self.readout is None:
            raise RuntimeError("ScoreMethod: call fit() (or load_bundle) before scoring")

    # --- inference ---------------------------------------------------------------------
    def _embed_standardised(self, x: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """(F, 128) no-grad embeddings of standardised tokens x (F, P, W) with mask (F, P); memoised
        (exact inputs) when the weights carry an encoder-cache key."""
        key = None
        if self._weights_key is not None and self._weights_of == (id(self.encoder), id(self.standardiser)):
            key = (self._weights_key, _inputs_digest(x, mask))   # weights still those the key names
        if key is not None and key in _EMBED_MEMO:
            _EMBED_MEMO.move_to_end(key)
            return _EMBED_MEMO[key].copy()
        out = self._embed_uncached(x, mask)
        if key is not None:
            _memo_put(key, out.copy())
        return out

    def _embed_uncached(self, x: np.ndarray, mask: np.ndarray) -> np.ndarray:
        out = np.zeros((x.shape[0], self.encoder.embed_dim), np.float32)
        step = self.config.embed_batch_frames
        self.encoder.eval()
        with torch.no_grad():
            for s in range(0, x.shape[0], step):
                out[s:s + step] = embed_frames(self.encoder, torch.from_numpy(np.ascontiguousarray(x[s:s + step])),
                                               torch.from_numpy(np.asarray(mask[s:s + step], bool))).numpy()
        return out

    def embed(self, frames: FrameSet) -> np.ndarray:
        """z_f: (F, 128) frame embeddings (no grad, batched)."""
        self._check_fitted()
        if frames.tokens.shape[2] != self.standardiser.width:
            raise DataError("frames.tokens", f"token width must be {self.standardiser.width}; got {frames.tokens.shape[2]}")
        return self._embed_standardised(self.standardiser.transform(frames.tokens), frames.mask)

    def embed_shifted(self, frames: FrameSet, shift: np.ndarray) -> np.ndarray:
        """z_f: (F, 128) embeddings of ``frames`` with every valid peak's standardised token moved by
        ``shift`` (W,), in standardised units. The frames' pooled inputs (:meth:`pooled_inputs`) move by
        exactly ``shift`` (a frame without valid peaks does not move); a probe of how the encoder maps a
        displacement of its inputs (``protocol.scaling``)."""
        self._check_fitted()
        x = self.standardiser.transform(frames.tokens)
        shift = np.asarray(shift, np.float32)
        if shift.shape != (x.shape[2],) or not np.all(np.isfinite(shift)):
            raise DataError("shift", f"need a finite ({x.shape[2]},) shift in standardised token units; "
                                     f"got shape {shift.shape}")
        mask = np.asarray(frames.mask, bool)
        return self._embed_standardised((x + mask[..., None] * shift).astype(np.float32), mask)

    def window_scores(self, frame_z: np.ndarray, windows: list[np.ndarray]) -> np.ndarray:
        """r_w: frame embeddings (F, 128) and windows (positions) -> (n_windows, 4)."""
        self._check_fitted()
        return self.readout.scores(window_means(frame_z, windows))

    def scores(self, frames: FrameSet, windows: list[np.ndarray]) -> np.ndarray:
        self._check_fitted()
        if len(windows) == 0:
            return np.zeros((0, len(self.classes)))
        used = np.unique(np.concatenate([np.asarray(w, np.int64) for w in windows]))
        if used.size and (used[0] < 0 or used[-1] >= len(frames)):
            raise DataError("windows", f"positions must lie in [0, {len(frames)}); got {used[0]}..{used[-1]}")
        if frames.tokens.shape[2] != self.standardiser.width:
            raise DataError("frames.tokens", f"token width must be {self.standardiser.width}; got {frames.tokens.shape[2]}")
        z = np.zeros((len(frames), self.encoder.embed_dim), np.float32)
        z[used] = self._embed_standardised(self.standardiser.transform(frames.tokens[used]), frames.mask[used])
        return self.window_scores(z, windows)

    def window_embeddings(self, frames: FrameSet, windows: list[np.ndarray]) -> dict[str, list]:
        """Window representations for the t-SNE figure (paper, "Representation visualization").

        before: (n, W) standardised input tokens, masked mean over valid peaks, then over the window's frames;
        after:  (n, 128) z_w, the mean of the window's frame embeddings z_f.
        """
        self._check_fitted()
        pooled = self.pooled_inputs(frames)
        z = self.embed(frames)
        return {"before": window_means(pooled, windows).tolist(), "after": window_means(z, windows).tolist()}

    def pooled_inputs(self, frames: FrameSet) -> np.ndarray:
        """(F, W) the frames before encoding: standardised tokens, masked mean over valid peaks."""
        self._check_fitted()
        return self.standardiser.pooled(frames.tokens, frames.mask)

    def token_layout(self, frames: FrameSet) -> TokenLayout:
        """The token layout of ``frames`` as this method reads it (an explicit ``layout`` override, the
        store's meta, or the MMWCAS default)."""
        return layout_of(frames, self._layout_override)

    def input_coordinates(self) -> np.ndarray:
        """(k,) ascending token coordinates the fitted encoder reads: all W for the full encoder, the 54
        descriptor coordinates for physical-only, the 512 loop coordinates for temporal-only, all but the
        three legacy-geometry coordinates for no-legacy."""
        self._check_fitted()
        return self.encoder.cfg.input_index().numpy()

    def pooled_variant_inputs(self, frames: FrameSet) -> np.ndarray:
        """(F, k) :meth:`pooled_inputs` restricted to :meth:`input_coordinates`: the frames before encoding
        as the variant's encoder sees them (standardisation is per coordinate, so this is the pooled
        standardised tokens of those coordinates alone)."""
        return self.pooled_inputs(frames)[:, self.input_coordinates()]

    # --- bookkeeping -------------------------------------------------------------------
    def n_inference_params(self) -> int:
        """Encoder parameters + readout coefficients (38,880 + 640 = 39,520 for the full model).

        Before fitting, the count is that of the encoder the configured layout would build.
        """
        if self.encoder is None or self.readout is None:
            layout = self._layout_override
            if isinstance(layout, dict):
                layout = TokenLayout(**layout)
            cfg = EncoderConfig.from_layout(layout or TokenLayout.for_radar(DEFAULT_PROFILE, DEFAULT_GEOMETRY),
                                            variant=self.config.variant)
            return count_parameters(ScoreEncoder(cfg)) + (1 + len(self.classes)) * cfg.embed_dim
        return count_parameters(self.encoder) + self.readout.n_coefficients

    def config_dict(self) -> dict:
        return {"name": self.name, "profile": self.profile, **self.config.to_dict()}
