"""Unsupported-observation check and guarded answering.

Four class scores cannot establish physical observations (paper Sec. "Unsupported detail versus
useful elaboration" and Discussion). A sentence is flagged when it *asserts* one of:

- ``echo_absence``: absent/missing/lost echoes, returns, reflections or detections;
- ``doppler_phase``: a Doppler or phase change (increase, shift, fluctuation ...);
- ``numbered_receiver``: a specific receiver/antenna/channel/device by number or ordinal;
- ``return_shape``: a return-pattern shape (elliptical, figure-eight, spiral, smeared return ...);
- ``verified_repair``: a repair/cleaning/realignment that has been done or verified;
- ``measured_value``: a literal measurement with a unit (dB, Hz, degrees, %, m/s ...);
- ``signal_level``: an observed noise-floor/SNR/amplitude/power change stated with a copula
  ("the noise floor is elevated"), or a first-person/data observation ("we observed",
  "the spectrum shows").

General explanation and conditional inspection advice are not flagged: a sentence with a hedge or
condition marker (if, whether, may, might, could, can, typically, usually, often, such as, for
example, look for, check for, once, after, until, in case) is skipped, and general statements
("blockage reduces signal strength") do not match the copula forms. The rule is deterministic and
reviewable; it is not expert adjudication.

Guarded answering: when the judged fault of a generated answer differs from SCORE's decision or
the answer asserts an unsupported observation, the deterministic guidance for the decision is
returned instead, with the reasons.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

from scorelm.language.judge import judge_fault, sentences
from scorelm.language.renderer import render_answer

_NUM_WORDS = r"one|two|three|four|five|six|seven|eight|nine|ten|eleven|twelve|thirteen|fourteen|fifteen|sixteen"
_ORDINALS = r"first|second|third|fourth|fifth|sixth|seventh|eighth|ninth|tenth|last"
_RX = r"(?:receiver|rx|antenna|channel|device|chip|element)s?"
_CHANGE = (r"(?:increas\w*|decreas\w*|shift\w*|chang\w*|rose|risen|rising|drop\w*|spik\w*|jump\w*|higher|lower|"
           r"elevated|fluctuat\w*|vari\w*|unstable|spread\w*|abnormal)")

UNSUPPORTED_RULES: dict[str, re.Pattern] = {
    "echo_absence": re.compile(
        r"\b(?:no|absence of|absent|lack of|loss of|missing|zero|without)\s+(?:\w+\s+){0,2}"
        r"(?:echo(?:es)?|returns?|reflections?|detections?)\b"
        r"|\b(?:echo(?:es)?|returns?|reflections?|detections?)\s+(?:are|is|were|was|have|has)\s+(?:been\s+)?"
        r"(?:\w+\s+)?(?:absent|missing|gone|lost|disappeared|vanished)\b", re.I),
    "doppler_phase": re.compile(
        rf"\b(?:micro-)?(?:doppler|phase)\b[^.;]{{0,40}}?\b{_CHANGE}"
        rf"|\b{_CHANGE}\s+(?:\w+\s+)?(?:doppler|phase)\b", re.I),
    "numbered_receiver": re.compile(
        rf"\b{_RX}\s*(?:#|no\.?|number)?\s*\d+\b|\b{_RX}\s+(?:{_NUM_WORDS})\b|\b(?:{_ORDINALS})\s+{_RX}\b", re.I),
    "return_shape": re.compile(
        r"\b(?:elliptical|ellipse|ellipsoidal|figure[- ]?(?:eight|8)|spiral|ring[- ]shaped|crescent[- ]shaped)\b"
        r"|\b(?:circular|smeared|distorted|irregular|asymmetric|doubled)\s+(?:return|echo|reflection|pattern|shape)s?\b",
        re.I),
    "verified_repair": re.compile(
        r"\b(?:has|have|had|was|were)\s+(?:now\s+)?(?:been\s+)?(?:successfully\s+)?(?:repaired|replaced|fixed|"
        r"realigned|re-aligned|cleaned|tightened|recalibrated|resolved|corrected)\b"
        r"|\b(?:repair|fix|replacement|realignment|cleaning|recalibration)\s+(?:was|has been|is)\s+"
        r"(?:verified|confirmed|successful|complete)\b"
        r"|\bnow\s+(?:works|working|functions|operating|operates)\s+(?:normally|correctly|properly)\b", re.I),
    "measured_value": re.compile(
        r"\b\d+(?:\.\d+)?\s*(?:db|dbm|dbfs|hz|khz|mhz|ghz|deg|degrees?|°|%|percent|ms|us|µs|ns|m/s|mm|cm)(?![\w])",
        re.I),
    "signal_level": re.compile(
        rf"\b(?:noise floor|snr|signal[- ]to[- ]noise(?: ratio)?|amplitude|signal strength|signal level|"
        rf"received power|return power|intensity)\s+(?:is|was|has|have|had|shows?|showed|appears?)\s+"
        rf"(?:\w+\s+){{0,2}}?(?:{_CHANGE}|reduc\w*|weak\w*|low|high|degraded)"
        r"|\b(?:we|i)\s+(?:can\s+)?(?:observe[ds]?|see|saw|detect(?:ed)?|measured|noticed|found)\b"
        r"|\bthe\s+(?:data|spectrum|scan|measurement|plot|waveform|range[- ]doppler map|map|image)\s+(?:clearly\s+)?"
        r"(?:shows?|showed|reveals?|revealed|displays?)\b", re.I),
}
HEDGE = re.compile(r"\b(?:if|whether|may|might|could|can|possibly|potentially|typically|usually|often|generally|"
                   r"commonly|tends? to|such as|for example|e\.g\.|look for|check for|once|after|until|in case|"
                   r"would|should)\b", re.I)


@dataclass(frozen=True)
class UnsupportedCheck:
    flagged: bool
    hits: tuple[tuple[str, str], ...]     # (rule name, sentence)


def unsupported_observations(text: str) -> UnsupportedCheck:
    """Flag asserted physical observations that four class scores cannot establish."""
    hits = []
    for s in sentences(text):
        if HEDGE.search(s):
            continue
        for name, pat in UNSUPPORTED_RULES.items():
            if pat.search(s):
                hits.append((name, s))
    return UnsupportedCheck(bool(hits), tuple(hits))


@dataclass(frozen=True)
class GuardResult:
    text: str                 # the answer to show
    fired: bool               # True when the deterministic guidance replaced the generated answer
    reasons: tuple[str, ...]
    generated: str            # the generated answer as produced
    judged: int | None        # the generated answer's judged fault


def guard_answer(generated: str, decision: int, question: str | None = None) -> GuardResult:
    """Keep the generated answer only if it states SCORE's decision and asserts no unsupported observation."""
    j = judge_fault(generated)
    u = unsupported_observations(generated)
    reasons = []
    if j.label != int(decision):
        reasons.append(f"judged fault {j.name} differs from SCORE's decision")
    if u.flagged:
        reasons.append("asserts unsupported observations: " + ", ".join(sorted({h[0] for h in u.hits})))
    if reasons:
        return GuardResult(render_answer(decision, question), True, tuple(reasons), generated, j.label)
    return GuardResult(generated, False, (), generated, j.label)
