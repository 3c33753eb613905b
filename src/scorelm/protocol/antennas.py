"""Validating the per-antenna evidence channel against known attenuated antennas (beyond the paper).

The paper's language interface cannot say "receiver three failed" without "an additional
validated evidence channel" (Discussion). :mod:`scorelm.dsp.antennas` is that channel; this
study measures how often it names the right receivers and transmitters.

Protocol (healthy-only reference, no fault recording enters any fit):

* the reference is fitted on the first half of the healthy recording's quality frames;
* every recording is cut into non-overlapping windows (ten frames by default) inside runs of
  consecutive quality frames (a frame with an all-zero receiving device is excluded, as in the
  paper's protocol); the healthy recording contributes only windows of its second
  half, so no evaluated healthy frame was fitted;
* truth: the receivers and transmitters under the blockage layer, the receivers under the
  conductive foil (the simulator's ground truth ``covered_rx`` / ``covered_tx``); none for
  healthy, vibration and misalignment. Without ground truth (a real capture) the study still
  reports what it flags, with truth marked unknown;
* per recording and side: window exact-set accuracy (flagged set = truth set, both sides),
  precision and recall over all windows, false flags per window, and the mean deficit of truth
  and of other antennas (dB);
* severity by extent: for blockage (30 / 60 % of the aperture) and degradation (6 / 10 RX)
  the physics predicts more attenuated antennas at severity 2, so the mean count of flagged
  antennas per window is compared between the two captures of each fault.

Levels are cached per recording under ``OUT/levels/`` (atomic writes), so an interrupted study
resumes; ``antennas.json`` and ``antennas.section.md`` summarise.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Callable

import numpy as np

from ..atomic import atomic_path, write_json
from ..dsp.antennas import DEFAULT_BINS, DEFAULT_THRESHOLD_DB, LEVELS_VERSION, SIDES, AntennaReference
from ..errors import DataError
from ..radar import DEFAULT_GEOMETRY
from ..recordings import RECORDING_NAMES, Fault, FrameSource
from .cells import cell
from .windows import CENTRE_WINDOW, consecutive_runs, split_windows

STUDY_VERSION = 4                # 2: Hann range window; 3: scene offset = median of the clear antennas; 4: periodic Hann
HEALTHY = "healthy"
#: Faults whose second acquisition setting covers more antennas (blockage 30 -> 60 %, foil 6 -> 10 RX).
EXTENT_FAULTS = ("blockage", "degradation")

ProgressFn = Callable[[str, int, int], None]


def quality_windows(indices: np.ndarray, quality: np.ndarray, length: int) -> list[np.ndarray]:
    """Non-overlapping windows of ``length`` positions inside runs of consecutive quality frames of one
    recording (the protocol's window rule, ``windows.consecutive_runs`` + ``windows.split_windows``).

    indices: (n,) frame indices in store order; quality: (n,) bool. Returns position arrays.
    """
    return split_windows(consecutive_runs(np.asarray(indices), np.flatnonzero(quality)), length)


def source_truth(source: FrameSource, rec: str) -> dict[str, list[int]] | None:
    """1-based attenuated antennas {"rx": [...], "tx": [...]} of ``rec`` from a simulator's ground truth,
    or None when the source has none."""
    summary = getattr(source, "recording_summary", None)
    if summary is None:
        return None
    s = summary(rec)
    return {"rx": sorted(int(r) + 1 for r in s["covered_rx"]), "tx": sorted(int(t) for t in s["covered_tx"])}


def _levels_key(source_id: str, rec: str, n_bins: int, max_frames: int | None) -> str:
    blob = json.dumps([LEVELS_VERSION, source_id, rec, n_bins, max_frames], sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


class _Head:
    """The first ``n`` frames of one recording of a source (for ``max_frames``)."""

    def __init__(self, source: FrameSource, n: int | None):
        self.source, self.n = source, n
        self.geometry = getattr(source, "geometry", DEFAULT_GEOMETRY)

    def recordings(self) -> list[str]:
        return self.source.recordings()

    def frame_infos(self, rec: str):
        return self.source.frame_infos(rec)[: self.n]

    def read(self, rec: str, index: int) -> np.ndarray:
        return self.source.read(rec, index)


def _quality(infos, no_zero_device: np.ndarray) -> np.ndarray:
    """(n,) bool: the source's quality flag and no all-zero receiving device (the paper's exclusion)."""
    return np.array([i.quality_ok for i in infos], bool) & no_zero_device


def cached_levels(source: FrameSource, source_id: str, rec: str, cache: Path, n_bins: int, max_frames: int | None,
                  workers: int, progress: ProgressFn | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(levels (n, n_rx + n_tx) dB, frame indices (n,), quality (n,)) of ``rec``, from ``cache`` when computed."""
    from .. import pipeline

    key = _levels_key(source_id, rec, n_bins, max_frames)
    path = cache / f"{rec}.npz"
    if path.exists():
        try:
            with np.load(path, allow_pickle=False) as z:
                stored, levels, index, quality = str(z["key"]), z["levels"], z["index"], z["quality"]
                version = int(z["levels_version"]) if "levels_version" in z.files else 2
        except (OSError, KeyError, ValueError) as exc:
            raise DataError(path, f"not a readable antenna-level cache ({type(exc).__name__}); delete it") from exc
        if version != LEVELS_VERSION:
            raise DataError(path, f"antenna levels of another level definition (version {version}; this is "
                                  f"{LEVELS_VERSION}, see dsp.antennas); delete the cache to measure them again")
        if stored != key:
            raise DataError(path, "antenna levels of another input or setting; use another --out")
        return levels, index, quality
    view = _Head(source, max_frames)
    infos = view.frame_infos(rec)
    levels, ok = pipeline.antenna_levels_of(view, rec, n_bins, workers, progress)
    index = np.array([i.index for i in infos], np.int64)
    quality = _quality(infos, ok)
    with atomic_path(path, ".npz.part") as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, key=np.array(key), levels=levels, index=index, quality=quality,
                     levels_version=np.array(LEVELS_VERSION))
    return levels, index, quality


def reference_from_frames(frames, threshold_db: float = DEFAULT_THRESHOLD_DB,
                          where: str = "input") -> AntennaReference | None:
    """The evidence channel's reference from the levels of every quality frame of the healthy recordings
    (fault id 0) of a FrameSet (``FrameSet.antenna_levels``, from the front end or a token store); None
    when it has no healthy frame. Raises DataError naming ``where`` when the frames carry no levels of
    this level definition (token stores written before the stores held levels: extract them again)."""
    levels = frames.antenna_levels
    if levels is None:
        stale = frames.meta.get("antenna_levels_stale")
        raise DataError(where, "the frames carry no per-antenna levels" + (
            f" of this level definition (stored: {stale})" if stale else "") +
            "; extract the token stores again into a fresh folder (`scorelm extract`) or give raw input")
    keep = (frames.labels == int(Fault.HEALTHY)) & frames.quality
    if not keep.any():
        return None
    d = frames.meta["antenna_levels"]
    return AntennaReference.fit(levels[keep], int(d["n_rx"]), threshold_db, int(d["n_bins"]),
                                where=f"{where} (healthy frames)")


def _side_scores(flagged: list[list[int]], deficit: np.ndarray, truth: list[int]) -> dict:
    """Precision, recall, false flags per window and mean deficits of one side against its truth."""
    t = set(truth)
    tp = sum(len(set(f) & t) for f in flagged)
    fp = sum(len(set(f) - t) for f in flagged)
    fn = sum(len(t - set(f)) for f in flagged)
    mask = np.zeros(deficit.shape[1], bool)
    mask[[k - 1 for k in truth]] = True
    return {"precision": tp / (tp + fp) if tp + fp else None, "recall": tp / (tp + fn) if tp + fn else None,
            "false_flags_per_window": fp / len(flagged),
            "truth_deficit_db": float(deficit[:, mask].mean()) if mask.any() else None,
            "other_deficit_db": float(deficit[:, ~mask].mean()) if (~mask).any() else None,
            "other_max_deficit_db": float(deficit[:, ~mask].max()) if (~mask).any() else None}


def score_recording(ref: AntennaReference, levels: np.ndarray, windows: list[np.ndarray],
                    truth: dict[str, list[int]] | None, evidence: list[dict] | None = None) -> dict:
    """Window evidence of one recording against its truth (1-based antennas per side, or None = unknown).

    ``evidence``: the windows' ``ref.window_evidence`` when the caller has computed them already.
    """
    if evidence is None:
        evidence = [ref.window_evidence(levels[w]) for w in windows]
    elif len(evidence) != len(windows):
        raise ValueError(f"score_recording: {len(evidence)} evidence entries for {len(windows)} windows")
    row: dict = {"windows": len(windows), "truth": truth,
                 "mean_flagged": float(np.mean([len(e["attenuated_rx"]) + len(e["attenuated_tx"]) for e in evidence]))
                 if evidence else None}
    for side in SIDES:
        n = ref.n_rx if side == "rx" else ref.n_tx
        row[f"flag_counts_{side}"] = [int(sum(k in e[f"attenuated_{side}"] for e in evidence)) for k in range(1, n + 1)]
    if truth is None or not windows:
        return row
    row["exact"] = float(np.mean([all(sorted(e[f"attenuated_{s}"]) == truth[s] for s in SIDES) for e in evidence]))
    for side in SIDES:
        deficit = np.array([e[f"deficit_{side}_db"] for e in evidence])
        row[side] = _side_scores([e[f"attenuated_{side}"] for e in evidence], deficit, truth[side])
    return row


def extent_ordering(rows: dict[str, dict]) -> dict[str, dict]:
    """Per fault of :data:`EXTENT_FAULTS` with both captures present: the mean flagged antennas per
    window at each severity and whether severity 2 flags more."""
    out = {}
    for fault in EXTENT_FAULTS:
        n1, n2 = rows.get(f"{fault}1", {}).get("mean_flagged"), rows.get(f"{fault}2", {}).get("mean_flagged")
        if n1 is None or n2 is None:
            continue
        out[fault] = {"severity1": n1, "severity2": n2, "ordered": bool(n2 > n1)}
    return out


def frames_levels(frames, rec: str, max_frames: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(levels (n, n_rx + n_tx) dB, frame indices (n,), quality (n,)) of ``rec`` from a FrameSet's own levels
    (the token stores' or the front end's), its first ``max_frames`` frames when given."""
    pos = frames.of_recording(rec)[:max_frames]
    return frames.antenna_levels[pos], frames.index[pos], frames.quality[pos]


def run_antenna_study(source: FrameSource, source_id: str, out: Path, window: int = CENTRE_WINDOW,
                      threshold_db: float = DEFAULT_THRESHOLD_DB, n_bins: int = DEFAULT_BINS,
                      max_frames: int | None = None, workers: int = 1, progress: ProgressFn | None = None,
                      frames=None) -> dict:
    """Fit the healthy reference, score every recording, write ``antennas.json`` and the report section.

    ``frames`` (optional): the source's FrameSet (its token stores) whose per-antenna levels are used
    instead of reading the raw frames again, when it has levels over ``n_bins`` bins of every recording;
    otherwise the levels are measured from ``source`` into ``out/levels`` caches. ``source`` gives the
    truth either way.
    """
    out = Path(out)
    recs = source.recordings()
    if HEALTHY not in recs:
        raise DataError(source_id, f"the antenna study needs a '{HEALTHY}' recording for its reference; "
                                   f"found {', '.join(recs)}")
    stored = None if frames is None or frames.antenna_levels is None else frames.meta.get("antenna_levels", {})
    if stored is not None and int(stored.get("n_bins", -1)) == n_bins and set(recs) <= set(frames.recordings()):
        data = {r: frames_levels(frames, r, max_frames) for r in recs}
        for r, (_, idx, _) in data.items():
            if idx.tolist() != [i.index for i in source.frame_infos(r)][:max_frames]:
                raise DataError(source_id, f"the frames given for recording {r} are not this source's frames")
    else:
        data = {r: cached_levels(source, source_id, r, out / "levels", n_bins, max_frames, workers, progress)
                for r in recs}
    lv, idx, q = data[HEALTHY]
    half = len(idx) // 2
    fit_rows = np.flatnonzero(q[:half])
    if fit_rows.size < 2:
        raise DataError(f"{source_id}:{HEALTHY}", f"needs at least two quality frames in its first half for the "
                                                 f"antenna reference; found {fit_rows.size}")
    n_rx = getattr(source, "geometry", DEFAULT_GEOMETRY).n_rx
    ref = AntennaReference.fit(lv[fit_rows], n_rx, threshold_db, n_bins, where=f"{source_id}:{HEALTHY}")
    rows = {}
    for r in recs:
        lv, idx, q = data[r]
        qq = q.copy()
        if r == HEALTHY:
            qq[:half] = False                      # evaluate only frames the reference did not see
        infos = source.frame_infos(r)
        rows[r] = {"fault": Fault(infos[0].fault).label if infos else None,
                   **score_recording(ref, lv, quality_windows(idx, qq, window), source_truth(source, r))}
    result = {"study_version": STUDY_VERSION, "input": source_id, "window": window, "max_frames": max_frames,
              "reference": ref.to_dict(), "reference_frames": int(fit_rows.size), "recordings": rows,
              "extent_ordering": extent_ordering(rows)}
    write_json(out / "antennas.json", result)
    with atomic_path(out / "antennas.section.md", ".md.part") as tmp:
        tmp.write_text(section_markdown(result))
    return result


def headline(result: dict) -> str:
    """One line: mean recall and precision per side over the recordings with covered antennas, and the
    largest false-flag rate over the others."""
    rows = [r for r in result["recordings"].values() if r.get("truth") is not None and r["windows"]]
    parts = []
    for side, name in (("rx", "receivers"), ("tx", "transmitters")):
        hit = [r[side] for r in rows if r["truth"][side]]
        if hit:
            recall = cell(np.mean([h['recall'] for h in hit]), 1, 100)
            precision = cell(np.mean([h['precision'] or 0.0 for h in hit]), 1, 100)
            parts.append(f"covered {name} found in {recall} % (precision {precision} %) over {len(hit)} recordings")
    clean = [r for r in rows if not r["truth"]["rx"] and not r["truth"]["tx"]]
    if clean:
        worst = max(r["rx"]["false_flags_per_window"] + r["tx"]["false_flags_per_window"] for r in clean)
        parts.append(f"at most {worst:.2f} false flags per window on {len(clean)} recordings without covered antennas")
    return "antenna evidence: " + ("; ".join(parts) if parts else "no ground truth to score against")


def _truth(t: list[int] | None) -> str:
    return "unknown" if t is None else (",".join(map(str, t)) or "none")


def section_markdown(result: dict) -> str:
    """The report section: per recording and side, what the evidence channel flags against the truth."""
    ref = result["reference"]
    lines = ["### Per-antenna evidence channel (beyond the paper)", "",
             f"Receivers and transmitters reading more than {ref['threshold_db']:.0f} dB below a healthy reference "
             f"({result['reference_frames']} frames of the healthy recording's first half; the scene's common power "
             f"change removed as the median deficit of each side's clear antennas, those within the threshold of the least attenuated one) are reported as attenuated, per "
             f"{result['window']}-frame window. Truth: antennas under the blockage layer or the foil. Healthy "
             "rows use only the second half of the healthy recording. Exact: both flagged sets equal the truth.", "",
             "| recording | windows | exact % | side | flagged / window | truth | precision % | recall % "
             "| false flags / window | truth deficit dB | other deficit dB (max) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    order = {n: i for i, n in enumerate(RECORDING_NAMES)}
    for name, r in sorted(result["recordings"].items(), key=lambda kv: (order.get(kv[0], len(order)), kv[0])):
        for i, side in enumerate(SIDES):
            s = r.get(side, {})
            truth = None if r["truth"] is None else r["truth"][side]
            head = [name, str(r["windows"]), cell(r.get("exact"), 1, 100)] if i == 0 else ["", "", ""]
            flagged = f"{sum(r[f'flag_counts_{side}']) / r['windows']:.2f}" if r["windows"] else "-"
            other = f"{cell(s.get('other_deficit_db'), 1)} ({cell(s.get('other_max_deficit_db'), 1)})"
            lines.append("| " + " | ".join(head + [side.upper(), flagged, _truth(truth),
                                                   cell(s.get("precision"), 1, 100), cell(s.get("recall"), 1, 100),
                                                   cell(s.get("false_flags_per_window"), 1),
                                                   cell(s.get("truth_deficit_db"), 1), other])
                         + " |")
    ext = result.get("extent_ordering") or {}
    if ext:
        lines += ["", "Severity by extent (mean flagged antennas per window; the physics predicts more at severity 2):", "",
                  "| fault | severity 1 | severity 2 | ordered |", "|---|---|---|---|"]
        lines += [f"| {f} | {e['severity1']:.2f} | {e['severity2']:.2f} | {'yes' if e['ordered'] else 'no'} |"
                  for f, e in ext.items()]
    lines.append("")
    return "\n".join(lines)
