import numpy as np
import pytest

from scorelm.errors import DataError
from scorelm.language.evaluate import LanguageEvalConfig, prepare, synthetic_fold_windows
from scorelm.language.qa_data import (DIAGNOSIS_QUESTIONS, EVAL_QUESTIONS, GUIDANCE, TRAIN_QUESTIONS,
                                      ScoredWindow, build_training_pairs, eval_frame_keys, select_training_windows)
from scorelm.recordings import FAULT_RECORDINGS


@pytest.fixture(scope="module")
def prep():
    return prepare(synthetic_fold_windows(seed=0), LanguageEvalConfig())


def test_evaluation_set_has_75_questions_on_24_windows_with_24_canonical_ids(prep):
    qs = prep.questions
    assert len(qs) == 75 and len({q.qid for q in qs}) == 75
    windows = {q.window.key for q in qs}
    assert len(windows) == 24
    assert len(prep.canonical) == 24
    first = {}
    for q in qs:
        first.setdefault(q.window.key, q.qid)
    assert set(first.values()) == prep.canonical
    per_window = {k: sum(q.window.key == k for q in qs) for k in windows}
    assert sorted(per_window.values()) == [3] * 21 + [4] * 3
    per_fault = sorted(sum(q.window.annotation == f for q in qs) for f in range(1, 5))
    assert per_fault == [18, 19, 19, 19]
    for f, ws in prep.eval_windows.items():
        assert len(ws) == 3 and {w.recording for w in ws} == {FAULT_RECORDINGS[f]} and {w.fold for w in ws} == {f}


def test_wordings_are_disjoint_and_distinct_within_a_window(prep):
    assert not set(TRAIN_QUESTIONS) & set(EVAL_QUESTIONS)
    assert not set(TRAIN_QUESTIONS) & set(DIAGNOSIS_QUESTIONS)
    by_window = {}
    for q in prep.questions:
        by_window.setdefault(q.window.key, []).append(q.text)
    assert all(len(v) == len(set(v)) for v in by_window.values())


def test_projector_study_has_25_diagnosis_questions_on_24_windows(prep):
    ds = prep.diagnosis
    assert len(ds) == 25 and len({q.window.key for q in ds}) == 24


def test_training_uses_40_windows_per_fold_none_sharing_an_evaluation_frame(prep):
    excluded = eval_frame_keys(w for ws in prep.eval_windows.values() for w in ws)
    for f, ws in prep.train_windows.items():
        assert len(ws) == 40
        assert [sum(w.annotation == c for w in ws) for c in range(1, 5)] == [10] * 4
        assert not any(w.frame_keys() & excluded for w in ws)
        assert len(build_training_pairs(ws)) == 240


def test_selection_is_deterministic_from_the_seed():
    a = prepare(synthetic_fold_windows(seed=0), LanguageEvalConfig())
    b = prepare(synthetic_fold_windows(seed=0), LanguageEvalConfig())
    assert [q.qid + str(q.window.key) for q in a.questions] == [q.qid + str(q.window.key) for q in b.questions]
    c = prepare(synthetic_fold_windows(seed=0), LanguageEvalConfig(seed=1))
    assert [q.window.key for q in a.questions] != [q.window.key for q in c.questions]


def test_targets_follow_the_teacher_decision_not_the_annotation():
    w = ScoredWindow(7, "misalignment2", 3, annotation=2, decision=1, scores=np.array([0.6, 0.5, 0, 0]), frames=(1, 2))
    pairs = build_training_pairs([w])
    assert len(pairs) == 6 and all(p.target == GUIDANCE[1] for p in pairs)


def test_windows_overlapping_excluded_frames_are_dropped():
    ws = [ScoredWindow(i, "blockage1", 0, 1 + i % 4, 1 + i % 4, np.zeros(4), (i, i + 1)) for i in range(8)]
    picked = select_training_windows(ws, seed=0, exclude_frames={("blockage1", 1)}, n_per_fault=2)
    assert all(w.window_id not in (0, 1) for w in picked)


def test_scored_window_rejects_bad_scores_and_fault_ids():
    with pytest.raises(DataError, match="shape"):
        ScoredWindow(0, "vibration1", 0, 1, 1, np.zeros(5), (0,))
    with pytest.raises(DataError, match="cosine"):
        ScoredWindow(0, "vibration1", 0, 1, 1, np.array([2.0, 0, 0, 0]), (0,))
    with pytest.raises(DataError, match="decision"):
        ScoredWindow(0, "vibration1", 0, 1, 0, np.zeros(4), (0,))


def test_confirmation_set_has_75_questions_on_24_further_windows_in_its_own_wordings():
    from scorelm.language.prompts import check_prompt_clean
    from scorelm.language.qa_data import CONFIRMATION_QUESTIONS

    p = prepare(synthetic_fold_windows(seed=0), LanguageEvalConfig(), confirmation=True)
    conf = p.confirmation
    assert len(conf) == 75 and [q.qid for q in conf] == [f"C{i:03d}" for i in range(1, 76)]
    assert len({q.window.key for q in conf}) == 24
    dev_frames = eval_frame_keys(w for ws in p.eval_windows.values() for w in ws)
    assert not any(q.window.frame_keys() & dev_frames for q in conf)
    for f, ws in p.eval_windows.items():     # three per held-out recording, scored by its own fold
        mine = {q.window.key for q in conf if q.window.fold == f}
        assert len(mine) == 3 and {k[0] for k in mine} == {ws[0].recording}
    assert {q.text for q in conf} == set(CONFIRMATION_QUESTIONS)
    for used in (TRAIN_QUESTIONS, EVAL_QUESTIONS, DIAGNOSIS_QUESTIONS):
        assert not set(CONFIRMATION_QUESTIONS) & set(used)
    for q in CONFIRMATION_QUESTIONS:
        check_prompt_clean(q)
    # drawing the confirmation set leaves the development protocol exactly as it was
    plain = prepare(synthetic_fold_windows(seed=0), LanguageEvalConfig())
    assert [(q.qid, q.window.key) for q in plain.questions] == [(q.qid, q.window.key) for q in p.questions]
    assert all([w.key for w in plain.train_windows[f]] == [w.key for w in p.train_windows[f]] for f in p.train_windows)
    assert plain.confirmation == []


def test_confirmation_draw_takes_only_windows_sharing_no_frame_with_the_development_set():
    from scorelm.language.qa_data import select_confirmation_windows

    def win(i, frames):
        return ScoredWindow(i, "vibration1", 0, 1, 1, np.array([0.9, 0.1, 0.1, 0.1]), frames)

    dev = [win(i, (i,)) for i in range(3)]
    with pytest.raises(DataError, match="outside the 3 development windows"):
        select_confirmation_windows(dev, dev, seed=1, n=3)
    # window 9 overlaps development frame 0, so only two candidates remain
    with pytest.raises(DataError, match="need 3 windows; got 2"):
        select_confirmation_windows(dev + [win(9, (0, 9)), win(7, (7,)), win(8, (8,))], dev, seed=1, n=3)
    got = select_confirmation_windows(dev + [win(9, (0, 9)), win(7, (7,)), win(8, (8,)), win(6, (6,))], dev,
                                      seed=1, n=3)
    assert sorted(w.window_id for w in got) == [6, 7, 8]
