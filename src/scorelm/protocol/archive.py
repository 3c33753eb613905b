"""Compressed archives of sweep records, small enough to keep under version control.

The paper's reproducibility archive keeps "split indices, source-window selections,
normalization identities, code versions, raw predictions"; a sweep record holds all of that
for one job (its raw per-window scores and predictions, the config hash, the data identity).
An archive is a folder laid out like a run, ``<archive>/jobs/<key>.json.gz``: the same JSON,
gzip-compressed with a zero timestamp, so archiving the same record twice gives the same
bytes. Everything that reads a run reads an archive (``sweep.collect``, ``scorelm report
--run ARCHIVE``), and a sweep pointed at an archive (``scorelm evaluate --out ARCHIVE``) runs
only the jobs it lacks, so results computed on different days accumulate in one place.

The label-budget selections (``label_selections.json``) are archived too, so a later label job
reuses exactly the stored resamples. With ``encoders=True`` (``scorelm archive --encoders``) the
run's label-free pretrained fold encoders (``encoder_cache/<key>.safetensors``, keyed by source
tokens, seed and configuration) are copied as well: label-budget, severity and session studies over
the archive then load them instead of pretraining again, and the archive keeps the weights behind
its records, not only their predictions.
"""
from __future__ import annotations

import gzip
import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from ..atomic import atomic_path
from ..numerics import describe
from .sweep import ARCHIVED_SUFFIX, _safe, collect, collect_named, slot_stem

GZIP_LEVEL = 9
SIDE_FILES = ("label_selections.json",)     # run-level files a later sweep must reuse (budgets.load_or_draw)


@dataclass
class ArchiveSummary:
    """What ``archive_run`` did: record keys added, already present with identical content, replaced."""

    added: list[str] = field(default_factory=list)
    unchanged: list[str] = field(default_factory=list)
    replaced: list[str] = field(default_factory=list)
    encoders: dict[str, list[str]] = field(default_factory=lambda: {"added": [], "unchanged": [], "replaced": []})


def record_bytes(record: dict) -> bytes:
    """Deterministic gzip bytes of one record (sorted keys, compact separators, mtime 0)."""
    text = json.dumps(record, sort_keys=True, separators=(",", ":"))
    return gzip.compress(text.encode(), compresslevel=GZIP_LEVEL, mtime=0)


ENCODER_DIR = "encoder_cache"


def _encoder_plan(run_dir: Path, archive_dir: Path) -> list[tuple[Path, Path, str]]:
    """(source, destination, "added" | "unchanged" | "replaced") for every cached encoder of the run.

    Each source must read as a safetensors file (ValueError naming it otherwise), so a torn
    cache entry never reaches the archive.
    """
    from safetensors import safe_open

    plan = []
    for src in sorted((run_dir / ENCODER_DIR).glob("*.safetensors")):
        try:
            with safe_open(str(src), framework="numpy") as fh:
                list(fh.keys())
        except Exception as exc:      # safetensors raises its own error types for a damaged header
            raise ValueError(f"{src}: not a readable safetensors encoder ({type(exc).__name__}: {exc})") from exc
        dst = archive_dir / ENCODER_DIR / src.name
        how = "added" if not dst.is_file() else ("unchanged" if dst.read_bytes() == src.read_bytes() else "replaced")
        plan.append((src, dst, how))
    return plan


def _one_campaign(archive_dir: Path, records: list[dict]) -> None:
    """Refuse ``records`` of more than one data identity, naming the numerics each was made with."""
    made = {}
    for r in records:
        made.setdefault(r.get("data_identity"), r.get("numerics"))
    if len(made) > 1:
        what = "; ".join(f"{i}: {describe(n)}" for i, n in sorted(made.items(), key=lambda kv: str(kv[0])))
        raise ValueError(f"{archive_dir}: records from {len(made)} different token stores (data identities {what}); "
                         "an archive holds one campaign. The same campaign regenerated on a CPU of another SIMD "
                         "level or BLAS kernel family differs in rounding and gets another identity "
                         "(see scorelm.numerics); archive such runs in a folder of their own")


def archive_run(run_dir: Path, archive_dir: Path, replace: bool = False, encoders: bool = False) -> ArchiveSummary:
    """Copy every done record of ``run_dir`` into ``archive_dir/jobs`` as ``<key>.json.gz`` (or
    ``<key>__<profile>.json.gz`` where the archive holds that key at another profile).

    A record whose key and profile the archive already holds with different content is a conflict (a rerun
    under changed code or data): without ``replace`` nothing at all is written and ValueError
    lists the conflicting keys. Records of other token stores than the archive's (another
    ``data_identity``) are refused the same way. Each file is written atomically. When
    ``run_dir`` is the archive itself, its plain records are compressed in place
    (:func:`compact_archive`).
    """
    run_dir, archive_dir = Path(run_dir), Path(archive_dir)
    if run_dir.resolve() == archive_dir.resolve():
        return compact_archive(archive_dir, replace=replace)
    if not (run_dir / "jobs").is_dir():
        raise FileNotFoundError(f"{run_dir}: no jobs/ folder; expected a run written by `scorelm evaluate`")
    jobs = archive_dir / "jobs"
    plan: list[tuple[str, bytes, str]] = []
    summary = ArchiveSummary()
    records = collect(run_dir)
    named = collect_named(archive_dir) if jobs.is_dir() else []
    _one_campaign(archive_dir, records + [r for _, r in named])
    # one file per (job key, profile): the archive's own name for a job it holds, else the name a
    # sweep would give it there (the plain key, or <key>__<profile> when the plain file holds
    # another profile's record, sweep.record_stem)
    held = {(r["key"], r["job"]["profile"]): (stem, r) for stem, r in named}
    plain_holds = {stem: r["job"]["profile"] for stem, r in named if stem == _safe(r["key"])}
    for rec in records:
        profile = rec["job"]["profile"]
        if (rec["key"], profile) in held:
            stem, old = held[(rec["key"], profile)]
            if old == rec:
                summary.unchanged.append(stem)
            else:
                plan.append((stem, record_bytes(rec), "replaced"))
            continue
        stem = slot_stem(rec["key"], profile, plain_holds.get(_safe(rec["key"])))
        plain_holds.setdefault(_safe(rec["key"]), profile)
        held[(rec["key"], profile)] = (stem, rec)
        plan.append((stem, record_bytes(rec), "added"))
    conflicts = [k for k, _, how in plan if how == "replaced"]
    if conflicts and not replace:
        raise ValueError(f"{archive_dir}: {len(conflicts)} archived records differ from the run's "
                         f"(first: {conflicts[0]}); pass replace=True (--replace) to overwrite them")
    sides = [(run_dir / n, archive_dir / n) for n in SIDE_FILES if (run_dir / n).is_file()]
    for src, dst in sides:                     # checked before anything is written
        if dst.is_file() and json.loads(dst.read_text()) != json.loads(src.read_text()):
            raise ValueError(f"{dst} differs from {src}: the run drew other label selections than the archive")
    enc_plan = _encoder_plan(run_dir, archive_dir) if encoders else []
    enc_conflicts = [src.name for src, _, how in enc_plan if how == "replaced"]
    if enc_conflicts and not replace:
        raise ValueError(f"{archive_dir / ENCODER_DIR}: {len(enc_conflicts)} archived encoders differ from the run's "
                         f"(first: {enc_conflicts[0]}); pass replace=True (--replace) to overwrite them")
    for key, data, how in plan:
        with atomic_path(jobs / f"{key}.json{ARCHIVED_SUFFIX}", ".gz.part") as tmp:
            tmp.write_bytes(data)
        getattr(summary, how).append(key)
    for src, dst in sides:
        with atomic_path(dst, ".part") as tmp:
            shutil.copyfile(src, tmp)
    for src, dst, how in enc_plan:
        if how != "unchanged":
            dst.parent.mkdir(parents=True, exist_ok=True)
            with atomic_path(dst, ".part") as tmp:
                shutil.copyfile(src, tmp)
        summary.encoders[how].append(src.name)
    return summary


def compact_archive(archive_dir: Path, replace: bool = False) -> ArchiveSummary:
    """Compress the plain done records (``<key>.json``) that ``evaluate --out ARCHIVE`` left in an archive.

    Each becomes ``<key>.json.gz`` (written atomically, read back and compared) and only then is
    the plain file removed, so an interruption leaves every record readable. A key held in both
    forms with different content is a conflict: nothing is written unless ``replace``, in which
    case the plain record (the one readers already prefer) wins. Records that are not done stay
    as they are; the one-campaign rule of :func:`archive_run` holds here too.
    """
    from .sweep import read_record

    archive_dir = Path(archive_dir)
    jobs = archive_dir / "jobs"
    if not jobs.is_dir():
        raise FileNotFoundError(f"{archive_dir}: no jobs/ folder; expected an archive or a run")
    summary = ArchiveSummary()
    records = collect(archive_dir)              # reads both forms; raises on a damaged file
    _one_campaign(archive_dir, records)
    plan: list[tuple[Path, Path, dict, str]] = []
    for plain in sorted(jobs.glob("*.json")):
        rec = read_record(plain)
        if not rec.get("done"):
            continue
        packed = plain.with_name(plain.name + ARCHIVED_SUFFIX)
        how = "added"
        if packed.is_file():
            how = "unchanged" if read_record(packed) == rec else "replaced"
        plan.append((plain, packed, rec, how))
    conflicts = [p.name for p, _, _, how in plan if how == "replaced"]
    if conflicts and not replace:
        raise ValueError(f"{archive_dir}: {len(conflicts)} plain records differ from their compressed copies "
                         f"(first: {conflicts[0]}); pass replace=True (--replace) to keep the plain ones")
    for plain, packed, rec, how in plan:
        if how != "unchanged":
            with atomic_path(packed, ".gz.part") as tmp:
                tmp.write_bytes(record_bytes(rec))
            if read_record(packed) != rec:
                raise ValueError(f"{packed}: compressed copy does not read back as {plain}")
        plain.unlink()
        getattr(summary, how).append(plain.name[: -len(".json")])
    return summary
