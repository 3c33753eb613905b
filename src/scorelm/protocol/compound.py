"""Simultaneous faults under SCORE's fold models (beyond the paper).

The paper's scope section lists simultaneous-fault diagnosis as future work; SCORE's readout
names one of four faults per window. What do its four cosines do when two faults act at once?
The study renders an independent simulated session's healthy drive (campaign seed
``session_seed``, never read by any fit) with each fault alone and with every pair of faults at
once (:mod:`scorelm.simulate.compound`), runs the main stores' front end over those
counterfactual recordings, and scores their ten-frame windows with every fold model (the
fold's source-only encoder from the run's encoder cache and its source-fitted directional
readout). Per window it asks:

* one fault alone: is it the top-1 fault (the single-fault recall on this session);
* two faults at once: is the top-1 fault one of the two (chance 1/2), are the top-2 faults
  exactly the two (chance 1/6), and which of the two wins top-1.

Two readouts: the source one (source healthy centre), and a commissioned one re-centred on the
session's first ``commission_windows`` healthy windows (``DirectionalReadout.recentred``, as in
the independent-session study); windows that share frame positions with those are left out for
both, so both score the same windows. Nothing is fitted on the session.

Beside the four scores, the per-antenna evidence channel (:func:`session_evidence`) reads the
same counterfactual recordings against a healthy reference from the commissioning frames: it
can name the covered receivers and transmitters of both faults, which no single-fault decision
can (a transmitter deficit is a blockage layer's, since foil covers receivers only).

Layout under the output folder (atomic files; reruns reuse what is complete):

    tokens/*.tokens.h5                       counterfactual session stores (resumable; they carry the
                                             per-antenna levels the evidence channel reads)
    folds/<target>__<method label>__s<seed>.json     one record per (fold, variant, seed)
    compound.json, compound.section.md       summary
"""
from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations
from pathlib import Path
from typing import Callable

import numpy as np

from ..atomic import atomic_path, write_json
from ..errors import DataError
from ..frameset import FrameSet
from ..methods.score.readout import window_means
from ..recordings import FAULT_NAMES, FAULT_RECORDINGS, recording_spec
from ..simulate.compound import BASE, compound_name, components_of
from .cells import cell
from .fold_study import FoldStudyConfig, fold_record, run_folds, study_records
from .sweep import data_identity
from .windows import make_windows

STUDY_VERSION = 2                # 2: records carry the session's healthy offset
READOUTS = ("source", "commissioned")


@dataclass(frozen=True)
class CompoundConfig(FoldStudyConfig):
    """The fold-study config plus the counterfactual session.

    pairs: fault-recording pairs rendered together; None = every pair of the four faults at
    ``severity``. Each pair's components are also rendered alone.
    """

    session_seed: int = 1                 # campaign seed of the independent session (main campaign: 0)
    severity: int = 1                     # acquisition setting of the default pairs (1 or 2)
    pairs: tuple[tuple[str, str], ...] | None = None
    commission_windows: int = 3           # healthy windows that re-centre the commissioned readout
    frames: int | None = None             # frames per counterfactual recording; None = the profile's

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.severity not in (1, 2):
            raise ValueError(f"CompoundConfig.severity must be 1 or 2; got {self.severity}")
        if self.commission_windows < 1:
            raise ValueError(f"CompoundConfig.commission_windows must be >= 1; got {self.commission_windows}")
        if self.frames is not None and self.frames < 1:
            raise ValueError(f"CompoundConfig.frames must be >= 1; got {self.frames}")
        if self.session_seed == 0:
            raise ValueError("CompoundConfig.session_seed 0 is the main campaign; the session must be independent")
        if self.pairs is not None:
            pairs = tuple(tuple(components_of(compound_name(p))) for p in self.pairs)
            if any(len(p) != 2 for p in pairs):
                raise ValueError(f"CompoundConfig.pairs must be pairs of fault recordings; got {self.pairs}")
            object.__setattr__(self, "pairs", pairs)

    def fault_pairs(self) -> list[tuple[str, str]]:
        if self.pairs is not None:
            return [tuple(p) for p in self.pairs]
        rec = [r for r in FAULT_RECORDINGS if recording_spec(r).severity == self.severity]
        return list(combinations(rec, 2))

    def fault_sets(self) -> list[tuple[str, ...]]:
        """Every single fault of the pairs (in fault order), then the pairs."""
        singles = sorted({c for p in self.fault_pairs() for c in p}, key=lambda r: recording_spec(r).fault)
        return [(s,) for s in singles] + self.fault_pairs()


def session_source(config: CompoundConfig):
    """The counterfactual FrameSource of ``config``'s independent session."""
    from ..simulate import CampaignConfig, SimulatedCampaign
    from ..simulate.compound import CompoundSession

    extra = {} if config.frames is None else {"frames_per_recording": config.frames}
    campaign = SimulatedCampaign(CampaignConfig.for_profile(config.profile, **extra), seed=config.session_seed)
    return CompoundSession(campaign, config.fault_sets())


def build_session_frames(main: FrameSet, config: CompoundConfig, out: Path, workers: int = 1,
                         progress: Callable[[str, int, int], None] | None = None, source=None) -> FrameSet:
    """Run the main stores' front end over the counterfactual session once (stores under ``out/tokens``);
    ``source`` defaults to :func:`session_source` of ``config``."""
    from ..io.stores import load_frameset
    from ..pipeline import extract_tokens, source_identity
    from .sessions import _frontend_of

    source = session_source(config) if source is None else source
    if source_identity(source.campaign) == str(main.meta.get("source", "")):
        raise DataError(str(out), f"session seed {config.session_seed} reproduces the main stores' campaign; "
                                  "choose another --session-seed")
    folder = Path(out) / "tokens"
    extract_tokens(source, folder, workers=workers, progress=progress, fe_config=_frontend_of(main))
    return load_frameset(folder, recordings=source.recordings())


def commissioning_windows(windows: list[np.ndarray], config: CompoundConfig) -> list[np.ndarray]:
    """The first ``config.commission_windows`` of the session's healthy windows; ValueError when no
    healthy window would be left after them."""
    k = config.commission_windows
    if len(windows) <= k:
        raise ValueError(f"the session's healthy drive has {len(windows)} {config.window}-frame windows; "
                         f"commissioning needs more than {k}")
    return windows[:k]


def session_evidence(source, session: FrameSet, config: CompoundConfig) -> dict:
    """The per-antenna evidence channel (:mod:`scorelm.dsp.antennas`) on the counterfactual session.

    The levels are the session stores' own (measured by the front end from the same range FFT as the
    tokens, :func:`build_session_frames`). The healthy reference is fitted on the frames of the
    session's first ``commission_windows`` healthy windows (the commissioning frames; no fault frame
    enters), and every fault set's windows that share no frame position with them are scored against
    the simulator's ground truth of the covered antennas (``protocol.antennas.score_recording``, truth
    from ``source``). No SCORE model and no seed enter.
    """
    from ..dsp.antennas import AntennaReference
    from .antennas import frames_levels, quality_windows, score_recording, source_truth

    if session.antenna_levels is None:
        raise DataError(str(session.meta.get("path", "session stores")),
                        "the session's token stores carry no per-antenna levels of this definition; delete the "
                        "study's tokens/ folder so the session is extracted again")
    n_rx = int(session.meta["antenna_levels"]["n_rx"])
    levels, index, quality = frames_levels(session, BASE)
    ref_pos = np.concatenate(commissioning_windows(quality_windows(index, quality, config.window), config))
    ref = AntennaReference.fit(levels[ref_pos], n_rx, where=f"{BASE} of the compound session")
    used = {int(i) for i in index[ref_pos]}
    rows = {}
    for name in session.recordings():
        if name == BASE:
            continue
        lv, idx, q = frames_levels(session, name)
        wins = [w for w in quality_windows(idx, q, config.window) if not {int(i) for i in idx[w]} & used]
        evidence = [ref.window_evidence(lv[w]) for w in wins]
        rows[name] = score_recording(ref, lv, wins, source_truth(source, name), evidence)
        rows[name]["tx_flagged_windows"] = [int(idx[w[0]]) for w, e in zip(wins, evidence) if e["attenuated_tx"]]
    return {"reference_frames": int(len(ref_pos)), "threshold_db": ref.threshold_db, "rows": rows}


def _shared_positions(frames: FrameSet, windows: list[np.ndarray]) -> set[int]:
    return {int(frames.index[p]) for w in windows for p in w}


def score_session(method, session: FrameSet, config: CompoundConfig) -> dict:
    """Per readout and counterfactual recording: the windows' first frames, scores (n, 4) in the
    readout's class order, the top-1 fault id and the top-2 fault ids (ascending) per window; and
    ``session_offset``: the commissioning centre minus the source healthy centre, its norm and its
    cosines with the four source fault directions (why the source readout leans one way on a new session)."""
    if [int(c) for c in method.readout.classes] != [1, 2, 3, 4]:
        raise ValueError(f"the compound study needs a readout over the four faults; got classes {method.readout.classes}")
    healthy = session.subset(session.of_recording(BASE))
    hw = commissioning_windows(make_windows(healthy, config.window), config)
    centre = window_means(method.embed(healthy), hw).mean(axis=0)
    readouts = {"source": method.readout, "commissioned": method.readout.recentred(centre)}
    used = _shared_positions(healthy, hw)
    offset = centre - method.readout.mu0
    out = {r: {} for r in READOUTS}
    # where the session's own healthy drive sits for the source readout: its cosines with the fault directions
    out["session_offset"] = {"norm": float(np.linalg.norm(offset)),
                             "cosines": method.readout.scores(centre[None])[0].round(7).tolist()}
    for name in session.recordings():
        if name == BASE:
            continue
        sub = session.subset(session.of_recording(name))
        wins = [w for w in make_windows(sub, config.window) if not _shared_positions(sub, [w]) & used]
        if not wins:
            raise ValueError(f"compound recording {name}: no {config.window}-frame window after the commissioning ones")
        zw = window_means(method.embed(sub), wins)
        for r, readout in readouts.items():
            s = readout.scores(zw)
            if not np.all(np.isfinite(s)):
                raise FloatingPointError(f"SCORE scores of compound recording {name} are not finite")
            ranked = np.asarray(readout.classes)[np.argsort(-s, axis=1, kind="stable")]
            out[r][name] = {"components": list(components_of(name)),
                            "start_index": [int(sub.index[w[0]]) for w in wins],
                            "scores": s.round(7).tolist(), "top1": ranked[:, 0].tolist(),
                            "top2": np.sort(ranked[:, :2], axis=1).tolist()}
    return out


def run_fold(frames: FrameSet, session: FrameSet, target: str, seed: int, config: CompoundConfig, out: Path,
             cache: Path, force: bool = False, session_identity: str | None = None) -> tuple[dict, bool]:
    """Fit SCORE on ``target``'s fold (source only; the cache's encoder when present) and score the session.

    Returns (record, whether this call computed it). A done record is reused when its hash and the
    session frames' identity match (``session_identity``: that identity when the caller has it).
    """
    key = fold_record(frames, target, seed, config, out, STUDY_VERSION, "compound", force)
    ident = data_identity(session) if session_identity is None else session_identity
    if key.done is not None and key.done.get("session_identity") == ident:
        return key.done, False
    fit = key.fit(frames, seed, cache)
    scored = score_session(fit.method, session, config)
    record = {**key.header(config, seed), "session_identity": ident,
              "readouts": {r: scored[r] for r in READOUTS}, "session_offset": scored["session_offset"], "done": True}
    write_json(key.path, record)
    return record, True


# --------------------------------------------------------------------------- measures
def entry_measures(entry: dict) -> dict:
    """Window rates of one recording's entry: recall (one fault), or top-1 in pair, top-2 = pair and
    the share of top-1 won by each component (two faults)."""
    top1 = np.asarray(entry["top1"])
    ids = [int(recording_spec(c).fault) for c in entry["components"]]
    if len(ids) == 1:
        return {"recall": float(np.mean(top1 == ids[0])), "windows": len(top1)}
    top2 = np.asarray(entry["top2"]).reshape(-1, 2)          # fault ids of the two highest cosines, ascending
    pair = np.sort(ids)
    return {"top1_in": float(np.mean(np.isin(top1, ids))),
            "top2_is": float(np.mean(np.all(top2 == pair, axis=1))),
            "top1_share": {c: float(np.mean(top1 == f)) for c, f in zip(entry["components"], ids)},
            "windows": len(top1)}


def pair_rises(entries: dict, name: str) -> dict | None:
    """For a two-fault recording ``name``: per component c, the mean over windows of c's cosine with both
    faults present minus c's cosine with only the other fault present (the same frame positions), i.e.
    how far adding fault c moves the scores towards c. None when a single-fault entry is missing."""
    comps = components_of(name)
    if len(comps) != 2 or any(c not in entries for c in comps):
        return None
    pair = entries[name]
    cls = [int(recording_spec(c).fault) for c in comps]
    out = {}
    for c, f, other in zip(comps, cls, reversed(comps)):
        alone = entries[other]
        common = sorted(set(pair["start_index"]) & set(alone["start_index"]))
        if not common:
            return None
        col = f - 1                                        # score columns follow the fault ids 1..4
        a = {i: row[col] for i, row in zip(pair["start_index"], pair["scores"])}
        b = {i: row[col] for i, row in zip(alone["start_index"], alone["scores"])}
        out[c] = float(np.mean([a[i] - b[i] for i in common]))
    return out


def _set_order(name: str) -> tuple:
    comps = components_of(name)
    return (len(comps), [int(recording_spec(c).fault) for c in comps])


def summarise(records: list[dict]) -> dict:
    """Per method label, readout and fault set: the mean of each measure over records (folds x seeds)
    and the population SD of the per-seed means."""
    out: dict = {}
    for label in sorted({r["method_label"] for r in records}):
        recs = [r for r in records if r["method_label"] == label]
        for readout in READOUTS:
            sets: dict = {}
            names = sorted({n for r in recs for n in r["readouts"][readout]}, key=_set_order)
            for name in names:
                per = [(r["seed"], entry_measures(r["readouts"][readout][name])) for r in recs
                       if name in r["readouts"][readout]]
                keys = [k for k in ("recall", "top1_in", "top2_is") if k in per[0][1]]
                row = {"components": list(components_of(name)), "records": len(per),
                       "windows": int(np.mean([m["windows"] for _, m in per]))}
                for k in keys:
                    vals = [m[k] for _, m in per]
                    seeds = sorted({s for s, _ in per})
                    by_seed = [np.mean([m[k] for s2, m in per if s2 == s]) for s in seeds]
                    row[k] = float(np.mean(vals))
                    row[f"{k}_sd_seeds"] = float(np.std(by_seed))
                if "top1_share" in per[0][1]:
                    row["top1_share"] = {c: float(np.mean([m["top1_share"][c] for _, m in per]))
                                         for c in row["components"]}
                    rises = [x for r in recs if (x := pair_rises(r["readouts"][readout], name)) is not None]
                    if rises:
                        row["rise"] = {c: float(np.mean([x[c] for x in rises])) for c in row["components"]}
                sets[name] = row
            offsets = [r["session_offset"]["cosines"] for r in recs if "session_offset" in r]
            out[f"{label} | {readout}"] = {"method": label, "readout": readout,
                                           "session_offset_cosines": np.mean(offsets, axis=0).tolist() if offsets else None,
                                           "seeds": sorted({r["seed"] for r in recs}), "records": len(recs),
                                           "sets": sets}
    return out


def _pct(x: float | None, sd: float | None = None) -> str:
    if x is None:
        return "-"
    return f"{100 * x:.1f}" + (f" ({100 * sd:.1f})" if sd is not None else "")


def headline(summary: dict, label: str = "score") -> str:
    """One line: the mean over pairs of top-1-in-pair and top-2-is-pair, per readout."""
    parts = []
    for readout in READOUTS:
        e = summary.get(f"{label} | {readout}")
        if not e:
            continue
        pairs = [v for v in e["sets"].values() if "top2_is" in v]
        singles = [v for v in e["sets"].values() if "recall" in v]
        if pairs:
            parts.append(f"{readout} readout: top-1 one of the two {_pct(np.mean([p['top1_in'] for p in pairs]))}% "
                         f"(chance 50), top-2 both {_pct(np.mean([p['top2_is'] for p in pairs]))}% (chance 16.7), "
                         f"single faults {_pct(np.mean([s['recall'] for s in singles]))}%")
    return "simultaneous faults: " + "; ".join(parts)


def section_markdown(summary: dict) -> str:
    lines = ["### Simultaneous faults (beyond the paper)", "",
             "An independent simulated session's healthy drive rendered with one fault, or two at once, and scored "
             "by every fold model (10-frame windows; mean over folds and seeds, population SD of the per-seed means "
             "in brackets). One fault: recall (top-1 is the fault). Two faults: \"top-1 in pair\" (chance 50 %), "
             "\"top-2 = pair\" (both faults are the two highest cosines; chance 16.7 %), and the share of windows "
             "whose top-1 is each component. \"Cosine rise\": per component c, its cosine with both faults present "
             "minus its cosine with only the other fault (same frames), i.e. how far adding c moves the scores "
             "towards c. \"commissioned\": the readout re-centred on the session's first "
             "healthy windows (left out of every recording's windows).", ""]
    header = ["Method", "readout", "seeds", "fault set", "windows", "recall / top-1 in pair", "top-2 = pair",
              "top-1 split", "cosine rise"]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for e in summary.values():
        for name, row in e["sets"].items():
            first = row.get("recall", row.get("top1_in"))
            first_sd = row.get("recall_sd_seeds", row.get("top1_in_sd_seeds"))
            split = " / ".join(f"{c} {_pct(v)}" for c, v in row["top1_share"].items()) if "top1_share" in row else "-"
            rise = " / ".join(f"{c} {v:+.3f}" for c, v in row["rise"].items()) if "rise" in row else "-"
            lines.append("| " + " | ".join([e["method"], e["readout"], ",".join(map(str, e["seeds"])), name,
                                            str(row["windows"]), _pct(first, first_sd),
                                            _pct(row.get("top2_is"), row.get("top2_is_sd_seeds")), split, rise]) + " |")
    for e in summary.values():
        if e["readout"] == "source" and e.get("session_offset_cosines"):
            cos = ", ".join(f"{f} {c:+.2f}" for f, c in zip(FAULT_NAMES, e["session_offset_cosines"]))
            lines += ["", f"{e['method']}: the session's healthy centre seen from the source healthy centre points "
                          f"along the fault directions with mean cosines {cos} (the source readout's lean on a new "
                          "session; commissioning removes it)."]
    lines += ["", headline(summary) if "score | source" in summary else "", ""]
    return "\n".join(lines)


def guidance_names_both(records: list[dict], evidence: dict) -> dict:
    """Blockage together with receiver degradation, as the guarded guidance would treat it: the share of
    windows in which SCORE's decision and the evidence step (``language.renderer.evidence_step``) name
    both faults, against the scores alone (top-2 = the pair).

    Both are named when the decision is one of the two and the other is named by the evidence:
    a degradation decision with transmitter deficits (foil covers receivers only, so the step sends
    the inspection to the radome too). A blockage decision's step names no receiver fault, so it
    counts only through the top-2. Returns {pair name: {readout: {"scores_top2", "with_evidence",
    "windows"}}} for every blockage+degradation pair present.
    """
    from ..language.renderer import radome_also
    from ..recordings import Fault

    out: dict = {}
    for name, row in evidence.get("rows", {}).items():
        comps = components_of(name)
        if sorted(int(recording_spec(c).fault) for c in comps) != [int(Fault.BLOCKAGE), int(Fault.DEGRADATION)]:
            continue
        tx = set(row.get("tx_flagged_windows", []))
        for readout in READOUTS:
            both, top2, n = 0, 0, 0
            for r in records:
                e = r["readouts"][readout].get(name)
                if e is None:
                    continue
                for start, t1, t2 in zip(e["start_index"], e["top1"], e["top2"]):
                    pair = sorted(t2) == [int(Fault.BLOCKAGE), int(Fault.DEGRADATION)]
                    top2 += pair
                    both += pair or (t1 == int(Fault.DEGRADATION) and radome_also(t1, start in tx))
                    n += 1
            if n:
                out.setdefault(name, {})[readout] = {"scores_top2": top2 / n, "with_evidence": both / n, "windows": n}
    return out


def evidence_markdown(evidence: dict) -> str:
    """The evidence channel's table on the counterfactual session."""
    lines = ["#### The antenna evidence channel on the same counterfactual recordings", "",
             f"Healthy reference: the session's {evidence['reference_frames']} commissioning frames; an antenna is "
             f"flagged when its window-mean deficit exceeds {evidence['threshold_db']:.0f} dB. Truth: the antennas "
             "under the blockage layer (receivers and transmitters) or the foil (receivers). Precision and recall "
             "in %, false flags per window; no SCORE model enters.", "",
             "| fault set | truth RX / TX | windows | exact set | RX recall | RX precision | RX false / window | "
             "TX recall | TX precision | TX false / window |", "|" + "---|" * 10]
    for name in sorted(evidence["rows"], key=_set_order):
        row = evidence["rows"][name]
        t = row.get("truth") or {"rx": [], "tx": []}
        rx, tx = row.get("rx", {}), row.get("tx", {})
        lines.append(f"| {name} | {len(t['rx'])} / {len(t['tx'])} | {row['windows']} | "
                     f"{cell(row.get('exact'), 0, 100)} | "
                     f"{cell(rx.get('recall'), 0, 100)} | {cell(rx.get('precision'), 0, 100)} | "
                     f"{rx.get('false_flags_per_window', 0):.2f} | {cell(tx.get('recall'), 0, 100)} | "
                     f"{cell(tx.get('precision'), 0, 100)} | {tx.get('false_flags_per_window', 0):.2f} |")
    lines.append("")
    return "\n".join(lines)


def guidance_markdown(named: dict) -> str:
    """One line per blockage+degradation pair and readout (:func:`guidance_names_both`)."""
    if not named:
        return ""
    lines = ["Both faults named, blockage with receiver degradation (windows over folds and seeds): by the "
             "scores alone (top-2 = the pair) against the decision plus the evidence step (a degradation decision "
             "whose transmitters read low sends the inspection to the radome as well).", ""]
    for name, per in named.items():
        for readout, v in per.items():
            lines.append(f"- {name}, {readout} readout: scores alone {_pct(v['scores_top2'])} %, with the evidence "
                         f"step {_pct(v['with_evidence'])} % ({v['windows']} windows)")
    lines.append("")
    return "\n".join(lines)


def run_compound(frames: FrameSet, configs: list[CompoundConfig], seeds: list[int], out: Path, cache: Path,
                 targets: list[str] | None = None, progress: Callable[[str, str, int, bool], None] | None = None,
                 workers: int = 1, store_progress: Callable[[str, int, int], None] | None = None) -> dict:
    """Build the counterfactual session once, every (config, seed, target) record, then one summary
    (compound.json, compound.section.md) over all the folder's records. The configs must share their
    session (seed, severity, pairs, frames)."""
    sessions = {(c.profile, c.session_seed, c.severity, c.pairs, c.frames) for c in configs}
    if len(sessions) != 1:
        raise ValueError("run_compound: every config must describe the same counterfactual session")
    source = session_source(configs[0])
    session = build_session_frames(frames, configs[0], out, workers, store_progress, source=source)
    session_ident = data_identity(session)
    evidence = session_evidence(source, session, configs[0])

    def one(frames_, target, seed, config, out_, cache_):
        return run_fold(frames_, session, target, seed, config, out_, cache_, session_identity=session_ident)

    run_folds(one, frames, configs, seeds, out, cache, targets, progress)
    ident = data_identity(frames)
    records = [r for r in study_records(out, ident, "compound") if r.get("session_identity") == session_ident]
    summary = summarise(records)
    named = guidance_names_both(records, evidence)
    write_json(Path(out) / "compound.json", {"data_identity": ident, "session_identity": session_ident,
                                             "records": sorted(r["key"] for r in records), "summary": summary,
                                             "evidence": evidence, "guidance_names_both": named})
    with atomic_path(Path(out) / "compound.section.md", ".md.part") as tmp:
        tmp.write_text(section_markdown(summary) + evidence_markdown(evidence) + guidance_markdown(named))
    return summary


__all__ = ["CompoundConfig", "READOUTS", "build_session_frames", "entry_measures", "headline", "run_compound",
           "run_fold", "score_session", "section_markdown", "session_evidence", "session_source", "summarise",
           "evidence_markdown", "guidance_markdown", "guidance_names_both", "pair_rises", "commissioning_windows"]
