"""The paper's published primary numbers, and how a run's ranking compares with them.

``PAPER_PRIMARY`` holds Table "primary" of the SCORE-LM paper, rows in the paper's order (Rad-R, eight capture-excluded
folds, five seeds): capture-mean recall (%) at 1/10/50/100 frames and pooled ten-frame balanced
accuracy and macro-F1 (%). It is the one place these values live; the report prints them
beside the recomputed ones and never feeds them into any computation of a result.

:func:`ranking_comparison` orders the methods a run has by their mean ten-frame recall and
compares that order with the paper's over the same methods: the rank of each, Kendall's tau,
and the method pairs whose order flips.
"""
from __future__ import annotations

from itertools import combinations

import numpy as np

PAPER_PRIMARY: dict[str, dict[str, float]] = {
    "rdcnn":    {"recall_1": 69.68, "recall_10": 71.94, "recall_50": 75.62, "recall_100": 80.00, "ba_10": 72.12, "f1_10": 71.36},
    "coral":    {"recall_1": 68.94, "recall_10": 70.18, "recall_50": 72.50, "recall_100": 73.75, "ba_10": 70.29, "f1_10": 68.85},
    "mixstyle": {"recall_1": 61.99, "recall_10": 63.29, "recall_50": 65.00, "recall_100": 73.75, "ba_10": 63.34, "f1_10": 63.45},
    "darm":     {"recall_1": 61.31, "recall_10": 64.62, "recall_50": 68.75, "recall_100": 73.75, "ba_10": 64.68, "f1_10": 63.22},
    "dddg":     {"recall_1": 67.51, "recall_10": 69.40, "recall_50": 70.83, "recall_100": 71.25, "ba_10": 69.39, "f1_10": 69.27},
    "bdc":      {"recall_1": 59.00, "recall_10": 63.69, "recall_50": 67.71, "recall_100": 67.50, "ba_10": 63.72, "f1_10": 64.48},
    "dwcn":     {"recall_1": 61.93, "recall_10": 62.89, "recall_50": 66.25, "recall_100": 68.75, "ba_10": 62.88, "f1_10": 61.24},
    "radrnet":  {"recall_1": 71.00, "recall_10": 72.83, "recall_50": 79.38, "recall_100": 85.00, "ba_10": 72.69, "f1_10": 77.37},
    "score":    {"recall_1": 84.56, "recall_10": 88.39, "recall_50": 88.54, "recall_100": 96.25, "ba_10": 88.23, "f1_10": 88.20},
}


def competition_ranks(values: dict[str, float]) -> dict[str, int]:
    """1 = highest; ties share the better rank."""
    ordered = sorted(values.values(), reverse=True)
    return {k: 1 + ordered.index(v) for k, v in values.items()}


def ranking_comparison(means: dict[str, float], metric: str = "recall_10") -> dict:
    """Compare a run's per-method means (``{method: value %}``, base method names) with the paper.

    Methods the paper does not report, and NaN means, are left out. Returns
    ``rows``: [{method, ours, paper, diff, rank_ours, rank_paper}] in the run's order (best first);
    ``tau``: Kendall's tau-b of the two orders (NaN with fewer than three methods);
    ``agree`` / ``pairs``: method pairs ordered as in the paper / all pairs;
    ``flipped``: [(a, b)] pairs where the run puts ``a`` above ``b`` and the paper does the opposite.
    """
    from scipy.stats import kendalltau

    ours = {m: float(v) for m, v in means.items() if m in PAPER_PRIMARY and v == v}
    paper = {m: PAPER_PRIMARY[m][metric] for m in ours}
    r_ours, r_paper = competition_ranks(ours), competition_ranks(paper)
    names = sorted(ours, key=lambda m: (-ours[m], m))
    rows = [{"method": m, "ours": ours[m], "paper": paper[m], "diff": ours[m] - paper[m],
             "rank_ours": r_ours[m], "rank_paper": r_paper[m]} for m in names]
    flipped, agree, pairs = [], 0, 0
    for a, b in combinations(names, 2):                 # a is ranked at or above b in the run
        if ours[a] == ours[b] or paper[a] == paper[b]:
            continue
        pairs += 1
        if paper[a] > paper[b]:
            agree += 1
        else:
            flipped.append((a, b))
    tau = float("nan")
    if len(names) >= 3:
        tau = float(kendalltau([ours[m] for m in names], [paper[m] for m in names]).statistic)
    return {"rows": rows, "tau": tau, "agree": agree, "pairs": pairs, "flipped": flipped}


def base_label(name: str) -> str:
    """The method label of a report row's name (``report.row_label``: ``label`` or ``label (profile)``)."""
    return name.split(" (")[0]


def _preference(row: dict) -> tuple[bool, int]:
    """Which of one method's primary rows the comparison uses: the paper recipe first, then more seeds."""
    return (row.get("profile") == "paper", int(row["seeds"]))


def comparison_markdown(prim_rows: list[dict]) -> str:
    """Markdown section comparing a report's primary rows (base methods only) with the paper.

    A method with rows at several profiles (``bdc`` and ``bdc (quick)``) enters once: its paper-recipe
    row when that has a complete seed, else the row with the most complete seeds; the table names
    the profile used."""
    chosen: dict[str, dict] = {}
    for r in prim_rows:
        name = base_label(r["method"])
        if "[" in name or not r.get("seeds") or "recall_10" not in r:
            continue
        if name not in chosen or _preference(r) > _preference(chosen[name]):
            chosen[name] = r
    cmp = ranking_comparison({m: r["recall_10"][0] for m, r in chosen.items()})
    if not cmp["rows"]:
        return ""
    lines = ["### Against the paper's primary table (10-frame capture-mean recall, %)", "",
             "Ranks are among the methods of this run (1 = best). The paper's values were measured on the "
             "real Rad-R recordings, this run's on its own campaign; they are printed side by side only to "
             "show which of the paper's orderings hold here.", "",
             "| Method | profile | seeds | this run | paper | difference | rank here | paper rank |",
             "|---|---|---|---|---|---|---|---|"]
    for row in cmp["rows"]:
        m = row["method"]
        lines.append(f"| {m} | {chosen[m].get('profile', '')} | {chosen[m]['seeds']} | {row['ours']:.2f} | "
                     f"{row['paper']:.2f} | {row['diff']:+.2f} | {row['rank_ours']} | {row['rank_paper']} |")
    lines.append("")
    if cmp["pairs"]:
        tau = "n/a (fewer than three methods)" if np.isnan(cmp["tau"]) else f"{cmp['tau']:.2f}"
        lines.append(f"Kendall's tau between the two orders: {tau}; {cmp['agree']} of {cmp['pairs']} method pairs "
                     "are ordered as in the paper.")
        if cmp["flipped"]:
            lines.append("Pairs in the opposite order here (higher here first): "
                         + ", ".join(f"{a} > {b}" for a, b in cmp["flipped"]) + ".")
        lines.append("")
    return "\n".join(lines) + "\n"
