import json

import numpy as np
import pytest

from scorelm.protocol.scaling import ScalingConfig, call_shares, headline, run_fold, run_scaling, section_markdown, summarise
from scorelm.protocol.sweep import Job, SweepContext, run_job


def test_call_shares_count_each_fault_among_the_windows():
    assert call_shares(np.array([1, 1, 2, 4])) == {"vibration": 0.5, "misalignment": 0.25, "blockage": 0.0,
                                                   "degradation": 0.25}
    assert set(call_shares(np.array([])).values()) == {0.0}


def test_the_scale_grid_is_sorted_deduplicated_and_must_be_finite_and_non_negative():
    assert ScalingConfig("ci", scales=(2, 0.5, 2.0)).scales == (0.5, 2.0)
    for bad in [(), (-1.0,), (float("nan"),)]:
        with pytest.raises(ValueError, match="scales"):
            ScalingConfig("ci", scales=bad)


@pytest.fixture(scope="module")
def fold(ci_tokens, tmp_path_factory):
    """The blockage1 fold of the ci campaign: the primary protocol's encoder, then the scaling record."""
    from scorelm.io.stores import load_frameset

    tmp = tmp_path_factory.mktemp("scaling")
    run_job(Job("score", "blockage1", 0, "ci"), SweepContext(ci_tokens, tmp / "run", horizons=(10,)))
    frames = load_frameset(ci_tokens)
    rec, computed = run_fold(frames, "blockage1", 0, ScalingConfig("ci"), tmp / "scal", tmp / "run" / "encoder_cache")
    return frames, rec, computed, tmp


def test_shifting_every_valid_token_moves_the_pooled_inputs_by_exactly_the_shift(ci_tokens):
    from scorelm.io.stores import load_frameset
    from scorelm.methods.registry import create
    from scorelm.protocol.folds import get_fold
    from scorelm.protocol.sweep import source_fit_data

    frames = load_frameset(ci_tokens)
    data, _, _ = source_fit_data(frames, get_fold("vibration1", frames.recordings()))
    method = create("score", profile="ci").fit(data, 0)
    sub = frames.subset(frames.of_recording("blockage2")[:12])
    shift = np.linspace(-1, 1, frames.tokens.shape[-1])
    moved = type(sub)(**{**vars(sub), "tokens": method.standardiser.mean
                         + (method.standardiser.transform(sub.tokens) + shift) * method.standardiser.scale})
    valid = sub.mask.any(axis=1)
    assert np.allclose(method.pooled_inputs(moved)[valid], (method.pooled_inputs(sub) + shift)[valid], atol=1e-4)
    # embedding the shifted standardised tokens is embedding the frames whose raw tokens carry that shift
    # (invalid peaks keep their tokens: the encoder masks them, so moving them changes nothing)
    assert np.allclose(method.embed_shifted(sub, shift), method.embed(moved), atol=1e-4)
    assert np.allclose(method.embed_shifted(sub, np.zeros_like(shift)), method.embed(sub))
    assert not np.allclose(method.embed_shifted(sub, shift), method.embed(sub))
    from scorelm.errors import DataError
    with pytest.raises(DataError, match="shift"):
        method.embed_shifted(sub, shift[:-1])
    with pytest.raises(DataError, match="finite"):
        method.embed_shifted(sub, np.full_like(shift, np.nan))


def test_a_fold_probes_its_twin_at_every_length_and_the_held_out_capture_without_fitting_on_it(fold):
    frames, rec, computed, _ = fold
    assert computed and rec["encoder_from_cache"] and rec["twin"] == "blockage2"
    rho = rec["length_ratio"]
    assert rho == pytest.approx(rec["input_length"]["held_out"] / rec["input_length"]["twin"])
    alphas = sorted(v["alpha"] for v in rec["twin_scaled"].values())
    assert alphas == sorted({*ScalingConfig("ci").scales, rho})
    one = rec["twin_scaled"][repr(1.0)]
    assert one["turn"] == pytest.approx(1.0) and rec["twin_at_ratio"]["alpha"] == rho
    for v in rec["twin_scaled"].values():
        assert sum(v["calls"].values()) == pytest.approx(1.0) and v["own"] == v["calls"]["blockage"]
        assert -1 <= v["turn"] <= 1 and set(v["directions"]) == {"vibration", "misalignment", "blockage", "degradation"}
    # a longer input displacement of the twin gives a longer encoded one at small scales (near the healthy centre)
    assert rec["twin_scaled"][repr(0.5)]["length"] < one["length"]
    h = rec["held_out"]
    assert 0 <= h["as_is"] <= 1 and h["as_is"] == h["calls_as_is"]["blockage"]
    groups = h["at_twin_centre_in_group"]
    assert "loop_iq" in groups and sum(g["residual_share"] for g in groups.values()) == pytest.approx(1.0)


def test_the_held_out_record_reads_as_the_primary_protocols_decisions(fold):
    """At shift zero the probe is the readout itself: its calls are the primary job's 10-frame window decisions."""
    frames, rec, _, tmp = fold
    job = next(p for p in (tmp / "run" / "jobs").glob("*blockage1*"))
    from scorelm.protocol.sweep import read_record

    preds = np.asarray(read_record(job)["horizons"]["10"]["pred"])
    assert rec["held_out"]["as_is"] == pytest.approx(float(np.mean(preds == 3)))


def test_a_rerun_reuses_the_record_and_the_summary_names_every_fold(fold):
    frames, rec, _, tmp = fold
    again, computed = run_fold(frames, "blockage1", 0, ScalingConfig("ci"), tmp / "scal", tmp / "nowhere")
    assert not computed and again == rec
    s = summarise([rec])
    assert s["score"]["all"]["records"] == 1 and s["score"]["per_fault"]["blockage"]["twin_at_ratio"] == \
        pytest.approx(rec["twin_at_ratio"]["own"])
    md = section_markdown(s, [rec])
    assert "| score | blockage | 1 |" in md and "| score | 0 | blockage1 |" in md and "moved onto its twin's" in md
    header = next(line for line in md.splitlines() if line.startswith("| Method | seed | held-out | loop_iq"))
    assert header.index("loop_iq") < header.index("rx_phasors") < header.index("legacy_geometry")
    assert headline(s).startswith("scaling (score, 1 folds): the source twin moved to the held-out capture's length")
    assert headline(s, "other") == "scaling: no records of other"


def test_the_scaling_command_writes_records_summary_and_a_report_section(ci_tokens, tmp_path):
    from typer.testing import CliRunner

    from scorelm.cli import app

    res = CliRunner().invoke(app, ["scaling", "--tokens", str(ci_tokens), "--run", str(tmp_path / "run"),
                                   "--out", str(tmp_path / "scal"), "--profile", "ci", "--folds", "vibration2",
                                   "--scales", "1,3", "--report-dir", str(tmp_path / "report")])
    assert res.exit_code == 0, res.output
    assert "| score | vibration | 1 |" in res.output and "twin x3" in res.output
    summary = json.loads((tmp_path / "scal" / "scaling.json").read_text())
    assert summary["records"] == ["vibration2__score__s0"] and summary["summary"]["score"]["scales"] == [1.0, 3.0]
    assert (tmp_path / "report" / "scaling.section.md").read_text().startswith("### Does the encoder keep")
    res = CliRunner().invoke(app, ["scaling", "--tokens", str(ci_tokens), "--out", str(tmp_path / "scal"),
                                   "--profile", "ci", "--scales", "one"])
    assert res.exit_code != 0 and "--scales" in res.output


def test_run_scaling_keeps_variants_apart(ci_tokens, tmp_path):
    from scorelm.io.stores import load_frameset

    configs = [ScalingConfig("ci", scales=(1.0,)), ScalingConfig("ci", variant="physical_only", scales=(1.0,))]
    s = run_scaling(load_frameset(ci_tokens), configs, [0], tmp_path / "scal", tmp_path / "cache", ["blockage2"])
    assert sorted(s) == ["score", "score[variant=physical_only]"]
    rec = json.loads((tmp_path / "scal" / "folds" / "blockage2__score[variant=physical_only]__s0.json").read_text())
    # the physical-only encoder reads no loop IQ, so neither the shift nor the per-group probe touches it
    assert "loop_iq" not in rec["held_out"]["at_twin_centre_in_group"]
