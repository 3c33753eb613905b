"""Joint projector + LoRA training with answer-token cross-entropy, checkpoints, and training checks.

Paper Sec. "Optimization and decoding": the projector and rank-8 LoRA adapters (alpha 32, dropout
0.1, on attention and MLP projections) train jointly; the language base and SCORE stay frozen.
Two epochs, batch one, gradient accumulation four (120 updates for 240 pairs), AdamW 5e-5,
weight decay 0.01, cosine schedule, clipping at one, seed zero, final checkpoint. Input/loss
checks, finite gradient and update checks, frozen-base checks and a checkpoint reload check
accompany every run; their outcomes are returned in ``LanguageInterface.checks``.

A checkpoint is a folder: ``projector.safetensors``, the peft adapter (``adapter_model.safetensors``
+ ``adapter_config.json``) and ``interface.json`` (configs, file hashes, training summary).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import resource
import shutil
import tempfile
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch

from scorelm.atomic import read_json
from scorelm.errors import DataError, ScoreLMError
from scorelm.language.backbone import Backbone
from scorelm.language.projector import ProjectorConfig, ScoreProjector, parameter_count
from scorelm.language.prompts import encode_answer, encode_prompt, splice
from scorelm.language.qa_data import TrainPair
from scorelm.profiles import check_profile

LORA_TARGETS = ("q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj",
                # fused equivalents (Phi-style) are used where a backbone has them instead
                "qkv_proj", "gate_up_proj")


class TrainingCheckFailed(ScoreLMError, RuntimeError):
    """A training-time invariant (finite loss/gradients/updates, frozen base, reload) was violated."""


@dataclass(frozen=True)
class LMTrainConfig:
    epochs: int = 2                    # two epochs per fold (Sec. "Optimization and decoding")
    batch_size: int = 1                # batch size one
    grad_accum: int = 4                # four microbatch losses averaged per update -> 120 updates
    lr: float = 5e-5                   # AdamW learning rate 5e-5
    weight_decay: float = 0.01         # AdamW weight decay 0.01
    clip_norm: float = 1.0             # gradient clipping at one
    seed: int = 0                      # seed zero, final-only checkpoint
    lora_rank: int = 8                 # rank-eight LoRA (Sec. "Interface and trainable modules")
    lora_alpha: int = 32               # scaling parameter 32
    lora_dropout: float = 0.1          # dropout 0.1
    target_modules: tuple[str, ...] = LORA_TARGETS  # attention and MLP projections
    max_updates: int | None = None     # None: epochs * pairs / (batch * accum); profiles may cap it
    check_frozen: bool = True          # hash base weights before and after training
    train_adapters: bool = True        # False: the projector alone is trained (beyond the paper, the
                                       # "separately trained projector-only comparison" of its Discussion);
                                       # the adapter stays at its initialisation, LoRA B = 0, an exact no-op

    def __post_init__(self):
        for name in ("epochs", "batch_size", "grad_accum", "lora_rank", "lora_alpha"):
            if int(getattr(self, name)) <= 0:
                raise ValueError(f"LMTrainConfig.{name} must be positive; got {getattr(self, name)}")
        if self.batch_size != 1:
            raise ValueError("LMTrainConfig.batch_size: only batch size one (the paper's) is implemented; "
                             f"got {self.batch_size}")
        if not (self.lr > 0 and self.weight_decay >= 0 and self.clip_norm > 0 and 0 <= self.lora_dropout < 1):
            raise ValueError(f"LMTrainConfig: invalid optimiser settings {self}")
        if self.max_updates is not None and self.max_updates <= 0:
            raise ValueError(f"LMTrainConfig.max_updates must be positive or None; got {self.max_updates}")

    @classmethod
    def for_profile(cls, name: str) -> "LMTrainConfig":
        check_profile(name)
        if name == "paper":
            return cls()
        if name == "quick":
            # 30 updates at 3e-4: on SmolLM2 (CPU) this already reproduces the template structure
            # (answer loss ~4.0 -> ~0.6 per token); a few minutes per fold instead of the paper's 120 updates
            return cls(epochs=1, lr=3e-4, max_updates=30)
        # ci: a handful of updates on the tiny model, larger rate so the loss visibly moves
        return cls(epochs=1, lr=3e-3, max_updates=4)

    def n_updates(self, n_pairs: int) -> int:
        n = math.ceil(n_pairs * self.epochs / (self.batch_size * self.grad_accum))
        return min(n, self.max_updates) if self.max_updates else n

    def to_dict(self) -> dict:
        d = asdict(self)
        d["target_modules"] = list(self.target_modules)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "LMTrainConfig":
        d = dict(d)
        d["target_modules"] = tuple(d["target_modules"])
        return cls(**d)


@dataclass
class LanguageInterface:
    """A trained projector plus the name of its LoRA adapter inside ``backbone.peft``."""

    backbone: Backbone
    projector: ScoreProjector
    adapter: str
    train_config: LMTrainConfig
    history: list[dict] = field(default_factory=list)
    checks: dict = field(default_factory=dict)
    identity: dict = field(default_factory=dict)

    @property
    def proj_config(self) -> ProjectorConfig:
        return self.projector.config

    def activate(self) -> None:
        self.backbone.peft.set_adapter(self.adapter)
        self.backbone.peft.eval()
        self.projector.eval()

    def release(self) -> None:
        """Remove this interface's adapter from the backbone (the base weights are untouched)."""
        release_adapter(self.backbone, self.adapter)

    def __enter__(self) -> "LanguageInterface":
        return self

    def __exit__(self, *exc) -> None:
        """``with`` an interface: its adapter is released however the block ends."""
        self.release()


# ---------------------------------------------------------------------------------------------
# Adapters on a shared frozen backbone
# ---------------------------------------------------------------------------------------------
def _targets(model: torch.nn.Module, wanted: Sequence[str]) -> list[str]:
    present = {n.rsplit(".", 1)[-1] for n, m in model.named_modules() if isinstance(m, torch.nn.Linear)}
    found = [t for t in wanted if t in present]
    if not found:
        raise DataError("LMTrainConfig.target_modules", f"none of {list(wanted)} are linear modules of the backbone; "
                                                        f"its linear names are {sorted(present)}")
    return found


def lora_config(model: torch.nn.Module, cfg: LMTrainConfig):
    from peft import LoraConfig

    return LoraConfig(r=cfg.lora_rank, lora_alpha=cfg.lora_alpha, lora_dropout=cfg.lora_dropout,
                      target_modules=_targets(model, cfg.target_modules), bias="none", task_type="CAUSAL_LM")


def attach_adapter(backbone: Backbone, name: str, cfg: LMTrainConfig) -> None:
    """Add a fresh LoRA adapter ``name`` (initialised from the global torch RNG) and make it active."""
    from peft import get_peft_model

    if backbone.peft is None:
        backbone.peft = get_peft_model(backbone.model, lora_config(backbone.model, cfg), adapter_name=name)
    else:
        if name in backbone.peft.peft_config:
            raise DataError("adapter", f"an adapter named {name!r} is already attached")
        backbone.peft.add_adapter(name, lora_config(backbone.base_model(), cfg))
    backbone.peft.set_adapter(name)


def release_adapter(backbone: Backbone, name: str) -> None:
    if backbone.peft is None or name not in backbone.peft.peft_config:
        return
    if len(backbone.peft.peft_config) == 1:
        backbone.model = backbone.peft.unload()
        backbone.peft = None
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # peft notes the active adapter switch
            backbone.peft.delete_adapter(name)
        remaining = list(backbone.peft.peft_config)
        backbone.peft.set_adapter(remaining[0])


def load_adapter(backbone: Backbone, folder: Path, name: str) -> None:
    from peft import PeftModel

    if backbone.peft is None:
        backbone.peft = PeftModel.from_pretrained(backbone.model, str(folder), adapter_name=name)
    else:
        backbone.peft.load_adapter(str(folder), adapter_name=name)
    backbone.peft.set_adapter(name)
    backbone.peft.eval()


def base_fingerprint(backbone: Backbone) -> dict[str, str]:
    """sha256 of every non-adapter parameter (name -> hex digest)."""
    out = {}
    for n, p in backbone.base_model().named_parameters():
        if "lora_" in n:
            continue
        t = p.detach().to("cpu").contiguous()
        n = n.replace(".base_layer", "")  # same key with or without LoRA wrappers
        out[n] = hashlib.sha256(t.view(torch.uint8).numpy().tobytes() if t.dtype == torch.bfloat16
                                else t.numpy().tobytes()).hexdigest()
    return out


def adapter_parameters(backbone: Backbone, name: str) -> dict[str, torch.nn.Parameter]:
    """The LoRA parameters of adapter ``name`` (name -> parameter)."""
    return {n: p for n, p in backbone.peft.named_parameters() if "lora_" in n and f".{name}." in n}


def trainable_parameters(interface_or_backbone, projector: ScoreProjector | None = None) -> list[torch.nn.Parameter]:
    bb = interface_or_backbone
    params = [p for n, p in bb.peft.named_parameters() if p.requires_grad] if bb.peft is not None else []
    bad = [n for n, p in bb.peft.named_parameters() if p.requires_grad and "lora_" not in n] if bb.peft else []
    if bad:
        raise TrainingCheckFailed(f"base parameters are trainable: {bad[:5]}")
    return params + (list(projector.parameters()) if projector is not None else [])


# ---------------------------------------------------------------------------------------------
# Loss
# ---------------------------------------------------------------------------------------------
def pair_inputs(backbone: Backbone, projector: ScoreProjector, pair: TrainPair, scores: torch.Tensor | None = None):
    tok = backbone.tokenizer
    kw = backbone.spec.template_kwargs()
    prompt = encode_prompt(tok, pair.question, kw)
    answer = encode_answer(tok, pair.question, pair.target, kw)
    r = scores if scores is not None else torch.as_tensor(pair.window.scores, dtype=torch.float32).view(1, -1)
    soft = projector(r.to(backbone.device))[0]
    pad = tok.pad_token_id if tok.pad_token_id is not None else 0
    return splice(backbone.embed, prompt, soft, answer, pad_id=int(pad))


def answer_loss(backbone: Backbone, projector: ScoreProjector, pair: TrainPair) -> torch.Tensor:
    """Mean cross-entropy over the answer tokens of one pair (prompt and soft positions masked)."""
    sp = pair_inputs(backbone, projector, pair)
    n_ans = int((sp.labels != -100).sum())
    if n_ans == 0:
        raise TrainingCheckFailed("a training pair has no supervised answer tokens")
    out = backbone.lm()(inputs_embeds=sp.embeds, labels=sp.labels, use_cache=False)
    return out.loss


def peak_memory_mb() -> dict:
    """Peak resident memory of this process (resource.getrusage, MiB) and peak CUDA memory if any."""
    d = {"peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}
    if torch.cuda.is_available():
        d["peak_cuda_mib"] = torch.cuda.max_memory_allocated() / 2**20
    return d


def _finite(tensors) -> bool:
    return all(bool(torch.isfinite(t).all()) for t in tensors if t is not None)


def train_interface(backbone: Backbone, pairs: Sequence[TrainPair], proj_config: ProjectorConfig,
                    config: LMTrainConfig, adapter_name: str = "fold",
                    progress: Callable[[int, int, float], None] | None = None,
                    checkpoint_dir: str | Path | None = None) -> LanguageInterface:
    """Train projector + LoRA jointly; return the interface (adapter active) with history and checks.

    With ``checkpoint_dir`` the final checkpoint is written there and its reload is verified.
    """
    from transformers import get_cosine_schedule_with_warmup

    if not pairs:
        raise DataError("pairs", "no training pairs")
    if proj_config.d_model != backbone.d_model:
        raise DataError("ProjectorConfig.d_model", f"expected the backbone width {backbone.d_model}; "
                                                   f"got {proj_config.d_model}")
    torch.manual_seed(config.seed)
    projector = ScoreProjector(proj_config).to(backbone.device)
    attach_adapter(backbone, adapter_name, config)
    checks: dict = {}
    if config.check_frozen:
        fp_before = base_fingerprint(backbone)
    score_fp = hashlib.sha256(np.stack([p.window.scores for p in pairs]).tobytes()).hexdigest()
    if not config.train_adapters:
        for p in adapter_parameters(backbone, adapter_name).values():
            p.requires_grad_(False)
    params = trainable_parameters(backbone, projector)
    opt = torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay)
    n_updates = config.n_updates(len(pairs))
    sched = get_cosine_schedule_with_warmup(opt, 0, n_updates)
    rng = np.random.default_rng(config.seed)
    order: list[int] = []
    while len(order) < n_updates * config.grad_accum:
        order.extend(rng.permutation(len(pairs)).tolist())
    order = order[: n_updates * config.grad_accum]

    backbone.peft.train()
    projector.train()
    history: list[dict] = []
    t0 = time.perf_counter()
    for u in range(n_updates):
        opt.zero_grad(set_to_none=True)
        total = 0.0
        for m in range(config.grad_accum):
            loss = answer_loss(backbone, projector, pairs[order[u * config.grad_accum + m]])
            if not torch.isfinite(loss):
                raise TrainingCheckFailed(f"update {u}: non-finite loss {float(loss)}")
            (loss / config.grad_accum).backward()
            total += float(loss.detach()) / config.grad_accum
        grads = [p.grad for p in params]
        if not _finite(grads):
            raise TrainingCheckFailed(f"update {u}: non-finite gradient")
        gnorm = float(torch.nn.utils.clip_grad_norm_(params, config.clip_norm))
        opt.step()
        sched.step()
        if not _finite(params):
            raise TrainingCheckFailed(f"update {u}: non-finite parameter after the update")
        history.append({"update": u + 1, "loss": total, "grad_norm": gnorm, "lr": sched.get_last_lr()[0]})
        if progress is not None:
            progress(u + 1, n_updates, total)
    seconds = time.perf_counter() - t0
    backbone.peft.eval()
    projector.eval()
    checks["finite_losses_gradients_updates"] = True
    checks["n_updates"] = n_updates
    checks["seconds_per_update"] = seconds / max(n_updates, 1)
    if config.check_frozen:
        fp_after = base_fingerprint(backbone)
        changed = [n for n in fp_before if fp_before[n] != fp_after.get(n)]
        if changed:
            raise TrainingCheckFailed(f"frozen base weights changed during training: {changed[:5]}")
        checks["base_unchanged"] = True
    if not config.train_adapters:
        nonzero = [n for n, p in adapter_parameters(backbone, adapter_name).items() if "lora_B" in n and p.any()]
        if nonzero:
            raise TrainingCheckFailed(f"projector-only training changed the adapter: {nonzero[:3]}")
        checks["adapter_is_identity"] = True
    if hashlib.sha256(np.stack([p.window.scores for p in pairs]).tobytes()).hexdigest() != score_fp:
        raise TrainingCheckFailed("SCORE inputs changed during training")
    checks["score_inputs_unchanged"] = True  # SCORE contributes only constant score vectors (no graph)
    checks.update(peak_memory_mb())
    iface = LanguageInterface(backbone, projector, adapter_name, config, history, checks)
    if checkpoint_dir is not None:
        iface.identity = save_interface(iface, checkpoint_dir)
        iface.checks["reload_max_abs_logit_diff"] = verify_reload(iface, checkpoint_dir, pairs[0])
    return iface


# ---------------------------------------------------------------------------------------------
# Checkpoints
# ---------------------------------------------------------------------------------------------
def _sha(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def save_interface(iface: LanguageInterface, folder: str | Path, extra: dict | None = None) -> dict:
    """Write the checkpoint folder atomically (built beside it, then renamed); returns its identity."""
    from safetensors.torch import save_file

    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    try:
        save_file({k: v.detach().cpu().contiguous() for k, v in iface.projector.state_dict().items()},
                  str(tmp / "projector.safetensors"))
        adir = tmp / "adapter"
        iface.backbone.peft.save_pretrained(str(adir), selected_adapters=[iface.adapter])
        weights = next(adir.rglob("adapter_model.safetensors"))
        if weights.parent != adir:  # peft nests non-default adapter names; flatten
            for f in weights.parent.iterdir():
                shutil.move(str(f), str(adir / f.name))
            shutil.rmtree(weights.parent)
        identity = {"projector_sha256": _sha(tmp / "projector.safetensors"),
                    "adapter_sha256": _sha(adir / "adapter_model.safetensors")}
        meta = {"backbone": iface.backbone.spec.key, "adapter": iface.adapter,
                "projector_config": iface.proj_config.to_dict(), "train_config": iface.train_config.to_dict(),
                "history": iface.history, "checks": iface.checks, "identity": identity, **(extra or {})}
        (tmp / "interface.json").write_text(json.dumps(meta, indent=2, sort_keys=True))
        if folder.exists():
            shutil.rmtree(folder)
        os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return identity


#: what an interface checkpoint folder holds (``save_interface``)
INTERFACE_FILES: tuple[str, ...] = ("interface.json", "projector.safetensors", "adapter")


def read_interface_meta(folder: str | Path) -> dict:
    """The ``interface.json`` of a checkpoint folder, once every part of the checkpoint is there; DataError
    naming the folder and the missing part otherwise (checked before any backbone is loaded)."""
    folder = Path(folder)
    missing = [name for name in INTERFACE_FILES if not (folder / name).exists()]
    if missing:
        raise DataError(folder, f"expected a language-interface checkpoint ({', '.join(INTERFACE_FILES)}); "
                                f"{', '.join(missing)} not found")
    meta = read_json(folder / "interface.json", "an interface checkpoint's config (save_interface)")
    absent = [k for k in ("backbone", "adapter", "projector_config", "train_config", "history", "checks", "identity")
              if k not in meta]
    if absent:
        raise DataError(folder / "interface.json", f"missing keys {absent}; expected a file written by save_interface")
    return meta


def load_interface(folder: str | Path, backbone: Backbone, adapter_name: str | None = None) -> LanguageInterface:
    """Reload a checkpoint onto ``backbone`` (adds its adapter under ``adapter_name``)."""
    from safetensors.torch import load_file

    folder = Path(folder)
    meta = read_interface_meta(folder)
    pcfg = ProjectorConfig.from_dict(meta["projector_config"])
    if pcfg.d_model != backbone.d_model:
        raise DataError(folder, f"checkpoint projector width {pcfg.d_model} does not match the backbone's "
                                f"{backbone.d_model} (trained on {meta['backbone']!r})")
    proj = ScoreProjector(pcfg)
    proj.load_state_dict(load_file(str(folder / "projector.safetensors")))
    proj.to(backbone.device).eval()
    name = adapter_name or meta["adapter"]
    load_adapter(backbone, folder / "adapter", name)
    return LanguageInterface(backbone, proj, name, LMTrainConfig.from_dict(meta["train_config"]), meta["history"],
                             meta["checks"], meta["identity"])


@torch.no_grad()
def probe_logits(iface: LanguageInterface, pair: TrainPair) -> torch.Tensor:
    iface.activate()
    sp = pair_inputs(iface.backbone, iface.projector, pair)
    return iface.backbone.lm()(inputs_embeds=sp.embeds, use_cache=False).logits.float().cpu()


def verify_reload(iface: LanguageInterface, folder: str | Path, pair: TrainPair) -> float:
    """Reload the checkpoint under a second adapter name; logits must be identical to the live model."""
    ref = probe_logits(iface, pair)
    other = load_interface(folder, iface.backbone, adapter_name=f"{iface.adapter}_reload")
    try:
        got = probe_logits(other, pair)
    finally:
        release_adapter(iface.backbone, other.adapter)
        iface.activate()
    diff = float((ref - got).abs().max())
    if diff != 0.0:
        raise TrainingCheckFailed(f"{folder}: reloaded checkpoint changes logits (max abs diff {diff:.3g})")
    return diff


def lm_info(iface: LanguageInterface) -> dict:
    """Trainable parameter counts: projector, LoRA (active adapter), total; plus the frozen base size."""
    bb = iface.backbone
    lora = sum(p.numel() for p in adapter_parameters(bb, iface.adapter).values()) if iface.train_config.train_adapters \
        else 0
    base = sum(p.numel() for n, p in bb.base_model().named_parameters() if "lora_" not in n)
    proj = parameter_count(iface.projector, trainable_only=False)
    return {"backbone": bb.spec.key, "d_model": bb.d_model, "projector_kind": iface.proj_config.kind,
            "projector_transform": iface.proj_config.transform, "projector_parameters": proj,
            "lora_parameters": int(lora), "trainable_parameters": int(proj + lora), "frozen_base_parameters": int(base)}
