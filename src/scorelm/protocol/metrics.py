"""Classifier metrics (paper, "Metrics and uncertainty").

- capture-mean recall R_s: recall per target recording, averaged equally over recordings;
- pooled four-fault balanced accuracy and macro-F1 over all decisions; a Healthy
  (or any non-fault) prediction on a fault window is a false negative for its true fault;
- population SD (ddof=0) across seeds;
- confusion matrices with four true-fault rows and five predicted-class columns.
"""
from __future__ import annotations

import numpy as np
from sklearn.metrics import confusion_matrix, f1_score, recall_score

from ..recordings import Fault

FAULT_IDS: tuple[int, ...] = tuple(int(f) for f in Fault if f != Fault.HEALTHY)
CLASS_IDS: tuple[int, ...] = tuple(int(f) for f in Fault)


def capture_mean_recall(y_true: np.ndarray, y_pred: np.ndarray, recording: np.ndarray) -> float:
    """R_s = mean over recordings g of (1/n_g) sum_i 1[pred == true]; in [0, 1]."""
    y_true, y_pred, recording = map(np.asarray, (y_true, y_pred, recording))
    if len(y_true) == 0:
        return float("nan")
    per = [np.mean(y_pred[recording == g] == y_true[recording == g]) for g in dict.fromkeys(recording.tolist())]
    return float(np.mean(per))


def per_recording_recall(y_true, y_pred, recording) -> dict[str, float]:
    y_true, y_pred, recording = map(np.asarray, (y_true, y_pred, recording))
    return {str(g): float(np.mean(y_pred[recording == g] == y_true[recording == g]))
            for g in dict.fromkeys(recording.tolist())}


def balanced_accuracy_4(y_true, y_pred) -> float:
    """Mean recall over the four faults (labels restricted to faults present in y_true)."""
    labels = [c for c in FAULT_IDS if c in set(np.asarray(y_true).tolist())]
    return float(recall_score(y_true, y_pred, labels=labels, average="macro", zero_division=0))


def macro_f1_4(y_true, y_pred) -> float:
    """(1/4) sum_c 2TP_c / (2TP_c + FP_c + FN_c) over the four faults."""
    labels = [c for c in FAULT_IDS if c in set(np.asarray(y_true).tolist())]
    return float(f1_score(y_true, y_pred, labels=labels, average="macro", zero_division=0))


def per_class_recall(y_true, y_pred) -> dict[int, float]:
    y_true, y_pred = np.asarray(y_true), np.asarray(y_pred)
    return {c: float(np.mean(y_pred[y_true == c] == c)) for c in FAULT_IDS if np.any(y_true == c)}


def fault_confusion(y_true, y_pred) -> np.ndarray:
    """(4, 5) counts: rows true faults (vibration..degradation), columns predicted healthy..degradation."""
    cm = confusion_matrix(y_true, y_pred, labels=list(CLASS_IDS))
    return cm[1:, :]


def summarise(values: list[float]) -> tuple[float, float]:
    """(mean, population SD) over seeds, ignoring NaN."""
    v = np.asarray([x for x in values if x == x], dtype=float)
    if len(v) == 0:
        return float("nan"), float("nan")
    return float(v.mean()), float(v.std(ddof=0))
