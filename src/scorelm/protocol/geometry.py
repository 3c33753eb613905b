"""Capture geometry under the capture-excluded protocol (beyond the paper).

The directional readout calls a held-out capture fault c when its healthy-relative displacement
points along the displacement of c's source capture(s). Whether that can work is a question of
geometry: does the held-out capture's displacement point towards its source twin (the same fault
at the other severity) more than towards any capture of another fault? And is that so before the
encoder (standardised tokens pooled over peaks) as well as after it?

For every capture r of a fold (the source fault captures and the held-out one), with windows of
``window`` frames and the source healthy centre h (mean of the healthy capture's window means):

    c_r = mean of r's window means                  capture centre (embedding or token units)
    d_r = c_r - h                                   displacement from healthy
    cos(r, q) = d_r . d_q / (|d_r| |d_q|)           pairwise displacement cosine

Two numbers per fold and representation summarise it:

* the held-out capture's cosine with its twin against its largest cosine with a capture of
  another fault (``margin`` = twin - other; the readout can only be right when it is positive,
  as a class direction is the mean displacement of that class's source windows);
* among the source captures, the mean cosine of same-fault pairs (both severities in the
  source) against that of different-fault pairs: how much fault-family structure the
  representation keeps. Captures at the vertices of a regular simplex (each its own cluster,
  equidistant) give 0.5 for every pair, so equal values mean capture identity without family.

Nothing is fitted here: the encoder, standardiser and readout are the fold's source-only ones,
and the target enters only as the capture whose geometry is measured (like the t-SNE figure).
The input-token representation uses the fold's source-fitted standardiser alone, so no seed
enters and each capture counts once in the summary. It pools every token coordinate, whatever
the variant reads; for a variant whose encoder reads fewer (physical-only, temporal-only,
no-legacy), a third representation, "variant inputs", pools only the coordinates that encoder
reads: whether a confusion is already in the variant's own input or made by its encoder.

What a fault changes in the token: for the input tokens, each fold also splits the squared length of
the held-out capture's displacement, its twin's and its nearest other-fault capture's over the
token's coordinate groups (``TokenLayout.token_slices``: the loop IQ, then the descriptor groups),
``share_g(r) = |d_r[g]|^2 / |d_r|^2`` (standardised units, so a group's share counts its coordinates'
shifts in units of their source spread). Two captures that a cosine cannot tell apart have similar shares.

Layout under the output folder (atomic files; reruns reuse records whose hash matches):

    folds/<target>__<method label>__s<seed>.json     one record per (fold, variant, seed)
    geometry.json, geometry.section.md               summary
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from ..atomic import write_json
from ..frameset import FrameSet
from ..methods.score.readout import window_means
from ..radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE, TokenLayout
from ..recordings import FAULT_NAMES, Fault, other_severity, recording_spec
from .cells import cell
from .fold_study import FoldStudyConfig, fold_record, mean_or_none, one_per_capture, run_study
from .windows import make_windows

STUDY_VERSION = 2      # 2: "variant inputs" and the displacement shares per coordinate group (a rerun recomputes v1 records)
SPACES = ("encoded", "input tokens", "variant inputs")
GeometryConfig = FoldStudyConfig


def displacement_cosines(centres: dict[str, np.ndarray], healthy: np.ndarray) -> dict:
    """Pairwise cosines of the captures' displacements from ``healthy``.

    centres: capture -> (d,) centre; healthy (d,). Returns {"norm": {r: |d_r|}, "cosine": {r: {q: cos}}}.
    A capture whose centre equals the healthy centre has no direction: ValueError naming it.
    """
    names = list(centres)
    d = np.array([np.asarray(centres[r], np.float64) - healthy for r in names])
    norms = np.linalg.norm(d, axis=1)
    if np.any(norms == 0):
        raise ValueError(f"capture {names[int(np.argmin(norms))]} sits on the healthy centre: no displacement direction")
    u = d / norms[:, None]
    c = u @ u.T
    return {"norm": {r: float(n) for r, n in zip(names, norms)},
            "cosine": {r: {q: float(c[i, j]) for j, q in enumerate(names)} for i, r in enumerate(names)}}


def group_shares(centres: dict[str, np.ndarray], healthy: np.ndarray, groups: dict[str, slice],
                 captures) -> dict[str, dict[str, float]]:
    """Share of each capture's squared displacement |c_r - h|^2 per coordinate group: {r: {group: share}}
    for the named ``captures`` (those among ``centres``); the shares of a capture sum to 1."""
    out = {}
    for r in captures:
        if r is None or r not in centres:
            continue
        d = np.asarray(centres[r], np.float64) - healthy
        total = float(d @ d)
        out[r] = {g: float(d[sl] @ d[sl]) / total for g, sl in groups.items()}
    return out


def fold_geometry(cos: dict[str, dict[str, float]], target: str) -> dict:
    """Per-fold summary numbers from the cosine table (captures: source fault captures and ``target``).

    twin: cos(target, its other-severity capture), or None when it is not among the captures;
    nearest_other: the other-fault capture with the largest cosine and that cosine; margin:
    twin - nearest_other; nearest_is_twin; source_same / source_other: mean cosine of source
    same-fault pairs / different-fault pairs (None when there is no such pair).
    """
    fault = recording_spec(target).fault
    twin = other_severity(target)
    others = {q: v for q, v in cos[target].items() if q != target and recording_spec(q).fault != fault}
    near = max(others, key=others.get) if others else None
    t = cos[target].get(twin)
    source = [r for r in cos if r != target]
    same, other = [], []
    for i, r in enumerate(source):
        for q in source[i + 1:]:
            (same if recording_spec(r).fault == recording_spec(q).fault else other).append(cos[r][q])
    return {"twin": t, "nearest_other": near, "nearest_other_cos": others.get(near) if near else None,
            "margin": None if t is None or near is None else t - others[near],
            "nearest_is_twin": None if t is None else bool(near is None or t > others[near]),
            "source_same": float(np.mean(same)) if same else None,
            "source_other": float(np.mean(other)) if other else None}


def capture_centres(z_of, fit, target_frames: FrameSet, target: str, window: int) -> tuple[dict, np.ndarray]:
    """Capture centres of every source fault capture and the target, and the healthy centre.

    z_of(frames) -> (F, d) per-frame representation; a centre is the mean of the capture's ``window``-frame
    window means. Returns ({capture: (d,) centre}, (d,) healthy centre)."""
    src = fit.data.frames
    centres, healthy = {}, None
    for rec in src.recordings():
        sub = src.subset(src.of_recording(rec))
        wins = make_windows(sub, window)
        if not wins:
            continue
        c = window_means(z_of(sub), wins).mean(axis=0)
        if recording_spec(rec).fault == Fault.HEALTHY:
            healthy = c
        else:
            centres[rec] = c
    wins = make_windows(target_frames, window)
    if healthy is None or not wins:
        raise ValueError(f"fold {target}: needs windows of the healthy source capture and of the held-out capture")
    centres[target] = window_means(z_of(target_frames), wins).mean(axis=0)
    return centres, healthy


def run_fold(frames: FrameSet, target: str, seed: int, config: GeometryConfig, out: Path, cache: Path,
             force: bool = False) -> tuple[dict, bool]:
    """Fit SCORE on ``target``'s fold (source only; the cache's encoder when present) and measure its geometry.

    Returns (record, whether this call computed it).
    """
    key = fold_record(frames, target, seed, config, out, STUDY_VERSION, "geometry", force)
    if key.done is not None:
        return key.done, False
    spec, method, path = key.spec, key.method, key.path
    fit = key.fit(frames, seed, cache)
    tgt = fit.held_out
    spaces = {}
    reads_all = len(method.input_coordinates()) == frames.tokens.shape[-1]
    for space, z_of in zip(SPACES, (method.embed, method.pooled_inputs, method.pooled_variant_inputs)):
        if space == "variant inputs" and reads_all:         # the same as "input tokens"
            continue
        centres, healthy = capture_centres(z_of, fit, tgt, spec.name, config.window)
        table = displacement_cosines(centres, healthy)
        spaces[space] = {**table, **fold_geometry(table["cosine"], spec.name)}
        if space == "input tokens":
            shown = (spec.name, other_severity(spec.name), spaces[space]["nearest_other"])
            spaces[space]["group_share"] = group_shares(centres, healthy, method.token_layout(frames).token_slices, shown)
    record = {**key.header(config, seed), "twin": other_severity(spec.name), "spaces": spaces, "done": True}
    write_json(path, record)
    return record, True


def summarise(records: list[dict]) -> dict:
    """Per method label and representation: mean per-fold numbers over captures (and seeds for "encoded").

    "input tokens" has no seed, so each capture counts once there (its latest-seed record).
    """
    out: dict = {}
    for label in sorted({r["method_label"] for r in records}):
        for space in SPACES:
            recs = [r for r in records if r["method_label"] == label and space in r.get("spaces", {})]
            if space != "encoded":
                recs = one_per_capture(recs)
            if not recs:
                continue
            g = [r["spaces"][space] for r in recs]
            per_fault = {}
            for f in FAULT_NAMES:
                fr = [r["spaces"][space] for r in recs if r["fault"] == f]
                if fr:
                    per_fault[f] = {"twin": mean_or_none(x["twin"] for x in fr),
                                    "margin": mean_or_none(x["margin"] for x in fr),
                                    "nearest_is_twin": sum(bool(x["nearest_is_twin"]) for x in fr), "records": len(fr)}
            out[f"{label} | {space}"] = {
                "method": label, "representation": space,
                "seeds": sorted({r["seed"] for r in recs}) if space == "encoded" else ["any"], "records": len(recs),
                "twin": mean_or_none(x["twin"] for x in g),
                "nearest_other_cos": mean_or_none(x["nearest_other_cos"] for x in g),
                "margin": mean_or_none(x["margin"] for x in g),
                "nearest_is_twin": sum(bool(x["nearest_is_twin"]) for x in g),
                "source_same": mean_or_none(x["source_same"] for x in g),
                "source_other": mean_or_none(x["source_other"] for x in g),
                "per_fault": per_fault}
    return out


def headline(summary: dict, label: str = "score") -> str:
    """One line: in how many folds the held-out capture points to its twin, after and before encoding."""
    parts = []
    for space in SPACES:
        e = summary.get(f"{label} | {space}")
        if e:
            parts.append(f"{space} {e['nearest_is_twin']}/{e['records']} (margin {cell(e['margin'], 2)}, source "
                         f"same-fault pairs {cell(e['source_same'], 2)} vs {cell(e['source_other'], 2)})")
    return "capture geometry: held-out capture nearest its source twin, " + "; ".join(parts)


def section_markdown(summary: dict, records: list[dict] | None = None) -> str:
    """The report section: the summary table and, when ``records`` are given, every fold's nearest capture
    (the full encoder's records when there are any, else all)."""
    lines = ["### Capture geometry of the held-out capture (beyond the paper)", "",
             "Cosine between healthy-relative capture displacements (capture centre = mean of its 10-frame window "
             "means, minus the source healthy centre). \"twin\": the held-out capture with the same fault at the "
             "other severity (in the source); \"other\": its largest cosine with a capture of another fault; the "
             "directional readout needs twin > other. \"same\" / \"different\": mean cosine of source capture "
             "pairs with the same / a different fault, i.e. how much fault-family structure the representation "
             "keeps (equidistant capture clusters give 0.5 for every pair). \"input tokens\": standardised tokens "
             "pooled over peaks, before encoding (no seed enters); \"variant inputs\": the same over only the "
             "coordinates the variant's encoder reads (variants that read fewer than all).", ""]
    header = ["Method", "representation", "seeds", "held-out: twin", "other", "twin - other", "nearest is twin",
              "source pairs: same fault", "different fault", *(f"twin - other: {f}" for f in FAULT_NAMES)]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for e in summary.values():
        per = [f"{cell(p['margin'], 2)} ({p['nearest_is_twin']}/{p['records']})" if (p := e["per_fault"].get(f)) else "-"
               for f in FAULT_NAMES]
        lines.append("| " + " | ".join([e["method"], e["representation"], ",".join(map(str, e["seeds"])),
                                        cell(e["twin"], 2), cell(e["nearest_other_cos"], 2), cell(e["margin"], 2),
                                        f"{e['nearest_is_twin']}/{e['records']}", cell(e["source_same"], 2),
                                        cell(e["source_other"], 2), *per]) + " |")
    full = [r for r in records or [] if r["method_label"] == "score"] or list(records or [])
    if full:
        shown = [sp for sp in SPACES if any(sp in r["spaces"] for r in full)]
        lines += ["", f"Per fold ({'the full encoder' if full[0]['method_label'] == 'score' else 'every record'}): "
                  "twin cosine, and the nearest capture of another fault (cosine).", "",
                  "| Method | seed | held-out | " + " | ".join(shown) + " |", "|---|---|---|" + "---|" * len(shown)]
        for r in sorted(full, key=lambda r: (r["method_label"], r["seed"], r["target"])):
            cells = [f"{cell(s['twin'], 2)} vs {s['nearest_other']} {cell(s['nearest_other_cos'], 2)}" if s else "-"
                     for s in (r["spaces"].get(sp) for sp in shown)]
            lines.append(f"| {r['method_label']} | {r['seed']} | {r['target']} | " + " | ".join(cells) + " |")
    lines += share_lines(records or [])
    lines.append("")
    return "\n".join(lines)


def in_token_order(groups) -> list[str]:
    """Coordinate-group names in the token's order (loop IQ, then the descriptor groups; names the
    MMWCAS layout lacks last, sorted): records are JSON with sorted keys, so they lose that order."""
    every = TokenLayout.for_radar(DEFAULT_PROFILE, DEFAULT_GEOMETRY, rx_spread=True, tx_spread=True).token_slices
    seen = set(groups)
    return [g for g in every if g in seen] + sorted(seen - set(every))


def share_lines(records: list[dict]) -> list[str]:
    """The table of displacement shares per coordinate group (input tokens): one block per held-out
    capture (its latest-seed record; no seed enters), rows for it, its twin and its nearest other-fault
    capture. Empty when no record has the shares (records written before they were added)."""
    recs = one_per_capture([r for r in records if "group_share" in r.get("spaces", {}).get("input tokens", {})])
    if not recs:
        return []
    groups = in_token_order(next(iter(recs[0]["spaces"]["input tokens"]["group_share"].values())))
    lines = ["", "Where each displacement lies (input tokens): share of |c_r - h|^2 per coordinate group, %, and "
             "|c_r - h| in standardised units; per held-out capture, the fold's view of it, its twin and its "
             "nearest capture of another fault.", "",
             "| held-out | capture | role | length | " + " | ".join(groups) + " |",
             "|---|---|---|---|" + "---|" * len(groups)]
    for r in sorted(recs, key=lambda r: r["target"]):
        g = r["spaces"]["input tokens"]
        roles = {r["target"]: "held-out", r["twin"]: "twin", g["nearest_other"]: "nearest other"}
        for cap, role in roles.items():
            if cap in g["group_share"]:
                sh = g["group_share"][cap]
                lines.append(f"| {r['target']} | {cap} | {role} | {g['norm'][cap]:.2f} | "
                             + " | ".join(f"{100 * sh[k]:.1f}" for k in groups) + " |")
    return lines


def run_geometry(frames: FrameSet, configs: list[GeometryConfig], seeds: list[int], out: Path, cache: Path,
                 targets: list[str] | None = None,
                 progress: Callable[[str, str, int, bool], None] | None = None) -> dict:
    """Every (config, seed, target) record, then one summary (geometry.json, geometry.section.md) under ``out``
    over all the folder's records. ``progress(method label, target, seed, computed)`` after each record."""
    return run_study("geometry", run_fold, summarise, section_markdown, frames, configs, seeds, out, cache, targets,
                     progress)
