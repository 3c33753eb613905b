"""Deterministic class-conditioned renderer of the maintenance guidance.

Beyond the paper (its Discussion asks for this comparison): the answer is the guidance template
of SCORE's decision, independent of the question wording. It is its own evaluation row and the
fallback of guarded answering (:mod:`scorelm.language.guard`).
"""
from __future__ import annotations

from scorelm.language.qa_data import guidance


def render_answer(decision: int, question: str | None = None) -> str:
    """Guidance for fault id ``decision`` (1..4); ``question`` is accepted and ignored by design."""
    return guidance(decision)
