"""Late fusion of two directional readouts from their stored records (beyond the paper)."""
import pytest

from scorelm.errors import DataError
from scorelm.protocol.fusion import fuse_pair, fused_records, fusion_label


def _rec(label, target, seed, scores, true, profile="paper", experiment="primary", budget=None, n_params=10):
    method = label.split("[")[0]
    h = {"recording": [target] * len(true), "start_index": [10 * i for i in range(len(true))], "true": list(true),
         "scores": [list(s) for s in scores], "pred": [max(range(4), key=lambda c: s[c]) + 1 for s in scores]}
    return {"key": f"{experiment}__{label}__{target}__s{seed}", "method_label": label, "classes": [1, 2, 3, 4],
            "job": {"method": method, "target": target, "seed": seed, "profile": profile, "experiment": experiment,
                    "budget": budget, "resample": 0, "overrides": []},
            "horizons": {"1": h, "10": h}, "done": True, "n_params": n_params}


def test_the_fused_score_is_the_mean_of_the_two_cosine_vectors_and_decides_by_its_argmax():
    # each part is wrong on one window (the other's right there); the mean is right on both
    a = _rec("score", "vibration1", 0, [[0.9, 0.2, 0.0, 0.0], [0.50, 0.45, 0.0, 0.0]], [1, 2])
    b = _rec("raw_readout", "vibration1", 0, [[0.3, 0.4, 0.0, 0.0], [0.1, 0.9, 0.0, 0.0]], [1, 2])
    assert a["horizons"]["10"]["pred"] == [1, 1] and b["horizons"]["10"]["pred"] == [2, 2]
    f = fuse_pair(a, b)
    assert f["method_label"] == fusion_label("score", "raw_readout") == "score+raw_readout"
    assert f["horizons"]["10"]["scores"][0] == pytest.approx([0.6, 0.3, 0.0, 0.0])
    assert f["horizons"]["10"]["scores"][1] == pytest.approx([0.3, 0.675, 0.0, 0.0])
    assert f["horizons"]["10"]["pred"] == [1, 2] and f["horizons"]["10"]["true"] == [1, 2]
    assert f["n_params"] == 20 and f["job"]["target"] == "vibration1" and f["job"]["overrides"] == []


def test_fusing_records_of_different_windows_or_classes_is_refused_naming_both_records():
    a = _rec("score", "vibration1", 0, [[1, 0, 0, 0]], [1])
    b = _rec("raw_readout", "vibration1", 0, [[1, 0, 0, 0]], [1])
    b["horizons"] = {h: {**v, "start_index": [5]} for h, v in b["horizons"].items()}
    with pytest.raises(DataError, match=r"primary__score__vibration1__s0 and primary__raw_readout__vibration1__s0.*start_index"):
        fuse_pair(a, b)
    c = _rec("raw_readout", "vibration1", 0, [[1, 0, 0, 0]], [1])
    c["classes"] = [0, 1, 2, 3]
    with pytest.raises(DataError, match="classes differ"):
        fuse_pair(a, c)


def test_only_jobs_both_parts_completed_at_the_same_fold_seed_and_profile_are_fused():
    s = [[1, 0, 0, 0]]
    records = [_rec("score", "vibration1", 0, s, [1]), _rec("raw_readout", "vibration1", 0, s, [1]),
               _rec("score", "vibration2", 0, s, [1]),                                  # no raw readout job
               _rec("score", "vibration1", 1, s, [1]), _rec("raw_readout", "vibration1", 1, s, [1], profile="quick"),
               _rec("score", "vibration1", 2, s, [1], experiment="labels", budget=1),
               _rec("raw_readout", "vibration1", 2, s, [1], experiment="labels", budget=1)]
    fused = fused_records(records)
    assert [(r["job"]["target"], r["job"]["seed"]) for r in fused] == [("vibration1", 0)]


def test_the_fusion_table_gives_each_part_over_exactly_the_fused_jobs():
    from scorelm.protocol.report import fusion_rows

    right, wrong = [[1.0, 0.0, 0.0, 0.0]], [[0.0, 1.0, 0.0, 0.0]]
    records = [_rec("score", "vibration1", 0, right, [1]), _rec("raw_readout", "vibration1", 0, right, [1]),
               _rec("score", "vibration1", 1, wrong, [1])]            # a seed the raw readout did not run
    rows = fusion_rows(records)
    assert len(rows) == 1 and rows[0]["method"] == "score+raw_readout" and rows[0]["seeds"] == 1
    first, second = rows[0]["parts"]
    assert first["recall_10"][0] == 100.0 and first["seeds"] == 1     # seed 1's wrong window stays out
    assert second["recall_10"][0] == 100.0 and rows[0]["recall_10"][0] == 100.0


def test_a_fusion_whose_jobs_cover_only_some_of_the_runs_folds_gives_no_row():
    from scorelm.protocol.report import fusion_rows

    s = [[1.0, 0.0, 0.0, 0.0]]
    records = [_rec("score", "vibration1", 0, s, [1]), _rec("raw_readout", "vibration1", 0, s, [1]),
               _rec("raw_readout", "vibration2", 0, s, [1])]           # SCORE never ran vibration2
    assert fusion_rows(records) == []


def _skip(label, target, seed, budget, resample=0):
    return {"key": f"labels__{label}__{target}__s{seed}__b{budget}r{resample}", "method_label": label, "done": True,
            "skipped": "too few source windows",
            "job": {"method": label, "target": target, "seed": seed, "profile": "paper", "experiment": "labels",
                    "budget": budget, "resample": resample, "overrides": []}}


def test_label_budget_jobs_are_fused_per_budget_and_resample_and_a_skip_of_both_parts_stays_a_skip():
    from scorelm.protocol.fusion import fused_label_records

    s = [[1, 0, 0, 0]]
    records = [_rec("score", "vibration1", 1, s, [1], experiment="labels", budget=1),
               _rec("raw_readout", "vibration1", 1, s, [1], experiment="labels", budget=1),
               _rec("raw_readout", "vibration1", 1, s, [1], experiment="labels", budget=2),   # no SCORE job
               _skip("score", "blockage1", 1, 20), _skip("raw_readout", "blockage1", 1, 20),
               _rec("score", "vibration1", 1, s, [1])]                                          # primary: not here
    r2 = _rec("raw_readout", "vibration1", 1, s, [1], experiment="labels", budget=1)
    r2["job"]["resample"] = 1                                                   # another stored selection
    fused = fused_label_records(records + [r2])
    assert [(r["job"]["target"], r["job"]["budget"], r["job"]["resample"], "skipped" in r) for r in fused] == [
        ("vibration1", 1, 0, False), ("blockage1", 20, 0, True)]
    assert all(r["method_label"] == "score+raw_readout" for r in fused)


def test_the_fused_label_curve_ends_at_the_fused_primary_jobs_and_counts_a_joint_skip_as_a_skip():
    from scorelm.protocol.fusion import fused_label_records
    from scorelm.protocol.report import label_rows

    right, wrong = [[1.0, 0.0, 0.0, 0.0]], [[0.0, 1.0, 0.0, 0.0]]
    base = [_rec("score", "vibration1", 1, right, [1]), _rec("raw_readout", "vibration1", 1, wrong, [1]),
            _rec("score", "blockage1", 1, wrong, [3]), _rec("raw_readout", "blockage1", 1, [[0, 0, 1.0, 0]], [3]),
            _rec("score", "vibration1", 1, right, [1], experiment="labels", budget=20),
            _rec("raw_readout", "vibration1", 1, [[0.2, 0.1, 0, 0]], [1], experiment="labels", budget=20),
            _skip("score", "blockage1", 1, 20), _skip("raw_readout", "blockage1", 1, 20)]
    rows = {(r["method"], r["budget"]): r for r in label_rows(base + fused_label_records(base) + fused_records(base))}
    f20 = rows[("score+raw_readout", "20")]
    assert f20["recall_10"][0] == 100.0 and f20["skipped_folds"] == ["blockage1"] and f20["seeds"] == [1]
    # all windows: vibration1 fused (1.0 + 0, 0 + 1.0) ties at argmax 1 -> right; blockage1 (0,1,0,0)+(0,0,1,0): 2 -> wrong
    assert rows[("score+raw_readout", "all (primary)")]["recall_10"][0] == 50.0


def test_source_window_scores_are_fused_too_so_the_fusion_gets_a_selective_prediction_row():
    from scorelm.protocol.report import selective_rows

    src = {"recording": ["healthy", "vibration2"], "start_index": [0, 10], "true": [0, 1]}
    a = _rec("score", "vibration1", 0, [[0.9, 0.1, 0.0, 0.0]], [1])
    b = _rec("raw_readout", "vibration1", 0, [[0.5, 0.3, 0.0, 0.0]], [1])
    a["source_windows"] = {**src, "scores": [[0.2, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]]}
    b["source_windows"] = {**src, "scores": [[0.0, 0.4, 0.0, 0.0], [0.6, 0.0, 0.0, 0.0]]}
    f = fuse_pair(a, b)
    assert f["source_windows"]["scores"] == [pytest.approx([0.1, 0.2, 0.0, 0.0]), pytest.approx([0.8, 0.0, 0.0, 0.0])]
    rows = selective_rows([a, b, f], method="score+raw_readout")
    # fused target (0.7, 0.2, 0, 0): max softmax 0.385 above the 10 % quantile of the fused source windows' (0.296)
    assert [(r["coverage"], r["selective_recall"], r["recordings_accepted"]) for r in rows] == [(100.0, 100.0, 1)]
    b["source_windows"] = {**src, "start_index": [0, 20], "scores": b["source_windows"]["scores"]}
    with pytest.raises(DataError, match="source windows differ in `start_index`"):
        fuse_pair(a, b)
    del b["source_windows"]
    assert "source_windows" not in fuse_pair(a, b)              # a part that kept none: no fused threshold
