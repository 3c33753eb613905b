import numpy as np
import pytest

from scorelm.protocol.budgets import draw_selections, select


def test_budget_selections_are_nested_and_per_class():
    labels = np.array([0] * 6 + [1] * 4 + [2] * 8)
    sel = draw_selections({"vibration1": labels})
    one = select(sel, "vibration1", 0, 1, labels)
    two = select(sel, "vibration1", 0, 2, labels)
    assert len(one) == 3 and len(two) == 6
    assert set(one) <= set(two)
    assert sorted(np.bincount(labels[two]).tolist()) == [2, 2, 2]


def test_budget_beyond_a_class_skips_the_fold():
    labels = np.array([0] * 6 + [1] * 4)
    sel = draw_selections({"x": labels})
    assert select(sel, "x", 0, 5, labels) is None
    assert len(select(sel, "x", 0, None, labels)) == 10


def test_resamples_differ_but_are_reproducible():
    labels = np.array([0] * 20 + [1] * 20)
    a = draw_selections({"x": labels}, seed=0)
    b = draw_selections({"x": labels}, seed=0)
    assert a == b
    assert a["folds"]["x"][0] != a["folds"]["x"][1]


def test_stored_selections_that_are_not_readable_are_named_not_drawn_again(tmp_path):
    from scorelm.errors import DataError
    from scorelm.protocol.budgets import load_or_draw

    path = tmp_path / "label_selections.json"
    labels = {"vibration1": np.repeat(np.arange(5), 30)}
    first = load_or_draw(path, labels)
    assert load_or_draw(path, labels) == first                       # stored once, read back
    path.write_text("{")
    with pytest.raises(DataError, match="label_selections.json: not readable JSON"):
        load_or_draw(path, labels)
    assert path.read_text() == "{"                                   # left as found, not redrawn
