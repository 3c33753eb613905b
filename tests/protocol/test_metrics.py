import numpy as np

from scorelm.protocol.metrics import (balanced_accuracy_4, capture_mean_recall, fault_confusion, macro_f1_4,
                                      summarise)


def test_capture_mean_recall_weights_recordings_equally():
    y = np.array([1, 1, 1, 1, 2, 2])
    p = np.array([1, 1, 1, 1, 3, 3])
    g = np.array(["a", "a", "a", "a", "b", "b"])
    assert capture_mean_recall(y, p, g) == 0.5          # pooled accuracy would be 4/6


def test_healthy_prediction_is_a_false_negative_in_f1_and_ba():
    y = np.array([1, 2, 3, 4])
    perfect = macro_f1_4(y, y)
    with_healthy = macro_f1_4(y, np.array([0, 2, 3, 4]))
    assert perfect == 1.0 and with_healthy < 1.0
    assert balanced_accuracy_4(y, np.array([0, 2, 3, 4])) == 0.75


def test_macro_f1_matches_the_paper_formula():
    y = np.array([1, 1, 2, 2, 3, 3, 4, 4])
    p = np.array([1, 2, 2, 2, 3, 0, 4, 1])
    f1 = []
    for c in (1, 2, 3, 4):
        tp = np.sum((p == c) & (y == c)); fp = np.sum((p == c) & (y != c)); fn = np.sum((p != c) & (y == c))
        f1.append(2 * tp / (2 * tp + fp + fn))
    assert np.isclose(macro_f1_4(y, p), np.mean(f1))


def test_confusion_has_four_fault_rows_and_five_prediction_columns():
    cm = fault_confusion(np.array([1, 2, 3, 4]), np.array([0, 2, 3, 1]))
    assert cm.shape == (4, 5)
    assert cm[0, 0] == 1 and cm[3, 1] == 1


def test_population_sd_uses_ddof_zero():
    assert summarise([1.0, 3.0]) == (2.0, 1.0)
