"""Stored recipes: flattened JSON-comparable settings, and what changed since a record ran."""
from scorelm.protocol.recipes import flat_settings, recipe_changes


def test_nested_settings_flatten_to_dotted_names_with_tuples_as_the_lists_json_gives_back():
    assert flat_settings({"epochs": 3, "pretrain": {"epochs": 60, "widths": (16, 32)}}) == \
        {"epochs": 3, "pretrain.epochs": 60, "pretrain.widths": [16, 32]}


def test_changes_name_each_stored_setting_that_differs_and_ignore_settings_added_since():
    stored = {"name": "dddg", "epochs": 2, "pretrain": {"lr": 1e-3}, "widths": [1, 2]}
    now = {"name": "dddg", "epochs": 3, "pretrain": {"lr": 1e-3}, "widths": (1, 2), "added_later": True}
    assert recipe_changes(stored, now) == ["epochs: 2 -> 3"]
    assert recipe_changes(None, now) == [] and recipe_changes(now, now) == []
