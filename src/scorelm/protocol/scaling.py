"""Does the encoder keep a displacement's direction when its length changes? (beyond the paper)

The directional readout assumes that a fault moves a capture along one direction from the
healthy centre, whatever its severity: a held-out capture is called by the direction of its
source twin (the same fault at the other severity). In the input tokens the two severities of a
fault can lie along nearly one direction at different lengths (the geometry study,
``protocol.geometry``). The readout then needs the encoder to map a longer or shorter input
displacement onto (nearly) the same encoded direction. A linear encoder through the healthy
centre would; SCORE's is not linear, and nothing in its source-only objective asks for it.

This study measures that directly, with the fold's source-only encoder, standardiser and
readout (nothing is fitted here). In standardised token units, with the source healthy centre h
and capture centres c_r (mean of the capture's ``window``-frame window means of its pooled
inputs, as in the geometry study), restricted to the coordinates the encoder reads:

    d_twin = c_twin - h,  d_out = c_out - h           the twin's and the held-out capture's displacements
    rho    = |d_out| / |d_twin|                       the held-out capture's length in units of its twin's

* the source twin scaled: every valid peak token of the twin's frames moves by (alpha - 1) d_twin,
  so its pooled centre sits at h + alpha d_twin, for each alpha of the grid and for alpha = rho
  (the twin at the held-out capture's length). Per alpha: the share of its windows the readout
  calls each fault, and the encoded displacement e(alpha) = mean window embedding - mu_0 with
  its cosine to e(1) (how far the encoded direction turns) and to the readout's fault directions.
* the held-out capture scaled to its twin's length: its tokens move by (1/rho - 1) d_out, and
  the share of its windows called each fault, against the same capture as it is;
* the held-out capture placed on its twin's centre: its tokens move by d_twin - d_out, so its
  pooled centre is the twin's and it differs from the twin only in what a pooled mean cannot
  see (how the tokens of a frame spread over its peaks, and how frames vary about the centre);
  and the same one coordinate group at a time (``TokenLayout.token_slices``: only that group's
  part of d_twin - d_out), with that group's share of |d_twin - d_out|^2: which group's part of
  the difference between the two centres the encoder's call turns on.

If the twin at alpha = rho is still called its own fault but the held-out capture is not, length
alone does not explain the failure; if the held-out capture on its twin's centre is still not
called its fault, neither does the direction of its mean token: the encoder reads what the
pooled mean leaves out. If the twin scaled to rho is lost as well, the encoder's response to
length alone turns the direction. The shift moves every token of a frame by the same vector, so
it changes the frames' mean token and nothing of their spread over peaks: a probe of the
encoder's geometry, not a rendering of another severity. The held-out capture enters only as the
capture whose geometry is measured (as in the geometry and t-SNE studies); no fit reads it.

Layout under the output folder (atomic files; reruns reuse records whose hash matches):

    folds/<target>__<method label>__s<seed>.json     one record per (fold, variant, seed)
    scaling.json, scaling.section.md                 summary
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..atomic import write_json
from ..frameset import FrameSet
from ..methods.score.readout import window_means
from ..recordings import FAULT_NAMES, other_severity
from .cells import cell
from .fold_study import FoldStudyConfig, fold_record, mean_or_none, read_record, run_study
from .geometry import capture_centres, in_token_order
from .windows import make_windows

STUDY_VERSION = 1
DEFAULT_SCALES = (0.5, 0.75, 1.0, 1.25, 1.5, 2.0)


@dataclass(frozen=True)
class ScalingConfig(FoldStudyConfig):
    """The fold-study config plus the grid of lengths (multiples of the twin's displacement) probed."""

    scales: tuple[float, ...] = DEFAULT_SCALES

    def __post_init__(self) -> None:
        super().__post_init__()
        scales = tuple(float(a) for a in self.scales)
        if not scales or any(not np.isfinite(a) or a < 0 for a in scales):
            raise ValueError(f"ScalingConfig.scales must be finite multiples >= 0; got {self.scales}")
        object.__setattr__(self, "scales", tuple(sorted(set(scales))))


def _cos(a: np.ndarray, b: np.ndarray) -> float:
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    return float(np.clip(a @ b / (na * nb), -1.0, 1.0)) if na > 0 and nb > 0 else float("nan")


def call_shares(predicted: np.ndarray) -> dict[str, float]:
    """Share of windows called each fault: (n,) Fault ids -> {fault name: share} (zeros when n = 0)."""
    p = np.asarray(predicted)
    return {f: float(np.mean(p == i + 1)) if p.size else 0.0 for i, f in enumerate(FAULT_NAMES)}


def probe(method, frames: FrameSet, windows: list[np.ndarray], shift: np.ndarray) -> dict:
    """The fitted method on ``frames`` moved by ``shift`` (W,): window calls and the encoded displacement.

    Returns {"calls": {fault: share}, "displacement": (128,) mean window embedding - mu_0}.
    """
    wm = window_means(method.embed_shifted(frames, shift), windows)
    return {"calls": call_shares(method.readout.predict(wm)), "displacement": wm.mean(axis=0) - method.readout.mu0}


def run_fold(frames: FrameSet, target: str, seed: int, config: ScalingConfig, out: Path, cache: Path,
             force: bool = False) -> tuple[dict, bool]:
    """Fit SCORE on ``target``'s fold (source only; the cache's encoder when present) and probe the scaling.

    Returns (record, whether this call computed it).
    """
    key = fold_record(frames, target, seed, config, out, STUDY_VERSION, "scaling", force)
    if key.done is not None:
        return key.done, False
    spec, method = key.spec, key.method
    fit = key.fit(frames, seed, cache)
    twin = other_severity(spec.name)
    tgt = fit.held_out
    src = fit.data.frames
    twin_frames = src.subset(src.of_recording(twin))
    centres, healthy = capture_centres(method.pooled_inputs, fit, tgt, spec.name, config.window)
    if twin not in centres:
        raise ValueError(f"fold {spec.name}: its source twin {twin} has no {config.window}-frame window to scale")
    read = np.zeros(frames.tokens.shape[-1], bool)
    read[method.input_coordinates()] = True
    d_twin = np.where(read, centres[twin] - healthy, 0.0)
    d_out = np.where(read, centres[spec.name] - healthy, 0.0)
    if not np.linalg.norm(d_twin) > 0:
        raise ValueError(f"fold {spec.name}: its twin {twin} sits on the healthy centre in the coordinates the "
                         "encoder reads, so it has no displacement to scale")
    rho = float(np.linalg.norm(d_out) / np.linalg.norm(d_twin))
    twin_windows, out_windows = make_windows(twin_frames, config.window), make_windows(tgt, config.window)
    fault = FAULT_NAMES[int(spec.fault) - 1]
    as_is = probe(method, tgt, out_windows, np.zeros_like(d_out))
    base = probe(method, twin_frames, twin_windows, np.zeros_like(d_twin))
    scaled = {}
    for alpha in sorted(set(config.scales) | {1.0, rho}):
        p = base if alpha == 1.0 else probe(method, twin_frames, twin_windows, (alpha - 1.0) * d_twin)
        e = p["displacement"]
        scaled[repr(alpha)] = {"alpha": alpha, "calls": p["calls"], "own": p["calls"][fault],
                               "turn": _cos(e, base["displacement"]), "length": float(np.linalg.norm(e)),
                               "to_held_out": _cos(e, as_is["displacement"]),
                               "directions": {f: _cos(e, method.readout.directions[i])
                                              for i, f in enumerate(FAULT_NAMES)}}
    moved = probe(method, tgt, out_windows, (1.0 / rho - 1.0) * d_out)
    placed = probe(method, tgt, out_windows, d_twin - d_out)
    by_group, gap = {}, float((d_twin - d_out) @ (d_twin - d_out))
    for g, sl in method.token_layout(frames).token_slices.items():
        if not read[sl].any():
            continue
        shift = np.zeros_like(d_out)
        shift[sl] = (d_twin - d_out)[sl]
        by_group[g] = {"own": probe(method, tgt, out_windows, shift)["calls"][fault],
                       "residual_share": float(shift @ shift) / gap if gap > 0 else 0.0}
    record = {**key.header(config, seed), "twin": twin, "length_ratio": rho,
              "input_cosine": _cos(d_out, d_twin), "input_length": {"twin": float(np.linalg.norm(d_twin)),
                                                                     "held_out": float(np.linalg.norm(d_out))},
              "n_windows": {"twin": len(twin_windows), "held_out": len(out_windows)},
              "twin_scaled": scaled, "twin_at_ratio": scaled[repr(rho)],
              "held_out": {"as_is": as_is["calls"][fault], "at_twin_length": moved["calls"][fault],
                           "at_twin_centre": placed["calls"][fault],
                           "calls_as_is": as_is["calls"], "calls_at_twin_length": moved["calls"],
                           "calls_at_twin_centre": placed["calls"], "at_twin_centre_in_group": by_group,
                           "encoded_cosine_to_twin": _cos(as_is["displacement"], base["displacement"])},
              "done": True}
    write_json(key.path, record)
    return read_record(key.path, "scaling"), True      # as a rerun reads it (the config's tuples as lists)


def _row(recs: list[dict], scales: list[float]) -> dict:
    return {"records": len(recs), "length_ratio": mean_or_none(r["length_ratio"] for r in recs),
            "input_cosine": mean_or_none(r["input_cosine"] for r in recs),
            "twin": {repr(a): mean_or_none(r["twin_scaled"][repr(a)]["own"] for r in recs if repr(a) in r["twin_scaled"])
                     for a in scales},
            "twin_at_ratio": mean_or_none(r["twin_at_ratio"]["own"] for r in recs),
            "turn_at_ratio": mean_or_none(r["twin_at_ratio"]["turn"] for r in recs),
            "held_out_as_is": mean_or_none(r["held_out"]["as_is"] for r in recs),
            "held_out_at_twin_length": mean_or_none(r["held_out"]["at_twin_length"] for r in recs),
            "held_out_at_twin_centre": mean_or_none(r["held_out"]["at_twin_centre"] for r in recs)}


def summarise(records: list[dict]) -> dict:
    """Per method label: mean shares of windows called the capture's own fault (over folds and seeds),
    overall and per fault, for the twin at each grid length and at the held-out capture's length,
    and for the held-out capture as it is and at its twin's length."""
    out: dict = {}
    for label in sorted({r["method_label"] for r in records}):
        recs = [r for r in records if r["method_label"] == label]
        scales = sorted({float(a) for r in recs for a in r["config"]["scales"]})
        out[label] = {"method": label, "seeds": sorted({r["seed"] for r in recs}), "scales": scales,
                      "all": _row(recs, scales),
                      "per_fault": {f: _row(fr, scales) for f in FAULT_NAMES
                                    if (fr := [r for r in recs if r["fault"] == f])}}
    return out


def headline(summary: dict, label: str = "score") -> str:
    """One line: the twin at the held-out capture's length, and the held-out capture at its twin's."""
    e = summary.get(label)
    if not e:
        return f"scaling: no records of {label}"
    a = e["all"]
    pct = {k: cell(a[k], 0, 100) for k in ("twin_at_ratio", "held_out_as_is", "held_out_at_twin_length",
                                           "held_out_at_twin_centre")}
    return (f"scaling ({label}, {a['records']} folds): the source twin moved to the held-out capture's length "
            f"(x{cell(a['length_ratio'], 2)}) is called its own fault in {pct['twin_at_ratio']} % of windows "
            f"(encoded turn cos {cell(a['turn_at_ratio'], 2)}); the held-out capture is called right in "
            f"{pct['held_out_as_is']} % as it is, {pct['held_out_at_twin_length']} % at its twin's length, "
            f"{pct['held_out_at_twin_centre']} % on its twin's centre")


def section_markdown(summary: dict, records: list[dict] | None = None) -> str:
    """The report section: the summary table per method and fault, then every fold's record."""
    lines = ["### Does the encoder keep a displacement's direction when its length changes? (beyond the paper)", "",
             "Windows called the capture's own fault, %. \"twin x a\": the held-out capture's source twin with "
             "every token moved so that its pooled input centre lies at h + a (c_twin - h), standardised units, "
             "over the coordinates the encoder reads; \"twin x rho\": at the held-out capture's length "
             "(rho = |c_out - h| / |c_twin - h|); \"turn\": cosine of the twin's encoded displacement there with "
             "its own at x1. \"held-out\": the held-out capture as it is, moved to its twin's length, and moved onto "
             "its twin's pooled centre (then it differs from the twin only in what a pooled mean cannot see). "
             "\"input cos\": the held-out capture's input displacement against its twin's. The shift moves a "
             "frame's mean token only, not its spread over peaks.", ""]
    for e in summary.values():
        scales = e["scales"]
        header = ["Method", "fault", "folds", "rho", "input cos", *(f"twin x{a:g}" for a in scales),
                  "twin x rho", "turn", "held-out as is", "held-out at twin length", "held-out at twin centre"]
        lines += [f"Seeds {','.join(map(str, e['seeds']))}.", "", "| " + " | ".join(header) + " |",
                  "|" + "---|" * len(header)]
        for name, row in [*e["per_fault"].items(), ("all", e["all"])]:
            shares = [row["twin"][repr(a)] for a in scales] + [row["twin_at_ratio"]]
            held = [row["held_out_as_is"], row["held_out_at_twin_length"], row["held_out_at_twin_centre"]]
            lines.append("| " + " | ".join([e["method"], name, str(row["records"]), cell(row["length_ratio"], 2),
                                            cell(row["input_cosine"], 2), *(cell(x, 0, 100) for x in shares),
                                            cell(row["turn_at_ratio"], 2), *(cell(x, 0, 100) for x in held)]) + " |")
        lines.append("")
    if records:
        lines += ["Per fold: the twin at the held-out capture's length, what the readout calls it (largest share), "
                  "and the held-out capture as it is and at its twin's length.", "",
                  "| Method | seed | held-out | rho | twin x rho: own % | its largest call | held-out as is % | "
                  "at twin length % | its largest call there | at twin centre % | its largest call there |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in sorted(records, key=lambda r: (r["method_label"], r["seed"], r["target"])):
            at = r["twin_at_ratio"]["calls"]
            h = r["held_out"]
            moved, placed = h["calls_at_twin_length"], h["calls_at_twin_centre"]
            cells = [cell(r["length_ratio"], 2), cell(r["twin_at_ratio"]["own"], 0, 100), max(at, key=at.get),
                     cell(h["as_is"], 0, 100), cell(h["at_twin_length"], 0, 100), max(moved, key=moved.get),
                     cell(h["at_twin_centre"], 0, 100), max(placed, key=placed.get)]
            lines.append(f"| {r['method_label']} | {r['seed']} | {r['target']} | " + " | ".join(cells) + " |")
        lines += group_lines(records)
        lines.append("")
    return "\n".join(lines)


def group_lines(records: list[dict]) -> list[str]:
    """Per fold: the held-out capture moved onto its twin's centre in one coordinate group only, windows
    called its own fault % (that group's share of |c_twin - c_out|^2, %). Empty for records without it."""
    recs = [r for r in records if r["held_out"].get("at_twin_centre_in_group")]
    if not recs:
        return []
    groups = in_token_order({g for r in recs for g in r["held_out"]["at_twin_centre_in_group"]})
    lines = ["", "Per fold: the held-out capture moved onto its twin's centre in one coordinate group only "
             "(the other groups as they are): windows called its own fault, % (that group's share of the squared "
             "distance between the two centres, %).", "",
             "| Method | seed | held-out | " + " | ".join(groups) + " |", "|---|---|---|" + "---|" * len(groups)]
    for r in sorted(recs, key=lambda r: (r["method_label"], r["seed"], r["target"])):
        by = r["held_out"]["at_twin_centre_in_group"]
        cells = [f"{cell(by[g]['own'], 0, 100)} ({cell(by[g]['residual_share'], 0, 100)})" if g in by else "-"
                 for g in groups]
        lines.append(f"| {r['method_label']} | {r['seed']} | {r['target']} | " + " | ".join(cells) + " |")
    return lines


def run_scaling(frames: FrameSet, configs: list[ScalingConfig], seeds: list[int], out: Path, cache: Path,
                targets: list[str] | None = None,
                progress: Callable[[str, str, int, bool], None] | None = None) -> dict:
    """Every (config, seed, target) record, then one summary (scaling.json, scaling.section.md) under ``out``
    over all the folder's records. ``progress(method label, target, seed, computed)`` after each record."""
    return run_study("scaling", run_fold, summarise, section_markdown, frames, configs, seeds, out, cache, targets,
                     progress)
