import json

import numpy as np
import pytest

from scorelm.protocol.geometry import (GeometryConfig, displacement_cosines, fold_geometry, group_shares, headline,
                                       run_fold, run_geometry, section_markdown, summarise)
from scorelm.protocol.sweep import Job, SweepContext, run_job

CAPTURES = ["vibration1", "vibration2", "blockage1", "blockage2", "degradation1"]


def test_equidistant_capture_centres_give_every_displacement_pair_a_cosine_of_one_half():
    # healthy and four captures at the vertices of a regular simplex (unit vectors e_0..e_4)
    e = np.eye(5)
    t = displacement_cosines({r: e[i + 1] for i, r in enumerate(CAPTURES[:4])}, healthy=e[0])
    c = np.array([[t["cosine"][r][q] for q in CAPTURES[:4]] for r in CAPTURES[:4]])
    assert np.allclose(c[~np.eye(4, dtype=bool)], 0.5) and np.allclose(np.diag(c), 1.0)
    assert t["norm"]["vibration1"] == pytest.approx(np.sqrt(2.0))


def test_a_capture_on_the_healthy_centre_is_named():
    with pytest.raises(ValueError, match="blockage1 sits on the healthy centre"):
        displacement_cosines({"vibration1": np.ones(3), "blockage1": np.zeros(3)}, healthy=np.zeros(3))


def test_group_shares_split_each_named_captures_squared_displacement_over_the_groups():
    groups = {"a": slice(0, 2), "b": slice(2, 3)}
    centres = {"vibration1": np.array([1.0, 2.0, 3.0]), "blockage1": np.array([0.0, 0.0, 2.0]), "x": np.ones(3)}
    out = group_shares(centres, np.zeros(3), groups, ["vibration1", "blockage1", None, "absent"])
    assert sorted(out) == ["blockage1", "vibration1"]                      # only the named captures present
    assert out["vibration1"] == pytest.approx({"a": 5 / 14, "b": 9 / 14})
    assert out["blockage1"] == pytest.approx({"a": 0.0, "b": 1.0})


def _table(pairs: dict[tuple[str, str], float]) -> dict:
    cos = {r: {q: 1.0 if r == q else 0.0 for q in CAPTURES} for r in CAPTURES}
    for (r, q), v in pairs.items():
        cos[r][q] = cos[q][r] = v
    return cos


def test_the_held_out_capture_is_compared_with_its_twin_and_the_nearest_capture_of_another_fault():
    cos = _table({("degradation1", "blockage1"): 0.7, ("degradation1", "vibration2"): 0.2,
                  ("vibration1", "vibration2"): 0.9, ("blockage1", "blockage2"): 0.5, ("vibration1", "blockage1"): 0.3})
    g = fold_geometry(cos, "degradation1")          # its twin, degradation2, is not among these captures
    assert g["twin"] is None and g["margin"] is None and g["nearest_is_twin"] is None
    assert g["nearest_other"] == "blockage1" and g["nearest_other_cos"] == 0.7
    g = fold_geometry(cos, "vibration2")            # twin vibration1 (0.9) beats degradation1 (0.2)
    assert g["twin"] == 0.9 and g["nearest_other"] == "degradation1" and g["margin"] == pytest.approx(0.7)
    assert g["nearest_is_twin"] is True
    # source pairs of vibration2's fold: blockage1-blockage2 the only same-fault pair
    assert g["source_same"] == 0.5
    assert g["source_other"] == pytest.approx((0.3 + 0.7) / 5)     # 5 different-fault pairs: 0.3, 0.7 and three zeros
    assert fold_geometry(cos, "blockage2")["nearest_is_twin"] is True   # 0.5 against 0.0


def _record(target, seed, twin, other, space_twin_in=None):
    s = {"twin": twin, "nearest_other": "blockage1", "nearest_other_cos": other, "margin": twin - other,
         "nearest_is_twin": twin > other, "source_same": 0.5, "source_other": 0.5}
    return {"method_label": "score", "seed": seed, "target": target, "fault": target[:-1],
            "spaces": {"encoded": s, "input tokens": dict(s, twin=space_twin_in or twin,
                                                          margin=(space_twin_in or twin) - other)}}


def test_the_summary_averages_folds_and_counts_each_capture_once_before_encoding():
    recs = [_record("vibration1", 0, 0.9, 0.5), _record("vibration1", 1, 0.7, 0.5),
            _record("degradation1", 0, 0.4, 0.6, space_twin_in=0.8)]
    s = summarise(recs)
    enc, inp = s["score | encoded"], s["score | input tokens"]
    assert enc["seeds"] == [0, 1] and enc["records"] == 3 and enc["nearest_is_twin"] == 2
    assert enc["twin"] == pytest.approx((0.9 + 0.7 + 0.4) / 3)
    assert enc["per_fault"]["degradation"]["margin"] == pytest.approx(-0.2)
    assert inp["seeds"] == ["any"] and inp["records"] == 2                  # vibration1 counted once
    md = section_markdown(s, recs)
    assert "| score | encoded | 0,1 | 0.67 | 0.53 |" in md and "2/3" in md
    assert "| score | 0 | degradation1 | 0.40 vs blockage1 0.60 | 0.80 vs blockage1 0.60 |" in md
    assert headline(s).startswith("capture geometry: held-out capture nearest its source twin, encoded 2/3 (margin")
    assert "input tokens 1/2" in headline(s)
    variant = dict(recs[0], method_label="score[variant=physical_only]")
    md = section_markdown(summarise(recs + [variant]), recs + [variant])
    assert "| score[variant=physical_only] | encoded |" in md and "| score[variant=physical_only] | 0 |" not in md


def test_a_fold_reuses_the_primary_protocols_encoder_and_never_fits_on_the_held_out_capture(ci_tokens, tmp_path,
                                                                                             monkeypatch):
    from scorelm.io.stores import load_frameset
    from scorelm.methods.score.method import ScoreMethod

    run_job(Job("score", "blockage1", 0, "ci"), SweepContext(ci_tokens, tmp_path / "run", horizons=(10,)))
    seen = []
    fit = ScoreMethod.fit
    monkeypatch.setattr(ScoreMethod, "fit", lambda self, data, seed: seen.append(data.frames.recordings())
                        or fit(self, data, seed))
    frames = load_frameset(ci_tokens)
    rec, computed = run_fold(frames, "blockage1", 0, GeometryConfig("ci"), tmp_path / "geo",
                             tmp_path / "run" / "encoder_cache")
    assert computed and rec["encoder_from_cache"] and seen and all("blockage1" not in r for r in seen)
    assert rec["twin"] == "blockage2"
    for space in ("encoded", "input tokens"):
        g = rec["spaces"][space]
        assert set(g["cosine"]) == set(frames.recordings()) - {"healthy"}       # every fault capture, held-out included
        assert g["twin"] == pytest.approx(g["cosine"]["blockage1"]["blockage2"]) and -1 <= g["twin"] <= 1
        assert g["nearest_other"] not in ("blockage1", "blockage2")
    shares = rec["spaces"]["input tokens"]["group_share"]
    assert set(shares) == {"blockage1", "blockage2", rec["spaces"]["input tokens"]["nearest_other"]}
    assert all(sum(v.values()) == pytest.approx(1.0) and list(v)[0] == "loop_iq" for v in shares.values())
    md = section_markdown(summarise([rec]), [rec])
    assert "Where each displacement lies" in md and "| blockage1 | blockage2 | twin |" in md
    older = {**rec, "seed": 9, "spaces": {k: {f: v for f, v in g.items() if f != "group_share"}
                                          for k, g in rec["spaces"].items()}}   # a later seed without the shares
    assert "| blockage1 | blockage2 | twin |" in section_markdown(summarise([rec, older]), [rec, older])
    header = next(line for line in md.splitlines() if line.startswith("| held-out | capture |"))
    assert header.index("loop_iq") < header.index("doppler_response") < header.index("legacy_geometry")  # token order
    again, computed = run_fold(frames, "blockage1", 0, GeometryConfig("ci"), tmp_path / "geo", tmp_path / "nowhere")
    assert not computed and again == rec


def test_a_healthy_target_is_refused(ci_tokens, tmp_path):
    from scorelm.io.stores import load_frameset

    with pytest.raises(ValueError, match="fault recording"):
        run_fold(load_frameset(ci_tokens), "healthy", 0, GeometryConfig("ci"), tmp_path, tmp_path / "cache")


def test_the_geometry_command_writes_records_summary_and_a_report_section(ci_tokens, tmp_path):
    from typer.testing import CliRunner

    from scorelm.cli import app

    res = CliRunner().invoke(app, ["geometry", "--tokens", str(ci_tokens), "--run", str(tmp_path / "run"),
                                   "--out", str(tmp_path / "geo"), "--profile", "ci", "--folds", "vibration1",
                                   "--report-dir", str(tmp_path / "report")])
    assert res.exit_code == 0, res.output
    assert "Capture geometry" in res.output and "| score | encoded | 0 |" in res.output
    summary = json.loads((tmp_path / "geo" / "geometry.json").read_text())
    assert summary["records"] == ["vibration1__score__s0"] and summary["summary"]["score | encoded"]["records"] == 1
    assert (tmp_path / "report" / "geometry.section.md").read_text().startswith("### Capture geometry")
    res = CliRunner().invoke(app, ["geometry", "--tokens", str(ci_tokens), "--out", str(tmp_path / "geo"),
                                   "--profile", "ci", "--folds", "nothing1"])
    assert res.exit_code != 0 and "nothing1" in res.output


def test_run_geometry_summarises_every_variant_it_ran(ci_tokens, tmp_path):
    from scorelm.io.stores import load_frameset

    configs = [GeometryConfig("ci"), GeometryConfig("ci", variant="physical_only")]
    s = run_geometry(load_frameset(ci_tokens), configs, [0], tmp_path / "geo", tmp_path / "cache", ["blockage2"])
    assert sorted(s) == ["score | encoded", "score | input tokens", "score[variant=physical_only] | encoded",
                         "score[variant=physical_only] | input tokens", "score[variant=physical_only] | variant inputs"]
    assert len(list((tmp_path / "geo" / "folds").glob("*.json"))) == 2
    assert s["score[variant=physical_only] | variant inputs"]["seeds"] == ["any"]
    # the physical-only encoder reads the descriptors alone, so its own input geometry is not the 566-coordinate one
    assert s["score[variant=physical_only] | variant inputs"]["twin"] != s["score | input tokens"]["twin"]
    md = (tmp_path / "geo" / "geometry.section.md").read_text()
    assert "| score[variant=physical_only] | variant inputs | any |" in md
