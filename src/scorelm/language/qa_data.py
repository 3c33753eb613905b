"""Maintenance question/answer data: scored windows, guidance templates, training pairs, evaluation sets.

Paper Sec. "Training questions and targets" and "Language evaluation and units of analysis":

- Training, per fold: ten source windows per annotated fault (40), six question wordings
  (240 pairs). Targets state SCORE's own decision for the window (the teacher), not the
  annotation. Windows sharing any frame with a language-evaluation window are excluded.
- Evaluation: 24 windows (three per held-out fault recording, each scored by its own fold's
  model) and 75 questions. Assignment (deterministic from a seed): windows are ordered by
  recording (Fault/label-table order) then window id; every window gets three questions; three
  extra questions go to one window in each of three distinct faults drawn from the seed, so
  faults receive 19/19/19/18 questions as in the paper. Window i's questions use evaluation
  wordings (i + j) mod 4, j = 0, 1, 2(, 3), so wordings rotate over windows. Question ids
  Q001..Q075 follow window order, so each window's canonical question (its smallest id) is its
  first one.
- Projector study: 25 short diagnosis questions, one per window plus one repeat on a window
  drawn from the seed (ids D001..D025).
- Confirmation set (beyond the paper): 24 further windows (three more per held-out recording,
  sharing no frame with the development windows) and 75 questions (ids C001..C075) in four
  wordings of their own, assigned by the same rule as the development questions.

The guidance templates were written for this project: a fault statement plus the paper's three
steps (inspect the installation or sensing path; a conditional correction under the equipment
procedure; repeat a controlled measurement). They are short and assert no observation.
"""
from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from scorelm.errors import DataError
from scorelm.recordings import FAULT_NAMES, FAULT_RECORDINGS, Fault, recording_spec

N_FAULTS = len(FAULT_NAMES)


@dataclass(frozen=True, eq=False)
class ScoredWindow:
    """One radar window as the language interface sees it.

    scores: (4,) float, SCORE's raw cosine similarities r_w in Fault order (vibration, misalignment,
    blockage, degradation), each in [-1, 1]. decision/annotation: Fault ids 1..4. frames: frame
    positions (indices within ``recording``) the window averages.
    """

    window_id: int | str
    recording: str
    fold: int
    annotation: int
    decision: int
    scores: np.ndarray
    frames: tuple[int, ...]

    def __post_init__(self):
        s = np.asarray(self.scores, dtype=np.float32).reshape(-1)
        where = f"ScoredWindow({self.recording}, {self.window_id})"
        if s.shape != (N_FAULTS,):
            raise DataError(where, f"`scores` must have shape ({N_FAULTS},); got {np.asarray(self.scores).shape}")
        if not np.all(np.isfinite(s)) or np.any(np.abs(s) > 1.0 + 1e-4):
            raise DataError(where, f"`scores` must be finite cosine similarities in [-1, 1]; got {s.tolist()}")
        for name in ("annotation", "decision"):
            v = int(getattr(self, name))
            if not 1 <= v <= N_FAULTS:
                raise DataError(where, f"`{name}` must be a fault id 1..{N_FAULTS}; got {v}")
        object.__setattr__(self, "scores", s)
        object.__setattr__(self, "frames", tuple(int(f) for f in self.frames))
        object.__setattr__(self, "annotation", int(self.annotation))
        object.__setattr__(self, "decision", int(self.decision))

    @property
    def key(self) -> tuple[str, str]:
        return (self.recording, str(self.window_id))

    def frame_keys(self) -> set[tuple[str, int]]:
        return {(self.recording, f) for f in self.frames}

    def to_dict(self) -> dict:
        return {"window_id": self.window_id, "recording": self.recording, "fold": int(self.fold),
                "annotation": self.annotation, "decision": self.decision,
                "scores": [float(x) for x in self.scores], "frames": list(self.frames)}


# ---------------------------------------------------------------------------------------------
# Guidance templates (fault statement + three steps), one per fault id
# ---------------------------------------------------------------------------------------------
GUIDANCE: dict[int, str] = {
    int(Fault.VIBRATION): (
        "The radar scores indicate vibration. 1. Inspect the radar mount and bracket for looseness. "
        "2. If it is loose, secure it following the equipment procedure. 3. Repeat a controlled measurement."),
    int(Fault.MISALIGNMENT): (
        "The radar scores indicate misalignment. 1. Inspect the radar mounting angle and bracket. "
        "2. If the angle is off, realign the sensor following the equipment procedure. "
        "3. Repeat a controlled measurement."),
    int(Fault.BLOCKAGE): (
        "The radar scores indicate blockage. 1. Inspect the radome and sensing path for covering material. "
        "2. If material is present, remove it following the equipment procedure. 3. Repeat a controlled measurement."),
    int(Fault.DEGRADATION): (
        "The radar scores indicate degradation. 1. Inspect the receiver channels and their connections. "
        "2. If a receiver fault is confirmed, service it following the equipment procedure. "
        "3. Repeat a controlled measurement."),
}


def guidance(fault: int) -> str:
    if int(fault) not in GUIDANCE:
        raise DataError("fault", f"guidance exists for fault ids 1..{N_FAULTS}; got {fault}")
    return GUIDANCE[int(fault)]


# Question wordings. None names a fault or carries a number (checked by prompts.check_prompt_clean).
TRAIN_QUESTIONS: tuple[str, ...] = (
    "What fault do these radar scores indicate, and what should be done?",
    "Which hardware fault is present and how should it be handled?",
    "Give the diagnosis and the maintenance steps.",
    "What is wrong with the radar, and what should the technician do?",
    "Diagnose the radar and recommend inspection steps.",
    "Which fault is most likely, and what maintenance is needed?",
)
EVAL_QUESTIONS: tuple[str, ...] = (
    "What maintenance does the radar need based on these scores?",
    "Explain the fault and the inspection procedure for this radar.",
    "Identify the radar fault and list the next maintenance actions.",
    "What should a technician check on this radar, and why?",
)
DIAGNOSIS_QUESTIONS: tuple[str, ...] = (
    "Which fault does the radar have?",
    "What is the radar fault?",
)
# Beyond the paper: the confirmation set's wordings. The paper's Discussion notes that its 75 questions
# were reused during design and that "there is no untouched paper-scale confirmation set". These four
# wordings were written once, for the confirmation set only: no training pair, development question,
# judge rule or guard rule was written or revised against them.
CONFIRMATION_QUESTIONS: tuple[str, ...] = (
    "Based on these radar scores, what is the problem and how should it be fixed?",
    "What service does this radar unit require, and what is the likely cause?",
    "Summarise the likely hardware issue and the steps a technician should follow.",
    "Which part of the radar installation needs attention, and what should be done?",
)
CONFIRMATION_SEED_OFFSET = 1_000      # the confirmation draw's seed: the development seed + this + fold
N_EVAL_WINDOWS_PER_RECORDING = 3      # three windows per held-out fault recording (24 in all)
N_EVAL_QUESTIONS = 75                 # Sec. "Language evaluation": 75 questions on 24 windows
N_DIAGNOSIS_QUESTIONS = 25            # Sec. "Projector and score representation"
N_TRAIN_WINDOWS_PER_FAULT = 10        # Sec. "Training questions and targets": 40 windows per fold


@dataclass(frozen=True)
class TrainPair:
    window: ScoredWindow
    question: str
    wording: int                 # index into the training wordings
    target: str                  # guidance for SCORE's decision (the teacher)


@dataclass(frozen=True)
class Question:
    qid: str                     # "Q001".. or "D001"..
    window: ScoredWindow
    wording: int                 # index into the wording set
    text: str

    def to_dict(self) -> dict:
        return {"qid": self.qid, "wording": self.wording, "question": self.text, **self.window.to_dict()}


def _sorted(windows: Iterable[ScoredWindow]) -> list[ScoredWindow]:
    return sorted(windows, key=lambda w: (w.recording, str(w.window_id)))


def select_eval_windows(candidates: Sequence[ScoredWindow], seed: int,
                        n: int = N_EVAL_WINDOWS_PER_RECORDING) -> list[ScoredWindow]:
    """Draw ``n`` windows of one held-out recording (deterministic from ``seed``), ordered by window id."""
    if not candidates:
        raise DataError("eval candidates", "no evaluation windows were given for this fold")
    recs = {w.recording for w in candidates}
    if len(recs) != 1:
        raise DataError("eval candidates", f"expected windows of one held-out recording; got {sorted(recs)}")
    pool = _sorted(candidates)
    if len(pool) < n:
        raise DataError(f"eval candidates ({pool[0].recording})", f"need {n} windows; got {len(pool)}")
    idx = np.sort(np.random.default_rng(seed).choice(len(pool), size=n, replace=False))
    return [pool[i] for i in idx]


def select_confirmation_windows(candidates: Sequence[ScoredWindow], development: Sequence[ScoredWindow],
                                seed: int, n: int = N_EVAL_WINDOWS_PER_RECORDING) -> list[ScoredWindow]:
    """Draw ``n`` windows of one held-out recording that share no frame with its ``development`` windows.

    Beyond the paper: the untouched confirmation set. Its windows are drawn after the development
    windows, from the rest of the same recording, with a seed of their own (``seed`` should differ
    from the development draw's; the evaluation uses development seed + CONFIRMATION_SEED_OFFSET).
    """
    taken = eval_frame_keys(development)
    rest = [w for w in candidates if not (w.frame_keys() & taken)]
    if candidates and not rest:
        raise DataError(f"confirmation candidates ({candidates[0].recording})",
                        f"need {n} windows outside the {len(development)} development windows; none are left")
    return select_eval_windows(rest, seed, n)


def _recording_order(w: ScoredWindow) -> tuple:
    name = recording_spec(w.recording).name
    pos = FAULT_RECORDINGS.index(name) if name in FAULT_RECORDINGS else len(FAULT_RECORDINGS)
    return (pos, w.recording, str(w.window_id))


def assign_eval_questions(windows: Sequence[ScoredWindow], seed: int, n_questions: int = N_EVAL_QUESTIONS,
                          wordings: Sequence[str] = EVAL_QUESTIONS, prefix: str = "Q") -> list[Question]:
    """The maintenance question set: every window gets ``n_questions // len(windows)`` questions; the
    remainder go to one window in each of that many distinct faults drawn from ``seed``."""
    ws = sorted(windows, key=_recording_order)
    base, extra = divmod(n_questions, len(ws))
    counts = [base] * len(ws)
    if extra:
        rng = np.random.default_rng(seed)
        by_fault: dict[int, list[int]] = defaultdict(list)
        for i, w in enumerate(ws):
            by_fault[w.annotation].append(i)
        faults = sorted(by_fault)
        if extra > len(faults):
            extra_idx = rng.choice(len(ws), size=extra, replace=False)
        else:
            chosen = rng.choice(len(faults), size=extra, replace=False)
            extra_idx = [by_fault[faults[c]][int(rng.integers(len(by_fault[faults[c]])))] for c in sorted(chosen)]
        for i in extra_idx:
            counts[int(i)] += 1
    if max(counts) > len(wordings):
        raise DataError("wordings", f"a window needs {max(counts)} distinct wordings; only {len(wordings)} given")
    out: list[Question] = []
    for i, (w, k) in enumerate(zip(ws, counts)):
        for j in range(k):
            wi = (i + j) % len(wordings)
            out.append(Question(f"{prefix}{len(out) + 1:03d}", w, wi, wordings[wi]))
    return out


def diagnosis_questions(windows: Sequence[ScoredWindow], seed: int,
                        n_questions: int = N_DIAGNOSIS_QUESTIONS) -> list[Question]:
    """The projector-study set: one short diagnosis question per window, the remainder repeated on
    windows drawn from ``seed`` with the next diagnosis wording."""
    ws = sorted(windows, key=_recording_order)
    extra = n_questions - len(ws)
    if extra < 0:
        raise DataError("diagnosis questions", f"{n_questions} questions for {len(ws)} windows")
    repeat = set(int(i) for i in np.random.default_rng(seed).choice(len(ws), size=extra, replace=False))
    out: list[Question] = []
    for i, w in enumerate(ws):
        n = 2 if i in repeat else 1
        for j in range(n):
            wi = j % len(DIAGNOSIS_QUESTIONS)
            out.append(Question(f"D{len(out) + 1:03d}", w, wi, DIAGNOSIS_QUESTIONS[wi]))
    return out


def canonical_qids(questions: Sequence[Question]) -> set[str]:
    """Each window's smallest question id (the canonical 24-window view)."""
    best: dict[tuple[str, str], str] = {}
    for q in questions:
        k = q.window.key
        if k not in best or q.qid < best[k]:
            best[k] = q.qid
    return set(best.values())


def select_training_windows(windows: Sequence[ScoredWindow], seed: int,
                            exclude_frames: set[tuple[str, int]] = frozenset(),
                            n_per_fault: int = N_TRAIN_WINDOWS_PER_FAULT) -> list[ScoredWindow]:
    """Ten source windows per annotated fault, none sharing a frame with ``exclude_frames``.

    Faults with fewer eligible windows contribute all they have; a fault with none raises.
    """
    groups: dict[int, list[ScoredWindow]] = defaultdict(list)
    for w in windows:
        if not (w.frame_keys() & exclude_frames):
            groups[w.annotation].append(w)
    rng = np.random.default_rng(seed)
    out: list[ScoredWindow] = []
    for fault in range(1, N_FAULTS + 1):
        pool = _sorted(groups.get(fault, []))
        if not pool:
            raise DataError("training windows", f"no eligible source window annotated {FAULT_NAMES[fault - 1]} "
                                                f"(after excluding evaluation frames)")
        k = min(n_per_fault, len(pool))
        idx = np.sort(rng.choice(len(pool), size=k, replace=False))
        out.extend(pool[i] for i in idx)
    return out


def build_training_pairs(windows: Sequence[ScoredWindow],
                         questions: Sequence[str] = TRAIN_QUESTIONS) -> list[TrainPair]:
    """Every window x every training wording; the target is SCORE's decision's guidance."""
    return [TrainPair(w, q, j, guidance(w.decision)) for w in windows for j, q in enumerate(questions)]


def eval_frame_keys(windows: Iterable[ScoredWindow]) -> set[tuple[str, int]]:
    keys: set[tuple[str, int]] = set()
    for w in windows:
        keys |= w.frame_keys()
    return keys


def corpus_texts() -> list[str]:
    """All text the interface can emit or read (for building the tiny test tokenizer)."""
    from scorelm.language.prompts import USER_TEMPLATE

    return [*GUIDANCE.values(), *TRAIN_QUESTIONS, *EVAL_QUESTIONS, *DIAGNOSIS_QUESTIONS, *CONFIRMATION_QUESTIONS,
            USER_TEMPLATE]
