"""Fresh replay against stored results: the same jobs run again, compared decision by decision.

The paper's reproducibility section separates checks of stored results from fresh neural replay.
:func:`replay_rows` is the replay check: for every job key that a new run and a reference run (or
archive) both hold, it compares the held-out capture's window decisions at one horizon. A rerun on
the same machine, code and token stores repeats the decisions exactly
(``tests/e2e/test_score_protocol.py`` checks that for SCORE);
a rerun on a campaign regenerated on another CPU (another data identity, :mod:`scorelm.numerics`)
measures how far results move under rounding-level changes of the input, which is the spread a
reader on other hardware should expect.
"""
from __future__ import annotations

from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from ..atomic import atomic_path, write_json
from ..numerics import describe
from .metrics import capture_mean_recall
from .sweep import collect, horizon_decisions, read_record, record_file, record_stem

PCT = 100.0


def paired_records(new_dir: Path, reference_dir: Path) -> list[tuple[dict, dict]]:
    """(new, reference) records of every done job key the two runs share with the same profile, in key order.

    The reference's file of each job is the one a sweep would use there (:func:`sweep.record_stem`:
    the key, or ``<key>__<profile>`` beside another profile's record), and a reference record of
    another profile (another recipe, not a replay) is left out. Only the reference files of the new
    run's jobs are read, so an archive of thousands of records costs what the new run holds.
    """
    pairs = []
    jobs = Path(reference_dir) / "jobs"
    for rec in collect(new_dir):
        found = record_file(jobs / f"{record_stem(jobs, rec['key'], rec['job']['profile'])}.json")
        if found is None:
            continue
        ref = read_record(found)
        if ref.get("done") and ref.get("job", {}).get("profile") == rec.get("job", {}).get("profile"):
            pairs.append((rec, ref))
    return pairs


def compare_job(new: dict, ref: dict, horizon: str = "10") -> dict:
    """One job's replay: recall (%) of the held-out capture in each run, their difference and the share
    of windows (%) with the same decision and the largest absolute change of a window score (in the
    method's own score units: cosines for SCORE, logits or probabilities for the competitors; both NaN
    when the two runs scored different windows)."""
    tn, pn, gn, sn = horizon_decisions(new["horizons"][horizon])
    tr, pr, gr, sr = horizon_decisions(ref["horizons"][horizon])
    same_windows = len(pn) == len(pr) and np.array_equal(sn, sr) and np.array_equal(tn, tr)
    rn, rr = capture_mean_recall(tn, pn, gn) * PCT, capture_mean_recall(tr, pr, gr) * PCT
    sn_, sr_ = (np.asarray(rec["horizons"][horizon].get("scores", []), float) for rec in (new, ref))
    score_diff = float(np.abs(sn_ - sr_).max()) if same_windows and sn_.shape == sr_.shape and sn_.size else float("nan")
    return {"key": new["key"], "method": new["method_label"], "profile": new["job"]["profile"],
            "seed": int(new["job"]["seed"]), "target": new["job"]["target"], "recall_new": rn, "recall_reference": rr,
            "difference": rn - rr, "windows": int(len(pn)),
            "agreement": float(np.mean(pn == pr) * PCT) if same_windows and len(pn) else float("nan"),
            "max_score_difference": score_diff,
            "same_data": new.get("data_identity") == ref.get("data_identity")}


def replay_rows(pairs: list[tuple[dict, dict]], horizon: str = "10") -> tuple[list[dict], list[dict]]:
    """(per-job comparisons, one summary row per method label and profile).

    A summary row gives the jobs compared, the mean and largest absolute recall difference
    (percentage points), the mean window agreement (%), how many jobs repeat every decision, the
    largest window-score change, and whether the two sides ran on the same token stores.
    """
    # a skipped job (a label budget the fold cannot fill) has no horizons: nothing to compare
    jobs = [compare_job(n, r, horizon) for n, r in pairs
            if horizon in n.get("horizons", {}) and horizon in r.get("horizons", {})]
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for j in jobs:
        groups[(j["method"], j["profile"])].append(j)
    rows = []
    for (method, profile), js in sorted(groups.items()):
        d = np.abs([j["difference"] for j in js])
        agree = [j["agreement"] for j in js if j["agreement"] == j["agreement"]]
        rows.append({"method": method, "profile": profile, "jobs": len(js),
                     "seeds": sorted({j["seed"] for j in js}), "mean_abs_difference": float(d.mean()),
                     "max_abs_difference": float(d.max()),
                     "agreement": float(np.mean(agree)) if agree else float("nan"),
                     "identical": sum(j["agreement"] == 100.0 for j in js),
                     "max_score_difference": float(np.nanmax([j["max_score_difference"] for j in js]))
                     if any(j["max_score_difference"] == j["max_score_difference"] for j in js) else float("nan"),
                     "same_data": all(j["same_data"] for j in js)})
    return jobs, rows


def replay_markdown(rows: list[dict], pairs: list[tuple[dict, dict]], horizon: str = "10") -> str:
    """The summary as a Markdown section, with the data identities and numerics of both sides.

    One side's records may come from several machines (an archive filled over several sittings):
    each data identity lists every machine its records name, with the number of jobs from each.
    """
    idents: dict[tuple, Counter] = {}
    for n, r in pairs:
        for side, rec in (("new", n), ("reference", r)):
            idents.setdefault((side, rec.get("data_identity")), Counter())[describe(rec.get("numerics"))] += 1
    md = [f"### Fresh replay against the reference ({horizon}-frame decisions of the held-out capture)", "",
          "| Method | profile | jobs | seeds | mean abs recall difference (pp) | max (pp) | window agreement % | "
          "jobs with every decision repeated | max window-score change | same token stores |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r['method']} | {r['profile']} | {r['jobs']} | {' '.join(map(str, r['seeds']))} | "
                  f"{r['mean_abs_difference']:.2f} | {r['max_abs_difference']:.2f} | {r['agreement']:.2f} | "
                  f"{r['identical']} / {r['jobs']} | {r['max_score_difference']:.4g} | {'yes' if r['same_data'] else 'no'} |")
    md.append("")
    md += [f"- {side} data identity {ident}: " + "; ".join(f"{machine} ({k} job{'s' if k != 1 else ''})"
                                                          for machine, k in sorted(machines.items()))
           for (side, ident), machines in sorted(idents.items(), key=lambda kv: (kv[0][0], str(kv[0][1])))]
    return "\n".join(md) + "\n"


def run_replay(new_dir: Path, reference_dir: Path, out: Path | None = None, horizon: str = "10") -> dict:
    """Compare ``new_dir``'s jobs with ``reference_dir``'s; write ``replay.json`` and ``replay.section.md``
    under ``out`` when given. Returns {"jobs", "rows", "markdown"}."""
    pairs = paired_records(new_dir, reference_dir)
    if not pairs:
        raise ValueError(f"{new_dir}: none of its done jobs is in {reference_dir}; nothing to compare")
    jobs, rows = replay_rows(pairs, horizon)
    md = replay_markdown(rows, pairs, horizon)
    result = {"new": str(new_dir), "reference": str(reference_dir), "horizon": horizon, "rows": rows, "jobs": jobs}
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "replay.json", result)
        with atomic_path(out / "replay.section.md", ".md.part") as tmp:
            tmp.write_text(md)
    return {**result, "markdown": md}
