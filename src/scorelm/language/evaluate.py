"""The language evaluation: 75 maintenance questions (adapted / LoRA-removed / renderer / guarded)
and the projector study (25 diagnosis questions, five projector variants).

Both take ``fold_windows(fold) -> (train ScoredWindows, eval ScoredWindows)``: the source windows
SCORE scored for that fold's model, and the windows of the fold's held-out fault recording (also
scored by that fold's model). Everything is written under ``out_dir`` atomically:

- ``checkpoints/<study>/fold<k>/``: projector + adapter + interface.json (reused when the
  configuration hash matches, so an interrupted run resumes);
- ``maintenance_answers.jsonl`` / ``projector_answers.jsonl``: every raw answer with its judgment,
  unsupported-observation hits, guard outcome and checkpoint identity;
- ``maintenance_summary.json`` / ``projector_summary.json`` and ``language_tables.md``.

Beyond the paper, :func:`run_confirmation_evaluation` answers an untouched confirmation set with the
same fold interfaces (``confirmation_answers.jsonl``, ``confirmation_summary.json``, its own table),
and :func:`run_rank_study` is the isolated LoRA-rank ablation the paper's Discussion says its
rank-eight revision is not: only the rank changes, with the adapter scaling alpha / r, the windows,
the update count, the projector and the questions held fixed (``rank_answers.jsonl``,
``rank_summary.json``, its own table).
"""
from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from scorelm.atomic import atomic_path, read_json, write_json
from scorelm.errors import DataError
from scorelm.language.backbone import Backbone
from scorelm.language.generate import MAX_NEW_TOKENS, Answer, generate_answer
from scorelm.language.guard import guard_answer, unsupported_observations
from scorelm.language.judge import judge_fault, summarize
from scorelm.language.projector import ProjectorConfig
from scorelm.language.qa_data import (CONFIRMATION_QUESTIONS, CONFIRMATION_SEED_OFFSET, Question, ScoredWindow,
                                      assign_eval_questions, build_training_pairs, canonical_qids,
                                      diagnosis_questions, eval_frame_keys, select_confirmation_windows,
                                      select_eval_windows, select_training_windows)
from scorelm.language.renderer import render_answer
from scorelm.language.train import LanguageInterface, LMTrainConfig, lm_info, load_interface, train_interface
from scorelm.profiles import check_profile
from scorelm.recordings import FAULT_RECORDINGS, recording_spec

FoldWindows = Callable[[int], tuple[Sequence[ScoredWindow], Sequence[ScoredWindow]]]
VARIANTS = ("adapted", "lora_removed", "renderer", "guarded")
# beyond the paper: a separately trained projector-only interface (no adapter training; the paper's
# Discussion lists this comparison as future work, its LoRA-removed row being a removal control)
PROJECTOR_ONLY = "projector_only"
TABLE_VARIANTS = VARIANTS + (PROJECTOR_ONLY,)
# The confirmation set answers the variants a user meets (the LoRA-removed control is a development
# ablation and is left out; at the paper's 384-token cap it runs to the cap and costs most of the time).
CONFIRMATION_VARIANTS = ("adapted", "renderer", "guarded")
# Table "projector": (score transform, projector kind), in the paper's row order.
PROJECTOR_VARIANTS = (("softmax", "linear"), ("sigmoid", "linear"), ("raw", "linear"), ("sigmoid", "mlp"),
                      ("raw", "mlp"))


@dataclass(frozen=True)
class LanguageEvalConfig:
    folds: tuple[int, ...] = tuple(range(len(FAULT_RECORDINGS)))  # eight fault-recording folds
    seed: int = 0                     # window and question selection seed
    n_questions: int = 75             # Sec. "Language evaluation": 75 questions on 24 windows
    n_diagnosis: int = 25             # Sec. "Projector and score representation": 25 questions
    n_windows_per_recording: int = 3  # three windows per held-out recording
    n_train_per_fault: int = 10       # ten source windows per annotated fault (40 per fold)
    max_new_tokens: int = MAX_NEW_TOKENS  # 384-token cap (Sec. "Optimization and decoding")

    def __post_init__(self):
        if not self.folds or min(self.folds) < 0:
            raise ValueError(f"LanguageEvalConfig.folds must be non-negative fold ids; got {self.folds}")
        if min(self.n_questions, self.n_diagnosis, self.n_windows_per_recording, self.n_train_per_fault,
               self.max_new_tokens) <= 0:
            raise ValueError(f"LanguageEvalConfig counts must be positive; got {self}")

    @classmethod
    def for_profile(cls, name: str, n_folds: int | None = None) -> "LanguageEvalConfig":
        check_profile(name)
        folds = tuple(range(n_folds if n_folds is not None else len(FAULT_RECORDINGS)))
        if name == "paper":
            return cls(folds=folds)
        if name == "quick":
            # a 96-token cap keeps the LoRA-removed control (which tends to run to the cap) to minutes
            return cls(folds=folds, max_new_tokens=96)
        # ci: two folds, 2 windows each; counts scale down with them
        folds = folds[:2]
        return cls(folds=folds, n_questions=5, n_diagnosis=5, n_windows_per_recording=2, n_train_per_fault=2,
                   max_new_tokens=12)


@dataclass
class Prepared:
    eval_windows: dict[int, list[ScoredWindow]]
    train_windows: dict[int, list[ScoredWindow]]
    questions: list[Question]
    diagnosis: list[Question]
    canonical: set[str]
    confirmation: list[Question] = field(default_factory=list)   # empty unless prepare(confirmation=True)


def prepare(fold_windows: FoldWindows, cfg: LanguageEvalConfig, confirmation: bool = False) -> Prepared:
    """Select evaluation windows, assign questions, and select training windows with the evaluation
    frames excluded (every fold's training set excludes the frames of all evaluation windows).

    ``confirmation`` also draws the confirmation set: per fold ``n_windows_per_recording`` further
    windows of the held-out recording, outside its development windows, and ``n_questions`` questions
    in the confirmation wordings. It leaves the training windows as they are, so the development
    interfaces answer it. A fold's interface never trains on its own held-out recording (checked
    below); another fold's interface may train on a confirmation window as a source window, but it
    never answers that window.
    """
    raw: dict[int, tuple] = {f: fold_windows(f) for f in cfg.folds}
    ev: dict[int, list[ScoredWindow]] = {}
    for f, (_, cands) in raw.items():
        wrong = [w.key for w in cands if w.fold != f]
        if wrong:
            raise DataError(f"fold_windows({f})", f"evaluation windows must be scored by fold {f}'s model; "
                                                  f"got windows of fold(s) {sorted({w.fold for w in cands})}")
        ev[f] = select_eval_windows(cands, cfg.seed + f, cfg.n_windows_per_recording)
    all_eval = [w for f in cfg.folds for w in ev[f]]
    excluded = eval_frame_keys(all_eval)
    tr: dict[int, list[ScoredWindow]] = {}
    for f, (train, _) in raw.items():
        held = {recording_spec(w.recording).name for w in ev[f]}
        leak = [w.key for w in train if recording_spec(w.recording).name in held]
        if leak:
            raise DataError(f"fold_windows({f})", f"training windows come from the held-out recording "
                                                  f"{sorted(held)}: {leak[:3]}")
        tr[f] = select_training_windows(train, cfg.seed, excluded, cfg.n_train_per_fault)
    qs = assign_eval_questions(all_eval, cfg.seed, cfg.n_questions)
    ds = diagnosis_questions(all_eval, cfg.seed, cfg.n_diagnosis)
    conf: list[Question] = []
    if confirmation:
        windows = [w for f, (_, cands) in raw.items()
                   for w in select_confirmation_windows(cands, ev[f], cfg.seed + CONFIRMATION_SEED_OFFSET + f,
                                                        cfg.n_windows_per_recording)]
        conf = assign_eval_questions(windows, cfg.seed + CONFIRMATION_SEED_OFFSET, cfg.n_questions,
                                     wordings=CONFIRMATION_QUESTIONS, prefix="C")
    return Prepared(ev, tr, qs, ds, canonical_qids(qs), conf)


def _config_hash(backbone: Backbone, pcfg: ProjectorConfig, tcfg: LMTrainConfig, windows) -> str:
    blob = json.dumps({"backbone": backbone.spec.key, "projector": pcfg.to_dict(), "train": tcfg.to_dict(),
                       "windows": [w.to_dict() for w in windows]}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def fit_or_load(backbone: Backbone, windows: Sequence[ScoredWindow], pcfg: ProjectorConfig, tcfg: LMTrainConfig,
                folder: Path, name: str, progress=None) -> LanguageInterface:
    """Train one fold's interface, or reload it when ``folder`` holds a checkpoint of the same configuration."""
    h = _config_hash(backbone, pcfg, tcfg, windows)
    meta = folder / "interface.json"
    stored = read_json(meta, "an interface checkpoint's config", "; checkpoints are written atomically, so this "
                       "one is damaged: delete its folder to train this fold's interface again") if meta.is_file() else {}
    if stored.get("config_hash") == h:
        iface = load_interface(folder, backbone, adapter_name=name)
        iface.identity["config_hash"] = h
        return iface
    pairs = build_training_pairs(windows)
    iface = train_interface(backbone, pairs, pcfg, tcfg, adapter_name=name, progress=progress)
    from scorelm.language.train import save_interface, verify_reload

    iface.identity = save_interface(iface, folder, extra={"config_hash": h,
                                                          "train_windows": [w.to_dict() for w in windows]})
    iface.checks["reload_max_abs_logit_diff"] = verify_reload(iface, folder, pairs[0])
    iface.identity["config_hash"] = h
    return iface


def maintenance_interface(backbone: Backbone, prep: Prepared, fold: int, pcfg: ProjectorConfig,
                          train_config: LMTrainConfig, out: Path, progress=None) -> LanguageInterface:
    """Fold ``fold``'s maintenance interface under ``out``/checkpoints/maintenance (trained or reloaded)."""
    return fit_or_load(backbone, prep.train_windows[fold], pcfg, train_config,
                       out / "checkpoints" / "maintenance" / f"fold{fold}", f"fold{fold}",
                       _fold_progress(progress, f"maintenance fold {fold}"))


def _record(variant: str, q: Question, text: str, ans: Answer | None, identity: dict, extra: dict | None = None):
    j = judge_fault(text)
    u = unsupported_observations(text)
    return {"variant": variant, **q.to_dict(), "window": f"{q.window.recording}/{q.window.window_id}",
            "text": text, "label": j.label, "status": j.status, "diagnosed": list(j.diagnosed),
            "unsupported": u.flagged, "unsupported_hits": [list(h) for h in u.hits],
            "capped": bool(ans.capped) if ans else False, "n_new_tokens": ans.n_new_tokens if ans else 0,
            "seconds": ans.seconds if ans else 0.0, "checkpoint": identity, **(extra or {})}


def _write_jsonl(path: Path, records: list[dict]) -> None:
    with atomic_path(path, ".jsonl.part") as tmp:
        with open(tmp, "w") as fh:
            for r in records:
                fh.write(json.dumps(r, sort_keys=True, default=float) + "\n")


def _kept_answers(path: Path, key: str) -> list[dict] | None:
    """The answers kept in ``path`` under ``key``; None when the file is missing, of another key, or not
    readable or short of the count its key line gives (it is written atomically, so that is outside damage:
    the fold is answered again over it)."""
    if not path.is_file():
        return None
    try:
        lines = path.read_text().splitlines()
        head = json.loads(lines[0]) if lines else {}
        if not isinstance(head, dict) or head.get("answers_key") != key:
            return None
        records = [json.loads(line) for line in lines[1:]]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    whole = head.get("n_records", len(records)) == len(records)       # files before the count was kept: trusted
    return records if whole and all(isinstance(r, dict) for r in records) else None


def answers_of_fold(path: Path, iface: LanguageInterface, questions: Sequence[Question], variants: Sequence[str],
                    max_new_tokens: int) -> list[dict]:
    """:func:`answer_questions`, resumable: the fold's answers are kept in ``path`` (JSON lines after a key
    line) and reused when the checkpoint identity, questions, variants and cap are the same. Greedy
    decoding makes a reused answer the one a fresh run would give."""
    blob = json.dumps({"checkpoint": iface.identity, "questions": [q.to_dict() for q in questions],
                       "variants": list(variants), "max_new_tokens": int(max_new_tokens)}, sort_keys=True,
                      default=str)
    key = hashlib.sha256(blob.encode()).hexdigest()
    kept = _kept_answers(path, key)
    if kept is not None:
        return kept
    records = answer_questions(iface, questions, variants, max_new_tokens)
    path.parent.mkdir(parents=True, exist_ok=True)
    _write_jsonl(path, [{"answers_key": key, "n_records": len(records)}] + records)
    return records


def answer_questions(iface: LanguageInterface, questions: Sequence[Question], variants: Sequence[str],
                     max_new_tokens: int) -> list[dict]:
    out = []
    ident = dict(iface.identity)
    for q in questions:
        adapted = None
        if {"adapted", "guarded"} & set(variants):
            adapted = generate_answer(iface, q.window.scores, q.text, max_new_tokens, adapters=True)
        if "adapted" in variants:
            out.append(_record("adapted", q, adapted.text, adapted, ident))
        if "lora_removed" in variants:
            a = generate_answer(iface, q.window.scores, q.text, max_new_tokens, adapters=False)
            out.append(_record("lora_removed", q, a.text, a, ident))
        if "renderer" in variants:
            t0 = time.perf_counter()
            text = render_answer(q.window.decision, q.text)
            out.append(_record("renderer", q, text, Answer(text, [], 0, False, time.perf_counter() - t0, False), {}))
        if "guarded" in variants:
            g = guard_answer(adapted.text, q.window.decision, q.text)
            ga = replace(adapted, text=g.text, capped=adapted.capped and not g.fired)
            out.append(_record("guarded", q, g.text, ga, ident,
                               {"guard_fired": g.fired, "guard_reasons": list(g.reasons), "generated": g.generated}))
    return out


def _summaries(records: list[dict], canonical: set[str], variants: Sequence[str]) -> dict:
    out = {}
    for v in variants:
        rs = [r for r in records if r["variant"] == v]
        s = summarize(rs, canonical)
        s["seconds_per_answer"] = float(np.mean([r["seconds"] for r in rs])) if rs else 0.0
        if v == "guarded":
            s["guard_fired"] = sum(bool(r.get("guard_fired")) for r in rs)
        out[v] = s
    return out


def _fold_meta(iface: LanguageInterface) -> dict:
    """A fold interface's checkpoint identity, training checks and final answer loss (for the summary)."""
    return {"identity": iface.identity, "checks": iface.checks,
            "final_loss": iface.history[-1]["loss"] if iface.history else None}


def run_maintenance_evaluation(backbone: Backbone, fold_windows: FoldWindows, out_dir: str | Path,
                               train_config: LMTrainConfig, eval_config: LanguageEvalConfig,
                               proj_config: ProjectorConfig | None = None, variants: Sequence[str] = VARIANTS,
                               progress: Callable[[str], None] | None = None) -> dict:
    """Train (or reload) each fold's raw-score MLP interface and answer the maintenance questions.

    ``variants`` are answer variants of that interface (:data:`VARIANTS`), plus :data:`PROJECTOR_ONLY`:
    a second interface per fold, trained with the same recipe and windows but with the adapter left
    untrained (``LMTrainConfig.train_adapters=False``), answering the same questions.
    """
    out = Path(out_dir)
    prep = prepare(fold_windows, eval_config)
    pcfg = proj_config or ProjectorConfig(backbone.d_model)
    records: list[dict] = []
    folds_meta = {}
    for f in eval_config.folds:
        qs = [q for q in prep.questions if q.window.fold == f]
        with maintenance_interface(backbone, prep, f, pcfg, train_config, out, progress) as iface:
            records += answers_of_fold(out / "answers" / f"maintenance_fold{f}.jsonl", iface, qs,
                                       [v for v in variants if v != PROJECTOR_ONLY], eval_config.max_new_tokens)
            folds_meta[f] = _fold_meta(iface)
        if PROJECTOR_ONLY in variants:
            answers, meta = _adapted_answers(backbone, prep, prep.questions, f, pcfg, replace(train_config, train_adapters=False),
                                             out / "checkpoints" / PROJECTOR_ONLY / f"fold{f}", f"{PROJECTOR_ONLY}-fold{f}",
                                             out / "answers" / f"{PROJECTOR_ONLY}_fold{f}.jsonl", eval_config,
                                             _fold_progress(progress, f"projector-only fold {f}"))
            records += [{**r, "variant": PROJECTOR_ONLY} for r in answers]
            folds_meta[f][PROJECTOR_ONLY] = meta
        _write_jsonl(out / "maintenance_answers.jsonl", records)
        if progress:
            progress(f"maintenance fold {f}: {len(qs)} questions answered")
    summary = {"backbone": backbone.spec.key, "variants": _summaries(records, prep.canonical, variants),
               "canonical_qids": sorted(prep.canonical), "folds": folds_meta,
               "train_config": train_config.to_dict(), "eval_config": asdict(eval_config),
               "projector_config": pcfg.to_dict()}
    write_json(out / "maintenance_summary.json", summary)
    _write_tables(out, summary, None)
    return summary


def run_confirmation_evaluation(backbone: Backbone, fold_windows: FoldWindows, out_dir: str | Path,
                                train_config: LMTrainConfig, eval_config: LanguageEvalConfig,
                                proj_config: ProjectorConfig | None = None,
                                variants: Sequence[str] = CONFIRMATION_VARIANTS,
                                progress: Callable[[str], None] | None = None) -> dict:
    """Beyond the paper: answer the untouched confirmation set with each fold's maintenance interface.

    The interfaces are those of :func:`run_maintenance_evaluation` (same windows and recipe, so the
    saved checkpoints are reused; a missing one is trained). The confirmation windows, their
    questions and wordings enter no fit and no design decision; the judge and guard rules are the
    development ones, applied unchanged.
    """
    bad = [v for v in variants if v not in VARIANTS]
    if not variants or bad:
        raise ValueError(f"run_confirmation_evaluation: variants must be among {VARIANTS}; got {list(variants)}")
    out = Path(out_dir)
    prep = prepare(fold_windows, eval_config, confirmation=True)
    dev_windows = {w.key for ws in prep.eval_windows.values() for w in ws}
    overlap = [q.qid for q in prep.confirmation if q.window.key in dev_windows]
    if overlap:                                        # a guard on the selection, never expected to fire
        raise DataError("confirmation set", f"questions {overlap[:3]} fall on development windows")
    canonical = canonical_qids(prep.confirmation)
    pcfg = proj_config or ProjectorConfig(backbone.d_model)
    records: list[dict] = []
    folds_meta = {}
    for f in eval_config.folds:
        qs = [q for q in prep.confirmation if q.window.fold == f]
        with maintenance_interface(backbone, prep, f, pcfg, train_config, out, progress) as iface:
            records += answers_of_fold(out / "answers" / f"confirmation_fold{f}.jsonl", iface, qs, variants,
                                       eval_config.max_new_tokens)
            folds_meta[f] = {"identity": iface.identity}
        _write_jsonl(out / "confirmation_answers.jsonl", records)
        if progress:
            progress(f"confirmation fold {f}: {len(qs)} questions answered")
    summary = {"backbone": backbone.spec.key, "variants": _summaries(records, canonical, variants),
               "canonical_qids": sorted(canonical), "folds": folds_meta, "wordings": list(CONFIRMATION_QUESTIONS),
               "windows": sorted({r["window"] for r in records}),
               "train_config": train_config.to_dict(), "eval_config": asdict(eval_config),
               "projector_config": pcfg.to_dict()}
    write_json(out / "confirmation_summary.json", summary)
    _write_tables(out, None, None, confirmation=summary)
    return summary


def _adapted_answers(backbone: Backbone, prep: Prepared, questions: Sequence[Question], fold: int,
                     pcfg: ProjectorConfig, tcfg: LMTrainConfig, folder: Path, name: str, answers_path: Path,
                     eval_config: LanguageEvalConfig, progress=None) -> tuple[list[dict], dict]:
    """One interface of ``fold`` (trained or reloaded from ``folder``) answering the fold's share of
    ``questions`` (adapted answers, resumable); returns the answer records and the interface's
    :func:`_fold_meta` with its trainable parameters (projector + adapter)."""
    qs = [q for q in questions if q.window.fold == fold]
    with fit_or_load(backbone, prep.train_windows[fold], pcfg, tcfg, folder, name, progress) as iface:
        answers = answers_of_fold(answers_path, iface, qs, ("adapted",), eval_config.max_new_tokens)
        return answers, {**_fold_meta(iface), "trainable_parameters": lm_info(iface)["trainable_parameters"]}


def run_projector_study(backbone: Backbone, fold_windows: FoldWindows, out_dir: str | Path,
                        train_config: LMTrainConfig, eval_config: LanguageEvalConfig,
                        variants: Sequence[tuple[str, str]] = PROJECTOR_VARIANTS,
                        progress: Callable[[str], None] | None = None,
                        maintenance_config: ProjectorConfig | None = None) -> dict:
    """Every (transform, kind) variant trained per fold with the same recipe, on the 25 diagnosis questions.

    The maintenance interface (``maintenance_config``, default raw scores and the full MLP) is the same
    configuration trained on the same windows, so its row reuses the maintenance checkpoints when they
    exist (``fit_or_load`` checks the configuration hash and retrains on any mismatch).
    """
    out = Path(out_dir)
    prep = prepare(fold_windows, eval_config)
    canonical = canonical_qids(prep.diagnosis)
    records: list[dict] = []
    rows = []
    maintenance_cfg = maintenance_config or ProjectorConfig(backbone.d_model)
    for transform, kind in variants:
        pcfg = ProjectorConfig(backbone.d_model, kind=kind, transform=transform)
        tag = f"{transform}-{kind}"
        recs = []
        for f in eval_config.folds:
            if pcfg == maintenance_cfg:
                folder, name = out / "checkpoints" / "maintenance" / f"fold{f}", f"fold{f}"
            else:
                folder, name = out / "checkpoints" / "projector" / tag / f"fold{f}", f"{tag}-fold{f}"
            answers, _ = _adapted_answers(backbone, prep, prep.diagnosis, f, pcfg, train_config, folder, name,
                                          out / "answers" / f"projector_{tag}_fold{f}.jsonl", eval_config,
                                          _fold_progress(progress, f"projector {tag} fold {f}"))
            recs += [{**r, "projector": tag} for r in answers]
        records += recs
        _write_jsonl(out / "projector_answers.jsonl", records)
        s = summarize(recs, canonical)
        rows.append({"transform": transform, "kind": kind, **s})
    summary = {"backbone": backbone.spec.key, "rows": rows, "train_config": train_config.to_dict(),
               "eval_config": asdict(eval_config)}
    write_json(out / "projector_summary.json", summary)
    _write_tables(out, None, summary)
    return summary


RANK_QUESTION_SETS = ("diagnosis", "maintenance")


def rank_train_config(train_config: LMTrainConfig, rank: int) -> LMTrainConfig:
    """``train_config`` at LoRA rank ``rank`` with its adapter scaling alpha / r kept (alpha = r * alpha0 / r0).

    PEFT scales the adapter's update by alpha / r, so changing r alone would also change the
    effective step of every update; keeping the ratio isolates the rank. The ratio must give an
    integer alpha (the paper's 32 / 8 = 4 does for every rank).
    """
    if rank < 1:
        raise ValueError(f"LoRA rank must be >= 1; got {rank}")
    alpha = rank * train_config.lora_alpha / train_config.lora_rank
    if alpha != int(alpha):
        raise ValueError(f"rank {rank} with alpha / r = {train_config.lora_alpha}/{train_config.lora_rank} "
                         f"gives a non-integer alpha {alpha}")
    return replace(train_config, lora_rank=int(rank), lora_alpha=int(alpha))


def run_rank_study(backbone: Backbone, fold_windows: FoldWindows, out_dir: str | Path,
                   train_config: LMTrainConfig, eval_config: LanguageEvalConfig, ranks: Sequence[int] = (2, 4, 8, 16),
                   proj_config: ProjectorConfig | None = None, questions: str = "diagnosis",
                   progress: Callable[[str], None] | None = None) -> dict:
    """Beyond the paper: each fold's interface trained at every LoRA rank in ``ranks``, all else fixed.

    :func:`rank_train_config` keeps alpha / r; the projector (``proj_config``, default raw scores and the
    full MLP), training windows, recipe and seed are the maintenance interface's, so the row at the
    recipe's own rank reuses the maintenance checkpoints when they exist. ``questions``: the 25
    diagnosis questions of the projector study, or the 75 maintenance questions. Each row counts
    true faults, decoder agreement, unsupported observations, capped answers and the trainable
    parameters (projector + adapter).
    """
    if questions not in RANK_QUESTION_SETS:
        raise ValueError(f"questions must be one of {RANK_QUESTION_SETS}; got {questions!r}")
    if not ranks or len(set(ranks)) != len(ranks):
        raise ValueError(f"ranks must be distinct and at least one; got {list(ranks)}")
    out = Path(out_dir)
    prep = prepare(fold_windows, eval_config)
    canonical = canonical_qids(prep.diagnosis) if questions == "diagnosis" else prep.canonical
    pool = prep.diagnosis if questions == "diagnosis" else prep.questions
    pcfg = proj_config or ProjectorConfig(backbone.d_model)
    records: list[dict] = []
    rows = []
    for rank in ranks:
        tcfg = rank_train_config(train_config, rank)
        recs, params = [], None
        for f in eval_config.folds:
            if tcfg == train_config:
                folder, name = out / "checkpoints" / "maintenance" / f"fold{f}", f"fold{f}"
            else:
                folder, name = out / "checkpoints" / "rank" / f"r{rank}" / f"fold{f}", f"rank{rank}-fold{f}"
            answers, meta = _adapted_answers(backbone, prep, pool, f, pcfg, tcfg, folder, name,
                                             out / "answers" / f"rank{rank}_{questions}_fold{f}.jsonl", eval_config,
                                             _fold_progress(progress, f"rank {rank} fold {f}"))
            params = meta["trainable_parameters"]
            recs += [{**r, "lora_rank": int(rank)} for r in answers]
        records += recs
        _write_jsonl(out / "rank_answers.jsonl", records)
        s = summarize(recs, canonical)
        s["seconds_per_answer"] = float(np.mean([r["seconds"] for r in recs])) if recs else 0.0
        rows.append({"lora_rank": int(rank), "lora_alpha": tcfg.lora_alpha, "trainable_parameters": params, **s})
        if progress:
            progress(f"rank {rank}: {s['correct']}/{s['n']} true fault")
    summary = {"backbone": backbone.spec.key, "questions": questions, "rows": rows,
               "train_config": train_config.to_dict(), "eval_config": asdict(eval_config),
               "projector_config": pcfg.to_dict()}
    write_json(out / "rank_summary.json", summary)
    _write_tables(out, None, None, rank=summary)
    return summary


def _fold_progress(progress, label):
    if progress is None:
        return None
    return lambda u, n, loss: progress(f"{label}: update {u}/{n} loss {loss:.4f}")


# ---------------------------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------------------------
def _frac(a, n) -> str:
    return f"{a}/{n} ({100.0 * a / n:.1f}%)" if n else "0/0"


def lora_table(summary: dict) -> str:
    v = summary["variants"]
    cols = [c for c in TABLE_VARIANTS if c in v]
    head = "| Measure | " + " | ".join(cols) + " |\n|---|" + "---:|" * len(cols) + "\n"
    rows = [
        ("Correct fault, all questions", lambda s: _frac(s["correct"], s["n"])),
        ("Decoder agreement, all", lambda s: _frac(s["agree"], s["n"])),
        ("Correct fault, canonical windows", lambda s: f"{s['canonical_correct']}/{s['canonical_n']}"),
        ("Decoder agreement, canonical", lambda s: f"{s['canonical_agree']}/{s['canonical_n']}"),
        ("Output cap reached", lambda s: f"{s['capped']}/{s['n']}"),
        ("Unsupported observations (rule-based)", lambda s: f"{s['unsupported']}/{s['n']}"),
        ("Wrong/contradictory or unsupported", lambda s: f"{s['combined_error']}/{s['n']}"),
        ("Windows with differing diagnoses", lambda s: f"{s['windows_inconsistent']}/{s['n_windows']}"),
        ("Seconds per answer", lambda s: f"{s['seconds_per_answer']:.2f}"),
    ]
    body = "".join(f"| {name} | " + " | ".join(fn(v[c]) for c in cols) + " |\n" for name, fn in rows)
    extra = f"\nGuard fired on {v['guarded']['guard_fired']}/{v['guarded']['n']} answers.\n" if "guarded" in v else ""
    return head + body + extra


def projector_table(summary: dict) -> str:
    head = "| Score transform | Projector | True fault | Decoder agreement |\n|---|---|---:|---:|\n"
    return head + "".join(f"| {r['transform']} | {'Full MLP' if r['kind'] == 'mlp' else 'Linear'} | "
                          f"{r['correct']}/{r['n']} | {r['agree']}/{r['n']} |\n" for r in summary["rows"])


def rank_table(summary: dict) -> str:
    """The rank study: one row per LoRA rank (alpha / r fixed), counts over its question set."""
    head = ("| LoRA rank | alpha | Trainable parameters | True fault | Decoder agreement | Unsupported | Capped | "
            "Time / answer (s) |\n|---:|---:|---:|---:|---:|---:|---:|---:|\n")
    return head + "".join(f"| {r['lora_rank']} | {r['lora_alpha']} | {r['trainable_parameters']:,} | "
                          f"{_frac(r['correct'], r['n'])} | {_frac(r['agree'], r['n'])} | {r['unsupported']}/{r['n']} | "
                          f"{r['capped']}/{r['n']} | {r['seconds_per_answer']:.2f} |\n" for r in summary["rows"])


def backbone_row(summary: dict, variant: str = "adapted") -> str:
    """One row of the backbone table: correct / agreement / unsupported / capped / seconds per answer."""
    s = summary["variants"][variant]
    return (f"| {summary['backbone']} | {s['correct']} | {s['agree']} | {s['unsupported']} | {s['capped']} | "
            f"{s['seconds_per_answer']:.2f} |")


CONFIRMATION_TITLE = "Confirmation set (untouched windows and wordings)"
BACKBONE_TABLE_HEAD = ("| Backbone | Correct fault / {n} | Agreement / {n} | Unsupported / {n} | Capped / {n} | "
                       "Time / answer (s) |\n|---|---:|---:|---:|---:|---:|")


RANK_TITLE = "Rank study (only the LoRA rank changes)"


def _write_tables(out: Path, maintenance: dict | None, projector: dict | None,
                  confirmation: dict | None = None, rank: dict | None = None) -> None:
    path = out / "language_tables.md"
    parts = {}
    if path.is_file():
        text = path.read_text()
        for block in text.split("\n## ")[1:]:
            title, _, body = block.partition("\n")
            parts[title.strip()] = body
    if maintenance is not None:
        n = maintenance["variants"].get("adapted", next(iter(maintenance["variants"].values())))["n"]
        parts["Maintenance evaluation (LoRA vs removed)"] = "\n" + lora_table(maintenance)
        if "adapted" in maintenance["variants"]:
            parts["Backbone row"] = "\n" + BACKBONE_TABLE_HEAD.format(n=n) + "\n" + backbone_row(maintenance) + "\n"
    if projector is not None:
        parts["Projector study"] = "\n" + projector_table(projector)
    if confirmation is not None:
        parts[CONFIRMATION_TITLE] = ("\nBeyond the paper: 75 questions on 24 further windows, in four wordings "
                                     "used nowhere else; the development interfaces, judge and guard, unchanged.\n\n"
                                     + lora_table(confirmation))
    if rank is not None:
        n = rank["rows"][0]["n"] if rank["rows"] else 0
        parts[RANK_TITLE] = (f"\nBeyond the paper: each fold's interface retrained at every rank with alpha / r, "
                             f"windows, updates, projector and seed unchanged; the {n} {rank['questions']} "
                             f"questions, adapted answers.\n\n" + rank_table(rank))
    with atomic_path(path, ".md.part") as tmp:
        tmp.write_text("# Language results\n" + "".join(f"\n## {k}\n{v}" for k, v in parts.items()))


# ---------------------------------------------------------------------------------------------
# A synthetic fold_windows for demos and tests (language/radar_link.py builds the real one from SCORE records)
# ---------------------------------------------------------------------------------------------
def synthetic_fold_windows(seed: int = 0, windows_per_recording: int = 16, frames_per_window: int = 10,
                           teacher_accuracy: float = 0.9) -> FoldWindows:
    """Scored windows with scores near the annotated fault's direction; SCORE's decision is the argmax.

    Fold k holds out FAULT_RECORDINGS[k]; its training windows come from the other seven recordings.
    Windows are non-overlapping frame runs, so exclusion of evaluation frames is exercised only
    through the held-out recordings' own windows.
    """
    def _windows(fold: int) -> list[ScoredWindow]:
        out = []
        for ri, rec in enumerate(FAULT_RECORDINGS):
            fault = int(recording_spec(rec).fault)
            rng = np.random.default_rng([seed, fold, ri])
            for i in range(windows_per_recording):
                s = rng.uniform(-0.3, 0.3, 4)
                target = fault if rng.random() < teacher_accuracy else int(rng.integers(1, 5))
                s[target - 1] = rng.uniform(0.5, 0.95)
                frames = tuple(range(i * frames_per_window, (i + 1) * frames_per_window))
                out.append(ScoredWindow(i, rec, fold, fault, int(np.argmax(s)) + 1, s.astype(np.float32), frames))
        return out

    def fold_windows(fold: int):
        held = FAULT_RECORDINGS[fold % len(FAULT_RECORDINGS)]
        ws = _windows(fold)
        return [w for w in ws if w.recording != held], [w for w in ws if w.recording == held]

    return fold_windows
