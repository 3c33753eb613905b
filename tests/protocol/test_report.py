"""Report helpers: the paper's row order and the printed recipe deviations of reduced profiles."""
from scorelm.protocol.report import method_order, recipe_deviations


def _record(method, label, profile, overrides=()):
    return {"method_label": label, "job": {"method": method, "profile": profile, "overrides": [list(o) for o in overrides]}}


def test_rows_follow_the_papers_order_with_variants_and_extra_baselines_last():
    labels = ["score", "centroid", "radrnet", "score[variant=no_legacy]", "rdcnn", "dwcn", "coral"]
    assert sorted(labels, key=method_order) == ["rdcnn", "coral", "dwcn", "radrnet", "score", "centroid",
                                                "score[variant=no_legacy]"]


def test_a_reduced_profile_lists_each_setting_that_differs_from_the_paper_recipe():
    devs = recipe_deviations([_record("rdcnn", "rdcnn", "quick"), _record("rdcnn", "rdcnn", "quick")])
    assert list(devs) == ["rdcnn (quick)"]
    assert any(d.startswith("epochs: 6 (paper 60)") for d in devs["rdcnn (quick)"])


def test_paper_profile_runs_have_no_deviation_entry_and_nested_configs_are_flattened():
    devs = recipe_deviations([_record("rdcnn", "rdcnn", "paper"), _record("score", "score", "quick")])
    assert "rdcnn (paper)" not in devs
    assert any(d.startswith("pretrain.epochs:") for d in devs["score (quick)"])


def test_the_reduced_radrnet_profile_prints_its_architecture_deviations():
    devs = recipe_deviations([_record("radrnet", "radrnet", "quick")])["radrnet (quick)"]
    assert any(d.startswith("d_model:") for d in devs) and any(d.startswith("epochs:") for d in devs)
