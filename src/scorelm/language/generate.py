"""Greedy decoding with soft tokens: the prompt is prefilled through ``inputs_embeds`` (KV cache on),
then new tokens are fed one at a time through the cache.

Paper Sec. "Optimization and decoding": greedy generation, at most 384 new tokens, explicit reasoning
disabled; capped answers are kept and flagged. The LoRA-removed control uses the same projector,
scores, question and decoding inside peft's ``disable_adapter()`` context.

:func:`greedy_reference` recomputes the whole sequence at every step without a cache; it is the
plain twin the cached loop is tested against.
"""
from __future__ import annotations

import contextlib
import inspect
import time
from dataclasses import asdict, dataclass

import numpy as np
import torch

from scorelm.language.prompts import encode_prompt, splice
from scorelm.language.train import LanguageInterface

MAX_NEW_TOKENS = 384   # Sec. "Optimization and decoding"


@dataclass
class Answer:
    text: str
    token_ids: list[int]
    n_new_tokens: int
    capped: bool                 # the cap was reached before an end-of-turn token
    seconds: float
    adapters: bool               # False for the LoRA-removed control

    def to_dict(self) -> dict:
        return asdict(self)


def _adapter_context(iface: LanguageInterface, adapters: bool):
    if iface.backbone.peft is None:
        return contextlib.nullcontext()
    iface.activate()
    return contextlib.nullcontext() if adapters else iface.backbone.peft.disable_adapter()


def _prompt_embeds(iface: LanguageInterface, scores: np.ndarray, question: str):
    bb = iface.backbone
    prompt = encode_prompt(bb.tokenizer, question, bb.spec.template_kwargs())
    r = torch.as_tensor(np.asarray(scores, dtype=np.float32)).view(1, -1).to(bb.device)
    soft = iface.projector(r)[0]
    pad = bb.tokenizer.pad_token_id if bb.tokenizer.pad_token_id is not None else 0
    return splice(bb.embed, prompt, soft, pad_id=int(pad)).embeds


def _cache_api(model: torch.nn.Module) -> tuple[str, dict]:
    """The KV-cache argument name of this transformers version (``cache`` or ``past_key_values``) and
    ``logits_to_keep=1`` where supported (only the last position's logits are needed)."""
    params = inspect.signature(model.forward).parameters
    name = "cache" if "cache" in params else "past_key_values"
    keep = {"logits_to_keep": 1} if "logits_to_keep" in params else {}
    return name, keep


def _finish(iface, ids, stop, max_new_tokens, t0, adapters) -> Answer:
    capped = len(ids) >= max_new_tokens and (not ids or ids[-1] not in stop)
    body = ids[:-1] if ids and ids[-1] in stop else ids
    text = iface.backbone.tokenizer.decode(body, skip_special_tokens=True).strip()
    return Answer(text, ids, len(ids), bool(capped), time.perf_counter() - t0, adapters)


@torch.no_grad()
def generate_answer(iface: LanguageInterface, scores: np.ndarray, question: str,
                    max_new_tokens: int = MAX_NEW_TOKENS, adapters: bool = True) -> Answer:
    """Greedy answer to ``question`` given scores (4,) raw cosine similarities; KV-cached."""
    t0 = time.perf_counter()
    bb = iface.backbone
    stop = set(bb.stop_token_ids())
    ids: list[int] = []
    with _adapter_context(iface, adapters):
        lm = bb.lm()
        embeds = _prompt_embeds(iface, scores, question)
        cache_kw, keep_kw = _cache_api(bb.base_model())
        out = lm(inputs_embeds=embeds, use_cache=True, **keep_kw)
        while len(ids) < max_new_tokens:
            nxt = int(torch.argmax(out.logits[0, -1]))
            ids.append(nxt)
            if nxt in stop or len(ids) >= max_new_tokens:
                break
            past = getattr(out, cache_kw)
            out = lm(input_ids=torch.tensor([[nxt]], device=bb.device), use_cache=True, **{cache_kw: past}, **keep_kw)
    return _finish(iface, ids, stop, max_new_tokens, t0, adapters)


@torch.no_grad()
def greedy_reference(iface: LanguageInterface, scores: np.ndarray, question: str,
                     max_new_tokens: int = MAX_NEW_TOKENS, adapters: bool = True) -> Answer:
    """Uncached twin of :func:`generate_answer` (quadratic; for tests)."""
    t0 = time.perf_counter()
    bb = iface.backbone
    stop = set(bb.stop_token_ids())
    ids: list[int] = []
    with _adapter_context(iface, adapters):
        lm = bb.lm()
        embeds = _prompt_embeds(iface, scores, question)
        while len(ids) < max_new_tokens:
            seq = embeds if not ids else torch.cat([embeds, bb.embed(torch.tensor([ids]))], dim=1)
            nxt = int(torch.argmax(lm(inputs_embeds=seq, use_cache=False).logits[0, -1]))
            ids.append(nxt)
            if nxt in stop:
                break
    return _finish(iface, ids, stop, max_new_tokens, t0, adapters)


@torch.no_grad()
def prompt_logits(iface: LanguageInterface, scores: np.ndarray, question: str, adapters: bool = True) -> torch.Tensor:
    """Next-token logits (vocab,) after the prompt: the first decoding step, with or without adapters."""
    with _adapter_context(iface, adapters):
        embeds = _prompt_embeds(iface, scores, question)
        return iface.backbone.lm()(inputs_embeds=embeds, use_cache=False).logits[0, -1].float().cpu()
