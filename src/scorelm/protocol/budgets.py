"""Stored label-budget selections (paper, "Label budgets and component controls").

For every fold and each of five fixed resamples, one random order of the eligible
source ten-frame windows of each class is drawn once and stored; a budget of b
windows per class takes the first b of that order, so every method and budget
reuses the same selections (nested: the 2-window set contains the 1-window set).
A budget larger than a class's eligible windows makes the fold ineligible at that
budget (the paper's 20-window budget uses seven folds); ``None`` means all windows.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..atomic import read_json, write_json

BUDGETS: tuple[int | None, ...] = (1, 2, 5, 10, 20, None)
N_RESAMPLES = 5


def draw_selections(window_labels_by_fold: dict[str, np.ndarray], n_resamples: int = N_RESAMPLES,
                    seed: int = 0) -> dict:
    """Random per-class window orders.

    Args:
        window_labels_by_fold: fold target -> (n_windows,) Fault ids of that fold's source
            ten-frame windows, in ``make_windows`` order.
    Returns:
        {"seed", "n_resamples", "folds": {target: [[{class: [window ordinals...]}] per resample]}}
    """
    out: dict = {"seed": seed, "n_resamples": n_resamples, "folds": {}}
    for target, labels in sorted(window_labels_by_fold.items()):
        labels = np.asarray(labels)
        per_fold = []
        for r in range(n_resamples):
            rng = np.random.default_rng([seed, r, _stable(target)])
            per_fold.append({str(int(c)): rng.permutation(np.flatnonzero(labels == c)).tolist()
                             for c in np.unique(labels)})
        out["folds"][target] = per_fold
    return out


def select(selections: dict, target: str, resample: int, budget: int | None,
           labels: np.ndarray) -> np.ndarray | None:
    """Window ordinals chosen for ``budget`` per class, or None if the fold lacks enough windows.

    Args:
        labels: (n_windows,) the fold's source window labels (to check the stored selection matches).
    """
    if budget is None:
        return np.arange(len(labels))
    order = selections["folds"][target][resample]
    chosen = []
    for c, ids in order.items():
        if len(ids) < budget:
            return None
        ids = np.asarray(ids[:budget])
        if np.any(np.asarray(labels)[ids] != int(c)):
            raise ValueError(f"stored selection for fold {target!r} does not match its windows; "
                             "the token stores changed since the selections were drawn")
        chosen.append(ids)
    return np.sort(np.concatenate(chosen))


def load_or_draw(path: Path, window_labels_by_fold: dict[str, np.ndarray], seed: int = 0) -> dict:
    """Read stored selections from ``path`` or draw and store them once."""
    path = Path(path)
    if path.exists():
        return read_json(path, "the stored label selections", " (written atomically, so this is damage: restore it "
                                "from the archive, or delete it only if no label job of this run used it)")
    sel = draw_selections(window_labels_by_fold, seed=seed)
    write_json(path, sel)
    return sel


def _stable(name: str) -> int:
    import zlib

    return zlib.crc32(name.encode())
