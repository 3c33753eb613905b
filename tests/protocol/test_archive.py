import gzip
import json

import numpy as np
import pytest

from scorelm.protocol import sweep
from scorelm.protocol.archive import archive_run, record_bytes
from scorelm.protocol.report import primary_rows
from scorelm.protocol.sweep import Job, SweepContext, collect, is_done, read_record, run_sweep

from .test_sweep import FITS   # noqa: F401  (registers the toy_centroid method)

TARGETS = ("vibration1", "blockage2")


@pytest.fixture
def run(tmp_path, make_frameset):
    ctx = SweepContext(token_dir=tmp_path / "tokens", out_dir=tmp_path / "run", horizons=(1, 10))
    sweep._FRAMES_CACHE[str(ctx.token_dir.resolve())] = make_frameset()
    run_sweep([Job("toy_centroid", t, 0, "ci") for t in TARGETS], ctx)
    return ctx


def test_an_archive_holds_the_same_records_and_tables_as_the_run(run, tmp_path):
    s = archive_run(run.out_dir, tmp_path / "archive")
    assert len(s.added) == 2 and not s.unchanged and not s.replaced
    assert sorted(p.name for p in (tmp_path / "archive" / "jobs").iterdir()) == \
        sorted(p.name + ".gz" for p in run.jobs_dir.glob("*.json"))
    assert collect(tmp_path / "archive") == collect(run.out_dir)
    assert primary_rows(collect(tmp_path / "archive")) == primary_rows(collect(run.out_dir))


def test_archiving_twice_gives_identical_bytes_and_changes_nothing(run, tmp_path):
    archive_run(run.out_dir, tmp_path / "archive")
    files = {p.name: p.read_bytes() for p in (tmp_path / "archive" / "jobs").iterdir()}
    s = archive_run(run.out_dir, tmp_path / "archive")
    assert len(s.unchanged) == 2 and not s.added
    assert {p.name: p.read_bytes() for p in (tmp_path / "archive" / "jobs").iterdir()} == files
    rec = collect(run.out_dir)[0]
    assert record_bytes(rec) == record_bytes(json.loads(json.dumps(rec)))


def test_a_sweep_pointed_at_an_archive_runs_only_the_missing_jobs(run, tmp_path, make_frameset):
    archive_run(run.out_dir, tmp_path / "archive")
    ctx = SweepContext(token_dir=run.token_dir, out_dir=tmp_path / "archive", horizons=(1, 10))
    jobs = [Job("toy_centroid", t, s, "ci") for t in TARGETS for s in (0, 1)]
    assert [is_done(ctx.record_path(j)) for j in jobs] == [True, False, True, False]
    FITS.clear()
    records = run_sweep(jobs, ctx)
    assert [seed for _, seed in FITS] == [1, 1]                       # seed 0 came from the archive
    assert [r["job"]["seed"] for r in records] == [0, 1, 0, 1]
    assert len(collect(tmp_path / "archive")) == 4


def test_a_differing_archived_record_is_refused_without_replace_and_nothing_is_written(run, tmp_path):
    archive = tmp_path / "archive"
    archive_run(run.out_dir, archive)
    target = sorted((archive / "jobs").iterdir())[0]
    rec = read_record(target)
    rec["n_train_windows"] = -1
    target.write_bytes(record_bytes(rec))
    before = {p.name: p.read_bytes() for p in (archive / "jobs").iterdir()}
    with pytest.raises(ValueError, match="differ"):
        archive_run(run.out_dir, archive)
    assert {p.name: p.read_bytes() for p in (archive / "jobs").iterdir()} == before
    s = archive_run(run.out_dir, archive, replace=True)
    assert s.replaced == [target.name[:-len(".json.gz")]]
    assert read_record(target)["n_train_windows"] != -1


def test_records_of_another_campaign_are_refused(run, tmp_path, make_frameset):
    archive_run(run.out_dir, tmp_path / "archive")
    other = SweepContext(token_dir=tmp_path / "tokens2", out_dir=tmp_path / "run2", horizons=(1, 10))
    sweep._FRAMES_CACHE[str(other.token_dir.resolve())] = make_frameset(seed=1)
    run_sweep([Job("toy_centroid", "vibration1", 5, "ci")], other)
    with pytest.raises(ValueError, match="one campaign") as err:
        archive_run(other.out_dir, tmp_path / "archive")
    assert len(list((tmp_path / "archive" / "jobs").iterdir())) == 2
    assert "numpy" in str(err.value) and "another SIMD level" in str(err.value)   # the machine of each identity


def test_label_selections_travel_with_the_archive_and_a_different_draw_is_refused(run, tmp_path):
    (run.out_dir / "label_selections.json").write_text(json.dumps({"vibration1": {"1": [[0]]}}))
    archive_run(run.out_dir, tmp_path / "archive")
    assert json.loads((tmp_path / "archive" / "label_selections.json").read_text()) == {"vibration1": {"1": [[0]]}}
    (run.out_dir / "label_selections.json").write_text(json.dumps({"vibration1": {"1": [[1]]}}))
    with pytest.raises(ValueError, match="label selections"):
        archive_run(run.out_dir, tmp_path / "archive")


def test_a_damaged_archived_record_is_named_and_not_counted_done(run, tmp_path):
    archive_run(run.out_dir, tmp_path / "archive")
    target = sorted((tmp_path / "archive" / "jobs").iterdir())[0]
    target.write_bytes(target.read_bytes()[:20])                        # truncated gzip
    with pytest.raises(ValueError, match=target.name):
        collect(tmp_path / "archive")
    assert not is_done(target.with_name(target.name[:-3]))
    target.write_bytes(gzip.compress(b"[1, 2]"))
    with pytest.raises(ValueError, match="'job' key"):
        read_record(target)


def test_archiving_refuses_a_folder_without_records(run, tmp_path):
    with pytest.raises(FileNotFoundError, match="jobs/"):
        archive_run(tmp_path / "nothing", tmp_path / "archive")
    with pytest.raises(FileNotFoundError, match="jobs/"):
        archive_run(tmp_path / "nothing", tmp_path / "nothing")
    assert not (tmp_path / "archive").exists()


def test_archiving_a_folder_onto_itself_compresses_its_plain_records_in_place(run, tmp_path):
    before = collect(run.out_dir)
    partial = run.jobs_dir / "unfinished.json"
    partial.write_text(json.dumps({"job": {}, "key": "unfinished", "done": False}))
    s = archive_run(run.out_dir, run.out_dir)
    assert len(s.added) == 2 and not s.unchanged and not s.replaced
    assert sorted(p.name for p in run.jobs_dir.iterdir()) == sorted(
        [k + ".json.gz" for k in s.added] + ["unfinished.json"])            # records not done stay as they are
    assert collect(run.out_dir) == before
    archive_run(run.out_dir, tmp_path / "copy")                        # the same bytes as archiving elsewhere
    assert all((run.jobs_dir / f"{k}.json.gz").read_bytes() == (tmp_path / "copy" / "jobs" / f"{k}.json.gz").read_bytes()
               for k in s.added)
    s = archive_run(run.out_dir, run.out_dir)
    assert not (s.added or s.unchanged or s.replaced)                  # nothing plain left to compress


def test_in_place_compression_keeps_a_conflicting_pair_untouched_unless_replace(run):
    plain = sorted(run.jobs_dir.glob("*.json"))[0]
    rec = read_record(plain)
    packed = plain.with_name(plain.name + ".gz")
    packed.write_bytes(record_bytes({**rec, "n_train_windows": -1}))
    others = sorted(run.jobs_dir.iterdir())
    with pytest.raises(ValueError, match="differ from their compressed copies"):
        archive_run(run.out_dir, run.out_dir)
    assert sorted(run.jobs_dir.iterdir()) == others and read_record(packed)["n_train_windows"] == -1
    s = archive_run(run.out_dir, run.out_dir, replace=True)
    assert s.replaced == [plain.name[:-len(".json")]] and not plain.exists()
    assert read_record(packed) == rec                                   # the plain record, which readers preferred, won


def test_the_archive_command_reports_what_it_did_and_names_a_missing_run(run, tmp_path):
    from typer.testing import CliRunner

    from scorelm.cli import app

    res = CliRunner().invoke(app, ["archive", "--run", str(run.out_dir), "--out", str(tmp_path / "archive")])
    assert res.exit_code == 0 and "2 records added, 0 unchanged, 0 replaced" in " ".join(res.output.split())
    res = CliRunner().invoke(app, ["archive", "--run", str(tmp_path / "nothing"), "--out", str(tmp_path / "a2")])
    assert res.exit_code != 0 and "nojobs/folder" in "".join(ch for ch in res.output if ch not in "│ \n")


def _cache_file(folder, name, value):
    from safetensors.numpy import save_file

    folder.mkdir(parents=True, exist_ok=True)
    save_file({"encoder.w": np.full(3, value, np.float32)}, str(folder / name))


def test_encoders_travel_only_when_asked_and_a_differing_one_is_refused_before_anything_is_written(run, tmp_path):
    cache = run.out_dir / "encoder_cache"
    _cache_file(cache, "a.safetensors", 1.0)
    archive_run(run.out_dir, tmp_path / "archive")
    assert not (tmp_path / "archive" / "encoder_cache").exists()
    s = archive_run(run.out_dir, tmp_path / "archive", encoders=True)
    assert s.encoders["added"] == ["a.safetensors"] and len(s.unchanged) == 2
    assert (tmp_path / "archive" / "encoder_cache" / "a.safetensors").read_bytes() == (cache / "a.safetensors").read_bytes()
    assert archive_run(run.out_dir, tmp_path / "archive", encoders=True).encoders["unchanged"] == ["a.safetensors"]
    _cache_file(cache, "a.safetensors", 2.0)
    sorted((tmp_path / "archive" / "jobs").iterdir())[0].unlink()      # a record the next call would add
    before = {p: p.read_bytes() for p in (tmp_path / "archive").rglob("*") if p.is_file()}
    with pytest.raises(ValueError, match="differ"):
        archive_run(run.out_dir, tmp_path / "archive", encoders=True)
    assert {p: p.read_bytes() for p in (tmp_path / "archive").rglob("*") if p.is_file()} == before
    s = archive_run(run.out_dir, tmp_path / "archive", encoders=True, replace=True)
    assert s.encoders["replaced"] == ["a.safetensors"] and len(s.added) == 1


def test_a_torn_cached_encoder_is_named_and_not_archived(run, tmp_path):
    cache = run.out_dir / "encoder_cache"
    _cache_file(cache, "b.safetensors", 1.0)
    (cache / "b.safetensors").write_bytes((cache / "b.safetensors").read_bytes()[:7])
    with pytest.raises(ValueError, match="b.safetensors"):
        archive_run(run.out_dir, tmp_path / "archive", encoders=True)
    assert not (tmp_path / "archive").exists()


def test_another_profile_of_an_archived_job_is_added_beside_it_and_a_sweep_there_reuses_both(run, tmp_path):
    archive = tmp_path / "archive"
    archive_run(run.out_dir, archive)                                       # the ci records take the keys
    other = SweepContext(token_dir=run.token_dir, out_dir=tmp_path / "paper_run", horizons=(1, 10))
    run_sweep([Job("toy_centroid", t, 0, "paper") for t in TARGETS], other)  # same keys, another recipe
    s = archive_run(other.out_dir, archive)
    assert sorted(s.added) == sorted(f"{Job('toy_centroid', t, 0, 'paper').key}__paper" for t in TARGETS)
    assert not s.replaced
    assert len(archive_run(other.out_dir, archive).unchanged) == 2 and len(archive_run(run.out_dir, archive).unchanged) == 2
    assert sorted(r["job"]["profile"] for r in collect(archive)) == ["ci", "ci", "paper", "paper"]
    FITS.clear()
    at = SweepContext(token_dir=run.token_dir, out_dir=archive, horizons=(1, 10))
    run_sweep([Job("toy_centroid", t, 0, p) for t in TARGETS for p in ("ci", "paper")], at)
    assert FITS == []                                                       # every job found at its own file
    assert {r["method"]: r["profile"] for r in primary_rows(collect(archive))} == \
        {"toy_centroid": "paper", "toy_centroid (ci)": "ci"}
