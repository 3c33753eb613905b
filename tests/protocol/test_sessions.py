"""The independent-session study on the ci campaign: records, resumption, exclusion, session identity."""
import json

import numpy as np
import pytest

from scorelm.errors import DataError
from scorelm.io.stores import load_frameset
from scorelm.methods.score.method import ScoreMethod
from scorelm.protocol import sessions as sessions_mod
from scorelm.protocol.report import write_report
from scorelm.protocol.sessions import SessionPaths, SessionsConfig, build_session_stores, run_sessions

# ci_campaign (seed 0) and ci_tokens come from tests/conftest.py, built once per test session

TARGET = "vibration1"          # vibration2 stays source, so every class has source windows in the ci subset


class Spy:
    """Wraps ScoreMethod.fit: records what each fit saw and whether its IQ reader refuses the target."""

    def __init__(self):
        self.fits: list[dict] = []
        self._fit = ScoreMethod.fit

    def install(self, mp):
        spy = self

        def fit(method, data, seed):
            seen = {"recordings": set(data.frames.recording.tolist()), "source_read": False, "target_refused": False}
            seen["source_read"] = data.frames.iq_reader("healthy", 0) is not None
            try:
                data.frames.iq_reader(TARGET, 0)
            except PermissionError:
                seen["target_refused"] = True
            spy.fits.append(seen)
            return spy._fit(method, data, seed)

        mp.setattr(ScoreMethod, "fit", fit)
        # main-session frames get a raw-IQ reader, so the fit's guard can be exercised
        real = sessions_mod.load_frameset

        def load(folder, recordings=None, iq_source=None):
            fs = real(folder, recordings=recordings)
            if recordings is None:
                fs.iq_reader = lambda rec, i: np.zeros(1)
            return fs

        mp.setattr(sessions_mod, "load_frameset", load)


@pytest.fixture(scope="module")
def study(ci_tokens, tmp_path_factory):
    root = tmp_path_factory.mktemp("sessions")
    paths = SessionPaths(tokens=ci_tokens, out=root / "study", run=root / "run")
    cfg = SessionsConfig(profile="ci", seed=0, sessions=1, folds=(TARGET,), commission_windows=1)
    spy = Spy()
    with pytest.MonkeyPatch.context() as mp:
        spy.install(mp)
        first = run_sessions(cfg, paths)
        record_path = paths.record_path(TARGET, 0)
        first_record = json.loads(record_path.read_text())
        mtime = record_path.stat().st_mtime_ns
        n_fits_first = len(spy.fits)
        again = run_sessions(cfg, paths)                 # resumed: nothing to do
        n_fits_again = len(spy.fits)
        mtime_again = record_path.stat().st_mtime_ns
        forced = run_sessions(cfg, paths, force=True)    # refit from the run's encoder cache
    return {"paths": paths, "cfg": cfg, "spy": spy, "first": first, "first_record": first_record,
            "again": again, "forced": forced, "forced_record": json.loads(record_path.read_text()),
            "fits": (n_fits_first, n_fits_again), "mtimes": (mtime, mtime_again)}


def test_fold_record_holds_scores_and_gate_decisions_for_every_session_recording(study):
    rec = study["first_record"]
    assert rec["done"] and rec["target"] == TARGET and rec["classes"] == [1, 2, 3, 4]
    roles = {(e["session"], e["role"], e["recording"]) for e in rec["entries"]}
    assert roles == {("main", "source_healthy", "healthy"), ("main", "target", TARGET),
                     ("seed1", "session_healthy", "healthy"), ("seed1", "session_fault", TARGET),
                     ("seed1", "session_healthy_commissioned", "healthy"),
                     ("seed1", "session_fault_commissioned", TARGET)}
    for e in rec["entries"]:
        assert e["n_windows"] > 0
        assert np.asarray(e["scores"]).shape == (e["n_windows"], 4)
        assert len(e["gate_statistic"]) == len(e["gate_fault_present"]) == len(e["pred"]) == e["n_windows"]
        assert 0 not in e["pred"]                                     # SCORE has no Healthy output
        if "commissioned" not in e["role"]:
            thr = rec["gate"]["threshold"]
            assert e["gate_fault_present"] == [t > thr for t in e["gate_statistic"]]
    assert len(rec["gate"]["mu"]) == 128 and rec["gate"]["n_healthy"] >= 2
    src = next(e for e in rec["entries"] if e["role"] == "source_healthy")
    assert src["n_windows"] == rec["gate"]["n_healthy"]
    assert not list(study["paths"].record_path(TARGET, 0).parent.glob(".*part"))


def test_rerun_skips_the_done_fold_without_fitting_and_forced_rerun_reuses_the_cached_encoder(study):
    n_first, n_again = study["fits"]
    assert n_first == 1 and n_again == 1
    assert study["mtimes"][0] == study["mtimes"][1]
    assert study["again"] == study["first"]
    assert study["first_record"]["encoder_cache"]["hit"] is False        # empty run cache: pretrained and stored
    forced = study["forced_record"]
    assert forced["encoder_cache"]["hit"] is True
    assert len(list(study["paths"].encoder_cache.glob("*.safetensors"))) == 1
    a = {e["role"]: e["scores"] for e in study["first_record"]["entries"]}
    b = {e["role"]: e["scores"] for e in forced["entries"]}
    assert a == b


def test_fit_sees_only_source_recordings_and_its_reader_refuses_the_target(study):
    for seen in study["spy"].fits:
        assert TARGET not in seen["recordings"] and {"healthy", "vibration2"} <= seen["recordings"]
        assert seen["source_read"] and seen["target_refused"]


def test_a_failing_rerun_leaves_the_complete_record_untouched_and_no_temporary_file(study, monkeypatch):
    path = study["paths"].record_path(TARGET, 0)
    before = path.read_bytes()

    def boom(*a, **k):
        raise RuntimeError("interrupted")

    monkeypatch.setattr(sessions_mod.HealthyGate, "fit", boom)
    with pytest.raises(RuntimeError, match="interrupted"):
        run_sessions(study["cfg"], study["paths"], force=True)
    assert path.read_bytes() == before
    assert not [p for p in path.parent.iterdir() if p.name.startswith(".")]


def test_a_damaged_fold_record_is_named_and_left_as_it_is_as_in_the_other_fold_studies(study, tmp_path):
    import shutil

    out = tmp_path / "study"
    shutil.copytree(study["paths"].out, out)
    paths = SessionPaths(tokens=study["paths"].tokens, out=out, run=study["paths"].run)
    bad = paths.record_path(TARGET, 0)
    bad.write_text('{"done": tr')
    with pytest.raises(DataError, match=f"{bad.name}.*delete it"):
        run_sessions(study["cfg"], paths)
    assert bad.read_text() == '{"done": tr'


def test_independent_session_frames_come_from_another_campaign_seed(study, ci_tokens, ci_campaign):
    paths = study["paths"]
    manifest = json.loads((paths.campaign_dir(1) / "campaign.json").read_text())
    assert manifest["seed"] == 1 and json.loads((ci_campaign / "campaign.json").read_text())["seed"] == 0
    main = load_frameset(ci_tokens, recordings=["healthy"])
    other = load_frameset(paths.session_tokens(1), recordings=["healthy"])
    assert main.meta["config_hash"] != other.meta["config_hash"]
    assert main.tokens.shape == other.tokens.shape
    assert not np.allclose(main.tokens, other.tokens)
    assert study["first_record"]["sessions"]["1"]["data_identity"] != study["first_record"]["main_identity"]
    # a "session" that reproduces the main stores is refused
    with pytest.raises(DataError, match="reproduces"):
        build_session_stores(SessionPaths(paths.session_tokens(1), paths.out / "again"),
                             SessionsConfig("ci", sessions=1), ["healthy"], main=other)


def test_summary_and_report_section_are_written(study):
    out = study["paths"].out
    s = json.loads((out / "sessions.json").read_text())
    assert s["n_folds"] == 1 and s["folds"][0]["target"] == TARGET
    f = s["folds"][0]
    assert f["fa_source_loo"] <= 100 * (1 - (f["gate_rank"] - 1) / f["n_source_healthy"]) + 1e-9
    assert f["fa_source_in_sample"] <= f["fa_source_loo"]
    for k in ("fa_sessions", "det_target", "det_sessions", "recall_target", "recall_sessions"):
        assert 0.0 <= f[k] <= 100.0
    section = (out / "sessions.section.md").read_text()
    assert "Independent sessions" in section and TARGET in section
    md = write_report(study["paths"].run, out=out / "report_copy")
    assert "Independent sessions" not in md.read_text()
    (out / "report_copy" / "sessions.section.md").write_text(section)
    assert "Independent sessions" in write_report(study["paths"].run, out=out / "report_copy").read_text()


def test_cli_sessions_resumes_the_study_and_prints_its_section(study, ci_tokens):
    from typer.testing import CliRunner

    from scorelm.cli import app

    p = study["paths"]
    res = CliRunner().invoke(app, ["sessions", "--tokens", str(ci_tokens), "--run", str(p.run), "--out", str(p.out),
                                   "--profile", "ci", "--sessions", "1", "--folds", TARGET, "--commission", "1",
                                   "--report-dir", str(p.out / "cli_report")])
    assert res.exit_code == 0, res.output
    assert "already done" in res.output and "Independent sessions" in res.output
    assert (p.out / "cli_report" / "sessions.section.md").read_text().startswith("### Independent sessions")


def test_summary_rates_follow_the_window_decisions():
    from scorelm.protocol.sessions_summary import auc, fold_summary

    def entry(session, role, rec, true, pred, stats, thr=2.0):
        return {"session": session, "role": role, "recording": rec, "n_windows": len(true), "true": true,
                "pred": pred, "scores": [[0.0] * 4] * len(true), "start_index": list(range(len(true))),
                "gate_statistic": stats, "gate_fault_present": [t > thr for t in stats]}

    record = {"target": "blockage1", "classes": [1, 2, 3, 4], "encoder_cache": {"hit": True},
              "gate": {"threshold": 2.0, "rank": 4, "nominal_false_alarm": 0.2, "loo_statistics": [0.5, 1, 1.5, 2]},
              "entries": [entry("main", "source_healthy", "healthy", [0] * 4, [1, 1, 2, 3], [0.4, 0.9, 1.4, 1.9]),
                          entry("main", "target", "blockage1", [3] * 2, [3, 1], [5.0, 1.0]),
                          entry("seed1", "session_healthy", "healthy", [0] * 4, [2] * 4, [3.0, 3.0, 1.0, 1.0]),
                          entry("seed1", "session_fault", "blockage1", [3] * 4, [3, 3, 3, 2], [4.0, 1.0, 3.0, 3.0])]}
    f = fold_summary(record)
    assert f["fa_source_in_sample"] == 0 and f["fa_source_loo"] == 0 and f["fa_sessions"] == 50
    assert f["det_target"] == 50 and f["det_sessions"] == 75
    assert f["recall_target"] == 50 and f["recall_sessions"] == 75 and f["gated_recall_sessions"] == 50
    assert f["auc_in_session"] == 75.0 and f["by_session"]["seed1"] == {"fa": 50.0, "det": 75.0, "recall": 75.0,
                                                                      "auc": 68.75}
    assert f["session_healthy_decisions"] == {"vibration": 0, "misalignment": 4, "blockage": 0, "degradation": 0}
    assert auc([1.0], [1.0]) == 50.0 and np.isnan(auc([], [1.0]))


def test_commissioning_leaves_out_the_reference_windows_and_rescores_the_rest_from_the_session_centre(study):
    entries = {(e["role"]): e for e in study["first_record"]["entries"] if e["session"] == "seed1"}
    plain, comm = entries["session_healthy"], entries["session_healthy_commissioned"]
    assert comm["start_index"] == plain["start_index"][1:]            # K = 1 reference window left out
    assert entries["session_fault_commissioned"]["start_index"] == entries["session_fault"]["start_index"]
    # re-centred on the session's own healthy window: its healthy windows sit closer to the gate centre
    assert np.median(comm["gate_statistic"]) < np.median(plain["gate_statistic"][1:])
    f = study["first"]["folds"][0]
    assert np.isfinite(f["fa_commissioned"]) and np.isfinite(f["recall_commissioned"])


def test_a_variant_study_over_several_seeds_keeps_its_own_records_beside_the_full_ones(study):
    paths, full_path = study["paths"], study["paths"].record_path(TARGET, 0)
    before = full_path.read_bytes()
    cfg = SessionsConfig(profile="ci", seed=0, variant="physical_only", sessions=1, folds=(TARGET,),
                         commission_windows=1)
    assert "variant" not in study["cfg"].to_dict() and cfg.to_dict()["variant"] == "physical_only"
    summary = run_sessions(cfg, paths, seeds=[0, 1])
    assert full_path.read_bytes() == before                          # the full study's record is not touched
    for seed in (0, 1):
        rec = json.loads(paths.record_path(TARGET, seed, "physical_only").read_text())
        assert rec["done"] and rec["config"]["seed"] == seed and rec["score_config"]["variant"] == "physical_only"
        assert rec["key"] == f"sessions__score[variant=physical_only]__{TARGET}__s{seed}"
    assert [(f["target"], f["seed"]) for f in summary["folds"]] == [(TARGET, 0), (TARGET, 1)]
    assert summary["config"]["seeds"] == [0, 1]
    rates = [f["recall_sessions"] for f in summary["folds"]]
    assert summary["by_target"][TARGET]["recall_sessions"] == pytest.approx(np.mean(rates))
    section = (paths.out / "sessions.section.md").read_text()
    assert "physical-only variant" in section and f"| {TARGET} s1 |" in section and "averaged over the 2" in section
    with pytest.raises(ValueError, match="variant"):
        SessionsConfig(profile="ci", variant="no_such_variant")


def test_a_raw_readout_study_scores_the_sessions_with_the_encoder_free_fold_model_beside_scores_records(study):
    from scorelm.methods import registry
    from scorelm.methods.score.readout import window_means
    from scorelm.protocol.folds import get_fold
    from scorelm.protocol.sweep import source_fit_data
    from scorelm.protocol.windows import make_windows

    paths, full_path = study["paths"], study["paths"].record_path(TARGET, 0)
    before = full_path.read_bytes()
    cfg = SessionsConfig(profile="ci", seed=0, sessions=1, folds=(TARGET,), commission_windows=1,
                         method="raw_readout", variant="only_device_amplitudes")
    assert cfg.to_dict()["method"] == "raw_readout" and "method" not in study["cfg"].to_dict()
    run_sessions(cfg, paths)
    assert full_path.read_bytes() == before
    rec = json.loads(paths.record_path(TARGET, 0, "only_device_amplitudes", "raw_readout").read_text())
    assert rec["key"] == f"sessions__raw_readout[variant=only_device_amplitudes]__{TARGET}__s0"
    assert rec["encoder_cache"]["hit"] is False
    # the target entry is the readout the primary protocol fits on the same fold, window for window
    main = load_frameset(paths.tokens)
    data, _, _ = source_fit_data(main, get_fold(TARGET, main.recordings()))
    model = registry.create("raw_readout", profile="ci", variant="only_device_amplitudes").fit(data, seed=0)
    target = main.subset(main.of_recording(TARGET))
    wins = make_windows(target, cfg.window)
    (entry,) = [e for e in rec["entries"] if e["role"] == "target"]
    np.testing.assert_allclose(entry["scores"], model.scores(target, wins), atol=1e-6)
    assert model.embed(target).shape == (len(target), 4)
    assert np.allclose(window_means(model.embed(target), wins), model._window_inputs(target, wins))
    section = (paths.out / "sessions.section.md").read_text()
    assert "The raw readout (no encoder) (only-device-amplitudes variant)" in section and "no encoder:" in section
    with pytest.raises(ValueError, match="variant must be one of"):
        SessionsConfig(profile="ci", method="raw_readout", variant="gru")
    with pytest.raises(ValueError, match="method must be one of"):
        SessionsConfig(profile="ci", method="coral")


def test_cli_sessions_names_a_malformed_seed_list():
    from typer.testing import CliRunner

    from scorelm.cli import app

    res = CliRunner().invoke(app, ["sessions", "--seeds", "0,x"])
    assert res.exit_code == 2 and "--seeds" in res.output
    res = CliRunner().invoke(app, ["sessions", "--method", "coral"])
    assert res.exit_code == 2 and "method must be one of" in res.output


def test_summary_keeps_each_folds_recall_per_session_and_averages_it_over_seeds():
    from scorelm.protocol.sessions_summary import section_markdown, summarise

    def entry(session, role, true, pred):
        n = len(true)
        return {"session": session, "role": role, "recording": "blockage1", "n_windows": n, "true": true,
                "pred": pred, "scores": [[0.0] * 4] * n, "start_index": list(range(n)),
                "gate_statistic": [3.0] * n, "gate_fault_present": [True] * n}

    def record(seed, hits_seed1, hits_seed2):
        return {"target": "blockage1", "classes": [1, 2, 3, 4], "encoder_cache": {"hit": True},
                "config": {"seed": seed, "session_seeds": [1, 2], "window": 10, "profile": "ci"},
                "gate": {"threshold": 2.0, "rank": 2, "nominal_false_alarm": 0.3, "loo_statistics": [1.0, 1.5]},
                "entries": [entry("main", "source_healthy", [0, 0], [1, 1]), entry("main", "target", [3], [3]),
                            entry("seed1", "session_healthy", [0], [1]), entry("seed2", "session_healthy", [0], [1]),
                            entry("seed1", "session_fault", [3] * 4, [3] * hits_seed1 + [4] * (4 - hits_seed1)),
                            entry("seed2", "session_fault", [3] * 4, [3] * hits_seed2 + [4] * (4 - hits_seed2))]}

    summary = summarise([record(0, 1, 4), record(1, 3, 2)])
    assert summary["recall_by_target_session"] == {"blockage1": {"seed1": 50.0, "seed2": 75.0}}
    assert summary["by_target"]["blockage1"]["recall_sessions"] == 62.5
    md = section_markdown(summary)
    assert "| Fold | seed1 | seed2 |" in md and "| blockage1 | 50.0 | 75.0 |" in md
    assert "mean over the 2 SCORE seeds" in md and "| blockage1 s1 |" in md


def test_the_summary_lists_where_each_sessions_faults_lie_from_the_simulators_ground_truth(study):
    from scorelm.pipeline import load_campaign
    from scorelm.protocol.sessions import session_placements
    from scorelm.protocol.sessions_summary import _placement_lines

    paths = study["paths"]
    placements = session_placements(paths, study["cfg"], ["healthy", "vibration1", "blockage1", "degradation1"])
    truth = load_campaign(paths.campaign_dir(1))
    got = placements["seed1"]
    assert set(got) == {"blockage1", "degradation1"}                    # faults that cover no antenna are left out
    for rec, p in got.items():
        summary = truth.recording_summary(rec)
        assert p["covered_rx"] == summary["covered_rx"] and p["covered_tx"] == summary["covered_tx"]
        assert p["devices"] == sorted({r // 4 for r in summary["covered_rx"]})
    lines = _placement_lines({"seed1": {"blockage2": {"covered_rx": [4, 5, 6, 7, 8, 9, 10, 11], "covered_tx": [4, 5, 6],
                                                      "foil_rx": [], "devices": [1, 2]}}, "seed2": {}})
    assert "| blockage2 | RX 4-11 (devices 1-2); TX 4-6 | - |" in lines
