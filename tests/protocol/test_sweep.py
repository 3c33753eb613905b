import json

import numpy as np
import pytest
import torch

from scorelm.errors import DataError
from scorelm.methods.base import Method
from scorelm.methods.registry import register
from scorelm.provenance import code_version
from scorelm.protocol import sweep
from scorelm.protocol.report import write_report
from scorelm.protocol.sweep import Job, SweepContext, run_sweep, source_fit_data
from scorelm.protocol.folds import get_fold


FITS: list[tuple[str, int]] = []


@register("toy_centroid")
class ToyCentroid(Method):
    """Nearest class centroid on peak-mean tokens; records what it was fitted on."""

    def fit(self, data, seed):
        FITS.append((",".join(sorted(set(data.frames.recording.tolist()))), seed))
        self.seen = set(data.frames.recording.tolist())
        z = data.frames.tokens.mean(axis=1)
        self.centres = np.stack([np.mean([z[w].mean(0) for w, y in zip(data.windows, data.window_labels) if y == c], 0)
                                 for c in self.classes])
        return self

    def scores(self, frames, windows):
        z = np.stack([frames.tokens[w].mean(axis=(0, 1)) for w in windows])
        return -((z[:, None, :] - self.centres[None]) ** 2).sum(-1)

    def n_inference_params(self):
        return int(self.centres.size)


@register("toy_device_centroid")
class ToyDeviceCentroid(ToyCentroid):
    """The toy centroid, declared as a method that trains on SCORELM_DEVICE (or, with ``weights_from`` set,
    as one whose weights were trained on that device by an earlier fit, like SCORE's cached encoder)."""

    trains_on_fit_device = True
    weights_from = None

    def fit(self, data, seed):
        from scorelm.methods.fit_device import fit_device

        super().fit(data, seed)
        self.fitted_on = self.weights_from or str(fit_device())
        return self


@register("toy_raw_iq_centroid")
class ToyRawIQCentroid(ToyCentroid):
    """The toy centroid, declared as a method that reads raw IQ frames (as RadrNet-DS-CI does)."""

    reads_raw_iq = True


def test_fit_never_sees_the_target_recording(ctx):
    FITS.clear()
    jobs = [Job("toy_centroid", t, 0, "ci") for t in ("vibration1", "blockage2")]
    run_sweep(jobs, ctx)
    assert "vibration1" not in FITS[0][0] and "vibration2" in FITS[0][0] and "healthy" in FITS[0][0]
    assert "blockage2" not in FITS[1][0]


def test_a_method_that_reads_raw_iq_is_refused_before_any_fit_when_the_sweep_has_no_iq_source(ctx):
    from scorelm.errors import DataError

    FITS.clear()
    jobs = [Job("toy_centroid", "vibration1", 0, "ci"), Job("toy_raw_iq_centroid", "vibration1", 0, "ci")]
    with pytest.raises(DataError, match="toy_raw_iq_centroid reads raw IQ frames.*--campaign"):
        run_sweep(jobs, ctx)
    assert FITS == [] and not (ctx.out_dir / "jobs").exists()           # nothing ran, nothing written
    sweep._FRAMES_CACHE[str(ctx.token_dir.resolve())].iq_reader = lambda rec, i: np.zeros(1)   # a raw-IQ source
    run_sweep(jobs[1:], SweepContext(token_dir=ctx.token_dir, out_dir=ctx.out_dir, horizons=ctx.horizons,
                                     iq_factory=lambda: None))
    assert len(FITS) == 1
    run_sweep(jobs[1:], ctx)                                             # its record is done: no source needed


def test_guarded_iq_reader_refuses_the_target(ctx, make_frameset):
    frames = make_frameset()
    frames.iq_reader = lambda rec, i: np.zeros(1)
    data, _, _ = source_fit_data(frames, get_fold("degradation1"))
    data.frames.iq(0)
    data.frames.recording[0] = "degradation1"
    with pytest.raises(PermissionError, match="degradation1"):
        data.frames.iq(0)


def test_records_hold_raw_scores_and_a_done_marker(ctx):
    rec = run_sweep([Job("toy_centroid", "misalignment1", 3, "ci")], ctx)[0]
    assert rec["done"] and rec["classes"] == [0, 1, 2, 3, 4]
    h = rec["horizons"]["10"]
    assert len(h["scores"]) == len(h["pred"]) == 4 and all(t == 2 for t in h["true"])
    assert rec["config_hash"] and rec["data_identity"]
    assert rec["numerics"]["numpy"] == np.__version__ and "blas" in rec["numerics"]   # the machine's rounding make-up
    assert rec["code"] == code_version()                                                 # and the code's
    lines = (ctx.out_dir / "results.jsonl").read_text().splitlines()
    assert json.loads(lines[0])["key"] == rec["key"]


def test_records_name_the_fit_device_of_methods_that_train_on_it_and_only_theirs(ctx, monkeypatch):
    monkeypatch.setenv("SCORELM_DEVICE", "auto")
    expected = "cuda:0" if torch.cuda.is_available() else "cpu"
    on_device, cpu_only = run_sweep([Job("toy_device_centroid", "misalignment1", 0, "ci"),
                                     Job("toy_centroid", "misalignment1", 0, "ci")], ctx)
    assert on_device["fit_device"] == expected and "fit_device" not in cpu_only
    monkeypatch.setenv("SCORELM_DEVICE", "tpu")
    with pytest.raises(ValueError, match="SCORELM_DEVICE"):
        run_sweep([Job("toy_device_centroid", "misalignment2", 0, "ci")], ctx)
    assert not list(ctx.out_dir.glob("jobs/*misalignment2*"))


def test_a_record_names_the_device_that_trained_the_weights_not_the_current_setting(ctx, monkeypatch):
    monkeypatch.setenv("SCORELM_DEVICE", "cpu")
    monkeypatch.setattr(ToyDeviceCentroid, "weights_from", "cuda:3")     # as if loaded from a GPU fit's cache
    rec = run_sweep([Job("toy_device_centroid", "blockage1", 0, "ci")], ctx)[0]
    assert rec["fit_device"] == "cuda:3"


def test_records_hold_the_fits_process_cpu_time_beside_its_wall_time(ctx, monkeypatch):
    # stand-in clocks, so the record's fields are exact readings: which clock goes into which field
    monkeypatch.setattr(sweep, "cpu_clock", iter([10.0, 12.5]).__next__)
    monkeypatch.setattr(sweep, "wall_clock", iter([100.0, 104.0, 104.0, 105.0]).__next__)   # fit, then scoring
    rec = run_sweep([Job("toy_centroid", "misalignment1", 4, "ci")], ctx)[0]
    assert (rec["fit_cpu_seconds"], rec["fit_seconds"], rec["score_seconds"]) == (2.5, 4.0, 1.0)


def test_a_reused_done_record_that_ran_another_recipe_is_named_before_any_job_runs(ctx):
    job = Job("toy_centroid", "vibration1", 0, "ci")
    (first,) = run_sweep([job], ctx)
    path = ctx.record_path(job)
    old = {**first, "config": {**first["config"], "profile": "an earlier ci"}}   # as if the recipe changed since
    path.write_text(json.dumps(old))
    FITS.clear()
    notes = []
    (rec,) = run_sweep([job], ctx, notice=notes.append)
    assert rec == old and FITS == []                                # reused, not refitted
    assert notes == ["toy_centroid (ci): 1 done record ran another recipe than the current one "
                     "(profile: 'an earlier ci' -> 'ci'); reused; rerun them with --refit-changed, or use another --out"]
    path.write_text(json.dumps(first))
    notes.clear()
    run_sweep([job], ctx, notice=notes.append)
    assert notes == []                                              # the current recipe: nothing to say


def test_refit_changed_fits_again_only_the_jobs_whose_record_ran_another_recipe(ctx):
    jobs = [Job("toy_centroid", t, 0, "ci") for t in ("vibration1", "blockage1")]
    first = run_sweep(jobs, ctx)
    stale = {**first[0], "config": {**first[0]["config"], "profile": "an earlier ci"}, "stale_marker": True}
    ctx.record_path(jobs[0]).write_text(json.dumps(stale))
    FITS.clear()
    notes = []
    recs = run_sweep(jobs, ctx, notice=notes.append, refit_changed=True)
    assert len(FITS) == 1 and "vibration1" not in FITS[0][0]        # only the stale job is fitted, source-only
    assert recs[0]["config"] == first[0]["config"] and "stale_marker" not in recs[0]   # its record replaced
    assert recs[1] == first[1]                                       # the current one reused as it was
    assert json.loads(ctx.record_path(jobs[0]).read_text())["config"] == first[0]["config"]
    assert notes == ["toy_centroid (ci): 1 done record ran another recipe than the current one "
                     "(profile: 'an earlier ci' -> 'ci'); refitted with the current recipe (--refit-changed)"]
    FITS.clear()
    run_sweep(jobs, ctx, refit_changed=True)
    assert FITS == []                                                # nothing left to refit


def test_interrupted_sweep_resumes_without_refitting_done_jobs(ctx):
    FITS.clear()
    jobs = [Job("toy_centroid", t, 1, "ci") for t in ("vibration1", "vibration2", "blockage1")]
    run_sweep(jobs, ctx)
    assert len(FITS) == 3
    ctx.record_path(jobs[1]).unlink()           # as if interrupted before job 2 finished
    run_sweep(jobs, ctx)
    assert len(FITS) == 4 and FITS[-1][1] == 1


@register("toy_epochs")
class ToyEpochs(ToyCentroid):
    """ToyCentroid whose centres move over three resumable epochs of random draws."""

    def fit(self, data, seed):
        from scorelm.methods.resume import TrainingState

        super().fit(data, seed)
        shift = torch.nn.Parameter(torch.zeros(self.centres.shape, dtype=torch.float64))
        rng = np.random.default_rng(seed)
        state = TrainingState(self.resume, modules={"shift": torch.nn.ParameterList([shift])},
                              generators={"rng": rng}, epochs=3, progress=self.epoch_progress)
        start, history = state.restore()
        for epoch in range(start, 3):
            with torch.no_grad():
                shift += torch.from_numpy(rng.normal(size=self.centres.shape))
            history.append(epoch)
            state.epoch_done(epoch + 1, history)
        state.finish()
        self.resumed = state.resumed
        self.centres = self.centres + shift.detach().numpy()
        return self


def test_an_interrupted_job_resumes_its_fit_from_the_run_folder(ctx, tmp_path, monkeypatch):
    from scorelm.methods.resume import TrainingState

    job = Job("toy_epochs", "blockage1", 0, "ci")
    whole_ctx = SweepContext(token_dir=ctx.token_dir, out_dir=tmp_path / "whole", horizons=ctx.horizons)
    whole = run_sweep([job], whole_ctx)[0]
    real_save = TrainingState.save

    def save_then_stop(self, epochs_done, history):
        real_save(self, epochs_done, history)
        if epochs_done == 2:
            raise KeyboardInterrupt
    with monkeypatch.context() as mp:
        mp.setattr(TrainingState, "save", save_then_stop)
        with pytest.raises(KeyboardInterrupt):
            run_sweep([job], ctx)
    assert ctx.resume_path(job).is_file() and not ctx.record_path(job).exists()
    seen = []
    rec = run_sweep([job], ctx, epoch_progress=lambda j, done, total: seen.append((j.key, done, total)))[0]
    assert seen == [(job.key, 3, 3)]                                           # only the epoch left to run
    assert rec["fit_resumed_from_epoch"] == 2 and not ctx.resume_path(job).exists()
    assert rec["fit_seconds_total"] == rec["fit_seconds"] + rec["fit_seconds_earlier"]   # bookkeeping, not a time bound
    assert rec["fit_cpu_seconds_total"] == rec["fit_cpu_seconds"] + rec["fit_cpu_seconds_earlier"]   # likewise
    assert "fit_cpu_seconds_total" not in whole
    assert rec["fit_devices_earlier"] == ["cpu"] and "fit_devices_earlier" not in whole
    assert "fit_resumed_from_epoch" not in whole and "fit_seconds_total" not in whole
    for h in ("1", "10"):
        assert rec["horizons"][h]["scores"] == whole["horizons"][h]["scores"]


def test_a_records_fit_seconds_over_all_sittings_are_read_from_its_stored_fields():
    # made-up field values: what is read, not how long anything took
    one, resumed = {"fit_seconds": 4.0, "fit_cpu_seconds": 3.0}, {"fit_seconds": 1.0, "fit_seconds_total": 9.0,
                                                                  "fit_cpu_seconds": 1.0, "fit_resumed_from_epoch": 2,
                                                                  "fit_cpu_seconds_total": 7.0}
    assert (sweep.record_fit_seconds(one), sweep.record_fit_cpu_seconds(one)) == (4.0, 3.0)
    assert (sweep.record_fit_seconds(resumed), sweep.record_fit_cpu_seconds(resumed)) == (9.0, 7.0)
    assert sweep.record_fit_cpu_seconds({"fit_cpu_seconds": 5.0, "fit_resumed_from_epoch": 2}) is None   # part only
    assert sweep.record_fit_cpu_seconds({"fit_seconds": 5.0}) is None                  # a record from before
    assert sweep.record_fit_seconds({"skipped": "too few windows"}) is None


def test_another_profile_of_a_done_job_runs_into_a_file_of_its_own_and_both_are_reused(ctx):
    FITS.clear()
    ci, quick = Job("toy_centroid", "vibration1", 0, "ci"), Job("toy_centroid", "vibration1", 0, "quick")
    run_sweep([ci], ctx)
    (rec,) = run_sweep([quick], ctx)
    assert rec["job"]["profile"] == "quick" and len(FITS) == 2                # fitted, not answered by ci's record
    assert ctx.record_path(ci).name == f"{ci.key}.json"                        # the first profile keeps the key
    assert ctx.record_path(quick).name == f"{quick.key}__quick.json"
    assert ctx.resume_path(quick).name == f"{quick.key}__quick.pt"
    assert [r["job"]["profile"] for r in run_sweep([ci, quick], ctx)] == ["ci", "quick"] and len(FITS) == 2
    assert sorted(r["job"]["profile"] for r in sweep.collect(ctx.out_dir)) == ["ci", "quick"]


def test_a_record_of_another_profile_at_a_jobs_own_file_is_refused_not_reused(ctx):
    FITS.clear()
    ci, quick = Job("toy_centroid", "vibration1", 0, "ci"), Job("toy_centroid", "vibration1", 0, "quick")
    run_sweep([ci], ctx)
    stem = f"{quick.key}__quick"
    (ctx.jobs_dir / f"{stem}.json").write_text(ctx.record_path(ci).read_text())   # copied in by hand
    with pytest.raises(DataError, match="profile 'ci'.*asks for 'quick'"):     # the command line's "Error:" line
        run_sweep([quick], ctx)
    assert len(FITS) == 1


def test_an_unreadable_plain_record_leaves_its_file_to_the_job_that_runs_again(ctx):
    job = Job("toy_centroid", "vibration1", 0, "quick")
    ctx.jobs_dir.mkdir(parents=True, exist_ok=True)
    (ctx.jobs_dir / f"{job.key}.json").write_text('{"job": {"profile": "ci"')     # cut mid-write
    assert ctx.record_path(job).name == f"{job.key}.json"
    run_sweep([job], ctx)
    assert sweep.read_record(ctx.record_path(job))["job"]["profile"] == "quick"


def test_a_done_record_of_other_token_stores_is_refused_not_reused(ctx, make_frameset):
    FITS.clear()
    run_sweep([Job("toy_centroid", "vibration1", 0, "ci")], ctx)
    other = make_frameset()
    other.tokens[0, 0, 0] += 1.0                     # re-extracted from another campaign: other data identity
    sweep._FRAMES_CACHE[str(ctx.token_dir.resolve())] = other
    with pytest.raises(DataError, match="ran on other token stores.*same numerics.*inputs themselves differ"):
        run_sweep([Job("toy_centroid", "vibration1", 0, "ci")], ctx)
    with pytest.raises(DataError, match="ran on other token stores"):
        sweep.run_job(Job("toy_centroid", "vibration1", 0, "ci"), ctx)
    assert len(FITS) == 1


def test_report_gives_each_profile_of_a_method_its_own_row_the_paper_recipe_under_the_bare_label(ctx):
    from scorelm.protocol.report import primary_rows

    targets = ("vibration1", "blockage1")
    run_sweep([Job("toy_centroid", t, 0, "ci") for t in targets], ctx)
    run_sweep([Job("toy_centroid", t, s, "paper") for t in targets for s in (0, 1)], ctx)
    rows = {r["method"]: r for r in primary_rows(sweep.collect(ctx.out_dir))}
    assert set(rows) == {"toy_centroid", "toy_centroid (ci)"}
    assert (rows["toy_centroid"]["profile"], rows["toy_centroid"]["seeds"]) == ("paper", 2)
    assert (rows["toy_centroid (ci)"]["profile"], rows["toy_centroid (ci)"]["seeds"]) == ("ci", 1)
    ci_only = [r for r in sweep.collect(ctx.out_dir) if r["job"]["profile"] == "ci"]
    assert [r["method"] for r in primary_rows(ci_only)] == ["toy_centroid"]          # one profile: the bare label
    text = write_report(ctx.out_dir).read_text()
    assert "| toy_centroid (ci) | ci | 1 |" in text and "| toy_centroid | paper | 2 |" in text


def test_label_budget_trains_on_that_many_windows_per_class_and_skips_short_folds(ctx):
    r = run_sweep([Job("toy_centroid", "vibration1", 0, "ci", budget=2, experiment="labels")], ctx)[0]
    assert r["n_train_windows"] == 2 * 5
    r = run_sweep([Job("toy_centroid", "vibration1", 0, "ci", budget=20, experiment="labels")], ctx)[0]
    assert "skipped" in r


def test_report_writes_primary_table_and_figures(ctx):
    jobs = [Job("toy_centroid", t, s, "ci", gaps=True) for t in ("vibration1", "blockage1") for s in (0, 1)]
    run_sweep(jobs, ctx)
    md = write_report(ctx.out_dir)
    text = md.read_text()
    assert "toy_centroid" in text and "Primary" in text and "Frame-gap" in text
    assert (md.parent / "primary.csv").exists() and (md.parent / "confusion.png").exists()


def test_a_sweep_hashes_its_token_stores_once_and_again_only_when_they_are_reloaded(ctx, make_frameset, monkeypatch):
    calls = []
    real = sweep.data_identity
    monkeypatch.setattr(sweep, "data_identity", lambda frames: calls.append(1) or real(frames))
    run_sweep([Job("toy_centroid", t, 0, "ci") for t in ("vibration1", "blockage2")], ctx)
    assert len(calls) == 1
    sweep._FRAMES_CACHE[str(ctx.token_dir.resolve())] = make_frameset()           # stores loaded anew
    sweep.frames_identity(ctx)
    assert len(calls) == 2


def test_data_identity_sees_a_reordering_front_end_setting_but_keeps_the_papers_identity(make_frameset):
    import dataclasses

    from scorelm.dsp.frontend import FrontEndConfig

    frames = make_frameset()
    bare = sweep.data_identity(frames)
    paper = dataclasses.replace(frames, meta={**frames.meta, "frontend": json.dumps(FrontEndConfig().to_dict())})
    fixed = dataclasses.replace(frames, meta={**frames.meta,
                                              "frontend": json.dumps(FrontEndConfig(device_order="fixed").to_dict())})
    assert sweep.data_identity(paper) == bare                      # the paper's settings: identity as before
    assert sweep.data_identity(fixed) != bare                      # same token sum, other coordinates
    assert sweep.reordering_settings(fixed.meta) == {"device_order": "fixed"}
    assert sweep.reordering_settings({"frontend": "not json"}) == {}


def test_stores_loaded_without_a_raw_iq_reader_are_loaded_again_for_a_sweep_that_names_one(ci_campaign, ci_tokens,
                                                                                          tmp_path, monkeypatch):
    from scorelm.pipeline import load_campaign

    monkeypatch.setattr(sweep, "_FRAMES_CACHE", {})
    plain = sweep.load_frames(SweepContext(ci_tokens, tmp_path / "a"))
    assert plain.iq_reader is None
    with_iq = sweep.load_frames(SweepContext(ci_tokens, tmp_path / "b", iq_factory=lambda: load_campaign(ci_campaign)))
    assert with_iq.iq_reader is not None and with_iq.iq(0).ndim == 3
    assert sweep.load_frames(SweepContext(ci_tokens, tmp_path / "c")) is with_iq      # the richer load serves both


def test_label_rows_keep_profiles_apart_and_take_the_all_window_point_from_the_same_profile(ctx):
    from scorelm.protocol.report import label_rows

    targets = ("vibration1", "blockage1")
    run_sweep([Job("toy_centroid", t, 0, p, budget=2, experiment="labels") for t in targets for p in ("ci", "paper")],
              ctx)
    run_sweep([Job("toy_centroid", t, 0, "ci") for t in targets], ctx)          # primary records at ci only
    rows = {(r["method"], r["budget"]): r for r in label_rows(sweep.collect(ctx.out_dir))}
    assert set(rows) == {("toy_centroid", "2"), ("toy_centroid (ci)", "2"), ("toy_centroid (ci)", "all (primary)")}
    assert rows[("toy_centroid", "2")]["seeds"] == [0] and rows[("toy_centroid (ci)", "all (primary)")]["folds"] == 2
    assert rows[("toy_centroid", "2")]["profile"] == "paper" and rows[("toy_centroid (ci)", "2")]["profile"] == "ci"
    assert "| toy_centroid (ci) | ci | 2 |" in write_report(ctx.out_dir).read_text()     # the labels table says so
