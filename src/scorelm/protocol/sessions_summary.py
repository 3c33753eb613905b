"""Summaries of the independent-session study (``sessions.py``): rates per fold, means, Markdown.

All rates are fractions of ten-frame windows, reported in percent:

    false alarm   gate says "fault present" on a healthy window
                  (source healthy in-sample; source healthy leave-one-out; independent-session healthy)
    detection     gate says "fault present" on a fault window (held-out target; session fault recordings)
    recall        SCORE's decision equals the window's fault (held-out target vs session fault recordings:
                  does the fold model transfer across sessions?)
    gated recall  detected by the gate AND classified correctly (what a gated pipeline reports)
    commissioned  the same session rates after re-centring on the session's first K healthy windows
    AUC           threshold-free separation of the gate statistic: probability that a fault window's
                  statistic exceeds a healthy window's (ties count half); "sessions" pairs the
                  independent sessions' fault and healthy windows, "in-session" the held-out target
                  with the source healthy windows (in-sample)

Per fold, session rates pool the windows of all K sessions; ``by_session`` keeps them apart.
Fold means are unweighted means over folds (capture-mean, as the primary table), NaN-skipping
where a recording has no valid window. A study over several SCORE seeds has one row per
(fold, seed); its means weight every row alike, and ``by_target`` averages each fold over seeds.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..atomic import atomic_path, write_json
from ..recordings import FAULT_NAMES
from .cells import cell

RATES = ("nominal_false_alarm", "fa_source_in_sample", "fa_source_loo", "fa_sessions", "det_target", "det_sessions",
         "auc_in_session", "auc_sessions", "recall_target", "recall_sessions", "gated_recall_target",
         "gated_recall_sessions", "fa_commissioned", "det_commissioned", "auc_commissioned", "recall_commissioned",
         "gated_recall_commissioned")
ROLES = ("source_healthy", "target", "session_healthy", "session_fault")
BY_TARGET = ("recall_target", "recall_sessions", "recall_commissioned", "det_sessions", "fa_sessions")


def _rate(values) -> float:
    v = np.asarray(values, float)
    return float(100.0 * v.mean()) if v.size else float("nan")


def auc(fault_stats, healthy_stats) -> float:
    """P(fault statistic > healthy statistic) + 0.5 P(tie), in %, over all pairs (Mann-Whitney)."""
    f, h = np.asarray(fault_stats, float), np.asarray(healthy_stats, float)
    if not (f.size and h.size):
        return float("nan")
    d = f[:, None] - h[None, :]
    return float(100.0 * ((d > 0).mean() + 0.5 * (d == 0).mean()))


def _pool(entries: list[dict], key: str) -> list:
    return [x for e in entries for x in e[key]]


def _correct(entries: list[dict]) -> list[bool]:
    return [p == t for e in entries for p, t in zip(e["pred"], e["true"])]


def _gated_correct(entries: list[dict]) -> list[bool]:
    return [bool(g and p == t) for e in entries for g, p, t in zip(e["gate_fault_present"], e["pred"], e["true"])]


def _session_rates(healthy: list[dict], fault: list[dict], suffix: str = "") -> dict:
    """fa/det/auc/recall/gated_recall (``_<suffix>`` appended if given) of independent-session
    healthy and fault entries."""
    tail = f"_{suffix}" if suffix else ""
    return {f"fa{tail}": _rate(_pool(healthy, "gate_fault_present")),
            f"det{tail}": _rate(_pool(fault, "gate_fault_present")),
            f"auc{tail}": auc(_pool(fault, "gate_statistic"), _pool(healthy, "gate_statistic")),
            f"recall{tail}": _rate(_correct(fault)), f"gated_recall{tail}": _rate(_gated_correct(fault))}


def fold_summary(record: dict) -> dict:
    """Rates (%) and window counts of one fold record."""
    by_role: dict[str, list[dict]] = {}
    for e in record["entries"]:
        by_role.setdefault(e["role"], []).append(e)
    src, tgt = by_role.get("source_healthy", []), by_role.get("target", [])
    sh, sf = by_role.get("session_healthy", []), by_role.get("session_fault", [])
    gate = record["gate"]
    loo = np.asarray(gate["loo_statistics"], float)
    out = {"target": record["target"], "seed": record.get("config", {}).get("seed"),
           "gate_threshold": float(gate["threshold"]), "gate_rank": gate["rank"],
           "n_source_healthy": len(loo), "nominal_false_alarm": 100.0 * gate["nominal_false_alarm"],
           "encoder_cache_hit": bool(record["encoder_cache"]["hit"]),
           "fa_source_in_sample": _rate(_pool(src, "gate_fault_present")),
           "fa_source_loo": _rate(loo > gate["threshold"]),
           "det_target": _rate(_pool(tgt, "gate_fault_present")),
           "recall_target": _rate(_correct(tgt)), "gated_recall_target": _rate(_gated_correct(tgt)),
           "auc_in_session": auc(_pool(tgt, "gate_statistic"), _pool(src, "gate_statistic")),
           **_session_rates(sh, sf, "sessions"),
           **_session_rates(by_role.get("session_healthy_commissioned", []),
                            by_role.get("session_fault_commissioned", []), "commissioned"),
           "n_windows": {"source_healthy": sum(e["n_windows"] for e in src), "target": sum(e["n_windows"] for e in tgt),
                         "session_healthy": sum(e["n_windows"] for e in sh),
                         "session_fault": sum(e["n_windows"] for e in sf)},
           "median_statistic": {role: float(np.median(_pool(es, "gate_statistic"))) if _pool(es, "gate_statistic")
                                else float("nan") for role, es in by_role.items()},
           "session_healthy_decisions": {n: sum(1 for p in _pool(sh, "pred") if p == c)
                                         for c, n in zip(record["classes"], FAULT_NAMES)}}
    out["by_session"] = {}
    for name in dict.fromkeys(e["session"] for e in sh + sf):
        rates = _session_rates([e for e in sh if e["session"] == name], [e for e in sf if e["session"] == name])
        out["by_session"][name] = {k: rates[k] for k in ("fa", "det", "recall", "auc")}
    return out


def _nanmean(values) -> float:
    v = np.asarray(values, float)
    return float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")


def summarise(records: list[dict]) -> dict:
    """Per-fold rates, their fold means, and per-session means, from fold records."""
    folds = [fold_summary(r) for r in records]
    sessions = sorted({s for f in folds for s in f["by_session"]}, key=lambda s: int(s.removeprefix("seed")))
    by_session = {s: {k: _nanmean([f["by_session"].get(s, {}).get(k, np.nan) for f in folds])
                      for k in ("fa", "det", "auc", "recall")} for s in sessions}
    cfg = dict(records[0]["config"]) if records else {}
    seeds = sorted({f["seed"] for f in folds if f["seed"] is not None})
    cfg["seeds"] = seeds
    targets = list(dict.fromkeys(f["target"] for f in folds))
    by_target = {t: {k: _nanmean([f[k] for f in folds if f["target"] == t]) for k in BY_TARGET}
                 for t in targets}
    recall_by_session = {t: {s: _nanmean([f["by_session"].get(s, {}).get("recall", np.nan) for f in folds
                                           if f["target"] == t]) for s in sessions} for t in targets}
    return {"config": cfg, "folds": folds, "mean": {k: _nanmean([f[k] for f in folds]) for k in RATES},
            "by_target": by_target, "recall_by_target_session": recall_by_session,
            "mean_median_statistic": {r: _nanmean([f["median_statistic"].get(r, np.nan) for f in folds])
                                      for r in ROLES},
            "by_session": by_session,
            "encoder_cache_hits": sum(f["encoder_cache_hit"] for f in folds), "n_folds": len(folds)}


def section_markdown(summary: dict) -> str:
    """The report section (``*.section.md`` files are appended to ``report.md`` by ``write_report``)."""
    cfg = summary["config"]
    seeds = ", ".join(str(s) for s in cfg.get("session_seeds", []))
    score_seeds = cfg.get("seeds") or [cfg.get("seed")]
    several = len(score_seeds) > 1
    variant = cfg.get("variant", "full")
    name = {"score": "SCORE", "raw_readout": "The raw readout (no encoder)"}.get(cfg.get("method", "score"), cfg.get("method"))
    what = name if variant == "full" else f"{name} ({variant.replace('_', '-')} variant)"
    raw = cfg.get("method", "score") == "raw_readout"
    encoders = ("no encoder: the readout reads the pooled standardised tokens" if raw else
                f"{summary['encoder_cache_hits']}/{summary['n_folds']} fold encoders reused from the run's encoder cache")
    vector = "the window's mean pooled standardised token" if raw else "z_w"
    lines = [
        "### Independent sessions: fault-present gate and cross-session transfer", "",
        f"{what} seed{'s' if several else ''} {', '.join(str(s) for s in score_seeds)}, profile {cfg.get('profile')}, "
        f"{cfg.get('window')}-frame windows; fold models "
        f"fitted on the main session's source recordings ({encoders}). Independent sessions: campaign seeds {seeds} (own "
        "board calibration, site and scenes, ego tracks, mounting micro-offsets). Gate: Euclidean distance of "
        f"{vector} from the source healthy centre in units of the RMS leave-one-out distance of the source healthy "
        f"windows; threshold the ceil((n+1)q)-th smallest leave-one-out statistic (q = {cfg.get('quantile')}), "
        "capped at the largest. FA: false alarms of the gate on healthy windows; Det: gate detections on "
        "fault windows; nominal FA: the rank bound (n+1-k)/(n+1) for exchangeable healthy windows; AUC: "
        "P(fault window's statistic > healthy window's); Recall: the fold model's decisions equal to the window's fault. "
        "All in %.", "",
        "| Fold | src healthy windows | threshold | nominal FA | FA src in-sample | FA sessions | Det target | "
        "Det sessions | AUC in-session | AUC sessions | Recall target | Recall sessions | Gated recall sessions |",
        "|" + "---|" * 13]
    cols = ("nominal_false_alarm", "fa_source_in_sample", "fa_sessions", "det_target", "det_sessions",
            "auc_in_session", "auc_sessions", "recall_target", "recall_sessions", "gated_recall_sessions")
    for f in summary["folds"]:
        lines.append(f"| {_fold_label(f, several)} | {f['n_source_healthy']} | {f['gate_threshold']:.2f} | "
                     + " | ".join(cell(f[k], 1) for k in cols) + " |")
    m = summary["mean"]
    lines.append("| **mean** | | | " + " | ".join(cell(m[k], 1) for k in cols) + " |")
    med = summary["mean_median_statistic"]
    lines += ["", "Median gate statistic (units of the source healthy spread; fold mean): "
              + ", ".join(f"{r.replace('_', ' ')} {med[r]:.2f}" for r in ROLES if np.isfinite(med.get(r, np.nan)))
              + f"; mean threshold {_nanmean([f['gate_threshold'] for f in summary['folds']]):.2f}."]
    lines += ["", "| Session | FA healthy | Det fault | AUC fault vs healthy (same session) | Recall fault |",
              "|---|---|---|---|---|"]
    for s, d in summary["by_session"].items():
        lines.append(f"| {s} | {cell(d['fa'], 1)} | {cell(d['det'], 1)} | {cell(d['auc'], 1)} | {cell(d['recall'], 1)} |")
    lines += ["", "Fold means over the folds listed; session columns pool the windows of every session.", ""]
    by_ts = summary.get("recall_by_target_session", {})
    names = list(summary["by_session"])
    if len(names) > 1 and by_ts:
        lines += ["Recall of each fold's fault recording in each independent session (%"
                  + (f", mean over the {len(score_seeds)} SCORE seeds" if several else "") + "):", "",
                  "| Fold | " + " | ".join(names) + " |", "|" + "---|" * (len(names) + 1)]
        for t, d in by_ts.items():
            lines.append(f"| {t} | " + " | ".join(cell(d.get(n, float('nan')), 1) for n in names) + " |")
        lines.append("")
    if several:
        lines += [f"Each fold averaged over the {len(score_seeds)} SCORE seeds (%):", "",
                  "| Fold | Recall target | Recall sessions | Recall sessions, commissioned | Det sessions | FA sessions |",
                  "|" + "---|" * 6]
        for t, d in summary["by_target"].items():
            lines.append(f"| {t} | " + " | ".join(cell(d[k], 1) for k in BY_TARGET) + " |")
        lines.append("")
    lines += _placement_lines(summary.get("fault_placements") or {})
    k = cfg.get("commission_windows", 0)
    if k and any(np.isfinite(f["fa_commissioned"]) for f in summary["folds"]):
        lines += [f"#### With a commissioning reference: the first {k} healthy windows of each session", "",
                  f"The gate and the readout are re-centred on the mean of the session's first {k} healthy windows "
                  "(source fault directions and source healthy spread kept; the threshold scaled by "
                  f"sqrt((1 + 1/{k}) / (1 + 1/(n - 1))) for the noisier centre); those windows are left out of "
                  "the false-alarm rate. All in %.", "",
                  "| Fold | FA sessions | Det sessions | AUC sessions | Recall sessions | Gated recall sessions |",
                  "|" + "---|" * 6]
        ccols = ("fa_commissioned", "det_commissioned", "auc_commissioned", "recall_commissioned",
                 "gated_recall_commissioned")
        for f in summary["folds"]:
            lines.append(f"| {_fold_label(f, several)} | " + " | ".join(cell(f[c], 1) for c in ccols) + " |")
        lines += ["| **mean** | " + " | ".join(cell(m[c], 1) for c in ccols) + " |", ""]
    return "\n".join(lines)


def _runs(values: list[int]) -> str:
    """[0, 1, 2, 3, 8, 9] -> '0-3, 8-9'."""
    out, values = [], sorted(values)
    for v in values:
        if out and v == out[-1][1] + 1:
            out[-1][1] = v
        else:
            out.append([v, v])
    return ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in out)


def _placement_lines(placements: dict) -> list[str]:
    """Table of the sessions' covered antennas (simulator ground truth)."""
    recs = list(dict.fromkeys(r for per in placements.values() for r in per))
    if not recs:
        return []
    names = list(placements)
    lines = ["Where the faults lie in the independent sessions (simulator ground truth; receivers 0-15 are "
             "0-based, four per receiving device 0-3; transmitters 1-based):", "",
             "| Recording | " + " | ".join(names) + " |", "|" + "---|" * (len(names) + 1)]
    for r in recs:
        cells = []
        for n in names:
            p = placements[n].get(r)
            if p is None:
                cells.append("-")
                continue
            text = f"RX {_runs(p['covered_rx'])} (devices {_runs(p['devices'])})"
            cells.append(text + (f"; TX {_runs(p['covered_tx'])}" if p["covered_tx"] else ""))
        lines.append(f"| {r} | " + " | ".join(cells) + " |")
    return lines + [""]


def _fold_label(fold: dict, with_seed: bool) -> str:
    return f"{fold['target']} s{fold['seed']}" if with_seed else fold["target"]


def _finite_or_none(obj):
    """NaN (a recording without a valid window) as JSON null."""
    if isinstance(obj, dict):
        return {k: _finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite_or_none(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def write_summary(out: Path, records: list[dict], placements: dict | None = None) -> dict:
    """Write ``sessions.json`` and ``sessions.section.md`` under ``out`` (atomically); returns the summary.

    ``placements``: the sessions' fault ground truth (``sessions.session_placements``), kept in the
    summary and listed in the section."""
    summary = summarise(records)
    if placements:
        summary["fault_placements"] = placements
    out = Path(out)
    write_json(out / "sessions.json", _finite_or_none(summary))
    with atomic_path(out / "sessions.section.md", ".md.part") as tmp:
        tmp.write_text(section_markdown(summary))
    return summary
