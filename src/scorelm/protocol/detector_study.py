"""Sensitivity of a SCORE variant to the front end's detector settings (beyond the paper).

The paper's Discussion: "The legacy geometry heuristics and fixed detector settings remain
possible sources of dataset dependence." The front end is fixed processing (3x3 local maxima,
12 dB above the map's fifth-percentile level, at most 16 peaks); every token, descriptor and
response trajectory follows from the peaks it selects. This study compares the capture-excluded
protocol run on token stores of the same campaign extracted with other detector settings
(``scorelm extract --frontend KEY=VALUE``), one run folder per setting, against the paper's
settings, over the same seeds. The same study reads the order of the per-device descriptors
(``device_order=fixed``: the cascade's device order instead of the paper's sorted profiles), which
asks whether knowing *which* device is weak separates foil over some receivers from a blocked
aperture.

Each entry is (name, run folder, token folder). The token folder gives the detector settings (the
stores record their front-end configuration) and the data identity that every record of the run
must carry, so a run cannot be paired with the wrong tokens. Rows come from the records through
:func:`report.primary_rows`; only seeds covering every fold count.
"""
from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..atomic import atomic_path, write_json
from ..dsp.frontend import FrontEndConfig, recorded_settings
from ..errors import DataError
from ..io.stores import load_frameset
from .report import format_cell, primary_rows
from .sweep import collect, data_identity

STUDY_TITLE = "Front-end settings: detector and device-descriptor order (beyond the paper)"


def detector_settings(frames) -> dict[str, object]:
    """The front-end settings of a FrameSet's stores that differ from the paper's fixed ones."""
    cfg = recorded_settings(frames.meta)
    if cfg is None:
        raise DataError("token stores", "the stores record no front-end configuration (`frontend` meta)")
    paper = asdict(FrontEndConfig())
    return {k: v for k, v in cfg.items() if k in paper and v != paper[k]}


def peak_statistics(frames) -> dict[str, float]:
    """Mean selected peaks per frame and the share of frames that fill every peak slot."""
    n = frames.mask.sum(axis=1)
    return {"mean_peaks": float(n.mean()), "full_share": float((n == frames.mask.shape[1]).mean())}


def study_row(name: str, run_dir: Path, token_dir: Path, method_label: str, seeds: list[int]) -> dict:
    """The primary row of ``method_label`` over ``seeds`` in ``run_dir``, with the tokens' detector settings."""
    frames = load_frameset(token_dir)
    ident = data_identity(frames)
    records = [r for r in collect(run_dir) if r.get("method_label") == method_label
               and r["job"]["experiment"] == "primary" and int(r["job"]["seed"]) in seeds]
    if not records:
        raise DataError(str(run_dir), f"no primary records of {method_label} at seeds {seeds}")
    wrong = sorted({r["data_identity"] for r in records} - {ident})
    if wrong:
        raise DataError(str(run_dir), f"records of data identity {wrong} do not belong to the tokens in {token_dir} "
                                      f"({ident})")
    rows = primary_rows(records)
    if len(rows) != 1:
        raise DataError(str(run_dir), f"expected one method row for {method_label}; got {[r['method'] for r in rows]}")
    row = rows[0]
    return {"name": name, "run": str(run_dir), "tokens": str(token_dir), "data_identity": ident,
            "settings": detector_settings(frames), **peak_statistics(frames),
            "seeds": row["seeds"], "incomplete_seeds": row["incomplete_seeds"], "profile": row["profile"],
            **{k: row[k] for k in ("recall_1", "recall_10", "recall_50", "recall_100", "ba_10", "f1_10",
                                    "class_recall_10") if k in row}}


def section_markdown(rows: list[dict], method_label: str) -> str:
    """The study's report section: one line per detector setting, the paper's settings first."""
    head = ("| detector | mean peaks | frames filling every peak slot % | seeds | 1 fr | 10 fr | 50 fr | 100 fr | BA 10 | "
            "per-class 10 fr (vib/mis/blk/deg) |\n|---|---|---|---|---|---|---|---|---|---|\n")
    lines = []
    for r in rows:
        setting = ", ".join(f"{k}={v}" for k, v in r["settings"].items()) or "paper (12 dB, 3x3, 16 peaks)"
        cls = "/".join(f"{v:.1f}" for v in r.get("class_recall_10", {}).values())
        lines.append(f"| {setting} | {r['mean_peaks']:.2f} | {100 * r['full_share']:.0f} | {r['seeds']} | "
                     + " | ".join(format_cell(r.get(k)) for k in ("recall_1", "recall_10", "recall_50", "recall_100",
                                                                  "ba_10"))
                     + f" | {cls} |")
    base = rows[0]["recall_10"][0] if rows else float("nan")
    deltas = [f"{', '.join(f'{k}={v}' for k, v in r['settings'].items())}: {r['recall_10'][0] - base:+.2f}"
              for r in rows[1:] if np.isfinite(base)]
    return (f"## {STUDY_TITLE}\n\n`{method_label}`, capture-mean recall (%) under the capture-excluded protocol, mean "
            "(population SD) over the seeds that cover every fold; each row is a full extraction of the same campaign "
            "with the front-end settings its first column names changed.\n\n" + head + "\n".join(lines) + "\n\n"
            + (f"10-frame recall against the paper's settings: {'; '.join(deltas)}.\n" if deltas else ""))


def run_detector_study(entries: list[tuple[str, Path, Path]], method_label: str, seeds: list[int], out: Path) -> dict:
    """Rows for every entry (the first is the reference), written to ``out``/detector.json and .section.md."""
    if not entries:
        raise ValueError("run_detector_study: give at least one (name, run, tokens) entry")
    rows = [study_row(n, Path(r), Path(t), method_label, seeds) for n, r, t in entries]
    summary = {"method": method_label, "seeds": list(seeds), "rows": rows}
    out = Path(out)
    write_json(out / "detector.json", summary)
    with atomic_path(out / "detector.section.md", ".md.part") as tmp:
        tmp.write_text(section_markdown(rows, method_label))
    return summary
