import json
from dataclasses import replace

import pytest

from scorelm.language.evaluate import (PROJECTOR_ONLY, LanguageEvalConfig, run_maintenance_evaluation, run_projector_study,
                                       synthetic_fold_windows)
from scorelm.language.train import LMTrainConfig


def test_maintenance_evaluation_writes_every_variant_and_resumes_from_checkpoints(tiny, tmp_path):
    tcfg = LMTrainConfig.for_profile("ci")
    ecfg = LanguageEvalConfig.for_profile("ci")
    fw = synthetic_fold_windows(seed=0, windows_per_recording=6)
    s = run_maintenance_evaluation(tiny, fw, tmp_path, tcfg, ecfg)
    recs = [json.loads(l) for l in (tmp_path / "maintenance_answers.jsonl").read_text().splitlines()]
    assert len(recs) == ecfg.n_questions * 4
    assert {r["variant"] for r in recs} == {"adapted", "lora_removed", "renderer", "guarded"}
    for v in s["variants"].values():
        assert v["n"] == ecfg.n_questions and v["canonical_n"] == len(ecfg.folds) * ecfg.n_windows_per_recording
    assert s["variants"]["renderer"]["agree"] == ecfg.n_questions
    assert s["variants"]["guarded"]["agree"] == ecfg.n_questions  # the guard restores every disagreement
    assert all(r["checkpoint"]["adapter_sha256"] for r in recs if r["variant"] == "adapted")
    table = (tmp_path / "language_tables.md").read_text()
    assert "LoRA vs removed" in table and "Backbone row" in table
    again = run_maintenance_evaluation(tiny, fw, tmp_path, tcfg, ecfg)
    recs2 = [json.loads(l) for l in (tmp_path / "maintenance_answers.jsonl").read_text().splitlines()]
    assert [r["text"] for r in recs2] == [r["text"] for r in recs]
    assert again["folds"][0]["identity"]["adapter_sha256"] == s["folds"][0]["identity"]["adapter_sha256"]


def test_projector_study_trains_every_variant(tiny, tmp_path):
    tcfg = LMTrainConfig(epochs=1, lr=3e-3, max_updates=1, grad_accum=1)
    ecfg = LanguageEvalConfig.for_profile("ci")
    s = run_projector_study(tiny, synthetic_fold_windows(seed=0, windows_per_recording=6), tmp_path, tcfg, ecfg,
                            variants=(("sigmoid", "linear"), ("raw", "mlp")))
    assert [(r["transform"], r["kind"]) for r in s["rows"]] == [("sigmoid", "linear"), ("raw", "mlp")]
    assert all(r["n"] == ecfg.n_diagnosis for r in s["rows"])
    assert "Projector study" in (tmp_path / "language_tables.md").read_text()


def test_projector_only_variant_trains_a_second_interface_whose_adapter_stays_identity(tiny, tmp_path):
    tcfg = LMTrainConfig.for_profile("ci")
    ecfg = LanguageEvalConfig.for_profile("ci")
    fw = synthetic_fold_windows(seed=0, windows_per_recording=6)
    s = run_maintenance_evaluation(tiny, fw, tmp_path, tcfg, ecfg, variants=("adapted", PROJECTOR_ONLY))
    recs = [json.loads(l) for l in (tmp_path / "maintenance_answers.jsonl").read_text().splitlines()]
    alone = [r for r in recs if r["variant"] == PROJECTOR_ONLY]
    adapted = [r for r in recs if r["variant"] == "adapted"]
    assert [r["qid"] for r in alone] == [r["qid"] for r in adapted] and len(alone) == ecfg.n_questions
    assert s["variants"][PROJECTOR_ONLY]["n"] == ecfg.n_questions
    for f in ecfg.folds:
        meta = s["folds"][f][PROJECTOR_ONLY]
        assert meta["checks"]["adapter_is_identity"]
        assert meta["identity"]["projector_sha256"] != s["folds"][f]["identity"]["projector_sha256"]
    assert (tmp_path / "checkpoints" / PROJECTOR_ONLY / "fold0" / "interface.json").is_file()
    assert "projector_only" in (tmp_path / "language_tables.md").read_text()


def test_answered_folds_are_reused_on_resume_and_a_changed_cap_answers_again(tiny, tmp_path, monkeypatch):
    import scorelm.language.evaluate as ev

    tcfg = LMTrainConfig.for_profile("ci")
    ecfg = LanguageEvalConfig.for_profile("ci")
    fw = synthetic_fold_windows(seed=0, windows_per_recording=6)
    first = run_maintenance_evaluation(tiny, fw, tmp_path, tcfg, ecfg, variants=("adapted", "renderer"))
    assert sorted(p.name for p in (tmp_path / "answers").iterdir()) == [f"maintenance_fold{f}.jsonl"
                                                                        for f in ecfg.folds]

    def no_generation(*a, **k):
        raise AssertionError("an answered fold was generated again")

    monkeypatch.setattr(ev, "generate_answer", no_generation)
    again = run_maintenance_evaluation(tiny, fw, tmp_path, tcfg, ecfg, variants=("adapted", "renderer"))
    assert again["variants"] == first["variants"]
    with pytest.raises(AssertionError, match="generated again"):
        run_maintenance_evaluation(tiny, fw, tmp_path, tcfg, replace(ecfg, max_new_tokens=ecfg.max_new_tokens + 1),
                                   variants=("adapted", "renderer"))


def test_confirmation_set_is_answered_by_the_maintenance_interfaces_without_retraining(tiny, tmp_path, monkeypatch):
    import scorelm.language.evaluate as ev
    from scorelm.language.evaluate import CONFIRMATION_TITLE, run_confirmation_evaluation

    tcfg = LMTrainConfig.for_profile("ci")
    ecfg = LanguageEvalConfig.for_profile("ci")
    fw = synthetic_fold_windows(seed=0, windows_per_recording=6)
    dev = run_maintenance_evaluation(tiny, fw, tmp_path, tcfg, ecfg, variants=("adapted", "renderer"))

    def no_training(*a, **k):
        raise AssertionError("a fold interface was trained again")

    monkeypatch.setattr(ev, "train_interface", no_training)
    s = run_confirmation_evaluation(tiny, fw, tmp_path, tcfg, ecfg)
    recs = [json.loads(l) for l in (tmp_path / "confirmation_answers.jsonl").read_text().splitlines()]
    assert {r["variant"] for r in recs} == {"adapted", "renderer", "guarded"}
    assert len(recs) == 3 * ecfg.n_questions and all(r["qid"].startswith("C") for r in recs)
    dev_windows = {r["window"] for r in (json.loads(l) for l in
                                          (tmp_path / "maintenance_answers.jsonl").read_text().splitlines())}
    assert not dev_windows & {r["window"] for r in recs}
    for f in ecfg.folds:                          # the same checkpoints answered both sets
        assert s["folds"][f]["identity"] == dev["folds"][f]["identity"]
    assert s["variants"]["renderer"]["agree"] == ecfg.n_questions
    assert s["variants"]["guarded"]["agree"] == ecfg.n_questions
    table = (tmp_path / "language_tables.md").read_text()
    assert CONFIRMATION_TITLE in table and "LoRA vs removed" in table   # the development tables are kept
    with pytest.raises(ValueError, match="variants must be among"):
        run_confirmation_evaluation(tiny, fw, tmp_path, tcfg, ecfg, variants=("projector_only",))


def test_rank_train_config_changes_only_rank_and_alpha_keeping_their_ratio():
    from scorelm.language.evaluate import rank_train_config

    base = LMTrainConfig.for_profile("paper")
    for r in (1, 2, 4, 8, 16, 32):
        cfg = rank_train_config(base, r)
        assert (cfg.lora_rank, cfg.lora_alpha / cfg.lora_rank) == (r, base.lora_alpha / base.lora_rank)
        assert replace(cfg, lora_rank=base.lora_rank, lora_alpha=base.lora_alpha) == base
    assert rank_train_config(base, base.lora_rank) == base
    with pytest.raises(ValueError, match="non-integer alpha"):
        rank_train_config(replace(base, lora_rank=3, lora_alpha=4), 2)
    with pytest.raises(ValueError, match=">= 1"):
        rank_train_config(base, 0)


def test_rank_study_trains_each_rank_reuses_the_maintenance_checkpoint_at_the_recipes_rank(tiny, tmp_path):
    from scorelm.language.evaluate import run_rank_study

    tcfg = LMTrainConfig(epochs=1, lr=3e-3, max_updates=1, grad_accum=1)
    ecfg = LanguageEvalConfig.for_profile("ci")
    fw = synthetic_fold_windows(seed=0, windows_per_recording=6)
    m = run_maintenance_evaluation(tiny, fw, tmp_path, tcfg, ecfg, variants=("adapted",))
    s = run_rank_study(tiny, fw, tmp_path, tcfg, ecfg, ranks=(2, tcfg.lora_rank))
    assert [(r["lora_rank"], r["lora_alpha"]) for r in s["rows"]] == [(2, tcfg.lora_alpha // 4), (8, 32)]
    assert all(r["n"] == ecfg.n_diagnosis for r in s["rows"])
    small, base = (r["trainable_parameters"] for r in s["rows"])
    assert 0 < small < base                       # same projector, a rank-2 adapter has fewer parameters
    recs = [json.loads(l) for l in (tmp_path / "rank_answers.jsonl").read_text().splitlines()]
    at_base = [r for r in recs if r["lora_rank"] == tcfg.lora_rank]
    assert {r["checkpoint"]["adapter_sha256"] for r in at_base} <= \
        {m["folds"][f]["identity"]["adapter_sha256"] for f in ecfg.folds}
    assert not (tmp_path / "checkpoints" / "rank" / f"r{tcfg.lora_rank}").exists()
    assert (tmp_path / "checkpoints" / "rank" / "r2" / "fold0" / "interface.json").is_file()
    table = (tmp_path / "language_tables.md").read_text()
    assert "Rank study" in table and "LoRA vs removed" in table
    with pytest.raises(ValueError, match="distinct"):
        run_rank_study(tiny, fw, tmp_path, tcfg, ecfg, ranks=(2, 2))


def test_a_damaged_fold_checkpoint_is_named_not_trained_over(tiny, tmp_path, monkeypatch):
    from scorelm.errors import DataError
    from scorelm.language import evaluate as ev
    from scorelm.language.projector import ProjectorConfig

    train_windows, _ = synthetic_fold_windows(seed=0, windows_per_recording=2)(0)
    folder = tmp_path / "fold0"
    folder.mkdir()
    (folder / "interface.json").write_text("{")
    monkeypatch.setattr(ev, "train_interface", lambda *a, **k: pytest.fail("trained over a damaged checkpoint"))
    with pytest.raises(DataError, match="fold0/interface.json: not readable JSON.*delete its folder"):
        ev.fit_or_load(tiny, train_windows, ProjectorConfig(tiny.d_model, hidden=(16, 32)),
                       LMTrainConfig.for_profile("ci"), folder, "t")


def test_a_damaged_or_short_answers_file_is_answered_again_and_the_others_are_reused(tiny, tmp_path, monkeypatch):
    import scorelm.language.evaluate as ev

    tcfg = LMTrainConfig.for_profile("ci")
    ecfg = LanguageEvalConfig.for_profile("ci")
    fw = synthetic_fold_windows(seed=0, windows_per_recording=6)
    first = run_maintenance_evaluation(tiny, fw, tmp_path, tcfg, ecfg, variants=("adapted",))
    texts = [json.loads(l)["text"] for l in (tmp_path / "maintenance_answers.jsonl").read_text().splitlines()]
    folds = list(ecfg.folds)
    cut = tmp_path / "answers" / f"maintenance_fold{folds[0]}.jsonl"
    cut.write_text(cut.read_text()[:-5])                               # a line cut short: not JSON
    short = tmp_path / "answers" / f"maintenance_fold{folds[-1]}.jsonl"
    lines = short.read_text().splitlines()
    assert json.loads(lines[0])["n_records"] == len(lines) - 1
    short.write_text("\n".join(lines[:-1]) + "\n")                     # a whole answer missing
    answered = []
    real = ev.answer_questions
    monkeypatch.setattr(ev, "answer_questions", lambda iface, qs, *a: answered.append(len(qs)) or real(iface, qs, *a))
    again = run_maintenance_evaluation(tiny, fw, tmp_path, tcfg, ecfg, variants=("adapted",))
    assert len(answered) == (1 if folds[0] == folds[-1] else 2)       # the damaged folds only
    assert [json.loads(l)["text"] for l in (tmp_path / "maintenance_answers.jsonl").read_text().splitlines()] == texts
    keep = ("n", "correct", "agree", "canonical_n")          # the rest holds generation times
    assert {k: again["variants"]["adapted"][k] for k in keep} == {k: first["variants"]["adapted"][k] for k in keep}
    assert json.loads(cut.read_text().splitlines()[0])["n_records"] == len(cut.read_text().splitlines()) - 1
