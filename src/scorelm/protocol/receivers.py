"""Validating the per-receiver evidence channel against known attenuated receivers (beyond the paper).

The paper's language interface cannot say "receiver three failed" without "an additional
validated evidence channel" (Discussion). :mod:`scorelm.dsp.receivers` is that channel; this
study measures how often it names the right receivers.

Protocol (healthy-only reference, no fault recording enters any fit):

* the reference is fitted on the first half of the healthy recording's quality frames;
* every recording is cut into the protocol's non-overlapping windows (ten frames by default,
  quality-excluded frames break windows); the healthy recording contributes only windows of
  its second half, so no evaluated healthy frame was fitted;
* truth: the receivers under the blockage layer or the conductive foil (the simulator's ground
  truth, ``covered_rx``); none for healthy, vibration and misalignment. Without ground truth
  (a real capture) the study still reports what it flags, with truth marked unknown;
* per recording: window exact-set accuracy (flagged set = truth set), receiver-level precision
  and recall over all windows, false flags per window, and the mean deficit of truth and of
  other receivers (dB).

Levels are cached per recording under ``OUT/levels/`` (atomic writes), so an interrupted study
resumes; ``receivers.json`` and ``receivers.section.md`` summarise.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Callable

import numpy as np

from ..atomic import atomic_path, write_json
from ..dsp.receivers import DEFAULT_BINS, DEFAULT_THRESHOLD_DB, ReceiverReference
from ..errors import DataError
from ..radar import DEFAULT_GEOMETRY
from ..recordings import Fault, FrameSource
from .windows import CENTRE_WINDOW

STUDY_VERSION = 1
HEALTHY = "healthy"


def quality_windows(indices: np.ndarray, quality: np.ndarray, length: int) -> list[np.ndarray]:
    """Non-overlapping windows of ``length`` positions inside runs of consecutive quality frames.

    indices: (n,) frame indices in store order; quality: (n,) bool. Returns position arrays.
    """
    out: list[np.ndarray] = []
    pos = np.flatnonzero(quality)
    if pos.size == 0:
        return out
    for block in np.split(pos, np.flatnonzero(np.diff(indices[pos]) != 1) + 1):
        out.extend(block[k * length:(k + 1) * length] for k in range(len(block) // length))
    return out


def source_truth(source: FrameSource, rec: str) -> list[int] | None:
    """1-based attenuated receivers of ``rec`` from a simulator's ground truth, or None when unknown."""
    summary = getattr(source, "recording_summary", None)
    if summary is None:
        return None
    return sorted(int(r) + 1 for r in summary(rec)["covered_rx"])


def _levels_key(source_id: str, rec: str, n_bins: int, max_frames: int | None) -> str:
    blob = json.dumps([STUDY_VERSION, source_id, rec, n_bins, max_frames], sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def cached_levels(source: FrameSource, source_id: str, rec: str, cache: Path, n_bins: int, max_frames: int | None,
                  workers: int, progress: Callable[[str, int, int], None] | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(levels (n, n_rx) dB, frame indices (n,), quality (n,)) of ``rec``, from ``cache`` when already computed."""
    from ..pipeline import receiver_levels_of

    key = _levels_key(source_id, rec, n_bins, max_frames)
    path = cache / f"{rec}.npz"
    if path.exists():
        try:
            with np.load(path, allow_pickle=False) as z:
                if str(z["key"]) == key:
                    return z["levels"], z["index"], z["quality"]
        except (OSError, KeyError, ValueError) as exc:
            raise DataError(path, f"not a readable receiver-level cache ({type(exc).__name__}); delete it") from exc
        raise DataError(path, "receiver levels of another input or setting; use another --out")
    infos = source.frame_infos(rec)[:max_frames]
    view = _Head(source, rec, len(infos))
    levels = receiver_levels_of(view, rec, n_bins, workers, progress)
    index = np.array([i.index for i in infos], np.int64)
    quality = np.array([i.quality_ok for i in infos], bool) & np.isfinite(levels).all(axis=1)
    with atomic_path(path, ".npz.part") as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, key=np.array(key), levels=levels, index=index, quality=quality)
    return levels, index, quality


class _Head:
    """The first ``n`` frames of one recording of a source (for ``--max-frames``)."""

    def __init__(self, source: FrameSource, rec: str, n: int):
        self.source, self.rec, self.n = source, rec, n
        self.geometry = getattr(source, "geometry", DEFAULT_GEOMETRY)

    def recordings(self) -> list[str]:
        return [self.rec]

    def frame_infos(self, rec: str):
        return self.source.frame_infos(rec)[: self.n]

    def read(self, rec: str, index: int) -> np.ndarray:
        return self.source.read(rec, index)


def healthy_reference(source: FrameSource, threshold_db: float = DEFAULT_THRESHOLD_DB, n_bins: int = DEFAULT_BINS,
                      workers: int = 1, progress: Callable[[str, int, int], None] | None = None,
                      where: str = "input") -> ReceiverReference | None:
    """The evidence channel's reference from every quality frame of the source's healthy recordings
    (fault id 0); None when the source has no healthy recording."""
    from ..pipeline import receiver_levels_of

    parts = []
    for rec in source.recordings():
        infos = source.frame_infos(rec)
        if not infos or infos[0].fault != Fault.HEALTHY:
            continue
        levels = receiver_levels_of(source, rec, n_bins, workers, progress)
        parts.append(levels[np.array([i.quality_ok for i in infos], bool)])
    if not parts:
        return None
    return ReceiverReference.fit(np.concatenate(parts), threshold_db, n_bins, where=f"{where} (healthy frames)")


def score_recording(ref: ReceiverReference, levels: np.ndarray, windows: list[np.ndarray],
                    truth: list[int] | None) -> dict:
    """Window evidence of one recording against its truth (1-based receivers, or None = unknown)."""
    evidence = [ref.window_evidence(levels[w]) for w in windows]
    flagged = [e["attenuated_rx"] for e in evidence]
    deficit = np.array([e["deficit_db"] for e in evidence]).reshape(len(windows), ref.n_rx)
    row: dict = {"windows": len(windows), "truth_rx": truth,
                 "flag_counts": [int(sum(k in f for f in flagged)) for k in range(1, ref.n_rx + 1)],
                 "mean_flagged": float(np.mean([len(f) for f in flagged])) if flagged else float("nan")}
    if truth is None or not windows:
        return row
    t = set(truth)
    tp = sum(len(set(f) & t) for f in flagged)
    fp = sum(len(set(f) - t) for f in flagged)
    fn = sum(len(t - set(f)) for f in flagged)
    mask = np.zeros(ref.n_rx, bool)
    mask[[k - 1 for k in truth]] = True
    row.update({"exact": float(np.mean([set(f) == t for f in flagged])),
                "precision": tp / (tp + fp) if tp + fp else None, "recall": tp / (tp + fn) if tp + fn else None,
                "false_flags_per_window": fp / len(windows),
                "truth_deficit_db": float(deficit[:, mask].mean()) if mask.any() else None,
                "other_deficit_db": float(deficit[:, ~mask].mean()) if (~mask).any() else None,
                "other_max_deficit_db": float(deficit[:, ~mask].max()) if (~mask).any() else None})
    return row


def run_receiver_study(source: FrameSource, source_id: str, out: Path, window: int = CENTRE_WINDOW,
                       threshold_db: float = DEFAULT_THRESHOLD_DB, n_bins: int = DEFAULT_BINS,
                       max_frames: int | None = None, workers: int = 1,
                       progress: Callable[[str, int, int], None] | None = None) -> dict:
    """Fit the healthy reference, score every recording, write ``receivers.json`` and the report section."""
    out = Path(out)
    recs = source.recordings()
    if HEALTHY not in recs:
        raise DataError(source_id, f"the receiver study needs a '{HEALTHY}' recording for its reference; "
                                   f"found {', '.join(recs)}")
    data = {r: cached_levels(source, source_id, r, out / "levels", n_bins, max_frames, workers, progress) for r in recs}
    lv, idx, q = data[HEALTHY]
    half = len(idx) // 2
    fit_rows = np.flatnonzero(q[:half])
    if fit_rows.size < 2:
        raise DataError(f"{source_id}:{HEALTHY}", f"needs at least two quality frames in its first half for the "
                                                 f"receiver reference; found {fit_rows.size}")
    ref = ReceiverReference.fit(lv[fit_rows], threshold_db, n_bins, where=f"{source_id}:{HEALTHY}")
    rows = {}
    for r in recs:
        lv, idx, q = data[r]
        qq = q.copy()
        if r == HEALTHY:
            qq[:half] = False                      # evaluate only frames the reference did not see
        infos = source.frame_infos(r)
        fault = Fault(infos[0].fault).label if infos else "?"
        rows[r] = {"fault": fault, **score_recording(ref, lv, quality_windows(idx, qq, window), source_truth(source, r))}
    result = {"study_version": STUDY_VERSION, "input": source_id, "window": window, "max_frames": max_frames,
              "reference": ref.to_dict(), "reference_frames": int(fit_rows.size), "recordings": rows}
    write_json(out / "receivers.json", result)
    with atomic_path(out / "receivers.section.md", ".md.part") as tmp:
        tmp.write_text(section_markdown(result))
    return result


def _pct(v) -> str:
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{100 * v:.1f}"


def _db(v) -> str:
    return "-" if v is None else f"{v:.1f}"


def section_markdown(result: dict) -> str:
    """The report section: per recording, what the evidence channel flags against the truth."""
    ref = result["reference"]
    lines = ["### Per-receiver evidence channel (beyond the paper)", "",
             f"Receivers reading more than {ref['threshold_db']:.0f} dB below a healthy reference "
             f"({result['reference_frames']} frames of the healthy recording's first half; the scene's common power "
             f"change removed as the lower quartile over receivers) are reported as attenuated, per "
             f"{result['window']}-frame window. Truth: receivers under the blockage layer or the foil. Healthy "
             "rows use only the second half of the healthy recording.", "",
             "| recording | windows | truth RX | exact set % | precision % | recall % | false flags / window "
             "| truth deficit dB | other deficit dB (max) |", "|---|---|---|---|---|---|---|---|---|"]
    for name, r in result["recordings"].items():
        truth = "unknown" if r["truth_rx"] is None else (",".join(map(str, r["truth_rx"])) or "none")
        lines.append(f"| {name} | {r['windows']} | {truth} | {_pct(r.get('exact'))} | {_pct(r.get('precision'))} | "
                     f"{_pct(r.get('recall'))} | {_db(r.get('false_flags_per_window'))} | "
                     f"{_db(r.get('truth_deficit_db'))} | {_db(r.get('other_deficit_db'))} "
                     f"({_db(r.get('other_max_deficit_db'))}) |")
    lines.append("")
    return "\n".join(lines)
