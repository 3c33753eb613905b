"""Severity ordering under the capture-excluded protocol (beyond the paper).

The paper names severity estimation as future work, and its protocol couples recording and
severity: when a fault's capture at one severity is held out, the same fault's capture at the
other severity stays in the source. So the one question about severity that the protocol can
ask without labels from the target is ordinal: *is the held-out capture more or less severe
than the source capture of the same fault?*

SCORE's readout already measures displacement from the healthy centre. For a window mean z_w
(128,), the source healthy centre mu_0 and the unit direction d_c of fault c (both fitted on
source windows only, ``readout.DirectionalReadout``):

    a_w = (z_w - mu_0) . d_c          projection on the fault's direction (embedding units)
    n_w = ||z_w - mu_0||              distance from healthy, direction-free

The source reference is the mean of the same quantity over the source windows of fault c (all
from the other-severity capture). A target window reads "more severe than the source capture"
when its value exceeds that reference; the truth is whether the target's severity index (1 or
2, ``recordings.RecordingSpec``) exceeds the source capture's. Nothing here is fitted on, or
normalised by, the target: the rule has no free parameter.

The same two measures are also taken before encoding, on the frames' standardised tokens (masked
mean over valid peaks; the standardiser and a directional readout of its own fitted on the same
source windows), the space of the paper's "before" t-SNE. That separates what the encoder does to
the severity ordering from what the tokens already carry.

The projection uses the held-out capture's true fault (severity is judged given the diagnosis),
so these numbers are conditional on a correct fault decision; the record also keeps each
window's predicted fault so the two can be read together.

Severity indices are the dataset's acquisition settings, not magnitudes on one scale: for
blockage (30 / 60 %), degradation (6 / 16 against 10 / 16 RX covered) and misalignment (5 / 10
deg yaw) index 2 is the larger physical fault; for vibration (20 / 40 Hz) it is a higher
frequency, not a larger amplitude, so an ordering there is not implied by the physics.

Layout under the output folder (atomic files; reruns reuse records whose hash matches):

    folds/<target>__<method label>__s<seed>.json     one record per (fold, variant, seed)
    severity.json, severity.section.md               summary
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from ..atomic import write_json
from ..frameset import FrameSet
from ..methods.score.readout import DirectionalReadout, window_means
from ..recordings import FAULT_NAMES, other_severity, recording_spec
from .fold_study import FoldStudyConfig, fold_record, one_per_capture, run_study
from .windows import make_windows

MEASURES = ("projection", "distance")
# record field -> representation; "variant inputs" only for variants that read fewer than all coordinates
# (records written before it lack the field, and the summary leaves them out of that row)
SPACES = {"measures": "encoded", "input_measures": "input tokens", "variant_input_measures": "variant inputs"}
STUDY_VERSION = 2            # part of each record's hash: records of an older study are recomputed


SeverityConfig = FoldStudyConfig     # profile, variant, window (``fold_study``)


def severity_measures(readout: DirectionalReadout, window_z: np.ndarray, fault: int) -> dict[str, np.ndarray]:
    """a_w and n_w of window means (n, d) for ``fault`` (a Fault id in ``readout.classes``): each (n,)."""
    v = np.atleast_2d(np.asarray(window_z, np.float64)) - readout.mu0
    d = readout.directions[list(readout.classes).index(int(fault))]
    return {"projection": v @ d, "distance": np.linalg.norm(v, axis=1)}


def order_windows(target: dict[str, np.ndarray], source: dict[str, np.ndarray], target_more_severe: bool) -> dict:
    """Per measure: the source reference (mean), target values, per-window calls and their accuracy.

    target/source: measure -> (n,) values of the held-out capture's and the source capture's
    windows of the same fault. A window is called "more severe" when its value exceeds the
    source mean; ``target_more_severe`` is the truth.
    """
    out = {}
    for m in MEASURES:
        ref = float(np.mean(source[m]))
        vals = np.asarray(target[m], np.float64)
        calls = vals > ref
        out[m] = {"source_mean": ref, "source_sd": float(np.std(source[m])),
                  "target_median": float(np.median(vals)) if vals.size else float("nan"),
                  "ratio": float(np.median(vals) / ref) if vals.size and ref != 0 else float("nan"),
                  "more_severe": calls.tolist(),
                  "window_accuracy": float(np.mean(calls == target_more_severe)) if vals.size else float("nan"),
                  "capture_call": bool(np.median(vals) > ref) if vals.size else None}
    return out


def run_fold(frames: FrameSet, target: str, seed: int, config: SeverityConfig, out: Path, cache: Path,
             force: bool = False) -> tuple[dict, bool]:
    """Fit SCORE on ``target``'s fold (source only; the cache's encoder when present) and order the held-out capture.

    Returns (record, whether this call computed it).
    """
    key = fold_record(frames, target, seed, config, out, STUDY_VERSION, "severity", force)
    if key.done is not None:
        return key.done, False
    spec, method = key.spec, key.method
    fit = key.fit(frames, seed, cache)
    data, src_windows, src_labels = fit.data, fit.windows, fit.labels
    fault = int(spec.fault)
    src_z = method.embed(data.frames)
    src_fault = [w for w, y in zip(src_windows, src_labels) if int(y) == fault]
    tgt = fit.held_out
    tgt_windows = make_windows(tgt, config.window)
    tgt_means = window_means(method.embed(tgt), tgt_windows)
    source_name = other_severity(spec.name)
    truth = spec.severity > recording_spec(source_name).severity

    def before_encoding(pool) -> dict:
        """The measures on pooled inputs (``pool(frames) -> (F, k)``), with a source readout of their own."""
        src_in = pool(data.frames)
        readout_in = DirectionalReadout.fit(window_means(src_in, data.windows), np.asarray(data.window_labels),
                                            classes=method.classes)
        return order_windows(severity_measures(readout_in, window_means(pool(tgt), tgt_windows), fault),
                             severity_measures(readout_in, window_means(src_in, src_fault), fault), truth)
    record = {**key.header(config, seed), "source_capture": source_name,
              "target_severity": spec.severity, "source_severity": recording_spec(source_name).severity,
              "target_more_severe": bool(truth),
              "n_source_windows": len(src_fault), "n_target_windows": len(tgt_windows),
              "predicted": np.asarray(method.classes)[np.argmax(method.readout.scores(tgt_means), axis=1)].tolist()
              if len(tgt_windows) else [],
              "measures": order_windows(severity_measures(method.readout, tgt_means, fault),
                                        severity_measures(method.readout, window_means(src_z, src_fault), fault),
                                        truth),
              "input_measures": before_encoding(method.pooled_inputs),
              "done": True}
    if len(method.input_coordinates()) < frames.tokens.shape[-1]:
        record["variant_input_measures"] = before_encoding(method.pooled_variant_inputs)
    write_json(key.path, record)
    return record, True


def summarise(records: list[dict]) -> dict:
    """Per method label, representation and measure: capture-mean window accuracy, capture calls right, per fault.

    A (fold, seed) record is one capture; ``capture_mean`` averages the per-capture window accuracies
    (every capture counts once, as the paper's capture-mean recall does). Rows are keyed
    ``(label, representation)``: "encoded" (the method's embedding) and "input tokens" (before
    encoding), flattened to ``"label | representation"``.
    """
    out: dict = {}
    for label in sorted({r["method_label"] for r in records}):
        for field, space in SPACES.items():
            recs = [r for r in records if r["method_label"] == label and field in r and r["n_target_windows"]]
            if field != "measures":             # source-fitted standardiser and readout: no seed enters
                recs = one_per_capture(recs)
            if not recs:
                continue
            entry = {"method": label, "representation": space,
                     "seeds": sorted({r["seed"] for r in recs}) if field == "measures" else ["any"],
                     "captures": len(recs), "measures": {}}
            for m in MEASURES:
                def right(r):
                    return r[field][m]["capture_call"] == r["target_more_severe"]
                per_fault = {}
                for f in FAULT_NAMES:
                    fr = [r for r in recs if r["fault"] == f]
                    if fr:
                        per_fault[f] = {"window_accuracy": float(np.mean([r[field][m]["window_accuracy"] for r in fr])),
                                        "capture_calls_right": int(sum(map(right, fr))), "captures": len(fr),
                                        "median_ratio": float(np.median([r[field][m]["ratio"] for r in fr]))}
                entry["measures"][m] = {"capture_mean": float(np.mean([r[field][m]["window_accuracy"] for r in recs])),
                                        "capture_calls_right": int(sum(map(right, recs))), "captures": len(recs),
                                        "per_fault": per_fault}
            out[f"{label} | {space}"] = entry
    return out


def section_markdown(summary: dict) -> str:
    """The report section: per method, measure and fault, window accuracy (%) and capture calls right."""
    lines = ["### Severity ordering of the held-out capture (beyond the paper)", "",
             "Is the held-out capture more or less severe than the source capture of the same fault? A window "
             "is called more severe when its healthy-relative projection on the fault's source direction "
             "(or its distance from the healthy centre) exceeds the source capture's mean. Chance is 50 %; "
             "the projection uses the true fault. \"input tokens\" takes the same measures before encoding "
             "(standardised tokens pooled over peaks, a readout of their own; no seed enters, so each capture "
             "counts once); \"variant inputs\" the same over only the coordinates a variant's encoder reads "
             "(variants that read fewer than all). Vibration's severities are "
             "20 and 40 Hz, so no ordering follows from the physics there.", ""]
    header = ["Method", "representation", "measure", "seeds", *FAULT_NAMES, "capture-mean window acc.",
              "capture calls right"]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for e in summary.values():
        for m in MEASURES:
            s = e["measures"][m]
            cells = []
            for f in FAULT_NAMES:
                pf = s["per_fault"].get(f)
                cells.append("-" if pf is None else f"{100 * pf['window_accuracy']:.1f} "
                                                    f"({pf['capture_calls_right']}/{pf['captures']}; x{pf['median_ratio']:.2f})")
            lines.append("| " + " | ".join([e["method"], e["representation"], m, ",".join(map(str, e["seeds"])), *cells,
                                            f"{100 * s['capture_mean']:.1f}",
                                            f"{s['capture_calls_right']}/{s['captures']}"]) + " |")
    lines += ["", "Per fault: window accuracy % (capture calls right / captures; median target / source ratio). "
              "The source reference is in-sample for the encoder and, for the projection, defines the direction "
              "itself, so a ratio below 1 at both severities of a fault means the measure tracks how familiar a "
              "capture is, not how severe.", ""]
    return "\n".join(lines)


def run_severity(frames: FrameSet, configs: list[SeverityConfig], seeds: list[int], out: Path, cache: Path,
                 targets: list[str] | None = None,
                 progress: Callable[[str, str, int, bool], None] | None = None) -> dict:
    """Every (config, seed, target) record, then one summary (severity.json, severity.section.md) under ``out``
    over all the folder's records (:func:`study_records`). ``progress(method label, target, seed, computed)``
    after each record.
    """
    return run_study("severity", run_fold, summarise, lambda summary, records: section_markdown(summary), frames,
                     configs, seeds, out, cache, targets, progress)
