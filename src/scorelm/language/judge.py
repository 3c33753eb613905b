"""Full-answer fault judge and the language metrics.

Paper Sec. "Language evaluation and units of analysis" and "Metrics and uncertainty": each answer
gets a judgment l in {1, 2, 3, 4, None}; None covers unresolved answers (no diagnosed fault) and
contradictory ones (two faults diagnosed). The judgment reads the whole answer, not the first
fault word.

Rules (deterministic):

1. The answer is split into sentences (``.``, ``!``, ``?``, ``;``, newlines).
2. Every fault mention is found with the synonym patterns in ``FAULT_PATTERNS``
   (vibration/vibrating/oscillation/shaking; misalignment/misaligned/yaw/mounting angle/out of
   alignment; blockage/blocked/obstruction/occlusion/radome covered; degradation/degraded/
   receiver fault/faulty receiver).
3. A mention is negated when a negation cue (not, no, without, rather than, instead of,
   unlikely, ruled out, other than ...) precedes it in the same clause, or "is not"/"is ruled
   out"/"is unlikely" follows it.
4. A mention inside a conditional sentence (if, whether, unless, in case, or rule out) is not a
   diagnosis.
5. The diagnosed set is the faults with a non-negated mention in a non-conditional sentence:
   exactly one -> that fault; none -> unresolved; more than one -> contradictory.
"""
from __future__ import annotations

import re
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Iterable, Sequence

from scorelm.recordings import FAULT_NAMES, Fault

FAULT_PATTERNS: dict[int, re.Pattern] = {
    int(Fault.VIBRATION): re.compile(r"\bvibrat\w*|\boscillat\w*|\bshak(?:e|es|ing|y)\b|\bwobbl\w*", re.I),
    int(Fault.MISALIGNMENT): re.compile(
        r"\bmis-?align\w*|\byaw(?:ed|ing)?\b|\bmounting angle\b|\bout of alignment\b|\bangular (?:offset|error)\b"
        r"|\bpointing error\b", re.I),
    int(Fault.BLOCKAGE): re.compile(
        r"\bblock(?:age|ages|ed|ing)?\b|\bobstruct\w*|\boccl?u(?:ded|sion)\b|\bradome (?:is |was )?(?:covered|obstructed)\b"
        r"|\bcovered radome\b", re.I),
    int(Fault.DEGRADATION): re.compile(
        r"\bdegrad\w*|\breceiver (?:fault|failure|damage)s?\b|\b(?:faulty|failed|failing|damaged) receivers?\b", re.I),
}
_NEG_BEFORE = re.compile(r"\b(?:not|no|never|without|rather than|instead of|isn't|aren't|wasn't|unlikely|"
                         r"rules? out|ruled out|excluding|except|other than|neither|nor)\b[^,;:]*$", re.I)
_NEG_AFTER = re.compile(r"^\W*(?:\w+\W+)?(?:is|are|was|were|has been|seems?)\s+(?:not|unlikely|ruled out|excluded)\b"
                        r"|^\W*(?:is|are)?\s*(?:unlikely|ruled out)\b", re.I)
_CONDITIONAL = re.compile(r"\b(?:if|whether|unless|in case|rule out)\b", re.I)
_SENTENCE = re.compile(r"(?<=[.!?;])\s+|\n+")


def sentences(text: str) -> list[str]:
    return [s.strip() for s in _SENTENCE.split(text or "") if s.strip()]


@dataclass(frozen=True)
class Mention:
    fault: int
    sentence: int
    negated: bool
    conditional: bool
    text: str


@dataclass(frozen=True)
class Judgment:
    label: int | None                 # fault id, or None for unresolved/contradictory
    status: str                       # "resolved", "unresolved" or "contradictory"
    diagnosed: tuple[int, ...]        # the distinct diagnosed faults
    mentions: tuple[Mention, ...] = field(default=())

    @property
    def name(self) -> str:
        return FAULT_NAMES[self.label - 1] if self.label else self.status


def fault_mentions(text: str) -> list[Mention]:
    out = []
    for si, s in enumerate(sentences(text)):
        cond = bool(_CONDITIONAL.search(s))
        for fault, pat in FAULT_PATTERNS.items():
            for m in pat.finditer(s):
                before = s[: m.start()]
                after = s[m.end():]
                neg = bool(_NEG_BEFORE.search(before[-60:])) or bool(_NEG_AFTER.search(after[:40]))
                out.append(Mention(fault, si, neg, cond, m.group(0)))
    return out


def judge_fault(text: str) -> Judgment:
    ms = fault_mentions(text)
    diag = sorted({m.fault for m in ms if not m.negated and not m.conditional})
    if len(diag) == 1:
        return Judgment(diag[0], "resolved", tuple(diag), tuple(ms))
    return Judgment(None, "unresolved" if not diag else "contradictory", tuple(diag), tuple(ms))


# ---------------------------------------------------------------------------------------------
# Metrics
# ---------------------------------------------------------------------------------------------
def combined_error(e: int, u: int) -> int:
    """e + u - e*u: an answer that is both wrong and unsupported counts once."""
    return int(e) + int(u) - int(e) * int(u)


def summarize(records: Sequence[dict], canonical: Iterable[str]) -> dict:
    """Counts over answer records.

    Each record needs: qid, window (a hashable key), annotation, decision (fault ids), label
    (judged fault or None), capped (bool), unsupported (bool). Optional: text.
    """
    canon = set(canonical)
    n = len(records)
    correct = sum(r["label"] == r["annotation"] for r in records)
    agree = sum(r["label"] == r["decision"] for r in records)
    can = [r for r in records if r["qid"] in canon]
    per_class: dict[str, list[int]] = {name: [0, 0] for name in FAULT_NAMES}
    by_window: dict = defaultdict(set)
    for r in records:
        c = per_class[FAULT_NAMES[r["annotation"] - 1]]
        c[0] += int(r["label"] == r["annotation"])
        c[1] += 1
        by_window[r["window"]].add(r["label"])
    unsupported = sum(bool(r["unsupported"]) for r in records)
    comb = sum(combined_error(r["label"] != r["annotation"], bool(r["unsupported"])) for r in records)
    return {
        "n": n, "correct": correct, "agree": agree,
        "canonical_n": len(can), "canonical_correct": sum(r["label"] == r["annotation"] for r in can),
        "canonical_agree": sum(r["label"] == r["decision"] for r in can),
        "capped": sum(bool(r["capped"]) for r in records),
        "capped_correct": sum(bool(r["capped"]) and r["label"] == r["annotation"] for r in records),
        "unsupported": unsupported,
        "correct_and_unsupported": sum(bool(r["unsupported"]) and r["label"] == r["annotation"] for r in records),
        "combined_error": comb,
        "contradictory": sum(r.get("status") == "contradictory" for r in records),
        "unresolved": sum(r.get("status") == "unresolved" for r in records),
        "per_class_correct": {k: f"{v[0]}/{v[1]}" for k, v in per_class.items()},
        "n_windows": len(by_window),
        "windows_inconsistent": sum(len(v) > 1 for v in by_window.values()),
        "unique_texts": len({r.get("text") for r in records}) if records and "text" in records[0] else None,
    }
