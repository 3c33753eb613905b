import json

import pytest

from scorelm.errors import DataError
from scorelm.protocol.plan import PlanRow, format_duration, job_seconds, plan_sweep, plan_total
from scorelm.protocol.sweep import Job, SweepContext, run_sweep

from .test_sweep import FITS   # registers the toy_centroid and toy_raw_iq_centroid methods


def _set_recorded_seconds(ctx, job, seconds, **extra):
    """Write made-up time fields into a done record: the plan only does arithmetic on what records hold."""
    path = ctx.record_path(job)
    rec = json.loads(path.read_text())
    rec.update(fit_seconds=seconds, score_seconds=0.0, **extra)
    path.write_text(json.dumps(rec))


def test_the_plan_counts_done_and_left_jobs_per_method_and_multiplies_the_median_recorded_job_seconds(ctx):
    targets = ("vibration1", "vibration2", "blockage1", "blockage2")
    jobs = [Job("toy_centroid", t, 0, "ci") for t in targets] + [Job("toy_raw_iq_centroid", "vibration1", 0, "ci")]
    run_sweep(jobs[:3], ctx)
    for job, s in zip(jobs[:3], (10.0, 30.0, 20.0)):
        _set_recorded_seconds(ctx, job, s)
    FITS.clear()
    before = sorted(p.name for p in ctx.jobs_dir.iterdir())
    rows = plan_sweep(jobs, ctx)
    assert FITS == [] and sorted(p.name for p in ctx.jobs_dir.iterdir()) == before    # fits and writes nothing
    toy, raw = rows
    assert (toy.method, toy.jobs, toy.done, toy.to_run, toy.changed) == ("toy_centroid", 4, 3, 1, 0)
    assert toy.median_job_s == 20.0 and toy.estimate_s == 20.0 and not toy.reads_raw_iq
    assert (raw.done, raw.to_run, raw.median_job_s, raw.estimate_s) == (0, 1, None, None) and raw.reads_raw_iq
    assert plan_total(rows) == (2, 20.0, 1)


def test_a_resumed_records_total_seconds_are_used_and_a_group_with_nothing_left_needs_no_time(ctx):
    job = Job("toy_centroid", "vibration1", 0, "ci")
    run_sweep([job], ctx)
    _set_recorded_seconds(ctx, job, 5.0, fit_seconds_total=50.0)
    (row,) = plan_sweep([job], ctx)
    assert row.median_job_s == 50.0 and row.to_run == 0 and row.estimate_s == 0.0
    assert job_seconds({"skipped": "too few windows", "done": True}) is None


def test_changed_recipes_are_left_to_run_only_when_refitted_and_saved_fit_states_are_counted(ctx):
    jobs = [Job("toy_centroid", t, 0, "ci") for t in ("vibration1", "blockage1", "blockage2")]
    first = run_sweep(jobs[:2], ctx)
    stale = {**first[0], "config": {**first[0]["config"], "profile": "an earlier ci"}}
    ctx.record_path(jobs[0]).write_text(json.dumps(stale))
    ctx.resume_path(jobs[2]).parent.mkdir(parents=True, exist_ok=True)
    ctx.resume_path(jobs[2]).write_bytes(b"state")
    (reused,) = plan_sweep(jobs, ctx)
    (refit,) = plan_sweep(jobs, ctx, refit_changed=True)
    assert (reused.done, reused.changed, reused.to_run, reused.resumable) == (2, 1, 1, 1)
    assert (refit.changed, refit.to_run, refit.resumable) == (1, 2, 1)


def test_the_plan_leaves_a_job_to_run_beside_another_profiles_record_as_the_sweep_would(ctx):
    run_sweep([Job("toy_centroid", "vibration1", 0, "ci")], ctx)
    (row,) = plan_sweep([Job("toy_centroid", "vibration1", 0, "quick")], ctx)
    assert (row.profile, row.done, row.to_run) == ("quick", 0, 1)
    run_sweep([Job("toy_centroid", "vibration1", 0, "quick")], ctx)
    (row,) = plan_sweep([Job("toy_centroid", "vibration1", 0, "quick")], ctx)
    assert (row.done, row.to_run) == (1, 0)


def test_durations_read_in_hours_minutes_or_seconds():
    assert [format_duration(s) for s in (None, 40.2, 125, 3900)] == ["?", "40s", "2m", "1h05m"]
    row = PlanRow("primary", "m", "ci", jobs=3, done=3, changed=0, refit=False, resumable=0, median_job_s=None,
                  reads_raw_iq=False)
    assert row.to_run == 0 and row.estimate_s == 0.0


def test_evaluate_plan_prints_the_plan_and_fits_nothing(ci_tokens, tmp_path):
    from typer.testing import CliRunner

    from scorelm.cli import app
    from scorelm.io.stores import load_frameset
    from scorelm.protocol.folds import make_folds

    n = 2 * 2 * len(make_folds(load_frameset(ci_tokens).recordings()))   # methods x seeds x folds
    out = tmp_path / "run"
    res = CliRunner().invoke(app, ["evaluate", "--plan", "--methods", "score,radrnet", "--tokens", str(ci_tokens),
                                   "--out", str(out), "--profile", "ci", "--seeds", "0,1"], env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    assert f"plan of {n} jobs" in res.output and f"{n} jobs to run" in res.output
    assert f"  primary radrnet: {n // 2} jobs, 0 done, {n // 2} left (0 resumable); median job ?" in res.output
    assert "radrnet read raw IQ frames: the run needs --campaign" in res.output
    assert not out.exists()


def test_a_group_without_recorded_seconds_takes_the_median_of_a_reference_runs_records(ctx, tmp_path):
    ref = SweepContext(token_dir=ctx.token_dir, out_dir=tmp_path / "reference", horizons=(1, 10))
    done = [Job("toy_centroid", t, 0, "ci") for t in ("vibration1", "blockage1")]
    run_sweep(done, ref)
    for job, s in zip(done, (40.0, 60.0)):
        _set_recorded_seconds(ref, job, s)
    other_profile = Job("toy_centroid", "vibration1", 0, "quick")      # another group: not timed by ci records
    run_sweep([other_profile], SweepContext(ctx.token_dir, tmp_path / "quick_ref", horizons=(1, 10)))
    jobs = [Job("toy_centroid", t, 1, "ci") for t in ("vibration1", "vibration2", "blockage1")]
    (row,) = plan_sweep(jobs, ctx, reference=ref.out_dir)
    assert (row.done, row.to_run, row.median_job_s, row.timed_from, row.estimate_s) == (0, 3, 50.0, "reference", 150.0)
    assert plan_sweep(jobs, ctx)[0].timed_from == ""
    run_sweep(jobs[:1], ctx)
    _set_recorded_seconds(ctx, jobs[0], 7.0)
    (own,) = plan_sweep(jobs, ctx, reference=ref.out_dir)
    assert (own.median_job_s, own.timed_from) == (7.0, "run")                # the run's own records come first
    (quick,) = plan_sweep([Job("toy_centroid", "blockage1", 0, "quick")], ctx, reference=tmp_path / "quick_ref")
    assert quick.timed_from == "reference"
    with pytest.raises(DataError, match="no jobs/ folder"):
        plan_sweep(jobs, ctx, reference=tmp_path / "nowhere")


def test_times_from_needs_plan_and_a_run_folder(ci_tokens, tmp_path):
    from typer.testing import CliRunner

    from scorelm.cli import app

    base = ["evaluate", "--methods", "score", "--tokens", str(ci_tokens), "--out", str(tmp_path / "run"),
            "--profile", "ci", "--times-from", str(tmp_path / "nowhere")]
    alone = CliRunner().invoke(app, base, env={"COLUMNS": "200"})
    assert alone.exit_code == 2 and "--times-from goes with --plan" in alone.output
    missing = CliRunner().invoke(app, base + ["--plan"], env={"COLUMNS": "200"})
    assert isinstance(missing.exception, DataError) and "no jobs/ folder" in str(missing.exception)
    assert not (tmp_path / "run").exists()


def test_the_cpu_median_counts_only_records_that_kept_all_their_cpu_seconds(ctx, tmp_path):
    jobs = [Job("toy_centroid", t, 0, "ci") for t in ("vibration1", "vibration2", "blockage1", "blockage2")]
    run_sweep(jobs[:3], ctx)
    _set_recorded_seconds(ctx, jobs[0], 10.0, fit_cpu_seconds=4.0)                      # one sitting
    _set_recorded_seconds(ctx, jobs[1], 30.0, fit_cpu_seconds=2.0, fit_resumed_from_epoch=3,
                          fit_cpu_seconds_total=8.0)                                    # resumed, all kept
    _set_recorded_seconds(ctx, jobs[2], 20.0, fit_cpu_seconds=1.0, fit_resumed_from_epoch=3)   # part only: left out
    (row,) = plan_sweep(jobs, ctx)
    assert (row.median_job_s, row.median_cpu_s, row.estimate_s, row.estimate_cpu_s) == (20.0, 6.0, 20.0, 6.0)
    assert job_seconds({"fit_seconds": 5.0, "score_seconds": 1.0}, cpu=True) is None   # a record from before
    fresh = SweepContext(ctx.token_dir, tmp_path / "fresh", horizons=(1, 10))
    (ref,) = plan_sweep(jobs, fresh, reference=ctx.out_dir)                            # the reference's, too
    assert (ref.timed_from, ref.median_cpu_s, ref.estimate_cpu_s) == ("reference", 6.0, 24.0)


def test_score_label_jobs_add_one_full_fit_per_fold_and_seed_whose_encoder_the_cache_lacks(ci_tokens, tmp_path):
    import shutil

    c = SweepContext(token_dir=ci_tokens, out_dir=tmp_path / "run")
    prim = [Job("score", t, 0, "ci") for t in ("vibration1", "blockage1")]
    run_sweep(prim, c)                                         # pretrains both folds' encoders into the cache
    for job, s in zip(prim, (100.0, 300.0)):
        _set_recorded_seconds(c, job, s)
    labels = [Job("score", t, seed, "ci", experiment="labels", budget=1) for t in ("vibration1", "blockage1", "misalignment1")
              for seed in (0, 1)]
    (row,) = plan_sweep(labels, c)
    # misalignment1 at seed 0 and all three folds at seed 1 have no cached encoder
    assert (row.to_run, row.shared_fits, row.shared_fit_s) == (6, 4, 200.0)
    assert row.median_job_s is None and row.estimate_s is None           # no label job timed yet
    (prim_row,) = plan_sweep(prim, c)
    assert prim_row.shared_fits is None                                   # a primary job fits in full anyway
    shutil.rmtree(c.out_dir / "encoder_cache")
    (row,) = plan_sweep(labels, c)
    assert row.shared_fits == 6


def test_methods_without_a_shared_fit_count_none_and_their_estimate_is_the_median_alone(ctx):
    jobs = [Job("toy_centroid", "vibration1", 0, "ci", experiment="labels", budget=b) for b in (1, 2)]
    run_sweep(jobs[:1], ctx)
    _set_recorded_seconds(ctx, jobs[0], 7.0)
    (row,) = plan_sweep(jobs, ctx)
    assert row.shared_fits is None and row.estimate_s == 7.0
