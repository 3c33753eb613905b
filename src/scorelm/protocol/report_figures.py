"""The report's figures (PNG): confusion matrices, size against accuracy, the low-label curves, t-SNE.

Each takes the rows ``report`` computes from the sweep records (``primary_rows``, ``label_rows``) or one
record's stored embeddings, and writes its PNG atomically; none computes a number of its own beyond the
percentages it draws. matplotlib is imported on first use, with the Agg backend.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..recordings import CLASS_NAMES, FAULT_NAMES
from .paper_reference import PAPER_PRIMARY, base_label

__all__ = ["confusion_figure", "count_noun", "is_paper_row", "label_figure", "label_legend", "recipe_name",
           "size_figure", "size_points", "tsne_figure", "unnamed_profile"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    with atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    _plt().close(fig)


def confusion_figure(rows: list[dict], path: Path) -> None:
    plt = _plt()
    rows = [r for r in rows if "confusion_10" in r]
    if not rows:
        return
    n = len(rows)
    cols = min(n, 3)
    fig, axes = plt.subplots((n + cols - 1) // cols, cols, figsize=(4 * cols, 3.4 * ((n + cols - 1) // cols)),
                             squeeze=False, layout="constrained")     # the title stays by the panels
    for ax, r in zip(axes.flat, rows):
        cm = np.asarray(r["confusion_10"], float)
        pct = cm / np.maximum(cm.sum(axis=1, keepdims=True), 1) * 100
        ax.imshow(pct, vmin=0, vmax=100, cmap="Blues")
        for i in range(pct.shape[0]):
            for j in range(pct.shape[1]):
                ax.text(j, i, f"{pct[i, j]:.0f}", ha="center", va="center", fontsize=7,
                        color="white" if pct[i, j] > 60 else "black")
        ax.set_xticks(range(5), [c[:5] for c in CLASS_NAMES], fontsize=7)
        ax.set_yticks(range(4), [c[:5] for c in FAULT_NAMES], fontsize=7)
        ax.set_title(recipe_name(r), fontsize=9)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.suptitle("10-frame confusion, row %, pooled over seeds")
    _save(fig, path)


def unnamed_profile(name: str, profile: str | None) -> str | None:
    """The profile a figure must add to the row name ``name``: ``profile`` when it is another recipe than
    the paper's and the name does not already say so (:func:`row_label`), else None."""
    profile = profile or "paper"
    return None if profile == "paper" or name.endswith(f"({profile})") else profile


def recipe_name(row: dict) -> str:
    """A primary row's name in a figure: its row name, with its profile in parentheses when
    :func:`unnamed_profile` says so ('dwcn (quick)'), so a reduced profile's point is never read as the
    paper recipe's."""
    extra = unnamed_profile(row["method"], row.get("profile"))
    return row["method"] if extra is None else f"{row['method']} ({extra})"


def is_paper_row(label: str) -> bool:
    """A row of one of the paper's nine methods as the paper ran it (any profile; no variant)."""
    return base_label(label) in PAPER_PRIMARY


def size_points(rows: list[dict], beyond: bool = False) -> list[dict]:
    """The primary rows of a size-versus-accuracy figure: those of the paper's nine methods, or
    (``beyond``) every row beyond them (SCORE's variants, the controls) with full SCORE as their
    reference; empty when there is nothing of that kind to draw. Rows need a count and a 10-frame mean."""
    pts = [r for r in rows if r.get("n_params") and "recall_10" in r]
    if not beyond:
        return [r for r in pts if is_paper_row(r["method"])]
    extra = [r for r in pts if not is_paper_row(r["method"])]
    return [r for r in pts if r["method"] == "score"] + extra if extra else []


def size_figure(rows: list[dict], path: Path, beyond: bool = False) -> None:
    """Recall against inference coefficients (:func:`size_points`): two figures, so that neither the
    paper's comparison nor the variants and controls crowd the other."""
    plt = _plt()
    pts = size_points(rows, beyond)
    if not pts:
        return
    fig, ax = plt.subplots(figsize=(5, 3.6))
    most = max(r.get("seeds", 0) for r in pts)
    for r in pts:
        m, sd = r["recall_10"]
        ax.errorbar(r["n_params"], m, yerr=sd, fmt="o", capsize=3)
        seeds = "" if r.get("seeds", 0) == most else f", {count_noun(r.get('seeds', 0), 'seed')}"   # fewer than the rest
        ax.annotate(recipe_name(r) + seeds, (r["n_params"], m), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_xlabel("inference coefficients")
    ax.set_ylabel("10-frame capture-mean recall (%)")
    _save(fig, path)


def count_noun(n: int, noun: str) -> str:
    """'1 seed', '5 seeds'."""
    return f"{n} {noun}{'s' if n != 1 else ''}"


def label_legend(method: str, rows: list[dict]) -> str:
    """The low-label figure's legend entry of ``method`` (a row name of :func:`label_rows`): its seeds and the
    label resamples its budget points average (the all-window endpoint has one), e.g. 'rdcnn (1 seed, 1 resample)',
    so a method swept at fewer resamples than another says so; a row of another recipe than the paper's
    names its profile first when the row name does not ('dwcn (quick; 1 seed, 5 resamples)')."""
    own = [r for r in rows if r["method"] == method]
    n_seeds = len(set().union(*(r["seeds"] for r in own)))
    n_res = max((r["resamples"] for r in own if not r["budget"].startswith("all")), default=1)
    extra = unnamed_profile(method, own[0]["profile"] if own else None)
    recipe = "" if extra is None else f"{extra}; "
    return f"{method} ({recipe}{count_noun(n_seeds, 'seed')}, {count_noun(n_res, 'resample')})"


def label_figure(rows: list[dict], path: Path, methods: list[str]) -> None:
    """Recall against labelled windows per class (:func:`report.label_rows`' rows), one curve per name
    in ``methods``, drawn (and listed in the legend) in that order."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 3.6))
    order = ["1", "2", "5", "10", "20", "all"]
    for method in methods:
        rs = {("all" if r["budget"] == "all (primary)" else r["budget"]): r for r in rows if r["method"] == method}
        xs = [i for i, b in enumerate(order) if b in rs]
        ax.errorbar(xs, [rs[order[i]]["recall_10"][0] for i in xs], yerr=[rs[order[i]]["recall_10"][1] for i in xs],
                    marker="o", capsize=3, label=label_legend(method, rows))
    ax.set_xticks(range(len(order)), order)
    ax.set_xlabel("labelled source windows per class")
    ax.set_ylabel("10-frame recall (%)")
    # beside the axes, not over the curves (nine methods and the controls fill the plot)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    _save(fig, path)


def tsne_figure(record: dict, path: Path) -> None:
    from sklearn.manifold import TSNE

    plt = _plt()
    e = record["embeddings"]
    labels = np.concatenate([e["source_labels"], e["target_labels"]])
    is_tgt = np.r_[np.zeros(len(e["source_labels"]), bool), np.ones(len(e["target_labels"]), bool)]
    panels = [(k, np.concatenate([np.asarray(e["source"][k]), np.asarray(e["target"][k])]))
              for k in ("before", "after") if k in e["source"]]
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4), squeeze=False)
    for ax, (name, X) in zip(axes.flat, panels):
        n = len(X)
        init = np.random.default_rng(0).normal(scale=1e-4, size=(n, 2)).astype(np.float32)
        Y = TSNE(n_components=2, metric="cosine", perplexity=min(30.0, max(2.0, (n - 1) / 3)), max_iter=1000,
                 init=init, random_state=0).fit_transform(X)
        for c in np.unique(labels):
            for tgt, mk in ((False, "o"), (True, "x")):
                sel = (labels == c) & (is_tgt == tgt)
                if sel.any():
                    ax.scatter(Y[sel, 0], Y[sel, 1], s=12, marker=mk,
                               label=f"{CLASS_NAMES[c]}{' (target)' if tgt else ''}")
        ax.set_title(f"{name} encoding ({X.shape[1]} dims)")
    axes.flat[0].legend(fontsize=6)
    _save(fig, path)
