"""The command line on the ci campaign, including a TI raw capture written in the cascade format."""
import json

import numpy as np
from typer.testing import CliRunner

from scorelm.cli import app
from scorelm.io.cascade import write_cascade_capture
from scorelm.pipeline import load_campaign

runner = CliRunner(mix_stderr=False) if "mix_stderr" in CliRunner.__init__.__code__.co_varnames else CliRunner()


def test_info_prints_the_paper_parameter_counts():
    res = runner.invoke(app, ["info"])
    assert res.exit_code == 0, res.output
    assert "38,880" in res.output and "39,520" in res.output and "16,256" in res.output


def test_train_then_diagnose_a_ti_capture_as_json(ci_campaign, ci_tokens, tmp_path):
    bundle = tmp_path / "bundle"
    res = runner.invoke(app, ["train", "--recordings", str(ci_tokens), "--out", str(bundle), "--profile", "ci"])
    assert res.exit_code == 0, res.output
    camp = load_campaign(ci_campaign)
    cap = tmp_path / "vib2_capture"
    frames = [camp.read("vibration2", i) for i in range(11)]
    write_cascade_capture(cap, frames, camp.profile, camp.geometry)
    res = runner.invoke(app, ["diagnose", str(cap), "--bundle", str(bundle), "--json", "--workers", "1"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout)
    assert len(rows) == 1 and rows[0]["frames"] == 10          # first frame skipped: 10 frames, one window
    r = rows[0]
    assert set(r["scores"]) == {"vibration", "misalignment", "blockage", "degradation"}
    top = sorted(r["scores"].values())
    assert np.isclose(r["margin"], top[-1] - top[-2]) and np.isclose(r["certified_radius"], r["margin"] / 2)


def test_a_bundle_trained_on_raw_input_names_the_foiled_receivers_of_a_ti_capture(ci_campaign, tmp_path):
    bundle = tmp_path / "bundle"
    res = runner.invoke(app, ["train", "--recordings", str(ci_campaign), "--out", str(bundle), "--profile", "ci",
                              "--workers", "1"])
    assert res.exit_code == 0, res.output
    assert (bundle / "antennas.json").is_file()
    camp = load_campaign(ci_campaign)
    foil = sorted(r + 1 for r in camp.recording_summary("degradation1")["foil_rx"])
    cap = tmp_path / "deg1_capture"
    write_cascade_capture(cap, [camp.read("degradation1", i) for i in range(11)], camp.profile, camp.geometry)
    res = runner.invoke(app, ["diagnose", str(cap), "--bundle", str(bundle), "--json", "--workers", "1"])
    assert res.exit_code == 0, res.output
    (row,) = json.loads(res.stdout)
    assert sorted(row["antennas"]["attenuated_rx"]) == foil and row["antennas"]["attenuated_tx"] == []
    res = runner.invoke(app, ["diagnose", str(cap), "--bundle", str(bundle), "--json", "--no-antennas"])
    assert "antennas" not in json.loads(res.stdout)[0]


def test_the_antennas_command_prints_the_validation_table_and_names_a_missing_input(ci_campaign, tmp_path):
    res = runner.invoke(app, ["antennas", "--input", str(ci_campaign), "--out", str(tmp_path / "rx"),
                              "--window", "5", "--max-frames", "12", "--workers", "1"])
    assert res.exit_code == 0, res.output
    assert "| degradation1 |" in res.stdout and (tmp_path / "rx" / "antennas.json").is_file()
    res = runner.invoke(app, ["antennas", "--input", str(tmp_path / "absent"), "--out", str(tmp_path / "rx2")])
    assert res.exit_code != 0 and "absent" in res.output + (res.stderr if hasattr(res, "stderr") else "")


def test_diagnose_reports_a_missing_bundle_clearly(ci_tokens, tmp_path):
    res = runner.invoke(app, ["diagnose", str(ci_tokens), "--bundle", str(tmp_path / "nope")])
    assert res.exit_code != 0
    assert "bundle" in str(res.exception) or "bundle" in res.output


def test_demo_runs_simulate_to_report_on_the_ci_profile(tmp_path):
    res = runner.invoke(app, ["demo", "--profile", "ci", "--out", str(tmp_path / "demo"), "--workers", "2",
                              "--no-language"])
    assert res.exit_code == 0, res.output + repr(res.exception)
    report = (tmp_path / "demo" / "report" / "report.md").read_text()
    assert "| score | ci | 1 | 8 |" in report
    assert len(list((tmp_path / "demo" / "eval" / "jobs").glob("primary__score__*.json"))) == 8
    assert "Per-antenna evidence channel" in report and "antenna evidence: covered receivers found" in res.output
