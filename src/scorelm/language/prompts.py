"""Chat construction with the backbone's native template, and the soft-token splice.

The user turn holds the question and a placeholder (``<radar>``). After templating, the text is
split at the placeholder and the two halves are tokenized separately, so the placeholder's
characters never become tokens (robust to merges such as ``>.``); the five projected vectors are
inserted between the halves at embedding level. Nothing else radar-derived reaches the prompt:
no textual fault label, reference answer or measurement (Sec. "Interface and trainable modules");
:func:`check_prompt_clean` enforces this on every question.

Training sequences are ``prefix | soft tokens | suffix | answer``; labels are -100 everywhere but
the answer tokens (Sec. "Optimization and decoding": prompt tokens do not contribute).
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import torch

from scorelm.errors import DataError

PLACEHOLDER = "<radar>"
IGNORE_INDEX = -100
USER_TEMPLATE = "Radar fault scores: " + PLACEHOLDER + "\n{question}"

# Words that would leak a fault label into the prompt (fault names and their synonyms) and any digit
# (a measurement or a score value written as text).
_LEAK = re.compile(r"vibrat|oscillat|misalign|\byaw|mounting angle|block|obstruct|occlu|degrad|receiver fault|\d",
                   re.IGNORECASE)


def check_prompt_clean(question: str, where: str = "question") -> None:
    """Raise DataError if ``question`` carries a fault label, a synonym, or any number."""
    m = _LEAK.search(question)
    if m:
        raise DataError(where, f"prompt text must carry no fault label or measurement; found {m.group(0)!r} "
                               f"in {question!r}")


def user_text(question: str) -> str:
    check_prompt_clean(question)
    return USER_TEMPLATE.format(question=question)


@dataclass(frozen=True)
class PromptIds:
    """Token ids around the soft-token slot: prefix (before), suffix (after, ends with the generation prompt)."""

    prefix: tuple[int, ...]
    suffix: tuple[int, ...]
    text: str                  # the templated prompt text, placeholder included (for records)


def _render(tokenizer, messages, add_generation_prompt: bool, template_kwargs: dict) -> str:
    return tokenizer.apply_chat_template(messages, tokenize=False, add_generation_prompt=add_generation_prompt,
                                         **template_kwargs)


def _ids(tokenizer, text: str) -> tuple[int, ...]:
    return tuple(int(i) for i in tokenizer(text, add_special_tokens=False)["input_ids"])


def encode_prompt(tokenizer, question: str, template_kwargs: dict | None = None) -> PromptIds:
    """Template the question with the native chat template and split it at the placeholder."""
    text = _render(tokenizer, [{"role": "user", "content": user_text(question)}], True, template_kwargs or {})
    if text.count(PLACEHOLDER) != 1:
        raise DataError("chat template", f"expected the placeholder {PLACEHOLDER!r} exactly once in the templated "
                                         f"prompt; found {text.count(PLACEHOLDER)} times")
    before, after = text.split(PLACEHOLDER)
    return PromptIds(_ids(tokenizer, before), _ids(tokenizer, after), text)


def encode_answer(tokenizer, question: str, answer: str, template_kwargs: dict | None = None) -> tuple[int, ...]:
    """Ids of the assistant turn as the native template writes it (answer + end-of-turn marker).

    The full conversation is rendered; the part after the generation prompt is the answer span.
    Templates whose full rendering does not extend the prompt fall back to ``answer + eos``.
    """
    kw = template_kwargs or {}
    msgs = [{"role": "user", "content": user_text(question)}]
    prompt = _render(tokenizer, msgs, True, kw)
    full = _render(tokenizer, msgs + [{"role": "assistant", "content": answer}], False, kw)
    eos = tokenizer.eos_token or ""
    if full.startswith(prompt):
        tail = full[len(prompt):]
        if eos and eos in tail:
            tail = tail[: tail.index(eos) + len(eos)]
    else:
        tail = answer + eos
    ids = _ids(tokenizer, tail)
    if not ids:
        raise DataError("answer", f"answer {answer!r} encodes to no tokens")
    return ids


@dataclass
class SplicedInput:
    embeds: torch.Tensor         # (1, T, d_model)
    labels: torch.Tensor | None  # (1, T) long, IGNORE_INDEX outside the answer; None at inference
    soft_span: tuple[int, int]   # [start, stop) positions of the soft tokens
    input_ids: torch.Tensor      # (1, T) long; soft positions hold the pad id (never embedded)


def splice(embed, prompt: PromptIds, soft: torch.Tensor, answer: tuple[int, ...] = (), pad_id: int = 0) -> SplicedInput:
    """Embed ``prefix | soft | suffix | answer``.

    embed: callable (1, T) long -> (1, T, d); soft: (n_tokens, d) projected vectors (keeps its graph).
    """
    n_soft = soft.shape[0]
    pre = torch.tensor([prompt.prefix], dtype=torch.long)
    post = torch.tensor([list(prompt.suffix) + list(answer)], dtype=torch.long)
    e_pre, e_post = embed(pre), embed(post)
    soft = soft.to(dtype=e_pre.dtype, device=e_pre.device).unsqueeze(0)
    embeds = torch.cat([e_pre, soft, e_post], dim=1)
    start = pre.shape[1]
    ids = torch.cat([pre, torch.full((1, n_soft), pad_id, dtype=torch.long), post], dim=1)
    labels = None
    if answer:
        labels = torch.full_like(ids, IGNORE_INDEX)
        labels[0, -len(answer):] = torch.tensor(answer, dtype=torch.long)
        labels = labels.to(embeds.device)
    return SplicedInput(embeds, labels, (start, start + n_soft), ids)
