import json

import numpy as np
import pytest

from scorelm.protocol.compound import (CompoundConfig, entry_measures, guidance_markdown, guidance_names_both,
                                       headline, pair_rises, run_compound, run_fold, section_markdown, summarise)
from scorelm.protocol.sweep import Job, SweepContext, run_job
from scorelm.errors import DataError

PAIR = ("blockage1", "degradation1")


def test_the_default_fault_sets_are_four_single_faults_and_their_six_pairs():
    c = CompoundConfig("ci")
    assert c.fault_sets()[:4] == [("vibration1",), ("misalignment1",), ("blockage1",), ("degradation1",)]
    assert len(c.fault_pairs()) == 6 and ("blockage1", "degradation1") in c.fault_pairs()
    assert ("vibration2", "blockage2") in CompoundConfig("ci", severity=2).fault_pairs()
    assert CompoundConfig("ci", pairs=(("block1", "rx1"),)).fault_sets() == [("blockage1",), ("degradation1",), PAIR]


@pytest.mark.parametrize("kw,match", [({"session_seed": 0}, "main campaign"), ({"severity": 3}, "severity"),
                                      ({"pairs": (("blockage1",),)}, "pairs"), ({"commission_windows": 0}, "commission")])
def test_a_config_that_cannot_describe_an_independent_compound_session_is_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        CompoundConfig("ci", **kw)


def test_window_rates_of_one_fault_and_of_two_faults_at_once():
    one = {"components": ["blockage1"], "top1": [3, 3, 4, 3], "top2": [[3, 4]] * 4}
    assert entry_measures(one) == {"recall": 0.75, "windows": 4}
    two = {"components": list(PAIR), "top1": [3, 4, 1, 3], "top2": [[3, 4], [1, 4], [1, 2], [3, 4]]}
    m = entry_measures(two)
    assert m["top1_in"] == 0.75 and m["top2_is"] == 0.5
    assert m["top1_share"] == {"blockage1": 0.5, "degradation1": 0.25}


def test_the_cosine_rise_compares_both_faults_with_the_other_fault_alone_on_the_same_frames():
    e = {"blockage1": {"start_index": [10, 20], "scores": [[0, 0, 0.5, 0.1], [0, 0, 0.4, 0.3]]},
         "degradation1": {"start_index": [20, 30], "scores": [[0, 0, 0.1, 0.6], [0, 0, 0.0, 0.9]]},
         "blockage1+degradation1": {"start_index": [20, 30], "scores": [[0, 0, 0.3, 0.5], [0, 0, 0.2, 0.8]]}}
    r = pair_rises(e, "blockage1+degradation1")
    # blockage1's cosine: 0.3/0.2 with both against 0.1/0.0 with degradation1 alone (windows 20, 30)
    assert r["blockage1"] == pytest.approx(0.2)
    # degradation1's: window 20 only is shared with blockage1 alone: 0.5 against 0.3
    assert r["degradation1"] == pytest.approx(0.2)
    assert pair_rises({"blockage1+degradation1": e["blockage1+degradation1"]}, "blockage1+degradation1") is None


def test_a_degradation_decision_with_low_transmitters_names_both_faults_the_scores_alone_do_not():
    name = "+".join(PAIR)
    # four windows: top-2 = pair in the first; degradation decisions in the next two, one with low transmitters
    e = {"start_index": [0, 10, 20, 30], "top1": [3, 4, 4, 3], "top2": [[3, 4], [1, 4], [2, 4], [1, 3]]}
    recs = [{"readouts": {"source": {name: e}, "commissioned": {name: e}}}]
    evidence = {"rows": {name: {"tx_flagged_windows": [10, 30]}, "blockage1": {"tx_flagged_windows": [0]}}}
    named = guidance_names_both(recs, evidence)
    assert list(named) == [name]
    v = named[name]["source"]
    assert v["scores_top2"] == 0.25 and v["with_evidence"] == 0.5 and v["windows"] == 4
    assert "scores alone 25.0 %, with the evidence step 50.0 %" in guidance_markdown(named)
    assert guidance_markdown({}) == ""


def _record(seed, top1_pair, target="vibration1"):
    single = {"components": ["blockage1"], "top1": [3, 3], "top2": [[3, 4]] * 2, "start_index": [0, 10],
              "scores": [[0, 0, 0.5, 0.1]] * 2}
    pair = {"components": list(PAIR), "top1": top1_pair, "top2": [[3, 4]] * len(top1_pair), "start_index": [0, 10],
            "scores": [[0, 0, 0.5, 0.3]] * 2}
    readouts = {r: {"blockage1": single, "+".join(PAIR): pair} for r in ("source", "commissioned")}
    return {"method_label": "score", "seed": seed, "target": target, "readouts": readouts}


def test_the_summary_averages_folds_and_seeds_and_reports_the_spread_of_seed_means():
    recs = [_record(0, [3, 3]), _record(0, [1, 1], "blockage2"), _record(1, [4, 4])]
    recs[0]["session_offset"] = {"norm": 1.0, "cosines": [0.1, 0.8, 0.0, -0.2]}
    s = summarise(recs)
    assert s["score | source"]["session_offset_cosines"] == [0.1, 0.8, 0.0, -0.2]
    row = s["score | source"]["sets"]["blockage1+degradation1"]
    assert row["records"] == 3 and row["top1_in"] == pytest.approx(2 / 3)
    assert row["top1_in_sd_seeds"] == pytest.approx(0.25)          # seed means 0.5 and 1.0
    assert row["top2_is"] == 1.0 and row["top1_share"]["blockage1"] == pytest.approx(1 / 3)
    assert s["score | commissioned"]["sets"]["blockage1"]["recall"] == 1.0
    md = section_markdown(s)
    assert "| score | source | 0,1 | blockage1+degradation1 | 2 | 66.7 (25.0) | 100.0 (0.0) |" in md
    assert md.index("| blockage1 |") < md.index("| blockage1+degradation1 |")      # single faults first
    assert "rise" not in row                     # no degradation1-alone entry to compare with
    assert "mean cosines vibration +0.10, misalignment +0.80, blockage +0.00, degradation -0.20" in md
    assert headline(s).startswith("simultaneous faults: source readout: top-1 one of the two 66.7% (chance 50)")


def test_a_fold_scores_the_counterfactual_session_without_fitting_on_it_or_the_held_out_capture(ci_tokens, tmp_path,
                                                                                                monkeypatch):
    from scorelm.io.stores import load_frameset
    from scorelm.methods.score.method import ScoreMethod
    from scorelm.protocol.compound import build_session_frames

    run_job(Job("score", "blockage1", 0, "ci"), SweepContext(ci_tokens, tmp_path / "run", horizons=(10,)))
    frames = load_frameset(ci_tokens)
    config = CompoundConfig("ci", pairs=(PAIR,), commission_windows=1)
    session = build_session_frames(frames, config, tmp_path / "cmp")
    assert session.recordings() == ["healthy", "blockage1", "degradation1", "blockage1+degradation1"]
    seen = []
    fit = ScoreMethod.fit
    monkeypatch.setattr(ScoreMethod, "fit", lambda self, data, seed: seen.append(
        (data.frames.recordings(), data_id(data.frames))) or fit(self, data, seed))
    rec, computed = run_fold(frames, session, "blockage1", 0, config, tmp_path / "cmp", tmp_path / "run" / "encoder_cache")
    assert computed and rec["encoder_from_cache"] and seen
    assert all("blockage1" not in recs and "blockage1+degradation1" not in recs for recs, _ in seen)
    for readout in ("source", "commissioned"):
        entries = rec["readouts"][readout]
        assert set(entries) == {"blockage1", "degradation1", "blockage1+degradation1"}
        for e in entries.values():
            # 24 ci frames: two windows, the first shares its frames with the commissioning window
            assert e["start_index"] == [10] and np.asarray(e["scores"]).shape == (1, 4)
            assert e["top1"][0] in (1, 2, 3, 4) and sorted(e["top2"][0]) == e["top2"][0]
    assert rec["readouts"]["source"]["blockage1"]["scores"] != rec["readouts"]["commissioned"]["blockage1"]["scores"]
    off = rec["session_offset"]
    assert off["norm"] > 0 and len(off["cosines"]) == 4 and all(-1 <= c <= 1 for c in off["cosines"])
    again, computed = run_fold(frames, session, "blockage1", 0, config, tmp_path / "cmp", tmp_path / "nowhere")
    assert not computed and again == json.loads(json.dumps(rec))


def test_the_evidence_channel_names_the_covered_antennas_of_both_faults(ci_tokens, tmp_path, monkeypatch):
    from scorelm.io.stores import load_frameset
    from scorelm.protocol.compound import build_session_frames, evidence_markdown, session_evidence, session_source

    config = CompoundConfig("ci", pairs=(PAIR,), commission_windows=1)
    source = session_source(config)
    session = build_session_frames(load_frameset(ci_tokens), config, tmp_path, source=source)

    def boom(*a, **k):
        raise AssertionError("raw frames read again for the levels")
    monkeypatch.setattr("scorelm.pipeline.antenna_levels_of", boom)     # the stores' levels serve
    ev = session_evidence(source, session, config)
    truth = {n: source.recording_summary(n) for n in ("blockage1", "degradation1", "blockage1+degradation1")}
    both = truth["blockage1+degradation1"]
    assert set(both["covered_rx"]) == set(truth["blockage1"]["covered_rx"]) | set(truth["degradation1"]["covered_rx"])
    assert both["covered_tx"] == truth["blockage1"]["covered_tx"] and truth["degradation1"]["covered_tx"] == []
    assert ev["reference_frames"] == 10 and set(ev["rows"]) == set(truth)
    row = ev["rows"]["blockage1+degradation1"]
    assert row["windows"] == 1 and row["truth"]["tx"] == both["covered_tx"]
    # the foil alone (20-30 dB over 6 of 16 receivers) is named exactly; it covers no transmitter
    foil = ev["rows"]["degradation1"]
    assert foil["exact"] == 1.0 and foil["rx"]["recall"] == foil["rx"]["precision"] == 1.0
    assert foil["tx"]["recall"] is None
    # the layer covers receivers and transmitters; its own near-range reflection must not hide its loss
    layer = ev["rows"]["blockage1"]
    assert layer["rx"]["recall"] == layer["tx"]["recall"] == 1.0 and layer["rx"]["precision"] == 1.0
    # together the transmitter deficits still name the layer (foil covers receivers only)
    assert row["tx"]["recall"] == 1.0 and row["tx"]["precision"] == 1.0 and row["tx_flagged_windows"] == [10]
    assert "| blockage1+degradation1 |" in evidence_markdown(ev)
    session.antenna_levels = None                                      # stores written before they held levels
    with pytest.raises(DataError, match="no per-antenna levels"):
        session_evidence(source, session, config)


def data_id(frames):
    from scorelm.protocol.sweep import data_identity

    return data_identity(frames)


def test_run_compound_refuses_configs_of_different_sessions(ci_tokens, tmp_path):
    from scorelm.io.stores import load_frameset

    with pytest.raises(ValueError, match="same counterfactual session"):
        run_compound(load_frameset(ci_tokens), [CompoundConfig("ci"), CompoundConfig("ci", session_seed=2)], [0],
                     tmp_path, tmp_path / "cache")


def test_the_compound_command_writes_session_stores_records_and_a_report_section(ci_tokens, tmp_path):
    from typer.testing import CliRunner

    from scorelm.cli import app

    args = ["compound", "--tokens", str(ci_tokens), "--run", str(tmp_path / "run"), "--out", str(tmp_path / "cmp"),
            "--profile", "ci", "--folds", "vibration1", "--pairs", "blockage1+degradation1", "--commission", "1",
            "--workers", "1", "--report-dir", str(tmp_path / "report")]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    assert "Simultaneous faults" in res.output and "| score | commissioned | 0 | blockage1+degradation1 |" in res.output
    summary = json.loads((tmp_path / "cmp" / "compound.json").read_text())
    assert summary["records"] == ["vibration1__score__s0"]
    assert len(list((tmp_path / "cmp" / "tokens").glob("*.tokens.h5"))) == 4
    section = (tmp_path / "report" / "compound.section.md").read_text()
    assert section.startswith("### Simultaneous faults") and "antenna evidence channel" in section
    res = CliRunner().invoke(app, args[:-2] + ["--pairs", "blockage1+blockage2"])
    assert res.exit_code != 0 and "two severities" in res.output
