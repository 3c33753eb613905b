"""Method rankings across independent sessions (beyond the paper).

The paper's Discussion: "More sessions, devices, backgrounds, and healthy recordings are needed to
establish deployment robustness." Its comparison is one recording session, and its uncertainty is
the population SD over five training seeds on that session. A training seed varies the fit; it
does not vary the data: which placements the foils and blockages take, the site, the scenes and
the calibration stay the same. On the simulator every campaign seed draws a whole independent
session (``scorelm simulate --seed S``), so the capture-excluded protocol can be run once per
session and a method's spread over sessions read beside its spread over training seeds.

Each entry is (name, run folder): an ``evaluate`` run or archive on one session's token stores.
All of a run's records must carry one data identity, and no two entries may share one (the same
session entered twice would count as agreement). Rows come from each run's records through
:func:`report.primary_rows` restricted to the requested seeds; a method enters a session's column
only when every requested seed covers every fold of that run there, so each cell averages the same
seeds. A method that lacks a session is listed, not averaged.

Per method present in every session: the 10-frame capture-mean recall in each session, its mean
and population SD over sessions, the mean within-session SD over seeds (zero for one seed), the
rank in each session (1 = best; ties share the better rank) and the mean rank, and the pooled
per-fault recall averaged over sessions. Per pair of sessions: Kendall's tau-b between the two
orders of the common methods, and the method pairs they order alike.
"""
from __future__ import annotations

from itertools import combinations
from pathlib import Path

import numpy as np

from ..atomic import atomic_path, write_json
from ..errors import DataError
from ..recordings import FAULT_NAMES
from .cells import cell
from .paper_reference import base_label, competition_ranks
from .report import primary_rows
from .sweep import collect

STUDY_TITLE = "Rankings across sessions (beyond the paper)"
METRIC = "recall_10"


def _row_key(row: dict) -> str:
    """A method's name across sessions: its label, with the profile unless it is the paper recipe (a method
    run at another recipe in one session is another row, not the same method)."""
    label = base_label(row["method"])
    return label if row["profile"] == "paper" else f"{label} ({row['profile']})"


def session_rows(name: str, run_dir: Path, seeds: list[int]) -> dict:
    """One session's primary rows at ``seeds``: ``{name, run, data_identity, methods: {key: row}, partial}``.

    ``methods`` holds the methods whose every requested seed covers every fold of the run;
    ``partial`` names the others and the seeds they lack. DataError (naming the run) when the run has
    no primary records at these seeds or mixes data identities.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise DataError(str(run_dir), "no such run folder; expected one written by `scorelm evaluate` or `archive`")
    wanted = set(int(s) for s in seeds)
    records = [r for r in collect(run_dir) if r["job"]["experiment"] == "primary" and r["job"]["budget"] is None
               and int(r["job"]["seed"]) in wanted]
    if not records:
        raise DataError(str(run_dir), f"no primary records at seeds {sorted(wanted)}")
    idents = sorted({r.get("data_identity") for r in records}, key=str)
    if len(idents) != 1 or idents[0] is None:
        raise DataError(str(run_dir), f"the records carry data identities {idents}; one session's run must carry one")
    methods, partial = {}, {}
    for row in primary_rows(records):
        key = _row_key(row)
        missing = sorted(wanted - set(row["complete_seeds"]))
        if missing:
            partial[key] = missing
        else:
            methods[key] = {METRIC: row[METRIC], "class_recall_10": row.get("class_recall_10", {}),
                            "seeds": row["seeds"], "folds": row["folds"]}
    return {"name": name, "run": str(run_dir), "data_identity": idents[0], "methods": methods, "partial": partial}


def ranking_summary(sessions: list[dict]) -> dict:
    """Cross-session statistics of :func:`session_rows` outputs (see the module docstring).

    Returns ``rows`` (methods in every session, best mean first), ``pairs`` (one per session pair:
    tau, agree, pairs, methods), ``absent`` ({method: [sessions without a complete row]}).
    """
    from scipy.stats import kendalltau

    names = [s["name"] for s in sessions]
    every = set.union(*(set(s["methods"]) for s in sessions)) if sessions else set()
    common = sorted(m for m in every if all(m in s["methods"] for s in sessions))
    absent = {m: [s["name"] for s in sessions if m not in s["methods"]] for m in sorted(every - set(common))}
    ranks = [competition_ranks({m: s["methods"][m][METRIC][0] for m in common}) for s in sessions]
    rows = []
    for m in common:
        cells = [s["methods"][m] for s in sessions]
        values = np.array([c[METRIC][0] for c in cells], float)
        per_fault = {f: float(np.mean([c["class_recall_10"].get(f, np.nan) for c in cells])) for f in FAULT_NAMES}
        rows.append({"method": m, "per_session": dict(zip(names, values.tolist())),
                     "mean": float(values.mean()), "session_sd": float(values.std(ddof=0)),
                     "seed_sd": float(np.mean([c[METRIC][1] for c in cells])), "seeds": int(cells[0]["seeds"]),
                     "ranks": dict(zip(names, (r[m] for r in ranks))),
                     "mean_rank": float(np.mean([r[m] for r in ranks])), "class_recall_10": per_fault,
                     "class_recall_by_session": {n: {f: float(c["class_recall_10"].get(f, np.nan))
                                                     for f in FAULT_NAMES} for n, c in zip(names, cells)}})
    rows.sort(key=lambda r: (-r["mean"], r["method"]))
    pairs = []
    for (i, a), (j, b) in combinations(enumerate(sessions), 2):
        va = [a["methods"][m][METRIC][0] for m in common]
        vb = [b["methods"][m][METRIC][0] for m in common]
        agree = total = 0
        for x, y in combinations(range(len(common)), 2):
            if va[x] == va[y] or vb[x] == vb[y]:
                continue
            total += 1
            agree += (va[x] > va[y]) == (vb[x] > vb[y])
        tau = float(kendalltau(va, vb).statistic) if len(common) >= 3 else float("nan")
        pairs.append({"sessions": [a["name"], b["name"]], "tau": tau, "agree": agree, "pairs": total,
                      "methods": len(common)})
    return {"rows": rows, "pairs": pairs, "absent": absent}


def section_markdown(summary: dict) -> str:
    """The study's report section: the per-session table, the pairwise rank agreement, the absent methods."""
    names = [s["name"] for s in summary["sessions"]]
    seeds = ", ".join(map(str, summary["seeds"]))
    where = ", ".join(f"`{s['name']}`: `{s['run']}`, data identity `{s['data_identity']}`" for s in summary["sessions"])
    lines = [f"## {STUDY_TITLE}", "",
             f"10-frame capture-mean recall (%) under the capture-excluded protocol on {len(names)} sessions "
             f"({where}), seeds {seeds} in every cell. Between sessions the data change (each entry is its own "
             "campaign: an independent draw, or a controlled variant of one); between seeds only the fit does.", ""]
    rows = summary["rows"]
    if rows:
        lines += ["| method | " + " | ".join(names) + " | mean over sessions | SD over sessions | mean SD over seeds | "
                  "ranks | mean rank | per fault, mean over sessions (vib / mis / blk / deg) |",
                  "|---|" + "---|" * len(names) + "---|---|---|---|---|---|"]
        for r in rows:
            cells = " | ".join(f"{r['per_session'][n]:.2f}" for n in names)
            ranks = " / ".join(str(r["ranks"][n]) for n in names)
            faults = " / ".join(f"{r['class_recall_10'][f]:.1f}" for f in FAULT_NAMES)
            seed_sd = f"{r['seed_sd']:.2f}" if len(summary["seeds"]) > 1 else "one seed"
            lines.append(f"| `{r['method']}` | {cells} | {r['mean']:.2f} | {r['session_sd']:.2f} | {seed_sd} | "
                         f"{ranks} | {r['mean_rank']:.2f} | {faults} |")
        lines += ["", "Per fault and session: pooled 10-frame recall of the fault's windows (%, vib / mis / blk / deg); "
                      "a fault that moves between sessions while the mean stays shows what the mean hides.", "",
                  "| method | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
        for r in rows:
            cells = " | ".join(" / ".join(cell(r["class_recall_by_session"][n][f], 0) for f in FAULT_NAMES)
                               for n in names)
            lines.append(f"| `{r['method']}` | {cells} |")
        lines += ["", "| sessions | methods | Kendall's tau-b | pairs ordered alike |", "|---|---|---|---|"]
        for p in summary["pairs"]:
            lines.append(f"| {p['sessions'][0]} / {p['sessions'][1]} | {p['methods']} | "
                         f"{p['tau']:.2f} | {p['agree']} of {p['pairs']} |")
        varying = [r for r in rows if r["seed_sd"] > 1e-9]    # a deterministic method's seeds agree (to rounding)
        if len(summary["seeds"]) > 1 and varying:
            spread = [r for r in varying if r["session_sd"] > r["seed_sd"]]
            lines += ["", f"Of the {len(varying)} methods whose decisions change with the seed, {len(spread)} spread "
                          "more over sessions than over seeds (mean SD over sessions "
                          f"{np.mean([r['session_sd'] for r in varying]):.2f}, over seeds "
                          f"{np.mean([r['seed_sd'] for r in varying]):.2f})."]
    else:
        lines.append("No method has a complete row in every session at these seeds.")
    if summary["absent"]:
        lines += ["", "Not in every session (no complete row at these seeds): "
                  + "; ".join(f"`{m}` (missing: {', '.join(s)})" for m, s in summary["absent"].items()) + "."]
    return "\n".join(lines) + "\n"


def run_session_ranking(entries: list[tuple[str, Path]], seeds: list[int], out: Path) -> dict:
    """Rows for every (name, run folder) entry, written to ``out``/session_ranking.json and .section.md.

    Every entry is read and checked before anything is written: at least two entries, unique names,
    and no two runs of one data identity (DataError naming both).
    """
    if len(entries) < 2:
        raise ValueError("run_session_ranking: give at least two (name, run) entries, one per session")
    names = [n for n, _ in entries]
    if len(set(names)) != len(names):
        raise ValueError(f"run_session_ranking: entry names must be unique; got {names}")
    if not seeds:
        raise ValueError("run_session_ranking: give at least one seed")
    sessions = [session_rows(n, Path(r), seeds) for n, r in entries]
    for a, b in combinations(sessions, 2):
        if a["data_identity"] == b["data_identity"]:
            raise DataError(f"{a['run']} and {b['run']}", f"both runs carry data identity {a['data_identity']}: "
                                                          "one session entered twice is not two sessions")
    summary = {"seeds": sorted(set(int(s) for s in seeds)), "metric": METRIC, "sessions": sessions,
               **ranking_summary(sessions)}
    out = Path(out)
    write_json(out / "session_ranking.json", summary)
    with atomic_path(out / "session_ranking.section.md", ".md.part") as tmp:
        tmp.write_text(section_markdown(summary))
    return summary
