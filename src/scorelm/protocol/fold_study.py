"""What the per-fold studies over SCORE's fold models share (``severity``, ``geometry``).

Each study refits nothing that the primary protocol has: for a held-out fault recording and a
seed it builds the fold's source-only fit data, loads that fold's label-free pretrained encoder
from an encoder cache when the primary run left one there (else pretrains it), fits the
directional readout on the source windows, and then measures something about the held-out
capture. Records are one JSON file per (fold, method label, seed) under ``<out>/folds/``,
written atomically and reused on a rerun when their hash matches.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..atomic import atomic_path, read_json, write_json
from ..errors import DataError
from ..frameset import FrameSet
from ..methods import registry
from ..profiles import check_profile
from ..recordings import FAULT_NAMES, FAULT_RECORDINGS, Fault, recording_spec
from .folds import Fold, get_fold
from .sweep import _safe, data_identity, encoder_cache, set_job_threads, source_fit_data, variant_label
from .windows import CENTRE_WINDOW


@dataclass(frozen=True)
class FoldStudyConfig:
    """One study over SCORE (or a variant) at ``profile``, one seed per record; ``window`` frames per window."""

    profile: str = "paper"
    variant: str | None = None          # None: the full encoder; else a ScoreConfig variant
    window: int = CENTRE_WINDOW

    def __post_init__(self) -> None:
        check_profile(self.profile)
        if self.window < 1:
            raise ValueError(f"{type(self).__name__}.window must be >= 1; got {self.window}")

    @property
    def overrides(self) -> dict:
        return {} if self.variant is None else {"variant": self.variant}

    @property
    def method_label(self) -> str:
        return variant_label("score", self.variant)


@dataclass
class FoldFit:
    """A fitted fold: the SCORE method, its source fit data, labelled source windows and the held-out frames."""

    method: object                      # a fitted ScoreMethod
    fold: Fold
    data: object                        # FitData (source frames, windows, labels)
    windows: list[np.ndarray]           # labelled source windows (positions into data.frames)
    labels: np.ndarray                  # (n_windows,) their Fault ids
    held_out: FrameSet                  # the held-out fault recording's frames (read by no fit)


@dataclass
class FoldRecord:
    """Where one (fold, config, seed) record of a study lives and what it is keyed by."""

    spec: object                        # RecordingSpec of the held-out fault recording
    method: object                      # a fresh (unfitted) ScoreMethod of the config
    identity: str                       # data identity of the token stores
    config_hash: str
    path: Path
    done: dict | None                   # the reusable record already there, if any

    def header(self, config: FoldStudyConfig, seed: int) -> dict:
        """The fields every study's record starts with (call after the method is fitted)."""
        return {"key": self.path.stem, "target": self.spec.name, "fault": FAULT_NAMES[int(self.spec.fault) - 1],
                "seed": int(seed), "method_label": config.method_label, "config": asdict(config),
                "config_hash": self.config_hash, "data_identity": self.identity,
                "encoder_from_cache": bool(self.method.encoder_from_cache)}

    def fit(self, frames: FrameSet, seed: int, cache: Path) -> FoldFit:
        """:func:`fit_fold` of this record's method on its held-out recording's fold."""
        return fit_fold(frames, self.spec.name, seed, self.method, cache)


def fold_record(frames: FrameSet, target: str, seed: int, config: FoldStudyConfig, out: Path, version: int,
                what: str, force: bool = False) -> FoldRecord:
    """Key the record of ``target``'s fold; ValueError for a healthy target. ``done`` is the record at
    the path when its hash matches (and not ``force``)."""
    spec = recording_spec(target)
    if spec.fault == Fault.HEALTHY:
        raise ValueError(f"the {what} study needs a fault recording as the held-out target; got healthy")
    method = registry.create("score", profile=config.profile, **config.overrides)
    ident = data_identity(frames)
    chash = record_hash(version, config, spec.name, seed, ident, method.config_dict())
    path = record_path(out, spec.name, config, seed)
    return FoldRecord(spec, method, ident, chash, path, None if force else reusable(path, chash, what))


def fit_fold(frames: FrameSet, target: str, seed: int, method, cache: Path) -> FoldFit:
    """Fit ``method`` on ``target``'s fold from source recordings only (the cache's encoder when present)."""
    fold = get_fold(recording_spec(target).name, frames.recordings())
    set_job_threads()
    data, src_windows, src_labels = source_fit_data(frames, fold)
    with encoder_cache(Path(cache)):
        method.fit(data, seed)
    held_out = frames.subset(frames.of_recording(fold.target))
    return FoldFit(method, fold, data, src_windows, np.asarray(src_labels), held_out)


def record_hash(version: int, config: FoldStudyConfig, target: str, seed: int, ident: str, method_cfg: dict) -> str:
    blob = json.dumps([version, asdict(config), target, seed, ident, method_cfg], sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def record_path(out: Path, target: str, config: FoldStudyConfig, seed: int) -> Path:
    return Path(out) / "folds" / f"{_safe(f'{target}__{config.method_label}__s{seed}')}.json"


def read_record(path: Path, what: str) -> dict:
    """One fold record; DataError (a ValueError) naming the file when it is not a readable JSON object."""
    return read_json(path, f"a {what} record", "; records are written atomically, so this one is damaged: delete "
                                               "it to fit this fold again")


def reusable(path: Path, config_hash: str, what: str) -> dict | None:
    """The done record at ``path`` when its hash is ``config_hash``, else None."""
    if not path.is_file():
        return None
    old = read_record(path, what)
    return old if old.get("done") and old.get("config_hash") == config_hash else None


def study_records(out: Path, identity: str, what: str) -> list[dict]:
    """Every done fold record of the study folder ``out`` that ran on the token stores ``identity``.

    A study folder accumulates like a run folder: later calls with other seeds or variants add
    records, and the summary covers them all. A record of other token stores is an error.
    """
    records = []
    for path in sorted((Path(out) / "folds").glob("*.json")):
        rec = read_record(path, what)
        if not rec.get("done"):
            continue
        if rec.get("data_identity") != identity:
            raise DataError(path, f"ran on other token stores (data identity {rec.get('data_identity')}, "
                                  f"expected {identity}); use another --out")
        records.append(rec)
    return records


def run_folds(run_fold, frames: FrameSet, configs: list[FoldStudyConfig], seeds: list[int], out: Path, cache: Path,
              targets: list[str] | None, progress=None) -> None:
    """``run_fold(frames, target, seed, config, out, cache) -> (record, computed)`` for every (config, seed,
    target); ``targets`` None means every fault recording. ``progress(label, target, seed, computed)`` after each."""
    targets = list(FAULT_RECORDINGS) if targets is None else [recording_spec(t).name for t in targets]
    for config in configs:
        for seed in seeds:
            for t in targets:
                _, computed = run_fold(frames, t, seed, config, out, cache)
                if progress:
                    progress(config.method_label, t, seed, computed)


def mean_or_none(values) -> float | None:
    """Mean of the values that are numbers (None and non-finite values left out); None when none is."""
    v = [x for x in values if x is not None and np.isfinite(x)]
    return float(np.mean(v)) if v else None


def one_per_capture(records: list[dict]) -> list[dict]:
    """One record per held-out capture (its highest seed): for measures in which no seed enters."""
    return list({r["target"]: r for r in sorted(records, key=lambda r: r["seed"], reverse=True)}.values())


def run_study(what: str, run_fold, summarise, section, frames: FrameSet, configs: list[FoldStudyConfig],
              seeds: list[int], out: Path, cache: Path, targets: list[str] | None = None, progress=None) -> dict:
    """A whole study: every (config, seed, target) record (:func:`run_folds`), then one summary over all the
    folder's records (:func:`study_records`), written as ``<what>.json`` and ``<what>.section.md`` under ``out``
    (atomic). ``summarise(records) -> summary``; ``section(summary, records) -> Markdown``. Returns the summary."""
    run_folds(run_fold, frames, configs, seeds, out, cache, targets, progress)
    ident = data_identity(frames)
    records = study_records(out, ident, what)
    summary = summarise(records)
    write_json(Path(out) / f"{what}.json", {"data_identity": ident, "records": sorted(r["key"] for r in records),
                                            "summary": summary})
    with atomic_path(Path(out) / f"{what}.section.md", ".md.part") as tmp:
        tmp.write_text(section(summary, records))
    return summary
