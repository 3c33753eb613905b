"""The paper's tables (Markdown + CSV) from sweep records, and its figures (PNG) through ``report_figures``.

Every number is recomputed from the raw per-window predictions stored in the job
records; nothing is copied from elsewhere.
"""
from __future__ import annotations

import csv
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..methods.registry import available, get
from ..recordings import FAULT_NAMES, FAULT_RECORDINGS, recording_spec
from .metrics import (balanced_accuracy_4, capture_mean_recall, fault_confusion, macro_f1_4,
                      per_class_recall, summarise)
from .fusion import FUSIONS, all_window_records, fused_label_records, fused_records, fusion_label, job_key
from .paper_reference import PAPER_PRIMARY, base_label, comparison_markdown
from .recipes import flat_settings, json_value
from .report_figures import confusion_figure, label_figure, size_figure, tsne_figure
from .sweep import (collect, horizon_decisions, label_name, parse_label, record_fit_cpu_seconds, record_fit_seconds,
                    variant_label)

PCT = 100.0


def _pooled(records: list[dict], horizon: str, key: str = "horizons") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(true, pred, recording) of every record's ``record[key][horizon]`` decisions, concatenated."""
    ts, ps, rs = [], [], []
    for r in records:
        t, p, g, _ = horizon_decisions(r[key][horizon])
        ts.append(t), ps.append(p), rs.append(g)
    if not ts:
        return np.array([]), np.array([]), np.array([])
    return np.concatenate(ts), np.concatenate(ps), np.concatenate(rs)


def by_seed(records: list[dict]) -> dict[int, list[dict]]:
    out: dict[int, list[dict]] = defaultdict(list)
    for r in records:
        out[int(r["job"]["seed"])].append(r)
    return dict(sorted(out.items()))


def complete_seeds(records: list[dict], targets: set[str] | None = None) -> tuple[dict[int, list[dict]], list[int]]:
    """Split one method's records by seed into the seeds that cover every fold and the rest.

    "Every fold" is ``targets`` when given (the folds the run's primary records cover, over all
    methods: ``primary_targets``), else every fold any of these records covers. A capture-mean over
    a subset of folds is a different quantity, so only complete seeds enter means (an interrupted or
    still-running seed is reported as incomplete instead, even when it is the method's only seed).
    """
    all_seeds = by_seed(records)
    targets = {r["job"]["target"] for r in records} if targets is None else set(targets)
    done = {s: rs for s, rs in all_seeds.items() if {r["job"]["target"] for r in rs} == targets}
    return done, sorted(set(all_seeds) - set(done))


def row_label(label: str, profile: str, profiles: set[str]) -> str:
    """A report row's name: the method label, and its profile in parentheses when the label ran at
    several ``profiles`` (the paper recipe keeps the bare label): a row averages one recipe."""
    return label if len(profiles) <= 1 or profile == "paper" else f"{label} ({profile})"


def profile_rows(records: list[dict], key) -> dict[str, list[dict]]:
    """``records`` grouped by :func:`row_label` of (``key(record)``, its profile)."""
    profiles: dict[str, set[str]] = defaultdict(set)
    for r in records:
        profiles[key(r)].add(r["job"].get("profile"))
    groups: dict[str, list[dict]] = defaultdict(list)
    for r in records:
        groups[row_label(key(r), r["job"].get("profile"), profiles[key(r)])].append(r)
    return groups


def primary_groups(records: list[dict], experiment: str = "primary", field: str = "horizons") -> dict[str, list[dict]]:
    """All-window records of ``experiment`` that hold ``field``, grouped by method label and profile
    (:func:`row_label`)."""
    return profile_rows([r for r in records if r["job"]["experiment"] == experiment and r["job"]["budget"] is None
                         and field in r], key=lambda r: r["method_label"])


def primary_targets(records: list[dict], experiment: str = "primary") -> set[str]:
    """The folds (target recordings) that the all-window records of ``experiment`` cover, over every method."""
    return {r["job"]["target"] for recs in primary_groups(records, experiment).values() for r in recs}


def primary_rows(records: list[dict], experiment: str = "primary", folds: set[str] | None = None) -> list[dict]:
    """One row per method label and profile (:func:`row_label`): recall at each horizon, 10-frame BA/F1,
    mean and population SD over seeds.

    A seed enters the means only if it covers every fold of the run (:func:`primary_targets` of
    ``records``, or the given ``folds``).
    """
    rows = []
    folds = primary_targets(records, experiment) if folds is None else set(folds)
    for label, group in primary_groups(records, experiment).items():
        recs = group
        seeds, incomplete = complete_seeds(recs, folds)
        row: dict = {"method": label, "seeds": len(seeds), "folds": len({r["job"]["target"] for r in recs}),
                     "complete_seeds": sorted(seeds), "incomplete_seeds": incomplete,
                     "profile": recs[0]["job"]["profile"]}
        recs = [r for rs in seeds.values() for r in rs]
        horizons = sorted({h for r in recs for h in r["horizons"]}, key=int)
        for h in horizons:
            vals = [capture_mean_recall(*_pooled(rs, h)) for rs in seeds.values()]
            row[f"recall_{h}"] = summarise([v * PCT for v in vals])
            row[f"decisions_{h}"] = int(np.mean([len(_pooled(rs, h)[0]) for rs in seeds.values()]))
        if "10" in horizons:
            row["ba_10"] = summarise([balanced_accuracy_4(*_pooled(rs, "10")[:2]) * PCT for rs in seeds.values()])
            row["f1_10"] = summarise([macro_f1_4(*_pooled(rs, "10")[:2]) * PCT for rs in seeds.values()])
            t, p, _ = _pooled(recs, "10")
            row["class_recall_10"] = {FAULT_NAMES[c - 1]: v * PCT for c, v in per_class_recall(t, p).items()}
            row["confusion_10"] = fault_confusion(t, p).tolist()
        n = [r.get("n_params") for r in group if r.get("n_params")]          # incomplete seeds count here too
        row["n_params"] = int(n[0]) if n else None
        fits = [record_fit_seconds(r) for r in group]                         # all sittings of a resumed fit
        row["fit_seconds"] = float(np.mean([np.nan if f is None else f for f in fits]))
        cpu = [c for c in map(record_fit_cpu_seconds, group) if c is not None]   # the records that know it all
        row["fit_cpu_seconds"] = float(np.mean(cpu)) if cpu else float("nan")
        row["fit_cpu_records"] = len(cpu)
        rows.append(row)
    return sorted(rows, key=lambda r: method_order(r["method"]))


def fold_rows(records: list[dict], experiment: str = "primary", horizon: str = "10") -> tuple[list[str], list[dict]]:
    """Per method label and held-out capture: recall (%) at ``horizon``, mean over every seed that ran the fold.

    Returns (folds in the run's order, rows); each row has ``method``, ``profile`` and ``folds``:
    {target: (mean recall %, number of seeds)} for the folds the method ran. Unlike the primary
    table, incomplete seeds count here: a fold's cell says what the seeds that ran it decided.
    """
    present = primary_targets(records, experiment)
    order = [t for t in FAULT_RECORDINGS if t in present] + sorted(present - set(FAULT_RECORDINGS))
    rows = []
    for label, group in primary_groups(records, experiment).items():
        per_fold: dict[str, list[float]] = defaultdict(list)
        for r in group:
            if horizon in r["horizons"]:
                per_fold[r["job"]["target"]].append(capture_mean_recall(*_pooled([r], horizon)) * PCT)
        rows.append({"method": label, "profile": group[0]["job"]["profile"],
                     "folds": {t: (float(np.mean(v)), len(v)) for t, v in per_fold.items()}})
    return order, sorted(rows, key=lambda r: method_order(r["method"]))


# The paper's table order (the rows of its primary table: the eight competitors, then SCORE);
# variants and extra baselines after.
PAPER_ORDER = tuple(PAPER_PRIMARY)


def method_order(label: str) -> tuple:
    """Sort key of a method label (``name`` or ``name[key=value,...]``, either with a `` (profile)``) in
    the paper's row order."""
    name = label_name(base_label(label))
    rank = PAPER_ORDER.index(name) if name in PAPER_ORDER else len(PAPER_ORDER)
    return (base_label(label) != name, rank, label)


def row_note(label: str) -> str | None:
    """What the row ``label`` (a method label, with or without `` (profile)``) is, from its method's
    ``note`` or ``variant_note``; None for the paper's nine methods as published, for methods no
    longer registered and for a label that does not parse (an override value holding a comma)."""
    try:
        name, overrides = parse_label(base_label(label))
    except ValueError:
        return None
    if name not in available():
        return None
    method = get(name)
    note = method.variant_note(overrides["variant"]) if "variant" in overrides else method.note
    recipe = {k: v for k, v in overrides.items() if k != "variant"}      # evaluate --recipe settings
    if not recipe:
        return note
    paper = method.recipe_fields()
    changed = ", ".join(f"{k}={v} (paper {paper[k]!r})" if k in paper else f"{k}={v}" for k, v in recipe.items())
    prefix = f"{note}; " if note else ""
    return f"{prefix}beyond the paper: the recipe changed to {changed}"


def variant_notes(labels: list[str]) -> list[str]:
    """One Markdown line per row among ``labels`` that is not one of the paper's nine methods, saying what
    it is (:func:`row_note`): the variants of the paper's methods first, then the methods beyond them."""
    noted = [(label, row_note(label)) for label in dict.fromkeys(map(base_label, labels))]
    lines = [(label_name(label) not in PAPER_ORDER, f"- `{label}`: {note}.") for label, note in noted if note]
    return [line for _, line in sorted(lines, key=lambda x: x[0])]


def _capture_recall(r: dict, horizon: str) -> float:
    """The held-out capture's recall (%) of one primary record at ``horizon`` frames."""
    return capture_mean_recall(*_pooled([r], horizon)) * PCT


def _pairs(recs: list[dict], other: dict[tuple, dict], horizon: str) -> list[tuple[tuple, float, float]]:
    """(job key, recall of ``recs``' record, recall of ``other``'s record) for every job key both hold at
    ``horizon``."""
    return [(k, _capture_recall(r, horizon), _capture_recall(other[k], horizon))
            for k, r in ((job_key(r), r) for r in recs)
            if k in other and horizon in r["horizons"] and horizon in other[k]["horizons"]]


def _pair_summary(pairs: list[tuple[tuple, float, float]]) -> dict:
    """Profiles, counts, both means, the difference (first minus second) and its wins / ties / losses."""
    a = np.array([p[1] for p in pairs])
    b = np.array([p[2] for p in pairs])
    d = a - b
    return {"profile": ", ".join(sorted({k[2] for k, _, _ in pairs})), "pairs": len(pairs),
            "seeds": sorted({k[1] for k, _, _ in pairs}), "folds": len({k[0] for k, _, _ in pairs}),
            "first": float(a.mean()), "second": float(b.mean()), "difference": summarise(list(d)),
            "wins": int((d > 0).sum()), "ties": int((d == 0).sum()), "losses": int((d < 0).sum())}


def paired_variant_rows(records: list[dict], horizon: str = "10", base: str | None = None) -> list[dict]:
    """Each variant (``name[variant=...]``) against its own method ``name`` on the (held-out capture, seed)
    jobs both ran: SCORE's variants against SCORE, the raw readout's input sets against the raw readout.
    ``base`` restricts the rows to one method's variants.

    A pair is one fold at one seed with the same profile, scored by the recall (%) of the held-out
    capture at ``horizon`` frames. Pairs need no complete seed, so a variant that is still running
    (or ran some seeds only) is compared on what it has, against the full model's same folds and
    seeds. Over complete seeds the mean difference equals the difference of the two primary rows,
    because capture-mean recall is the mean of the per-fold recalls. Descriptive only: the folds of
    one seed share most of their source data, so pairs are not independent trials.

    Returns one dict per variant label: method, profile, pairs, seeds, folds, variant / full
    (mean recall over the pairs), difference ((mean, population SD) of variant minus full), wins,
    ties, losses (pairs where the variant's recall is above, equal to, below the full model's).
    """
    groups = primary_groups(records)
    full: dict[str, dict] = {}
    for name, recs in groups.items():
        if "[" not in base_label(name):
            full.setdefault(base_label(name), {}).update({job_key(r): r for r in recs})
    rows = []
    for label, recs in groups.items():
        method = label_name(label)
        if "[" not in label or (base is not None and method != base):
            continue
        pairs = _pairs(recs, full.get(method, {}), horizon)
        if pairs:
            row = _pair_summary(pairs)
            v, f = row.pop("first"), row.pop("second")
            rows.append({"method": label, **row, "variant": v, "full": f})
    return sorted(rows, key=lambda r: method_order(r["method"]))


# SCORE's input sets: the full token and the coordinates of its three paper ablations
INPUT_SETS = (("all coordinates", None), ("descriptors", "physical_only"), ("loop IQ", "temporal_only"),
              ("all but legacy geometry", "no_legacy"))


def encoder_contrast_rows(records: list[dict], horizon: str = "10", encoder: str = "score",
                          control: str = "raw_readout") -> list[dict]:
    """Beyond the paper: what the learned encoder adds over its own inputs, input set by input set.

    For each of SCORE's input sets (:data:`INPUT_SETS`), the encoder model on that set (``score`` or
    ``score[variant=v]``) against the same directional readout on the same raw standardised
    coordinates without an encoder (``raw_readout`` or ``raw_readout[variant=v]``), paired by
    (held-out capture, seed, profile) as in :func:`paired_variant_rows`, with the mean held-out recall
    (%) of each fault's captures beside the overall mean. An input set the two share no job of is left
    out.

    Returns one dict per input set: inputs, variant, profile, pairs, seeds, folds, encoder / control
    (mean recall over the pairs), difference (encoder minus control, (mean, population SD)), wins,
    ties, losses, and by_fault: {fault: (encoder mean, control mean, pairs)} for the faults it covers.
    """
    groups: dict[str, list[dict]] = defaultdict(list)
    for k, v in primary_groups(records).items():       # every profile of a label: pairs keep to one profile
        groups[base_label(k)] += v

    rows = []
    for inputs, variant in INPUT_SETS:
        pairs = _pairs(groups.get(variant_label(encoder, variant), []),
                       {job_key(r): r for r in groups.get(variant_label(control, variant), [])}, horizon)
        if not pairs:
            continue
        row = _pair_summary(pairs)
        enc, ctrl = row.pop("first"), row.pop("second")
        by_fault = {}
        for fault in FAULT_NAMES:
            of = [p for p in pairs if recording_spec(p[0][0]).fault.label == fault]
            if of:
                by_fault[fault] = (float(np.mean([p[1] for p in of])), float(np.mean([p[2] for p in of])), len(of))
        rows.append({"inputs": inputs, "variant": variant or "full", **row, "encoder": enc, "control": ctrl,
                     "by_fault": by_fault})
    return rows


def fusion_rows(records: list[dict], fusions=FUSIONS) -> list[dict]:
    """Beyond the paper: the late fusions of :mod:`.fusion` (the mean of two readouts' cosines), as
    primary rows, with each part's row over the same jobs.

    Returns one dict per fused pair and profile with a seed that covers every fold of the run: the fused
    :func:`primary_rows` row plus ``parts``, the two parts' rows over exactly the jobs fused (so the three
    means cover the same folds and seeds).
    """
    out = []
    run_folds = primary_targets(records)              # a seed counts only where it covers the run's folds
    for first, second in fusions:
        fused = fused_records(records, [(first, second)])
        if not fused:
            continue
        keys = {job_key(r) for r in fused}
        used = [r for r in all_window_records(records) if job_key(r) in keys]
        parts = {m: {row["profile"]: row for row in primary_rows([r for r in used if r["method_label"] == m],
                                                                 folds=run_folds)}
                 for m in (first, second)}
        for row in primary_rows(fused, folds=run_folds):
            if "recall_10" in row:
                out.append({**row, "parts": [parts[m].get(row["profile"]) for m in (first, second)]})
    return out


def _settings(cfg) -> dict:
    """A config dataclass's flattened settings, with those it derives from its fields (``derived_settings()``)."""
    from dataclasses import asdict

    return flat_settings({**asdict(cfg), **getattr(cfg, "derived_settings", dict)()})


def _ran_settings(stored: dict | None, current):
    """The settings of the recipe a record ran: its stored ``config`` (the method's ``config_dict()``) rebuilt
    as the current config class, so derived settings are recomputed; ``current`` (the registry's recipe for
    the record's profile) when the record stores none; the stored values as they are when the class no
    longer takes them."""
    from dataclasses import replace

    if not stored:
        return _settings(current)
    fields = {k: v for k, v in stored.items() if k not in ("name", "profile")}
    try:
        from_dict = getattr(type(current), "from_dict", None)
        return _settings(from_dict(fields) if from_dict is not None else replace(current, **fields))
    except (TypeError, ValueError, KeyError):
        return flat_settings(fields)


def recipe_deviations(records: list[dict]) -> dict[str, list[str]]:
    """Per method label run at a non-paper profile: every setting of the recipe its records ran that differs
    from the method's paper recipe.

    The recipe is the one each record stores (``config``), so an archive's deviations stay those of the
    code that produced its numbers after a profile's recipe changes. Records that store none (a skipped
    label-budget job, or a record from before configs were stored) count as the registry's current recipe
    for their profile, and only where no record of their label and profile stores one. The paper recipe
    comes from the registry, and settings a config derives from its fields (``derived_settings()``, such
    as DDDG's warm-up epochs) are recomputed on both sides. Records of one label and profile whose
    recipes differ get an entry each ("recipe k of n"), with their record count.
    """
    from dataclasses import is_dataclass

    from ..methods import registry

    groups: dict[tuple, list[dict]] = {}
    for r in records:
        if r["job"]["profile"] != "paper":
            groups.setdefault((r["method_label"], r["job"]["method"], r["job"]["profile"]), []).append(r)
    out: dict[str, list[str]] = {}
    for (label, name, profile), recs in sorted(groups.items(), key=lambda kv: method_order(kv[0][0])):
        recs = [r for r in recs if r.get("config")] or recs
        recipes: dict[str, list] = {}               # stored recipe -> [overrides, stored, count]
        for r in recs:
            recipes.setdefault(json.dumps(json_value(r.get("config")), sort_keys=True),
                               [tuple(map(tuple, r["job"]["overrides"])), r.get("config"), 0])[2] += 1
        entries: dict[str, list] = {}               # deviations -> [deviations, count]
        for overrides, stored, count in recipes.values():
            try:
                cfg = {p: getattr(registry.create(name, profile=p, **dict(overrides)), "config", None)
                       for p in (profile, "paper")}
            except (KeyError, TypeError, ValueError):
                continue                      # a method the registry no longer knows, or bad overrides
            if not all(is_dataclass(c) for c in cfg.values()):
                continue
            a, b = _ran_settings(stored, cfg[profile]), _settings(cfg["paper"])
            diffs = [f"{k}: {a[k]!r} (paper {b.get(k)!r})" for k in sorted(a) if a[k] != b.get(k)]
            entries.setdefault(json.dumps(diffs), [diffs, 0])[1] += count
        for k, (diffs, count) in enumerate(entries.values(), 1):
            out[f"{label} ({profile})" if len(entries) == 1
                else f"{label} ({profile}, recipe {k} of {len(entries)}, {count} records)"] = diffs
    return out


def _language_recipe(folder: Path) -> str:
    """One line naming the training recipe and answer cap of a language folder's runs (from its summaries)."""
    for name in ("maintenance_summary.json", "confirmation_summary.json", "projector_summary.json"):
        path = folder / name
        if path.is_file():
            s = json.loads(path.read_text())
            t, e = s.get("train_config", {}), s.get("eval_config", {})
            counts = sorted({f["checks"]["n_updates"] for f in s.get("folds", {}).values() if "checks" in f})
            n = "/".join(map(str, counts)) or t.get("max_updates")          # the projector study keeps no fold checks
            updates = f"{n} updates" if n else f"{t.get('epochs')} epochs"
            p = s.get("projector_config", {})
            projector = f" Projector: {p.get('kind', 'mlp')} on {p.get('transform', 'raw')} scores." if p else ""
            return (f"\nBackbone {s.get('backbone')}; recipe: {updates} per fold at lr {t.get('lr')}, "
                    f"{e.get('max_new_tokens')}-token answer cap.{projector}\n")
    return ""


def label_rows(records: list[dict]) -> list[dict]:
    """Label efficiency: per method and budget, mean and SD across resample means (10-frame recall).

    Each resample's mean is over the seeds that cover every expected fold; ``seeds`` lists the seeds
    that entered any resample's mean, so rows of methods run at different seed counts say so."""
    groups: dict[tuple[str, str], dict[int, list[dict]]] = defaultdict(lambda: defaultdict(list))
    # one row set per method label and profile (row_label), like the primary table
    named = profile_rows([r for r in records if r["job"]["experiment"] == "labels"], key=lambda r: r["method_label"])
    recipe = {}                                  # row name -> (method label, profile)
    for name, recs in named.items():
        recipe[name] = (recs[0]["method_label"], recs[0]["job"]["profile"])
        for r in recs:
            b = "all" if r["job"]["budget"] is None else str(r["job"]["budget"])
            groups[(name, b)][int(r["job"]["resample"])].append(r)
    # the all-window endpoint is the primary protocol itself (same windows, same fit); methods whose
    # label sweep ran without it take it from their primary records of the same profile, of the seeds
    # the label sweep used
    label_seeds = {name: {int(r["job"]["seed"]) for r in recs} for name, recs in named.items()}
    for name, (label, profile) in recipe.items():
        if (name, "all") in groups:
            continue
        for r in records:
            j = r["job"]
            if (j["experiment"] == "primary" and j["budget"] is None and r["method_label"] == label
                    and j["profile"] == profile and int(j["seed"]) in label_seeds[name]):
                groups[(name, "all (primary)")][0].append(r)
    rows = []
    run_folds = primary_targets(records) | {r["job"]["target"] for r in records if r["job"]["experiment"] == "labels"}
    for (label, b), by_res in groups.items():
        means, folds, skipped, seeds = [], set(), set(), set()
        for recs in by_res.values():
            skipped |= {r["job"]["target"] for r in recs if "skipped" in r}
        for recs in by_res.values():
            done = [r for r in recs if "horizons" in r]
            folds |= {r["job"]["target"] for r in done}
            # every fold of the run except the budget's skipped ones, so a partly run resample stays out
            expected = run_folds - skipped
            complete = complete_seeds(done, expected)[0]
            per_seed = [capture_mean_recall(*_pooled(rs, "10")) * PCT for rs in complete.values()]
            seeds |= set(complete)
            if per_seed:
                means.append(float(np.mean(per_seed)))
        m, sd = summarise(means)
        rows.append({"method": label, "profile": recipe[label][1], "budget": b, "recall_10": (m, sd),
                     "resamples": len(means),
                     "seeds": sorted(seeds), "folds": len(folds), "skipped_folds": sorted(skipped)})
    order = {"1": 0, "2": 1, "5": 2, "10": 3, "20": 4, "all": 5, "all (primary)": 5}
    return sorted(rows, key=lambda r: (method_order(r["method"]), order.get(r["budget"], 9)))


def selective_rows(records: list[dict], coverage: float = 0.90, method: str = "score") -> list[dict]:
    """Maximum-softmax selective prediction over the four cosines (temperature 1), for ``method``'s
    primary row (SCORE's, or beyond the paper the raw readout's, whose records keep their source-window
    scores too).

    The threshold is the (1 - coverage) quantile of the source fault windows' maximum
    softmax, so that 90% of source fault windows are accepted; target coverage is the
    mean per-recording accepted fraction; selective recall averages only recordings
    with accepted windows. Seeds that do not cover every fold are left out (``complete_seeds``), and so
    are seeds with a record that kept no source-window scores (written before the method kept them).
    """
    rows = []
    seeds, _ = complete_seeds(primary_groups(records).get(method, []), primary_targets(records))
    for seed, recs in seeds.items():
        if any("source_windows" not in r for r in recs):
            continue
        covs, recalls = [], []
        for r in recs:
            src = np.asarray(r["source_windows"]["scores"])
            thr = np.quantile(_maxsoft(src), 1 - coverage) if len(src) else np.inf
            h = r["horizons"]["10"]
            s = np.asarray(h["scores"])
            acc = _maxsoft(s) >= thr
            covs.append(acc.mean() if len(acc) else np.nan)
            if acc.any():
                recalls.append(np.mean(np.asarray(h["pred"])[acc] == np.asarray(h["true"])[acc]))
        rows.append({"method": method, "seed": seed, "coverage": float(np.nanmean(covs)) * PCT,
                     "selective_recall": float(np.mean(recalls)) * PCT if recalls else float("nan"),
                     "recordings_accepted": len(recalls)})
    return rows


def _maxsoft(s: np.ndarray) -> np.ndarray:
    if len(s) == 0:
        return np.zeros(0)
    e = np.exp(s - s.max(axis=1, keepdims=True))
    return (e / e.sum(axis=1, keepdims=True)).max(axis=1)


def gap_rows(records: list[dict]) -> list[dict]:
    """Frame-gap removal: 10-frame recall per central gap, over the seeds that cover every fold."""
    rows = []
    folds = primary_targets(records)
    for label, recs in sorted(primary_groups(records, field="gaps").items()):
        seeds = complete_seeds(recs, folds)[0]
        if not seeds:
            continue
        for g in sorted({g for r in recs for g in r["gaps"]}, key=float):
            pooled = [_pooled(rs, g, key="gaps") for rs in seeds.values()]
            rows.append({"method": label, "gap": float(g) * PCT,
                         "recall_10": summarise([capture_mean_recall(*p) * PCT for p in pooled]),
                         "decisions_per_seed": float(np.mean([len(p[0]) for p in pooled]))})
    return rows


# --------------------------------------------------------------------------- writing
def format_cell(ms) -> str:
    """One table cell as text: (mean, SD) as "m.mm (s.ss)", NaN means as n/a, None as -, the rest with str()."""
    if ms is None:
        return "-"
    if isinstance(ms, tuple):
        m, sd = ms
        return "n/a" if m != m else f"{m:.2f} ({sd:.2f})"
    return str(ms)


def code_lines(records: list[dict]) -> list[str]:
    """Per primary-table method label: which code computed its records (short git commits with counts).

    Kernels that change rounding can move a training run's decisions, so a row that mixes commits
    says so; records older than the ``code`` field count as "not recorded".
    """
    out = []
    for label, recs in sorted(primary_groups(records).items(), key=lambda kv: method_order(kv[0])):
        counts: dict[str, int] = defaultdict(int)
        for r in recs:
            code = r.get("code") or {}
            commit = code.get("commit")
            name = "not recorded" if not commit else commit[:8] if commit != "unknown" else "unknown"
            counts[name + (" (modified)" if code.get("modified") else "")] += 1
        out.append(f"- {label}: " + ", ".join(f"{k} x{v}" for k, v in sorted(counts.items())))
    return out


def primary_table(prim: list[dict]) -> tuple[list[str], list[str], list[list]]:
    """The primary table of ``primary_rows``: (horizons, header, rows of raw cells).

    Cells are strings, ints, None or (mean, SD) tuples; the Markdown/CSV writer and the CLI's
    terminal table both format these rows, so the two always show the same columns.
    """
    horizons = sorted({k.split("_")[1] for r in prim for k in r if k.startswith("recall_")}, key=int)
    header = ["Method", "profile", "seeds", "folds"] + [f"{h}-frame recall" for h in horizons] + \
             ["10-frame BA", "10-frame F1", "params"]
    missing = (np.nan, np.nan)
    rows = [[r["method"], r["profile"], r["seeds"], r["folds"]] + [r.get(f"recall_{h}", missing) for h in horizons]
            + [r.get("ba_10", missing), r.get("f1_10", missing), r["n_params"]] for r in prim]
    return horizons, header, rows


def _write_table(out: Path, name: str, header: list[str], rows: list[list], title: str) -> str:
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / f"{name}.csv", ".csv.part") as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            for r in rows:
                w.writerow([x if not isinstance(x, tuple) else f"{x[0]:.4f}±{x[1]:.4f}" for x in r])
    md = [f"### {title}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    md += ["| " + " | ".join(format_cell(x) for x in r) + " |" for r in rows]
    return "\n".join(md) + "\n"


def _cpu_cell(row: dict) -> str:
    """'412.3 (40)': the mean fit CPU seconds and how many of the row's records it covers; 'n/a' for none."""
    n = row.get("fit_cpu_records", 0)
    return f"{row['fit_cpu_seconds']:.1f} ({n})" if n else "n/a"


def write_report(run_dir: Path, out: Path | None = None, extra_sections: list[str] | None = None) -> Path:
    """Write tables (report.md + CSVs) and figures for every record under ``run_dir``.

    ``run_dir``: a run folder or archive (FileNotFoundError naming it, before anything is written,
    if it is not a folder). One without a ``jobs`` folder (a study's run folder) reports its study
    sections only, and the report's first line says it has no job records.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: no such folder; expected a run folder written by `scorelm evaluate` "
                                f"or an archive written by `scorelm archive`")
    out = Path(out) if out else run_dir / "report"
    records = collect(run_dir)
    no_jobs = "" if (run_dir / "jobs").is_dir() else " (it has no jobs/ folder)"
    sections = ["# Results", "", f"{len(records)} job records from `{run_dir}`{no_jobs}.", ""]
    prim = primary_rows(records)
    if prim:
        horizons, header, rows = primary_table(prim)
        sections.append(_write_table(out, "primary", header, rows,
                                     "Primary: capture-mean recall (%) and pooled 10-frame BA / macro-F1, mean (population SD)"))
        notes = variant_notes([r["method"] for r in prim])
        if notes:
            sections += ["Rows beyond the paper's nine methods:", *notes, ""]
        paired = paired_variant_rows(records)
        if paired:
            sections.append(_write_table(
                out, "variants_paired", ["Variant", "profile", "pairs", "seeds", "folds", "variant recall",
                                         "full recall", "difference", "wins / ties / losses"],
                [[r["method"], r["profile"], r["pairs"], " ".join(map(str, r["seeds"])), r["folds"],
                  f"{r['variant']:.2f}", f"{r['full']:.2f}", r["difference"], f"{r['wins']} / {r['ties']} / {r['losses']}"]
                 for r in paired],
                "Variants against their full model (SCORE, or the raw readout), paired by held-out capture and seed "
                "(10-frame recall, %)"))
            sections.append("Each pair is one fold at one seed that both ran (incomplete seeds included); the "
                            "difference is variant minus full (a raw-readout variant against the full raw readout), "
                            "mean (population SD) over pairs. Folds of one seed "
                            "share most source data, so the pairs are descriptive, not independent trials.\n")
        contrast = encoder_contrast_rows(records)
        if contrast:
            sections.append(_write_table(
                out, "encoder_contrast", ["Input set", "profile", "pairs", "seeds", "encoder recall", "raw readout recall",
                                          "difference", "wins / ties / losses",
                                          *(f"{f} (encoder / raw)" for f in FAULT_NAMES)],
                [[r["inputs"], r["profile"], r["pairs"], " ".join(map(str, r["seeds"])), f"{r['encoder']:.2f}",
                  f"{r['control']:.2f}", r["difference"], f"{r['wins']} / {r['ties']} / {r['losses']}",
                  *(f"{r['by_fault'][f][0]:.1f} / {r['by_fault'][f][1]:.1f} ({r['by_fault'][f][2]})"
                    if f in r["by_fault"] else "" for f in FAULT_NAMES)] for r in contrast],
                "Beyond the paper: the encoder against its own inputs, by input set (10-frame recall, %)"))
            sections.append("Each input set's SCORE model (the full encoder or one of the paper's ablations) against "
                            "SCORE's directional readout applied to the same standardised coordinates with no encoder "
                            "(`raw_readout`), paired by held-out capture and seed; a fault's cell is the mean recall of "
                            "its held-out captures over the pairs (their number). The difference is encoder minus raw "
                            "readout, mean (population SD) over pairs.\n")
        fusion = fusion_rows(records)
        if fusion:
            sections.append(_write_table(
                out, "fusion", ["Fused readouts", "profile", "seeds", "folds", "1-frame recall", "10-frame recall",
                                "10-frame BA", "10-frame F1", *(f"{f} recall" for f in FAULT_NAMES),
                                "first part, 10-frame", "second part, 10-frame", "params"],
                [[r["method"], r["profile"], r["seeds"], r["folds"], r.get("recall_1", (np.nan, np.nan)), r["recall_10"],
                  r["ba_10"], r["f1_10"], *(f"{r['class_recall_10'].get(f, np.nan):.1f}" for f in FAULT_NAMES),
                  *(p["recall_10"] if p and "recall_10" in p else "" for p in r["parts"]), r["n_params"]]
                 for r in fusion],
                "Beyond the paper: late fusion of SCORE's and the raw readout's cosines (recall, %)"))
            sections.append("Each window scored by the mean of the two readouts' four cosines, decided by argmax "
                            "(`protocol/fusion.py`): equal weights fixed by construction, nothing fitted or chosen, "
                            "computed from the stored records of both parts' jobs (same folds, seeds and windows); "
                            "the parts' columns are their own 10-frame recall over the same jobs, mean (population SD) "
                            "over seeds; per-fault recalls pooled at ten frames.\n")
        partial = [f"{r['method']} (seeds {', '.join(map(str, r['incomplete_seeds']))})" for r in prim if r["incomplete_seeds"]]
        if partial:
            sections.append("Seeds that do not cover every fold are left out of the means: " + "; ".join(partial) + ".\n")
        dec = [[r["method"]] + [r.get(f"decisions_{h}") for h in horizons] for r in prim]
        sections.append(_write_table(out, "decisions", ["Method"] + [f"{h}-frame" for h in horizons], dec,
                                     "Decisions per seed"))
        cls = [[r["method"]] + [f"{r.get('class_recall_10', {}).get(c, float('nan')):.1f}" for c in FAULT_NAMES]
               + [f"{r['fit_seconds']:.1f}", _cpu_cell(r)] for r in prim]
        sections.append(_write_table(out, "class_recall", ["Method", *FAULT_NAMES, "fit s/fold", "fit CPU s/fold"],
                                     cls, "Pooled 10-frame per-class recall (%) and mean fit time (wall, all "
                                     "sittings; CPU, of the records that kept all of it: their number)"))
        folds, per_fold = fold_rows(records)
        cells = [[r["method"], r["profile"]]
                 + [f"{r['folds'][t][0]:.1f} ({r['folds'][t][1]})" if t in r["folds"] else "" for t in folds]
                 for r in per_fold]
        sections.append(_write_table(out, "fold_recall", ["Method", "profile", *folds], cells,
                                     "Per held-out capture: 10-frame recall (%), mean over the seeds that ran the fold "
                                     "(number of seeds)"))
        sections.append("Incomplete seeds count in this table (not in the primary table's means); an empty cell is a "
                        "fold the method has not run.\n")
        sections += ["Code that computed each row's records (git commit; records older than the `code` field: "
                     "not recorded):", *code_lines(records), ""]
        sections.append(comparison_markdown(prim))
        confusion_figure(prim, out / "confusion.png")
        size_figure(prim, out / "size_vs_accuracy.png")
        size_figure(prim, out / "size_vs_accuracy_beyond.png", beyond=True)
        devs = recipe_deviations(records)
        if devs:
            sections.append("### Recipe deviations of the profiles used, against each method's paper recipe\n")
            sections += [f"- **{k}**: " + ("; ".join(v) if v else "none") for k, v in devs.items()]
            sections.append("")
    # beyond the paper: the late fusion's label curve beside its parts' (its all-window end: the fused primary jobs)
    lab = label_rows(records + fused_label_records(records) + fused_records(records))
    if lab:
        sections.append(_write_table(out, "labels", ["Method", "profile", "windows/class", "10-frame recall",
                                                      "resamples", "seeds", "folds", "skipped folds"],
                                     [[r["method"], r["profile"], r["budget"], r["recall_10"], r["resamples"],
                                       " ".join(map(str, r["seeds"])) or "-", r["folds"],
                                       " ".join(r["skipped_folds"]) or "-"] for r in lab],
                                     "Label efficiency: mean (SD across resample means)"))
        label_figure(lab, out / "labels.png", sorted({r["method"] for r in lab}, key=method_order))
    fused_prim = [r for r in fused_records(records) if r["method_label"] == fusion_label(*FUSIONS[0])]
    sel = (selective_rows(records) + selective_rows(records, method="raw_readout")
           + selective_rows(records + fused_prim, method=fusion_label(*FUSIONS[0])))
    if sel:
        sections.append(_write_table(out, "selective", ["method", "seed", "target coverage %", "selective recall %",
                                                         "recordings accepted"],
                                     [[r["method"], r["seed"], f"{r['coverage']:.2f}", f"{r['selective_recall']:.2f}",
                                       r["recordings_accepted"]] for r in sel],
                                     "SCORE selective prediction (max softmax, 90% source coverage; beyond the "
                                     "paper, the raw readout's and their late fusion's too)"))
    gaps = gap_rows(records)
    if gaps:
        sections.append(_write_table(out, "gaps", ["Method", "central gap %", "10-frame recall", "decisions/seed"],
                                     [[r["method"], f"{r['gap']:.0f}", r["recall_10"], f"{r['decisions_per_seed']:.0f}"]
                                      for r in gaps], "Frame-gap removal"))
    emb = [r for r in records if "embeddings" in r]
    if emb:
        tsne_figure(emb[0], out / "tsne.png")
        sections.append(f"t-SNE figure: `tsne.png` (fold {emb[0]['job']['target']}-excluded, seed {emb[0]['job']['seed']}).\n")
    for s in extra_sections or []:
        sections.append(s)
    for lang in sorted(run_dir.glob("language*/language_tables.md")):   # `scorelm lm evaluate --out RUN/language*`
        body = lang.read_text().replace("# Language results", "", 1).replace("\n## ", "\n### ")
        sections.append(f"## Language results (`{lang}`)\n{_language_recipe(lang.parent)}{body}")
    # study sections: copied into the report folder (--report-dir), or kept in a study folder inside
    # the run or archive (e.g. results/paper/severity/severity.section.md; other report folders, which
    # hold a report.md, are not study folders); each name appended once, the report folder's copy first
    extras = {p.name: p for p in sorted(run_dir.glob("*/*.section.md")) if not (p.parent / "report.md").exists()}
    extras.update({p.name: p for p in sorted(out.glob("*.section.md"))})
    for name in sorted(extras):
        sections.append(extras[name].read_text())
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "report.md", ".md.part") as tmp:
        tmp.write_text("\n".join(sections))
    return out / "report.md"
