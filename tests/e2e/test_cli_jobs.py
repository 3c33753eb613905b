"""The evaluate command's job grid: experiments, label budgets and resamples."""
from scorelm.cli.evaluation import _jobs
from scorelm.protocol.budgets import BUDGETS, N_RESAMPLES

TARGETS = ["vibration1", "blockage2"]


def test_default_label_grid_is_every_budget_with_five_resamples_and_one_all_window_job():
    jobs = _jobs(["coral"], ["labels"], [0], "ci", TARGETS)
    per_target = (len(BUDGETS) - 1) * N_RESAMPLES + 1
    assert len(jobs) == per_target * len(TARGETS)
    assert {j.budget for j in jobs} == set(BUDGETS)
    assert all(j.resample == 0 for j in jobs if j.budget is None)


def test_restricted_label_grid_keeps_only_the_given_budgets_and_resamples():
    jobs = _jobs(["coral", "score"], ["labels"], [0, 1], "ci", TARGETS, budgets=(1, 5), resamples=2)
    assert {j.budget for j in jobs} == {1, 5}
    assert {j.resample for j in jobs} == {0, 1}
    assert len(jobs) == 2 * 2 * 2 * 2 * len(TARGETS)


def test_primary_and_ablations_are_unaffected_by_the_label_grid():
    a = _jobs(["score"], ["primary", "ablations"], [0], "ci", TARGETS)
    b = _jobs(["score"], ["primary", "ablations"], [0], "ci", TARGETS, budgets=(1,), resamples=1)
    assert [j.key for j in a] == [j.key for j in b]
    assert {j.experiment for j in a} == {"primary"} and len(a) == 4 * len(TARGETS)


def test_ablations_can_be_restricted_to_named_variants_in_the_given_order():
    jobs = _jobs(["score"], ["ablations"], [0], "ci", TARGETS, variants=("no_legacy", "physical_only"))
    assert [dict(j.overrides)["variant"] for j in jobs] == ["no_legacy"] * 2 + ["physical_only"] * 2
    assert _jobs(["coral"], ["ablations"], [0], "ci", TARGETS, variants=("no_legacy",)) == []


def test_evaluate_rejects_an_unknown_ablation_variant(tmp_path):
    from typer.testing import CliRunner

    from scorelm.cli import app

    res = CliRunner().invoke(app, ["evaluate", "--experiments", "ablations", "--variants", "full",
                                   "--tokens", str(tmp_path), "--out", str(tmp_path / "run")])
    assert res.exit_code != 0 and "--variants" in res.output
    assert not (tmp_path / "run").exists()


def test_a_raw_readout_coordinate_group_runs_only_for_the_raw_readout_and_only_when_named(tmp_path):
    from typer.testing import CliRunner

    from scorelm.cli import app

    jobs = _jobs(["score", "raw_readout"], ["ablations"], [0], "ci", TARGETS,
                 variants=("physical_only", "only_device_amplitudes"))
    assert [(j.method, dict(j.overrides)["variant"]) for j in jobs] == (
        [("score", "physical_only")] * 2 + [("raw_readout", "physical_only")] * 2
        + [("raw_readout", "only_device_amplitudes")] * 2)
    assert not any(dict(j.overrides)["variant"].startswith("only_")
                   for j in _jobs(["raw_readout"], ["ablations"], [0], "ci", TARGETS))
    res = CliRunner().invoke(app, ["evaluate", "--experiments", "ablations", "--variants", "only_radome",
                                   "--tokens", str(tmp_path), "--out", str(tmp_path / "run")])
    assert res.exit_code != 0 and "only_device_amplitudes" in res.output and not (tmp_path / "run").exists()


def test_the_ablation_lists_are_the_encoders_variants_other_than_full():
    from scorelm.cli.evaluation import ABLATIONS, MIXER_ABLATIONS
    from scorelm.methods.score.encoder import MIXER_VARIANTS, PAPER_VARIANTS, VARIANTS

    assert ABLATIONS == tuple(v for v in PAPER_VARIANTS if v != "full")
    assert MIXER_ABLATIONS == MIXER_VARIANTS
    assert ABLATIONS + MIXER_ABLATIONS == tuple(v for v in VARIANTS if v != "full")


def test_the_default_ablations_are_the_papers_and_mixer_swaps_are_opt_in():
    default = {dict(j.overrides)["variant"] for j in _jobs(["score"], ["ablations"], [0], "ci", TARGETS)}
    assert default == {"physical_only", "temporal_only", "no_legacy"}
    jobs = _jobs(["score"], ["ablations"], [0], "ci", TARGETS, variants=("gru", "non_selective"))
    assert [dict(j.overrides)["variant"] for j in jobs] == ["gru"] * 2 + ["non_selective"] * 2


def test_the_printed_primary_table_keeps_a_variant_label_whole(tmp_path, monkeypatch):
    """Method labels like score[variant=gru] hold brackets, which the console must not take for markup."""
    from rich.console import Console

    from scorelm.cli import evaluation as cli
    from scorelm.protocol import report

    row = {"method": "score[variant=gru]", "profile": "quick", "seeds": 2, "folds": 8, "recall_10": (50.0, 1.0),
           "ba_10": (50.0, 1.0), "f1_10": (40.0, 1.0), "n_params": 38_749}
    monkeypatch.setattr(report, "primary_rows", lambda records: [row])
    monkeypatch.setattr(cli, "console", Console(record=True, width=200))
    cli._print_primary(tmp_path)
    text = cli.console.export_text()
    assert "score[variant=gru]" in text
    # the same cells as the report's primary table, profile included
    assert all(report.format_cell(c) in text for c in report.primary_table([row])[2][0])
    assert "quick" in text and "50.00 (1.00)" in text and "38749" in text


def test_evaluate_rejects_an_unknown_method_by_name_before_writing_anything(tmp_path):
    from typer.testing import CliRunner

    from scorelm.cli import app

    res = CliRunner().invoke(app, ["evaluate", "--methods", "score,nosuch", "--tokens", str(tmp_path),
                                   "--out", str(tmp_path / "run")])
    assert res.exit_code == 2 and "nosuch" in res.output and "rdcnn" in res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)
    assert not (tmp_path / "run").exists()


def test_evaluate_notes_records_that_ran_another_recipe_and_refits_them_when_asked(ci_tokens, tmp_path):
    import json

    from typer.testing import CliRunner

    from scorelm.cli import app

    args = ["evaluate", "--methods", "centroid", "--tokens", str(ci_tokens), "--out", str(tmp_path / "run"),
            "--profile", "ci", "--folds", "vibration1"]
    first = CliRunner().invoke(app, args)
    assert first.exit_code == 0, first.output
    (path,) = (tmp_path / "run" / "jobs").glob("*.json")
    rec = json.loads(path.read_text())
    path.write_text(json.dumps({**rec, "config": {**rec["config"], "profile": "an earlier ci"}}))
    again = CliRunner().invoke(app, args)
    assert again.exit_code == 0, again.output
    said = " ".join(again.output.split())
    assert "note: centroid (ci): 1 done record ran another recipe" in said and "reused;" in said
    assert "note:" not in first.output
    refit = CliRunner().invoke(app, args + ["--refit-changed"])
    assert refit.exit_code == 0, refit.output
    assert "refitted with the current recipe" in " ".join(refit.output.split())
    assert json.loads(path.read_text())["config"] == rec["config"]          # the record is the current recipe's again


def test_an_unknown_profile_fold_or_a_zero_window_is_refused_by_name_before_anything_is_written(ci_tokens, tmp_path):
    from typer.testing import CliRunner

    from scorelm.cli import app

    out = tmp_path / "run"
    cases = [(["simulate", "--profile", "bogus", "--out", str(out)], "unknown profile 'bogus'"),
             (["evaluate", "--tokens", str(ci_tokens), "--out", str(out), "--profile", "bogus"], "unknown profile"),
             (["evaluate", "--tokens", str(ci_tokens), "--out", str(out), "--profile", "ci", "--folds", "nosuch"],
              "unknown recording 'nosuch'"),
             (["evaluate", "--tokens", str(ci_tokens), "--out", str(out), "--profile", "ci", "--folds", "healthy"],
              "not a held-out fault recording"),
             (["diagnose", "--bundle", str(tmp_path / "b"), "--window", "0", str(ci_tokens)], "--window must be at least 1")]
    for args, said in cases:
        res = CliRunner().invoke(app, args)
        assert res.exit_code == 2 and said in " ".join(res.output.split()), (args, res.output)
    assert not out.exists()


def test_fold_names_are_taken_in_any_spelling_the_label_table_knows():
    from scorelm.cli.common import _fold_targets

    assert _fold_targets("all") is None
    assert _fold_targets("yaw1, degrade1,blockage2") == ["misalignment1", "degradation2", "blockage2"]


def test_the_raw_readout_takes_the_papers_input_set_ablations_and_no_mixer_swap():
    jobs = _jobs(["score", "raw_readout"], ["ablations"], [0], "ci", TARGETS, variants=("gru", "physical_only"))
    got = [(j.method, dict(j.overrides)["variant"]) for j in jobs]
    assert got == [("score", "gru")] * 2 + [("score", "physical_only")] * 2 + [("raw_readout", "physical_only")] * 2
    assert jobs[-1].method_label == "raw_readout[variant=physical_only]"


def test_a_recipe_setting_follows_the_variant_in_every_jobs_label_and_a_bad_one_stops_before_any_job(tmp_path):
    from typer.testing import CliRunner

    from scorelm.cli import app

    jobs = _jobs(["score"], ["primary", "ablations"], [0], "ci", ["vibration1"], variants=("physical_only",),
                 recipe=(("ssl_weight", 0.0),))
    assert [j.method_label for j in jobs] == ["score[ssl_weight=0.0]", "score[variant=physical_only,ssl_weight=0.0]"]
    for bad, says in ((["--recipe", "ssl_weight=-1"], "ssl_weight must be >= 0"),
                      (["--methods", "score,rdcnn", "--recipe", "ssl_weight=0"], "'rdcnn' has no such recipe"),
                      (["--recipe", "ssl_weight"], "KEY=VALUE")):
        res = CliRunner().invoke(app, ["evaluate", *bad, "--tokens", str(tmp_path), "--out", str(tmp_path / "run")])
        assert res.exit_code != 0 and says in res.output, res.output
    assert not (tmp_path / "run").exists()


def test_a_competitor_recipe_setting_trains_that_recipe_and_its_record_and_label_carry_it(ci_tokens, tmp_path):
    import json

    from typer.testing import CliRunner

    from scorelm.cli import app

    out = tmp_path / "run"
    res = CliRunner().invoke(app, ["evaluate", "--methods", "rdcnn", "--tokens", str(ci_tokens), "--out", str(out),
                                   "--profile", "ci", "--folds", "vibration1", "--recipe", "epochs=2",
                                   "--recipe", "lr=0.002"])
    assert res.exit_code == 0, res.output
    (path,) = (out / "jobs").glob("*.json")
    rec = json.loads(path.read_text())
    assert rec["method_label"] == "rdcnn[epochs=2,lr=0.002]"
    assert rec["config"]["epochs"] == 2 and rec["config"]["lr"] == 0.002
    said = " ".join(res.output.split())
    assert "2/2 fit rdcnn[epochs=2,lr=0.002] vibration1 s0: epoch" in said and "3/3 fit" not in said   # two epochs ran
    bad = CliRunner().invoke(app, ["evaluate", "--methods", "bdc", "--tokens", str(ci_tokens), "--out",
                                   str(tmp_path / "bad"), "--profile", "ci", "--recipe", "cov_weight=-1"])
    assert bad.exit_code != 0 and "cov_weight must be >= 0" in bad.output
    assert not (tmp_path / "bad").exists()
