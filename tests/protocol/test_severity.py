import json

import numpy as np
import pytest

from scorelm.errors import DataError

from scorelm.methods.score.readout import DirectionalReadout
from scorelm.protocol.severity import (SeverityConfig, order_windows, run_fold, run_severity, section_markdown,
                                       severity_measures, summarise)
from scorelm.protocol.sweep import Job, SweepContext, run_job


def _readout(d: int = 4) -> DirectionalReadout:
    """Healthy centre at 0; fault k (1..4) points along axis k - 1."""
    return DirectionalReadout(np.zeros(d), np.eye(4, d))


def test_projection_and_distance_measure_displacement_from_the_healthy_centre():
    z = np.array([[2.0, 0.0, 0.0, 0.0], [1.0, 3.0, 0.0, 0.0]])
    m = severity_measures(_readout(), z, fault=1)
    assert m["projection"].tolist() == [2.0, 1.0]
    assert np.allclose(m["distance"], [2.0, np.sqrt(10.0)])
    assert severity_measures(_readout(), z, fault=2)["projection"].tolist() == [0.0, 3.0]


def test_a_target_further_along_the_fault_direction_is_called_more_severe_and_scored_against_the_truth():
    src = severity_measures(_readout(), np.array([[1.0, 0, 0, 0], [1.2, 0, 0, 0]]), 1)
    tgt = severity_measures(_readout(), np.array([[2.0, 0, 0, 0], [0.5, 0, 0, 0], [3.0, 0, 0, 0]]), 1)
    right = order_windows(tgt, src, target_more_severe=True)["projection"]
    assert right["source_mean"] == pytest.approx(1.1) and right["more_severe"] == [True, False, True]
    assert right["window_accuracy"] == pytest.approx(2 / 3) and right["capture_call"] is True
    assert right["ratio"] == pytest.approx(2.0 / 1.1)
    wrong = order_windows(tgt, src, target_more_severe=False)["projection"]
    assert wrong["window_accuracy"] == pytest.approx(1 / 3)


def test_off_direction_displacement_moves_the_distance_but_not_the_projection():
    src = severity_measures(_readout(), np.array([[1.0, 0, 0, 0]]), 1)
    tgt = severity_measures(_readout(), np.array([[0.5, 5.0, 0, 0]]), 1)
    calls = order_windows(tgt, src, target_more_severe=True)
    assert calls["projection"]["more_severe"] == [False] and calls["distance"]["more_severe"] == [True]


def test_summary_counts_every_capture_once_and_per_fault():
    def rec(fault, truth, acc, call, seed):
        m = {"window_accuracy": acc, "capture_call": call, "ratio": 1.5}
        before = {"window_accuracy": 1.0, "capture_call": truth, "ratio": 2.0}
        return {"method_label": "score", "seed": seed, "fault": fault, "target_more_severe": truth,
                "n_target_windows": 4, "measures": {"projection": m, "distance": m},
                "input_measures": {"projection": before, "distance": before}}
    records = [rec("blockage", True, 1.0, True, 0), rec("blockage", False, 0.5, True, 0),
               rec("vibration", True, 0.0, False, 1)]
    for r, target in zip(records, ("blockage2", "blockage2", "vibration2")):
        r["target"] = target
    summary = summarise(records)
    assert sorted(summary) == ["score | encoded", "score | input tokens"]
    s = summary["score | encoded"]
    p = s["measures"]["projection"]
    assert s["seeds"] == [0, 1] and p["captures"] == 3 and p["capture_calls_right"] == 1
    assert p["capture_mean"] == pytest.approx(0.5)
    assert p["per_fault"]["blockage"]["captures"] == 2 and p["per_fault"]["blockage"]["window_accuracy"] == 0.75
    inputs = summary["score | input tokens"]
    assert inputs["seeds"] == ["any"] and inputs["captures"] == 2          # seed-free: one record per capture
    md = section_markdown(summary)
    assert "| score | encoded | projection | 0,1 |" in md and "1/3" in md
    assert "| score | input tokens | distance | any |" in md and "2/2" in md


def test_a_healthy_target_is_refused(ci_tokens, tmp_path):
    from scorelm.io.stores import load_frameset

    with pytest.raises(ValueError, match="fault recording"):
        run_fold(load_frameset(ci_tokens), "healthy", 0, SeverityConfig("ci"), tmp_path, tmp_path / "cache")


def test_a_fold_reuses_the_primary_protocols_encoder_and_orders_against_its_source_twin(ci_tokens, tmp_path):
    from scorelm.io.stores import load_frameset

    run_job(Job("score", "blockage1", 0, "ci"), SweepContext(ci_tokens, tmp_path / "run", horizons=(10,)))
    frames = load_frameset(ci_tokens)
    rec, computed = run_fold(frames, "blockage1", 0, SeverityConfig("ci"), tmp_path / "sev", tmp_path / "run" / "encoder_cache")
    assert computed and rec["encoder_from_cache"]                      # the same encoder as the primary job's
    assert rec["source_capture"] == "blockage2" and rec["target_more_severe"] is False
    assert rec["n_target_windows"] == len(rec["predicted"]) == len(rec["measures"]["projection"]["more_severe"]) > 0
    assert rec["n_source_windows"] > 0 and 0 not in rec["predicted"]
    assert len(rec["input_measures"]["distance"]["more_severe"]) == rec["n_target_windows"]
    again, computed = run_fold(frames, "blockage1", 0, SeverityConfig("ci"), tmp_path / "sev", tmp_path / "nowhere")
    assert not computed and again == rec


def test_the_severity_command_writes_records_summary_and_a_report_section(ci_tokens, tmp_path):
    from typer.testing import CliRunner

    from scorelm.cli import app

    res = CliRunner().invoke(app, ["severity", "--tokens", str(ci_tokens), "--run", str(tmp_path / "run"),
                                   "--out", str(tmp_path / "sev"), "--profile", "ci", "--folds", "vibration1",
                                   "--report-dir", str(tmp_path / "report")])
    assert res.exit_code == 0, res.output
    assert "Severity ordering" in res.output and "| score | encoded | projection | 0 |" in res.output
    summary = json.loads((tmp_path / "sev" / "severity.json").read_text())
    assert summary["records"] == ["vibration1__score__s0"] and summary["summary"]["score | encoded"]["captures"] == 1
    assert (tmp_path / "report" / "severity.section.md").read_text().startswith("### Severity ordering")
    res = CliRunner().invoke(app, ["severity", "--tokens", str(ci_tokens), "--out", str(tmp_path / "sev"),
                                   "--profile", "ci", "--folds", "nothing1"])
    assert res.exit_code != 0 and "nothing1" in res.output


def test_run_severity_summarises_every_variant_it_ran(ci_tokens, tmp_path):
    from scorelm.io.stores import load_frameset

    configs = [SeverityConfig("ci"), SeverityConfig("ci", variant="physical_only")]
    s = run_severity(load_frameset(ci_tokens), configs, [0], tmp_path / "sev", tmp_path / "cache", ["blockage2"])
    assert sorted(s) == ["score | encoded", "score | input tokens", "score[variant=physical_only] | encoded",
                         "score[variant=physical_only] | input tokens", "score[variant=physical_only] | variant inputs"]
    assert len(list((tmp_path / "sev" / "folds").glob("*.json"))) == 2
    only = s["score[variant=physical_only] | variant inputs"]          # the descriptors alone: its own readout
    assert only["seeds"] == ["any"] and only["captures"] == 1 and set(only["measures"]) == {"projection", "distance"}
    assert "| score[variant=physical_only] | variant inputs | distance | any |" in section_markdown(s)


def test_the_summary_covers_every_record_the_study_folder_holds_and_refuses_other_campaigns(ci_tokens, tmp_path):
    from scorelm.io.stores import load_frameset

    frames = load_frameset(ci_tokens)
    run_severity(frames, [SeverityConfig("ci")], [0], tmp_path / "sev", tmp_path / "cache", ["vibration1"])
    s = run_severity(frames, [SeverityConfig("ci")], [1], tmp_path / "sev", tmp_path / "cache", ["vibration1"])
    assert s["score | encoded"]["seeds"] == [0, 1] and s["score | encoded"]["captures"] == 2
    path = next((tmp_path / "sev" / "folds").glob("*s0.json"))
    path.write_text(json.dumps({**json.loads(path.read_text()), "data_identity": "elsewhere"}))
    with pytest.raises(DataError, match="other token stores"):
        run_severity(frames, [SeverityConfig("ci")], [1], tmp_path / "sev", tmp_path / "cache", ["vibration1"])


def test_a_damaged_fold_record_is_named(ci_tokens, tmp_path):
    from scorelm.io.stores import load_frameset

    (tmp_path / "sev" / "folds").mkdir(parents=True)
    bad = tmp_path / "sev" / "folds" / "vibration1__score__s0.json"
    bad.write_text('{"done": tr')
    with pytest.raises(DataError, match="vibration1__score__s0.json.*delete it to fit this fold again"):
        run_fold(load_frameset(ci_tokens), "vibration1", 0, SeverityConfig("ci"), tmp_path / "sev", tmp_path / "c")


def test_the_command_line_names_a_damaged_fold_record_without_a_traceback(ci_tokens, tmp_path):
    from typer.testing import CliRunner

    from scorelm.cli import app

    (tmp_path / "sev" / "folds").mkdir(parents=True)
    (tmp_path / "sev" / "folds" / "vibration1__score__s0.json").write_text('{"done": tr')
    res = CliRunner().invoke(app, ["severity", "--tokens", str(ci_tokens), "--run", str(tmp_path / "run"),
                                   "--out", str(tmp_path / "sev"), "--profile", "ci", "--folds", "vibration1"],
                               env={"COLUMNS": "400"})
    assert res.exit_code != 0 and isinstance(res.exception, SystemExit)          # a message, not a traceback
    assert "vibration1__score__s0.json" in res.output and "delete it" in res.output
