"""The command line on the ci campaign, including a TI raw capture written in the cascade format."""
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from scorelm.cli import app
from scorelm.io.cascade import write_cascade_capture
from scorelm.pipeline import load_campaign

runner = CliRunner(mix_stderr=False) if "mix_stderr" in CliRunner.__init__.__code__.co_varnames else CliRunner()


def test_info_prints_the_paper_parameter_counts():
    res = runner.invoke(app, ["info"])
    assert res.exit_code == 0, res.output
    assert "38,880" in res.output and "39,520" in res.output and "16,256" in res.output
    assert "39,136" in res.output and "16,512" in res.output    # rx_spread tokens: 4 more inputs x 64 = +256
    assert "39,200" in res.output and "16,576" in res.output    # rx_spread + tx_spread tokens: 5 more inputs
    assert "numpy_simd" in res.output and "blas" in res.output       # the machine's rounding make-up


def test_info_names_the_fit_device_and_an_unusable_one_without_failing(monkeypatch):
    monkeypatch.setenv("SCORELM_DEVICE", "cpu")
    res = runner.invoke(app, ["info"])
    assert res.exit_code == 0 and "fit device (SCORELM_DEVICE)" in res.output and "cpu (torch" in res.output
    monkeypatch.setenv("SCORELM_DEVICE", "tpu")
    res = runner.invoke(app, ["info"])
    assert res.exit_code == 0 and "unusable: SCORELM_DEVICE must be" in res.output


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


def test_a_fused_bundle_diagnoses_with_the_mean_of_both_readouts_and_names_each_parts_decision(ci_tokens, tmp_path):
    bundle = tmp_path / "fused"
    res = runner.invoke(app, ["train", "--recordings", str(ci_tokens), "--out", str(bundle), "--profile", "ci",
                              "--readout", "fused"])
    assert res.exit_code == 0, res.output
    assert "SCORE + raw readout (fused) bundle" in res.output
    res = runner.invoke(app, ["diagnose", str(ci_tokens), "--bundle", str(bundle), "--json", "--recording",
                              "blockage1", "--no-antennas"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout)
    assert rows
    for r in rows:
        assert r["readout"] == "fused" and set(r["parts"]) == {"score", "raw_readout"}
        for f, v in r["scores"].items():
            assert np.isclose(v, (r["parts"]["score"]["scores"][f] + r["parts"]["raw_readout"]["scores"][f]) / 2)
        assert r["decision"] == max(r["scores"], key=r["scores"].get)
    res = runner.invoke(app, ["diagnose", str(ci_tokens), "--bundle", str(bundle), "--recording", "blockage1",
                              "--no-antennas"])
    assert res.exit_code == 0 and "(fused) diagnosis" in res.output and "Fused scores: the mean" in res.output
    res = runner.invoke(app, ["train", "--recordings", str(ci_tokens), "--out", str(tmp_path / "x"), "--profile",
                              "ci", "--readout", "median"])
    assert res.exit_code != 0 and "--readout must be one of score, fused" in res.output + res.stderr
    assert not (tmp_path / "x").exists()                   # refused before anything is read or written


def _tiny_interface(backbone_dir, folder):
    """A language interface on the tiny test backbone, trained two updates on one window per fault; saved to
    ``folder``, which is returned."""
    from scorelm.language.backbone import load_backbone
    from scorelm.language.projector import ProjectorConfig
    from scorelm.language.qa_data import ScoredWindow, build_training_pairs
    from scorelm.language.train import LMTrainConfig, save_interface, train_interface

    tiny = load_backbone(str(backbone_dir))
    windows = [ScoredWindow(f"{f}", "vibration1", 0, f, f, np.eye(4, dtype=np.float32)[f - 1], (f,))
               for f in range(1, 5)]
    iface = train_interface(tiny, build_training_pairs(windows), ProjectorConfig(tiny.d_model, hidden=(16, 32)),
                            LMTrainConfig(epochs=1, lr=1e-2, max_updates=2, grad_accum=1), "t")
    save_interface(iface, folder)
    return folder


def test_ask_with_a_fused_bundle_names_the_fused_decision_and_warns_the_interface_read_scores_alone(
        ci_tokens, tiny_backbone_dir, tmp_path):
    from scorelm.language.guard import guard_answer
    from scorelm.language.qa_data import EVAL_QUESTIONS

    bundle = tmp_path / "fused"
    res = runner.invoke(app, ["train", "--recordings", str(ci_tokens), "--out", str(bundle), "--profile", "ci",
                              "--readout", "fused"])
    assert res.exit_code == 0, res.output
    _tiny_interface(tiny_backbone_dir, tmp_path / "interface")
    question = EVAL_QUESTIONS[0]
    res = runner.invoke(app, ["ask", str(ci_tokens), question, "--bundle", str(bundle), "--interface",
                              str(tmp_path / "interface"), "--backbone", str(tiny_backbone_dir), "--recording",
                              "blockage1", "--max-new-tokens", "12"])
    assert res.exit_code == 0, res.output
    out = " ".join(res.stdout.split())
    (row, *_) = json.loads(runner.invoke(app, ["diagnose", str(ci_tokens), "--bundle", str(bundle), "--json",
                                               "--recording", "blockage1", "--no-antennas"]).stdout)
    assert f"fused (SCORE + raw readout) decision {row['decision']}" in out
    assert "it was trained on SCORE's own, and the guard keeps the decision" in out
    decision = ["vibration", "misalignment", "blockage", "degradation"].index(row["decision"]) + 1
    assert " ".join(guard_answer("", decision, question).text.split()) in out      # the fused decision's guidance


def test_token_stores_carry_the_evidence_channel_through_train_and_diagnose(ci_campaign, ci_tokens, raw_bundle,
                                                                            tmp_path):
    import shutil

    import h5py

    bundle = tmp_path / "bundle"
    res = runner.invoke(app, ["train", "--recordings", str(ci_tokens), "--out", str(bundle), "--profile", "ci"])
    assert res.exit_code == 0, res.output
    assert (bundle / "antennas.json").is_file() and "antenna reference" in res.output
    from_stores, from_raw = (json.loads((b / "antennas.json").read_text()) for b in (bundle, raw_bundle))
    np.testing.assert_allclose(from_stores["level_db"], from_raw["level_db"], rtol=0, atol=1e-9)
    assert from_stores["n_frames"] == from_raw["n_frames"]
    res = runner.invoke(app, ["diagnose", str(ci_tokens), "--bundle", str(bundle), "--json", "--recording",
                              "degradation1"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout)
    foil = sorted(r + 1 for r in load_campaign(ci_campaign).recording_summary("degradation1")["foil_rx"])
    assert rows and all(sorted(r["antennas"]["attenuated_rx"]) == foil for r in rows)
    old = tmp_path / "old_tokens"                   # stores written before they held levels
    shutil.copytree(ci_tokens, old)
    for p in old.glob("*.tokens.h5"):
        with h5py.File(p, "a") as f:
            del f["antenna_levels"]
    res = runner.invoke(app, ["diagnose", str(old), "--bundle", str(bundle), "--json", "--recording", "degradation1"])
    assert res.exit_code == 0, res.output
    assert "antennas" not in json.loads(res.stdout)[0]
    res = runner.invoke(app, ["train", "--recordings", str(old), "--out", str(bundle), "--profile", "ci"])
    assert res.exit_code == 0 and "no antenna reference" in res.output and "extract the token stores again" in res.output
    assert not (bundle / "antennas.json").exists()          # the earlier fit's reference does not outlive it


@pytest.fixture(scope="module")
def raw_bundle(ci_campaign, tmp_path_factory):
    """A ci SCORE bundle trained on the raw campaign, so it carries the antennas' healthy reference."""
    bundle = tmp_path_factory.mktemp("raw") / "bundle"
    res = runner.invoke(app, ["train", "--recordings", str(ci_campaign), "--out", str(bundle), "--profile", "ci",
                              "--workers", "1"])
    assert res.exit_code == 0, res.output
    return bundle


def _capture(ci_campaign, folder, recording: str, n: int = 11):
    """The first ``n`` frames of a ci recording written as a TI cascade capture; returns (folder, campaign)."""
    camp = load_campaign(ci_campaign)
    write_cascade_capture(folder, [camp.read(recording, i) for i in range(n)], camp.profile, camp.geometry)
    return folder, camp


def test_a_bundle_trained_on_raw_input_names_the_foiled_receivers_of_a_ti_capture(ci_campaign, raw_bundle, tmp_path):
    bundle = raw_bundle
    assert (bundle / "antennas.json").is_file()
    cap, camp = _capture(ci_campaign, tmp_path / "deg1_capture", "degradation1")
    foil = sorted(r + 1 for r in camp.recording_summary("degradation1")["foil_rx"])
    res = runner.invoke(app, ["diagnose", str(cap), "--bundle", str(bundle), "--json", "--workers", "1"])
    assert res.exit_code == 0, res.output
    (row,) = json.loads(res.stdout)
    assert sorted(row["antennas"]["attenuated_rx"]) == foil and row["antennas"]["attenuated_tx"] == []
    res = runner.invoke(app, ["diagnose", str(cap), "--bundle", str(bundle), "--json", "--no-antennas"])
    assert "antennas" not in json.loads(res.stdout)[0]


def test_ask_answers_a_ti_capture_guarded_from_a_saved_backbone_and_interface(ci_campaign, raw_bundle,
                                                                             tiny_backbone_dir, tmp_path):
    """The whole user path: a backbone folder on disk, a trained interface checkpoint, a SCORE bundle and a
    raw capture; the printed answer is the guard's, and the measured antenna step names the foiled receivers."""
    from scorelm.language.guard import guard_answer
    from scorelm.language.qa_data import EVAL_QUESTIONS

    backbone = tiny_backbone_dir
    _tiny_interface(backbone, tmp_path / "interface")
    cap, camp = _capture(ci_campaign, tmp_path / "deg1_capture", "degradation1")
    question = EVAL_QUESTIONS[0]
    res = runner.invoke(app, ["ask", str(cap), question, "--bundle", str(raw_bundle), "--interface",
                              str(tmp_path / "interface"), "--backbone", str(backbone), "--max-new-tokens", "12",
                              "--workers", "1"])
    assert res.exit_code == 0, res.output
    out = " ".join(res.stdout.split())                          # undo the console's line wrapping
    assert "SCORE decision" in out and "measured, not generated" in out
    (row,) = json.loads(runner.invoke(app, ["diagnose", str(cap), "--bundle", str(raw_bundle), "--json",
                                            "--workers", "1"]).stdout)
    decision = ["vibration", "misalignment", "blockage", "degradation"].index(row["decision"]) + 1
    assert f"SCORE decision {row['decision']}" in out
    # a 12-token answer from a two-update tiny model never passes the guard: the printed text is its guidance
    assert " ".join(guard_answer("", decision, question).text.split()) in out
    foil = sorted(r + 1 for r in camp.recording_summary("degradation1")["foil_rx"])
    assert all(f"RX{r}" in out for r in (foil[0], foil[-1]))
    res = runner.invoke(app, ["ask", str(cap), "Is the vibration sensor fine?", "--bundle", str(raw_bundle),
                              "--interface", str(tmp_path / "interface"), "--backbone", str(backbone)])
    assert res.exit_code != 0                                  # a question naming a fault label is refused


def test_the_antennas_command_prints_the_validation_table_and_names_a_missing_input(ci_campaign, ci_tokens, tmp_path):
    res = runner.invoke(app, ["antennas", "--input", str(ci_campaign), "--out", str(tmp_path / "rx"),
                              "--window", "5", "--max-frames", "12", "--workers", "1"])
    assert res.exit_code == 0, res.output
    assert "| degradation1 |" in res.stdout and (tmp_path / "rx" / "antennas.json").is_file()
    res = runner.invoke(app, ["antennas", "--input", str(ci_campaign), "--tokens", str(ci_tokens), "--out",
                              str(tmp_path / "st"), "--window", "5", "--max-frames", "12"])
    assert res.exit_code == 0, res.output
    assert not (tmp_path / "st" / "levels").exists()            # the stores' levels, no raw frame read
    same = [json.loads((tmp_path / d / "antennas.json").read_text())["recordings"] for d in ("rx", "st")]
    assert same[0] == same[1]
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
    assert "Capture geometry" in report and "capture geometry: held-out capture nearest its source twin, encoded" \
        in " ".join(res.output.split())
    assert "Simultaneous faults" in report and "simultaneous faults: source readout" in " ".join(res.output.split())
    assert "blockage1+degradation1: both faults named by the scores alone" in " ".join(res.output.split())


def test_extract_with_a_detector_setting_records_it_and_gives_other_tokens(tmp_path):
    import json

    from scorelm.io.stores import load_frameset
    from scorelm.pipeline import write_campaign
    from scorelm.protocol.sweep import data_identity

    camp = write_campaign(tmp_path / "campaign", "ci", seed=0, recordings=["healthy"])
    for name, extra in (("paper", []), ("strict", ["--frontend", "threshold_db=30", "--frontend", "neighbourhood=5"])):
        res = runner.invoke(app, ["extract", "--input", str(camp), "--out", str(tmp_path / name), "--workers", "1",
                                  *extra])
        assert res.exit_code == 0, res.output
    paper, strict = load_frameset(tmp_path / "paper"), load_frameset(tmp_path / "strict")
    assert json.loads(strict.meta["frontend"])["threshold_db"] == 30.0
    assert json.loads(strict.meta["frontend"])["neighbourhood"] == 5
    assert json.loads(paper.meta["frontend"])["threshold_db"] == 12.0
    assert strict.mask.sum() < paper.mask.sum()                 # a stricter detector keeps fewer peaks
    assert data_identity(strict) != data_identity(paper)
    bad = runner.invoke(app, ["extract", "--input", str(camp), "--out", str(tmp_path / "bad"),
                              "--frontend", "threshold=30"])
    flat = lambda out: " ".join(out.replace("│", " ").split())          # the error box wraps long lines
    assert bad.exit_code != 0 and "no field 'threshold'" in flat(bad.output) and not (tmp_path / "bad").exists()
    bad = runner.invoke(app, ["extract", "--input", str(camp), "--out", str(tmp_path / "bad"),
                              "--frontend", "neighbourhood=4"])
    assert bad.exit_code != 0 and "neighbourhood must be odd" in flat(bad.output)


@pytest.mark.parametrize("settings,field,value,paper", [(("device_order=fixed",), "device_order", "fixed", "sorted"),
                                                        (("rx_spread=true", "tx_spread=true"), "rx_spread", True, False),
                                                        (("rx_phase_reference=strongest_peak",), "rx_phase_reference",
                                                         "strongest_peak", "absolute")])
def test_a_bundle_keeps_its_front_end_settings_and_diagnose_refuses_stores_of_other_settings(ci_campaign, ci_tokens,
                                                                                             tmp_path, settings, field,
                                                                                             value, paper):
    from scorelm.methods.score.bundle import bundle_frontend, load_bundle

    fixed = tmp_path / "fixed_tokens"
    res = runner.invoke(app, ["extract", "--input", str(ci_campaign), "--out", str(fixed), "--workers", "1"]
                        + [arg for s in settings for arg in ("--frontend", s)])
    assert res.exit_code == 0, res.output
    bundle = tmp_path / "bundle"
    res = runner.invoke(app, ["train", "--recordings", str(fixed), "--out", str(bundle), "--profile", "ci"])
    assert res.exit_code == 0, res.output
    assert getattr(bundle_frontend(bundle), field) == value
    if field == "rx_spread":                                  # 4 receiver spreads + the TX spread: 54 -> 59 inputs
        assert bundle_frontend(bundle).tx_spread is True and load_bundle(bundle).encoder.cfg.descriptor_width == 59
    flat = lambda out: " ".join(out.replace("│", " ").split())          # the error box wraps long lines
    res = runner.invoke(app, ["diagnose", str(ci_tokens), "--bundle", str(bundle), "--json", "--recording", "blockage1"])
    out = flat(res.output + (res.stderr if hasattr(res, "stderr") else ""))
    assert res.exit_code != 0 and f"{field}={paper}" in out and f"{field}={value}" in out
    # raw input runs through the bundle's own front end: the same scores as its stores
    by_stores, by_raw = (runner.invoke(app, ["diagnose", str(src), "--bundle", str(bundle), "--json", "--recording",
                                             "blockage1", "--workers", "1", "--no-antennas"])
                         for src in (fixed, ci_campaign))
    assert by_stores.exit_code == 0 and by_raw.exit_code == 0, by_stores.output + by_raw.output
    a, b = json.loads(by_stores.stdout), json.loads(by_raw.stdout)
    assert len(a) == len(b) > 0
    for x, y in zip(a, b):
        assert x["decision"] == y["decision"]
        np.testing.assert_allclose(list(x["scores"].values()), list(y["scores"].values()), atol=1e-5)


def test_evaluate_shows_a_fitting_jobs_epochs_and_times_only_the_epochs_after_its_first_report():
    from scorelm.cli.common import _EpochTasks
    from scorelm.console_progress import LineProgress
    from scorelm.protocol.sweep import Job

    lines, clock = [], iter(range(0, 10_000, 60))
    progress = LineProgress(lines.append, min_interval_s=0.0, clock=lambda: float(next(clock)))
    tasks = _EpochTasks(progress)
    job = Job("rdcnn", "blockage1", 3, "paper")
    for done in (36, 37, 38):                       # a fit resumed after 35 of 60 epochs, one clock tick per epoch
        tasks(job, done, 60)
    assert progress.tasks[0]["start_completed"] == 36   # epoch 36 ended before the task's clock started
    assert "36/60" in lines[0] and "eta" not in lines[0]
    # two epochs timed over two ticks of 60 s: 22 epochs left at 60 s each
    assert "38/60" in lines[-1] and "fit rdcnn blockage1 s3: epoch" in lines[-1] and "eta 22m00s" in lines[-1]
    tasks.close(job)
    assert job not in tasks.tasks


def test_a_recordings_task_starts_at_its_first_report_and_times_only_the_frames_after_it():
    from scorelm.cli.common import _RecordingBars
    from scorelm.console_progress import LineProgress

    lines, clock = [], iter(range(0, 10_000, 10))
    progress = LineProgress(lines.append, min_interval_s=0.0, clock=lambda: float(next(clock)))
    bars = _RecordingBars(progress, "extract")
    for done in (50, 100, 150):                     # one chunk of 50 frames per 10-s clock tick
        bars("healthy", done, 200)
    assert "50/200" in lines[0] and "eta" not in lines[0]
    assert "150/200" in lines[-1] and "eta 0m10s" in lines[-1]   # 100 frames timed in 20 s: the last 50 take 10 s


def test_bad_input_at_the_command_line_prints_the_message_without_a_traceback(tmp_path):
    import subprocess
    import sys

    missing = tmp_path / "no_tokens"
    res = subprocess.run([sys.executable, "-m", "scorelm.cli", "summary", "--tokens", str(missing)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 1
    assert "Error:" in res.stderr and "no_tokens" in res.stderr and ".tokens.h5" in res.stderr
    assert "Traceback" not in res.stderr + res.stdout and not missing.exists()


def test_radr_dataset_names_are_given_as_role_equals_name_and_a_bad_one_is_refused(ci_campaign, tmp_path):
    from typer.testing import CliRunner

    from scorelm.cli import app
    from scorelm.cli.common import _radr_keys

    assert _radr_keys([]) is None
    assert _radr_keys(["iq=cube_data", " capture = cap "]) == {"iq": "cube_data", "capture": "cap"}
    for bad in (["cube_data"], ["nosuch=x"], ["iq="]):
        res = CliRunner().invoke(app, ["extract", "--input", str(ci_campaign), "--out", str(tmp_path / "t"),
                                       "--radr-key", bad[0]])
        assert res.exit_code == 2 and "ROLE=NAME" in " ".join(res.output.split()), res.output
    res = CliRunner().invoke(app, ["extract", "--input", str(ci_campaign), "--out", str(tmp_path / "t"),
                                   "--radr-key", "iq=cube_data"])        # a campaign is not a Rad-R cache
    assert res.exit_code != 0 and "Rad-R cache only" in " ".join(str(res.exception).split())
    assert not (tmp_path / "t").exists()
