"""Fresh replay: the same jobs run again are compared decision by decision with the stored ones."""
import numpy as np
import pytest

from scorelm.protocol import sweep
from scorelm.protocol.archive import archive_run
from scorelm.protocol.replay import run_replay
from scorelm.protocol.sweep import Job, SweepContext, run_sweep

from .test_sweep import FITS   # registers the toy_centroid method

TARGETS = ("vibration1", "blockage2")


def _run(tmp_path, name, frames):
    ctx = SweepContext(token_dir=tmp_path / f"tokens_{name}", out_dir=tmp_path / name, horizons=(1, 10))
    sweep._FRAMES_CACHE[str(ctx.token_dir.resolve())] = frames
    FITS.clear()
    run_sweep([Job("toy_centroid", t, 0, "ci") for t in TARGETS], ctx)
    assert len(FITS) == len(TARGETS)               # a fresh run: every job fitted, none reused
    return ctx.out_dir


def test_a_rerun_on_the_same_tokens_repeats_every_decision_of_the_archive(tmp_path, make_frameset):
    archive_run(_run(tmp_path, "first", make_frameset()), tmp_path / "archive")
    result = run_replay(_run(tmp_path, "again", make_frameset()), tmp_path / "archive", tmp_path / "out")
    (row,) = result["rows"]
    assert (row["method"], row["jobs"], row["identical"], row["same_data"]) == ("toy_centroid", 2, 2, True)
    assert row["agreement"] == 100.0 and row["max_abs_difference"] == 0.0 and row["max_score_difference"] == 0.0
    assert (tmp_path / "out" / "replay.json").is_file()
    assert "| toy_centroid | ci | 2 | 0 |" in (tmp_path / "out" / "replay.section.md").read_text()


def test_a_rerun_on_perturbed_tokens_reports_its_disagreements_and_other_data(tmp_path, make_frameset):
    ref = _run(tmp_path, "first", make_frameset())
    noisy = make_frameset()
    noisy.tokens += np.random.default_rng(5).normal(scale=30.0, size=noisy.tokens.shape).astype(np.float32)
    result = run_replay(_run(tmp_path, "noisy", noisy), ref)
    (row,) = result["rows"]
    assert row["same_data"] is False and row["agreement"] < 100.0 and row["identical"] < 2
    assert row["max_score_difference"] > 0.0
    for job in result["jobs"]:                     # the per-job numbers are the recalls of each side's decisions
        assert job["difference"] == pytest.approx(job["recall_new"] - job["recall_reference"])
    assert "new data identity" in result["markdown"] and "reference data identity" in result["markdown"]


def test_a_reference_without_any_of_the_jobs_is_refused_by_name(tmp_path, make_frameset):
    new = _run(tmp_path, "first", make_frameset())
    (tmp_path / "empty" / "jobs").mkdir(parents=True)
    with pytest.raises(ValueError, match="none of its done jobs"):
        run_replay(new, tmp_path / "empty")


def test_the_section_lists_every_machine_of_one_sides_records_with_its_job_count():
    from scorelm.protocol.replay import replay_markdown

    v2 = {"numpy_simd": "X86_V2", "blas": "openblas Haswell", "numba_cpu": "znver2"}
    v3 = dict(v2, numba_cpu="znver3")
    ref = {"data_identity": "aa", "numerics": None}
    pairs = [({"data_identity": "bb", "numerics": v2}, ref), ({"data_identity": "bb", "numerics": v3}, ref),
             ({"data_identity": "bb", "numerics": v3}, ref)]
    md = replay_markdown([], pairs)
    (line,) = [ln for ln in md.splitlines() if ln.startswith("- new data identity bb")]
    assert "numba znver2 (1 job)" in line and "numba znver3 (2 jobs)" in line
    assert "- reference data identity aa: machine not recorded (3 jobs)" in md


def test_skipped_jobs_on_either_side_are_left_out_of_the_comparison():
    from scorelm.protocol.replay import replay_rows

    done = {"key": "k", "method_label": "m", "job": {"profile": "ci", "seed": 0, "target": "vibration1"},
            "horizons": {"10": {"truth": [1, 1], "pred": [1, 2], "recording": ["vibration1"] * 2,
                                "scores": [[0.0] * 4, [0.0] * 4]}}}
    skipped = {"key": "k", "method_label": "m", "job": done["job"], "skipped": "fold has too few windows"}
    jobs, rows = replay_rows([(skipped, done), (done, skipped), (skipped, skipped)])
    assert jobs == [] and rows == []


def test_a_job_key_of_another_profile_in_the_reference_is_not_a_replay(tmp_path, make_frameset):
    import json

    from scorelm.protocol.replay import paired_records

    ref = _run(tmp_path, "first", make_frameset())
    new = _run(tmp_path, "again", make_frameset())
    path = sorted((ref / "jobs").glob("*.json"))[0]
    rec = json.loads(path.read_text())
    rec["job"]["profile"] = "quick"                      # the same key, another recipe
    path.write_text(json.dumps(rec))
    pairs = paired_records(new, ref)
    assert len(pairs) == len(TARGETS) - 1 and all(n["job"]["profile"] == r["job"]["profile"] for n, r in pairs)


def test_a_job_beside_another_profiles_record_in_the_reference_is_replayed_against_its_own_file(tmp_path,
                                                                                                 make_frameset):
    from scorelm.protocol.replay import paired_records

    ref = _run(tmp_path, "first", make_frameset())                      # ci records hold the keys
    ctx = SweepContext(token_dir=tmp_path / "tokens_first", out_dir=ref, horizons=(1, 10))
    run_sweep([Job("toy_centroid", t, 0, "paper") for t in TARGETS], ctx)
    new = SweepContext(token_dir=tmp_path / "tokens_again", out_dir=tmp_path / "again", horizons=(1, 10))
    sweep._FRAMES_CACHE[str(new.token_dir.resolve())] = make_frameset()
    run_sweep([Job("toy_centroid", t, 0, "paper") for t in TARGETS], new)
    pairs = paired_records(new.out_dir, ref)
    assert len(pairs) == len(TARGETS) and all(r["job"]["profile"] == "paper" for _, r in pairs)
    assert all(n["horizons"] == r["horizons"] for n, r in pairs)          # same tokens: the same decisions
