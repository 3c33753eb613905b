"""Language folds built from SCORE sweep records."""
import json

import numpy as np
import pytest

from scorelm.atomic import write_json
from scorelm.errors import DataError
from scorelm.language.evaluate import LanguageEvalConfig, prepare
from scorelm.language.radar_link import fold_windows_from_run
from scorelm.recordings import FAULT_RECORDINGS, RECORDINGS, recording_spec


def _block(recs, n, rng, start=0):
    rows = {"scores": [], "pred": [], "true": [], "recording": [], "start_index": []}
    for rec in recs:
        f = int(recording_spec(rec).fault)
        for i in range(n):
            s = rng.uniform(-0.5, 0.5, 4)
            s[f - 1] = 0.9
            rows["scores"].append(s.tolist()), rows["pred"].append(int(np.argmax(s)) + 1)
            rows["true"].append(f), rows["recording"].append(rec), rows["start_index"].append(start + 10 * i)
    return rows


@pytest.fixture
def run_dir(tmp_path):
    rng = np.random.default_rng(0)
    for target in FAULT_RECORDINGS:
        source = [r.name for r in RECORDINGS if r.name not in ("healthy", target)]
        write_json(tmp_path / "jobs" / f"{target}.json", {
            "done": True, "job": {"method": "score", "overrides": [], "experiment": "primary", "budget": None,
                                  "seed": 0, "target": target},
            "horizons": {"10": _block([target], 6, rng)}, "source_windows": _block(source, 20, rng)})
    return tmp_path


def test_each_fold_trains_on_its_own_source_windows_and_evaluates_its_target(run_dir):
    fw = fold_windows_from_run(run_dir)
    for k, target in enumerate(FAULT_RECORDINGS):
        train, ev = fw(k)
        assert {w.recording for w in ev} == {target} and all(w.fold == k for w in ev)
        assert target not in {w.recording for w in train}
        assert all(len(w.frames) == 10 for w in train + ev)


def test_prepare_gives_75_questions_on_24_windows_from_the_records(run_dir):
    prep = prepare(fold_windows_from_run(run_dir), LanguageEvalConfig.for_profile("paper"))
    assert len(prep.questions) == 75
    assert len({q.window.key for q in prep.questions}) == 24
    ev_frames = {(w.recording, f) for ws in prep.eval_windows.values() for w in ws for f in w.frames}
    for ws in prep.train_windows.values():
        assert len(ws) == 40
        assert not any((w.recording, f) in ev_frames for w in ws for f in w.frames)


def test_a_run_without_score_records_is_refused(tmp_path):
    with pytest.raises(DataError, match="no primary SCORE records"):
        fold_windows_from_run(tmp_path)


def test_lm_evaluate_runs_the_projector_only_comparison_from_run_records(run_dir, tiny_backbone_dir):
    from typer.testing import CliRunner

    from scorelm.cli import app

    res = CliRunner().invoke(app, ["lm", "evaluate", "--run", str(run_dir), "--backbone", str(tiny_backbone_dir),
                                   "--profile", "ci", "--projector-only"])
    assert res.exit_code == 0, res.output
    table = (run_dir / "language" / "language_tables.md").read_text()
    assert "| Measure | adapted | lora_removed | renderer | guarded | projector_only |" in table
    assert (run_dir / "language" / "checkpoints" / "projector_only" / "fold1" / "interface.json").is_file()


def test_lm_evaluate_runs_the_confirmation_set_and_a_chosen_projector_variant(run_dir, tiny_backbone_dir):
    from typer.testing import CliRunner

    from scorelm.cli import app
    from scorelm.language.evaluate import CONFIRMATION_TITLE

    res = CliRunner().invoke(app, ["lm", "evaluate", "--run", str(run_dir), "--backbone", str(tiny_backbone_dir),
                                   "--profile", "ci", "--no-maintenance", "--confirmation", "--projector-study",
                                   "--projector-variants", "standardised-mlp", "--transform", "standardised"])
    assert res.exit_code == 0, res.output
    out = run_dir / "language"
    table = (out / "language_tables.md").read_text()
    assert CONFIRMATION_TITLE in table and "| standardised | Full MLP |" in table
    assert (out / "confirmation_summary.json").is_file() and not (out / "maintenance_summary.json").exists()
    conf = json.loads((out / "confirmation_summary.json").read_text())
    assert conf["projector_config"]["transform"] == "standardised"
    # the study's standardised-MLP row is the maintenance interface itself: its checkpoints are reused
    assert (out / "checkpoints" / "maintenance" / "fold0" / "interface.json").is_file()
    assert not (out / "checkpoints" / "projector").exists()
    bad = CliRunner().invoke(app, ["lm", "evaluate", "--run", str(run_dir), "--backbone", str(tiny_backbone_dir),
                                   "--profile", "ci", "--projector-study", "--projector-variants", "tanh-mlp"])
    assert bad.exit_code != 0 and "--projector-variants" in bad.output
    bad = CliRunner().invoke(app, ["lm", "evaluate", "--run", str(run_dir), "--backbone", str(tiny_backbone_dir),
                                   "--profile", "ci", "--transform", "tanh"])
    assert bad.exit_code != 0 and "--transform" in bad.output


def test_lm_evaluate_runs_the_rank_study_from_run_records_and_refuses_bad_ranks(run_dir, tiny_backbone_dir):
    from typer.testing import CliRunner

    from scorelm.cli import app
    from scorelm.language.evaluate import RANK_TITLE

    res = CliRunner().invoke(app, ["lm", "evaluate", "--run", str(run_dir), "--backbone", str(tiny_backbone_dir),
                                   "--profile", "ci", "--no-maintenance", "--rank-study", "--ranks", "2,4"])
    assert res.exit_code == 0, res.output
    out = run_dir / "language"
    summary = json.loads((out / "rank_summary.json").read_text())
    assert [r["lora_rank"] for r in summary["rows"]] == [2, 4] and summary["questions"] == "diagnosis"
    assert RANK_TITLE in (out / "language_tables.md").read_text()
    assert not (out / "maintenance_summary.json").exists()
    for ranks in ("2,2", "0", "two"):
        bad = CliRunner().invoke(app, ["lm", "evaluate", "--run", str(run_dir), "--backbone", str(tiny_backbone_dir),
                                       "--profile", "ci", "--no-maintenance", "--rank-study", "--ranks", ranks])
        assert bad.exit_code != 0 and "--ranks" in bad.output, ranks
