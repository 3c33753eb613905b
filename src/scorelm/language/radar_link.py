"""From the radar protocol to the language interface: frozen SCORE fold models' window scores.

Each SCORE job record of the primary sweep holds, for its fold, the four raw cosine scores and
the decision of every target ten-frame window (``horizons["10"]``) and of every source fault
window (``source_windows``), all computed by that fold's frozen encoder and readout. Fold k of
the language stage is the radar fold that holds out ``FAULT_RECORDINGS[k]``: its training
windows are its own source windows, its evaluation candidates its own target windows, so every
evaluation window is scored by its own fold's model and no training window comes from the
held-out recording.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import DataError
from ..protocol.sweep import collect
from ..protocol.windows import CENTRE_WINDOW
from ..recordings import FAULT_RECORDINGS
from .qa_data import ScoredWindow


def score_records(run_dir: str | Path, seed: int = 0) -> dict[str, dict]:
    """Primary, full-variant, all-label SCORE records of one seed, by target recording."""
    out = {}
    for r in collect(Path(run_dir)):
        j = r["job"]
        if (j["method"] == "score" and not j["overrides"] and j["experiment"] == "primary"
                and j["budget"] is None and int(j["seed"]) == seed and "horizons" in r):
            out[j["target"]] = r
    return out


def _windows(block: dict, fold: int, length: int = CENTRE_WINDOW) -> list[ScoredWindow]:
    out = []
    for s, pred, true, rec, start in zip(block["scores"], block["pred"], block["true"], block["recording"],
                                         block["start_index"]):
        if int(true) == 0:
            continue
        out.append(ScoredWindow(f"{rec}:{int(start)}", rec, fold, int(true), int(pred),
                                np.asarray(s, dtype=np.float32), tuple(range(int(start), int(start) + length))))
    return out


def fold_windows_from_run(run_dir: str | Path, seed: int = 0):
    """A ``fold_windows(fold) -> (train ScoredWindows, eval ScoredWindows)`` over a SCORE sweep."""
    records = score_records(run_dir, seed)
    missing = [t for t in FAULT_RECORDINGS if t not in records]
    if len(missing) == len(FAULT_RECORDINGS):
        raise DataError(run_dir, f"no primary SCORE records of seed {seed}; run `scorelm evaluate --methods score` first")

    def fold_windows(fold: int) -> tuple[Sequence[ScoredWindow], Sequence[ScoredWindow]]:
        target = FAULT_RECORDINGS[fold]
        if target not in records:
            raise DataError(run_dir, f"no SCORE record for fold {fold} ({target}-excluded, seed {seed})")
        r = records[target]
        return _windows(r["source_windows"], fold), _windows(r["horizons"][str(CENTRE_WINDOW)], fold)

    fold_windows.available = [i for i, t in enumerate(FAULT_RECORDINGS) if t in records]
    return fold_windows
