"""Rankings across independent sessions: per-session rows, spread over sessions, rank agreement."""
import json

import pytest
from typer.testing import CliRunner

from scorelm.cli import app
from scorelm.errors import DataError
from scorelm.protocol.session_ranking import STUDY_TITLE, run_session_ranking, section_markdown

runner = CliRunner()
FOLDS = {"vibration1": 1, "blockage1": 3}          # held-out recording -> its fault class


def _write(run, label, seed, target, correct, identity, n=4, profile="paper"):
    """One done primary record of ``label`` with ``correct`` of its ``n`` 10-frame windows right."""
    cls = FOLDS[target]
    pred = [cls] * correct + [0] * (n - correct)
    rec = {"done": True, "method_label": label, "data_identity": identity,
           "job": {"experiment": "primary", "budget": None, "seed": seed, "target": target, "method": label,
                   "profile": profile, "overrides": []},
           "horizons": {"10": {"true": [cls] * n, "pred": pred, "recording": [target] * n}}}
    jobs = run / "jobs"
    jobs.mkdir(parents=True, exist_ok=True)
    (jobs / f"primary__{label}__{target}__s{seed}__{profile}.json").write_text(json.dumps(rec))


def _session(root, name, identity, correct_by_method, seeds=(0,)):
    """A run folder whose every method covers both folds at ``seeds``; recall = correct / 4 on each fold."""
    run = root / name
    for label, correct in correct_by_method.items():
        for seed in seeds:
            for target in FOLDS:
                _write(run, label, seed, target, correct, identity)
    return run


def test_each_method_gets_one_cell_per_session_with_its_spread_and_ranks(tmp_path):
    s0 = _session(tmp_path, "s0", "id0", {"a": 4, "b": 3, "c": 2})
    s1 = _session(tmp_path, "s1", "id1", {"a": 2, "b": 4, "c": 1})
    s = run_session_ranking([("s0", s0), ("s1", s1)], [0], tmp_path / "out")
    rows = {r["method"]: r for r in s["rows"]}
    assert [r["method"] for r in s["rows"]] == ["b", "a", "c"]          # best mean over sessions first
    assert rows["a"]["per_session"] == {"s0": 100.0, "s1": 50.0}
    assert rows["a"]["mean"] == 75.0 and rows["a"]["session_sd"] == 25.0   # population SD over sessions
    assert rows["b"]["mean"] == 87.5 and rows["b"]["session_sd"] == 12.5
    assert rows["a"]["ranks"] == {"s0": 1, "s1": 2} and rows["b"]["ranks"] == {"s0": 2, "s1": 1}
    assert rows["a"]["class_recall_10"]["vibration"] == 75.0
    assert rows["a"]["class_recall_by_session"]["s1"]["vibration"] == 50.0
    assert rows["c"]["class_recall_by_session"]["s0"]["blockage"] == 50.0
    (pair,) = s["pairs"]
    assert pair["sessions"] == ["s0", "s1"] and pair["methods"] == 3
    assert (pair["agree"], pair["pairs"]) == (2, 3)                     # a>c and b>c kept, a>b flipped
    assert pair["tau"] == pytest.approx(1 / 3)
    section = (tmp_path / "out" / "session_ranking.section.md").read_text()
    assert STUDY_TITLE in section and "| `a` | 100.00 | 50.00 | 75.00 | 25.00 | one seed | 1 / 2 |" in section
    assert "| `c` | 50 / - / 50 / - | 25 / - / 25 / - |" in section   # faults without a fold here read '-'
    assert json.loads((tmp_path / "out" / "session_ranking.json").read_text())["sessions"][1]["data_identity"] == "id1"


def test_a_method_missing_a_fold_or_a_seed_in_one_session_is_listed_not_averaged(tmp_path):
    s0 = _session(tmp_path, "s0", "id0", {"a": 4, "b": 3}, seeds=(0, 1))
    s1 = _session(tmp_path, "s1", "id1", {"a": 2}, seeds=(0, 1))
    _write(s1, "b", 0, "vibration1", 4, "id1")                        # b: one fold of one seed only
    _session(tmp_path, "s1", "id1", {"c": 1}, seeds=(0,))             # c: seed 1 never ran there
    _session(tmp_path, "s0", "id0", {"c": 1}, seeds=(0, 1))
    s = run_session_ranking([("s0", s0), ("s1", s1)], [0, 1], tmp_path / "out")
    assert [r["method"] for r in s["rows"]] == ["a"]
    assert s["absent"] == {"b": ["s1"], "c": ["s1"]}
    assert s["sessions"][1]["partial"] == {"b": [0, 1], "c": [1]}
    assert "`b` (missing: s1)" in section_markdown(s)
    only_seed0 = run_session_ranking([("s0", s0), ("s1", s1)], [0], tmp_path / "out0")
    assert [r["method"] for r in only_seed0["rows"]] == ["a", "c"]


def test_the_seed_spread_is_the_mean_within_session_sd_and_is_compared_with_several_seeds(tmp_path):
    s0 = _session(tmp_path, "s0", "id0", {"a": 4}, seeds=(0,))
    _session(tmp_path, "s0", "id0", {"a": 2}, seeds=(1,))               # a: 100 then 50 on session 0
    s1 = _session(tmp_path, "s1", "id1", {"a": 3}, seeds=(0, 1))        # 75 twice on session 1
    s = run_session_ranking([("s0", s0), ("s1", s1)], [0, 1], tmp_path / "out")
    (row,) = s["rows"]
    assert row["per_session"] == {"s0": 75.0, "s1": 75.0} and row["session_sd"] == 0.0
    assert row["seed_sd"] == 12.5                                        # mean of 25 (session 0) and 0
    assert ("Of the 1 methods whose decisions change with the seed, 0 spread more over sessions than over seeds "
            "(mean SD over sessions 0.00, over seeds 12.50)." in section_markdown(s))
    steady = _session(tmp_path, "steady", "id2", {"a": 4}, seeds=(0, 1))
    other = _session(tmp_path, "other", "id3", {"a": 2}, seeds=(0, 1))
    same = run_session_ranking([("steady", steady), ("other", other)], [0, 1], tmp_path / "out2")
    assert "change with the seed" not in section_markdown(same)          # a deterministic row: no seed spread


def test_the_same_session_twice_a_mixed_run_or_an_empty_one_is_refused_before_anything_is_written(tmp_path):
    s0 = _session(tmp_path, "s0", "id0", {"a": 4})
    copy = _session(tmp_path, "copy", "id0", {"a": 4})
    with pytest.raises(DataError, match="one session entered twice"):
        run_session_ranking([("s0", s0), ("copy", copy)], [0], tmp_path / "bad")
    mixed = _session(tmp_path, "mixed", "id1", {"a": 4})
    _write(mixed, "b", 0, "vibration1", 4, "id2")
    with pytest.raises(DataError, match="mixed.*data identities"):
        run_session_ranking([("s0", s0), ("mixed", mixed)], [0], tmp_path / "bad")
    with pytest.raises(DataError, match="no primary records at seeds"):
        run_session_ranking([("s0", s0), ("copy", copy)], [5], tmp_path / "bad")
    with pytest.raises(DataError, match="no such run folder"):
        run_session_ranking([("s0", s0), ("gone", tmp_path / "gone")], [0], tmp_path / "bad")
    with pytest.raises(ValueError, match="at least two"):
        run_session_ranking([("s0", s0)], [0], tmp_path / "bad")
    with pytest.raises(ValueError, match="unique"):
        run_session_ranking([("s0", s0), ("s0", copy)], [0], tmp_path / "bad")
    assert not (tmp_path / "bad").exists()


def test_a_method_at_a_reduced_profile_is_its_own_row(tmp_path):
    s0 = _session(tmp_path, "s0", "id0", {"a": 4})
    s1 = tmp_path / "s1"
    for target in FOLDS:
        _write(s1, "a", 0, target, 4, "id1", profile="quick")
    s = run_session_ranking([("s0", s0), ("s1", s1)], [0], tmp_path / "out")
    assert s["rows"] == [] and s["absent"] == {"a": ["s1"], "a (quick)": ["s0"]}
    assert "No method has a complete row in every session" in section_markdown(s)


def test_the_command_writes_the_section_and_rejects_a_malformed_entry(tmp_path):
    s0 = _session(tmp_path, "s0", "id0", {"a": 4, "b": 2})
    s1 = _session(tmp_path, "s1", "id1", {"a": 3, "b": 1})
    res = runner.invoke(app, ["session-ranking", "--entry", f"s0={s0}", "--entry", f"s1={s1}", "--out",
                              str(tmp_path / "cli"), "--report-dir", str(tmp_path / "rep")])
    assert res.exit_code == 0, res.output
    assert STUDY_TITLE in res.output and (tmp_path / "rep" / "session_ranking.section.md").is_file()
    bad = runner.invoke(app, ["session-ranking", "--entry", str(s0), "--entry", f"s1={s1}"])
    assert bad.exit_code == 2 and "NAME=RUN_DIR" in bad.output
    one = runner.invoke(app, ["session-ranking", "--entry", f"s0={s0}", "--out", str(tmp_path / "x")])
    assert one.exit_code == 2 and not (tmp_path / "x").exists()
