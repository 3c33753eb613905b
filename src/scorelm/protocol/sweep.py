"""Sweeps: jobs (method, fold, seed, budget, resample) run through any registered method.

Each job fits on source recordings only and writes one JSON record with its raw
per-window scores and predictions at every horizon, the config hash and the data
identity. Records are written atomically under ``<out>/jobs/``; a record's
existence with ``"done": true`` is its done marker, so an interrupted sweep resumes
where it stopped (DomainBed style). A record may also be stored gzip-compressed
(``<key>.json.gz``, see ``archive.py``): it counts as done and is read the same way, so a
sweep pointed at an archive only runs the jobs the archive lacks. Executors: ``local`` (sequential),
``process`` (a process pool) and ``ray`` (``ray.init(address=...)``).
"""
from __future__ import annotations

import hashlib
import json
import os
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from ..allocator import keep_freed_memory
from ..atomic import write_json
from ..errors import DataError
from ..frameset import FrameSet
from ..methods import registry
from ..methods.base import ENCODER_CACHE_ENV, FitData
from ..methods.fit_device import fit_device
from ..methods.resume import ResumeFile
from ..numerics import numerics, numerics_note
from ..provenance import code_version
from .budgets import load_or_draw, select
from .folds import Fold, get_fold, make_folds
from .recipes import recipe_changes
from .windows import CENTRE_WINDOW, HORIZONS, make_windows, remove_central_gap, window_labels

GAP_FRACTIONS: tuple[float, ...] = (0.0, 0.05, 0.10, 0.25)   # paper, "Central frame-gap removal"


@dataclass(frozen=True)
class Job:
    """One fit-and-evaluate unit."""

    method: str
    target: str
    seed: int
    profile: str = "quick"
    budget: int | None = None          # labelled source windows per class; None = all
    resample: int = 0                  # which stored label selection
    overrides: tuple[tuple[str, object], ...] = ()
    experiment: str = "primary"
    gaps: bool = False                 # also score the frame-gap windows
    keep_embeddings: bool = False      # store window embeddings (t-SNE), methods that expose them

    @property
    def method_label(self) -> str:
        if not self.overrides:
            return self.method
        return self.method + "[" + ",".join(f"{k}={v}" for k, v in self.overrides) + "]"

    @property
    def key(self) -> str:
        b = "all" if self.budget is None else str(self.budget)
        return f"{self.experiment}__{self.method_label}__{self.target}__s{self.seed}__b{b}r{self.resample}"

    def to_dict(self) -> dict:
        d = asdict(self)
        d["overrides"] = [list(kv) for kv in self.overrides]
        return d


def label_name(label: str) -> str:
    """The registered method name of a label: ``name[k=v,...]`` -> ``name`` (never raises)."""
    return label.partition("[")[0]


def parse_label(label: str) -> tuple[str, dict[str, str]]:
    """:attr:`Job.method_label`'s inverse: ``name[k=v,...]`` -> (name, {k: v}), values as written."""
    name, bracket, rest = label.partition("[")
    if not bracket:
        return label, {}
    if not rest.endswith("]"):
        raise ValueError(f"not a method label: {label!r} (expected name or name[key=value,...])")
    pairs = [kv.partition("=") for kv in rest[:-1].split(",")]
    if any(not eq or not k for k, eq, _ in pairs):
        raise ValueError(f"not a method label: {label!r} (expected name or name[key=value,...])")
    return name, {k: v for k, _, v in pairs}


def variant_label(method: str, variant: str | None = None) -> str:
    """The label a sweep's records give ``method`` run with the ``variant`` override (None or ``full``: the
    bare name), e.g. ``score[variant=physical_only]``."""
    return Job(method, "", 0, overrides=() if variant in (None, "full") else (("variant", variant),)).method_label


@dataclass
class SweepContext:
    """Where a sweep reads and writes."""

    token_dir: Path
    out_dir: Path
    horizons: tuple[int, ...] = HORIZONS
    iq_factory: Callable[[], object] | None = None   # picklable callable giving a FrameSource for raw IQ
    selection_seed: int = 0

    @property
    def jobs_dir(self) -> Path:
        return Path(self.out_dir) / "jobs"

    def record_path(self, job: Job) -> Path:
        """``jobs/<stem>.json`` of ``job`` (:func:`record_stem`: the job key, or ``<key>__<profile>`` when
        the key's plain file holds another profile's record)."""
        return self.jobs_dir / f"{record_stem(self.jobs_dir, job.key, job.profile)}.json"

    def resume_path(self, job: Job) -> Path:
        """Where the job's fit keeps its per-epoch training state until it finishes (``methods/resume.py``);
        named like its record, so two profiles of one job never share a training state."""
        return Path(self.out_dir) / "resume" / f"{record_stem(self.jobs_dir, job.key, job.profile)}.pt"


# --------------------------------------------------------------------------- record names
def record_stem(jobs_dir: Path, key: str, profile: str) -> str:
    """File stem of the record of job ``key`` at ``profile`` in ``jobs_dir``.

    Job keys leave the profile out, and the archived records keep those names. So a key's plain
    file (``<key>.json`` or ``.json.gz``) belongs to the first profile that ran it, and a job of
    another profile is named ``<key>__<profile>``: one run folder or archive can hold a method's
    quick and paper recipes side by side (the report gives each its own row). The profiled file,
    once it exists, is the job's; an unreadable plain file counts as free (the job runs again
    over it, as before).
    """
    plain = _safe(key)
    profiled = f"{plain}__{_safe(profile)}"
    if record_file(Path(jobs_dir) / f"{profiled}.json") is not None:
        return profiled
    return slot_stem(key, profile, held_profile(Path(jobs_dir) / f"{plain}.json"))


def slot_stem(key: str, profile: str, plain_holds: str | None) -> str:
    """The stem a new record of ``key`` at ``profile`` takes when the key's plain file holds a record of
    profile ``plain_holds`` (None: no readable record)."""
    plain = _safe(key)
    return plain if plain_holds in (None, profile) else f"{plain}__{_safe(profile)}"


_HELD_PROFILE: dict[tuple[str, int, int], str | None] = {}


def held_profile(path: Path) -> str | None:
    """The profile of the record at ``path`` (plain or archived), None when there is none or it is
    unreadable; remembered per file version, as a sweep or plan asks once per job."""
    found = record_file(path)
    if found is None:
        return None
    st = found.stat()
    memo = (str(found.resolve()), st.st_mtime_ns, st.st_size)
    if memo not in _HELD_PROFILE:
        try:
            _HELD_PROFILE[memo] = read_record(found).get("job", {}).get("profile")
        except ValueError:
            _HELD_PROFILE[memo] = None
    return _HELD_PROFILE[memo]


# --------------------------------------------------------------------------- data per process
_FRAMES_CACHE: dict[str, FrameSet] = {}


def load_frames(ctx: SweepContext) -> FrameSet:
    """The token stores of ``ctx``, loaded once per process; with ``ctx``'s raw-IQ reader attached when it
    names one (a folder loaded earlier without a reader is loaded again with it)."""
    key = str(Path(ctx.token_dir).resolve())
    cached = _FRAMES_CACHE.get(key)
    if cached is None or (ctx.iq_factory is not None and cached.iq_reader is None):
        from ..io.stores import load_frameset

        iq = ctx.iq_factory() if ctx.iq_factory is not None else None
        _FRAMES_CACHE[key] = load_frameset(ctx.token_dir, iq_source=iq)
    return _FRAMES_CACHE[key]


_IDENTITY_CACHE: dict[str, tuple[FrameSet, str]] = {}


def frames_identity(ctx: SweepContext) -> str:
    """:func:`data_identity` of :func:`load_frames` ``(ctx)``, computed once per loaded token folder."""
    frames = load_frames(ctx)
    key = str(Path(ctx.token_dir).resolve())
    cached = _IDENTITY_CACHE.get(key)
    if cached is None or cached[0] is not frames:
        cached = _IDENTITY_CACHE[key] = (frames, data_identity(frames))
    return cached[1]


def data_identity(frames: FrameSet) -> str:
    """Hash of what the frames are: recordings, frame indices, labels and a token checksum.

    The checksum (a sum of every token value) cannot see coordinates moved within a token, so the
    front-end settings that only reorder coordinates (``dsp.frontend.REORDERING_SETTINGS``) enter the
    hash by value when the stores record one other than the paper's. Stores of the paper's settings
    keep the identity they always had.
    """
    h = hashlib.sha256()
    for rec in frames.recordings():
        p = frames.of_recording(rec)
        h.update(rec.encode())
        h.update(np.ascontiguousarray(frames.index[p]).tobytes())
        h.update(np.ascontiguousarray(frames.labels[p]).tobytes())
        h.update(np.ascontiguousarray(frames.quality[p]).tobytes())
        h.update(np.float64(np.sum(frames.tokens[p], dtype=np.float64)).tobytes())
    reordering = reordering_settings(frames.meta)
    if reordering:
        h.update(json.dumps(reordering, sort_keys=True).encode())
    return h.hexdigest()[:16]


def reordering_settings(meta: dict) -> dict:
    """The stores' front-end settings among ``REORDERING_SETTINGS`` that differ from the paper's ({} if none)."""
    from ..dsp.frontend import REORDERING_SETTINGS, paper_settings, recorded_settings

    recorded, paper = recorded_settings(meta) or {}, paper_settings()
    return {k: recorded[k] for k in REORDERING_SETTINGS if k in recorded and recorded[k] != paper[k]}


def guarded(frames: FrameSet, allowed: Iterable[str]) -> FrameSet:
    """A FrameSet whose raw-IQ reader refuses any recording outside ``allowed``."""
    allowed = set(allowed)
    inner = frames.iq_reader
    if inner is None:
        return frames

    def reader(rec: str, index: int):
        if rec not in allowed:
            raise PermissionError(f"fit tried to read recording {rec!r}, which is not a source recording of this fold")
        return inner(rec, index)

    out = frames.subset(np.arange(len(frames)))
    out.iq_reader = reader
    return out


def source_fit_data(frames: FrameSet, fold: Fold, budget: int | None = None, resample: int = 0,
                    selections: dict | None = None) -> tuple[FitData, list[np.ndarray], np.ndarray] | None:
    """FitData for one fold from source recordings only.

    Returns (fit_data, all source ten-frame windows, their labels), or None when a budget
    cannot be met by the fold's source windows.
    """
    src_pos = np.flatnonzero(np.isin(frames.recording, fold.source))
    src = guarded(frames.subset(src_pos), fold.source)
    windows = make_windows(src, CENTRE_WINDOW)
    labels = window_labels(src, windows)
    if budget is None:
        chosen = np.arange(len(windows))
    else:
        if selections is None:
            raise ValueError("a label budget needs stored selections")
        chosen = select(selections, fold.target, resample, budget, labels)
        if chosen is None:
            return None
    data = FitData(src, [windows[i] for i in chosen], labels[chosen])
    return data, windows, labels


def selections_for(ctx: SweepContext, frames: FrameSet) -> dict:
    by_fold = {}
    for fold in make_folds(frames.recordings()):
        src = frames.subset(np.flatnonzero(np.isin(frames.recording, fold.source)))
        by_fold[fold.target] = window_labels(src, make_windows(src, CENTRE_WINDOW))
    return load_or_draw(Path(ctx.out_dir) / "label_selections.json", by_fold, seed=ctx.selection_seed)


# --------------------------------------------------------------------------- one job
def _score_windows(method, frames: FrameSet, windows: list[np.ndarray]) -> dict:
    if not windows:
        return {"scores": [], "pred": [], "true": [], "recording": [], "start_index": []}
    s = np.asarray(method.scores(frames, windows), dtype=np.float64)
    if s.shape != (len(windows), len(method.classes)):
        raise ValueError(f"{method.name}.scores returned shape {s.shape}; expected {(len(windows), len(method.classes))}")
    if not np.all(np.isfinite(s)):
        raise FloatingPointError(f"{method.name}.scores returned non-finite values")
    pred = np.asarray(method.classes)[np.argmax(s, axis=1)]
    return {"scores": s.round(7).tolist(), "pred": pred.tolist(),
            "true": window_labels(frames, windows).tolist(),
            "recording": [str(frames.recording[w[0]]) for w in windows],
            "start_index": [int(frames.index[w[0]]) for w in windows]}


def horizon_decisions(h: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(true, pred, recording, start_index) of one stored horizon ``record["horizons"][H]`` (as written by
    :func:`_score_windows`), one entry per window; start_index is empty in records that predate it."""
    return (np.asarray(h["true"]), np.asarray(h["pred"]), np.asarray(h["recording"], dtype=object),
            np.asarray(h.get("start_index", [])))


EpochProgress = Callable[[Job, int, int], None]   # (job, epochs done, epochs) after each training epoch


def run_job(job: Job, ctx: SweepContext, force: bool = False, epoch_progress: EpochProgress | None = None) -> dict:
    """Fit one method on one fold's source data and score its target windows; write the record.

    ``epoch_progress`` is called after each training epoch of the fit (methods that train in epochs)."""
    path = ctx.record_path(job)
    frames = load_frames(ctx)
    ident = frames_identity(ctx)
    if not force:
        done = done_record(job, ctx, ident)
        if done is not None:
            return done
    set_job_threads()
    fold = get_fold(job.target, frames.recordings())
    selections = selections_for(ctx, frames) if job.budget is not None else None
    built = source_fit_data(frames, fold, job.budget, job.resample, selections)
    method = registry.create(job.method, profile=job.profile, **dict(job.overrides))
    if epoch_progress is not None:
        method.epoch_progress = lambda done, total: epoch_progress(job, done, total)
    with encoder_cache(Path(ctx.out_dir) / "encoder_cache"):
        return _run_fitted(job, ctx, path, frames, fold, built, ident, method)


def done_record(job: Job, ctx: SweepContext, identity: str | None = None) -> dict | None:
    """The done record of ``job`` in the run folder, or None when it still has to run.

    Job keys leave the data out, so a record of token stores since re-extracted from another
    campaign would otherwise answer the request with it: a done record of another data identity
    than ``identity`` (when given) raises DataError (a ValueError) naming its file. Another
    profile's record has a file of its own (:func:`record_stem`); one found at the job's own
    name (a file copied in by hand) is refused the same way.
    """
    found = record_file(ctx.record_path(job))
    if found is None:
        return None
    try:
        record = read_record(found)
    except ValueError:                  # unreadable: not done (as ``is_done``), so the job runs again
        return None
    if not record.get("done"):
        return None
    had = record.get("job", {}).get("profile")
    if had != job.profile:
        raise DataError(found, f"this done record of {job.key} ran at profile {had!r}, but the sweep asks for "
                               f"{job.profile!r}; use another run folder (--out), or delete the record to rerun it")
    if identity is not None and record.get("data_identity") != identity:
        raise DataError(found, f"this done record of {job.key} ran on other token stores (data identity "
                               f"{record.get('data_identity')}, these are {identity}; "
                               f"{numerics_note(record.get('numerics'))}); use another run folder (--out), or delete "
                               "the record to rerun it")
    return record


def set_job_threads() -> None:
    """Torch threads of one job: SCORELM_THREADS (default 1, so parallel jobs do not oversubscribe).

    Also keeps freed memory in the job's process (``allocator``), for workers that start fresh.
    """
    keep_freed_memory()
    try:
        import torch

        torch.set_num_threads(max(1, int(os.environ.get("SCORELM_THREADS", "1"))))
    except ImportError:
        pass


@contextmanager
def encoder_cache(folder: Path):
    """Point label-free pretraining caches (SCORE's SCORELM_ENCODER_CACHE) at this run's folder."""
    key = ENCODER_CACHE_ENV
    old = os.environ.get(key)
    os.environ[key] = str(folder)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = old


#: The clocks a record's ``fit_seconds``/``score_seconds`` (wall) and ``fit_cpu_seconds`` (this process's
#: CPU) are read from, seconds; module attributes so a test can stand in clocks of its own.
wall_clock: Callable[[], float] = time.perf_counter
cpu_clock: Callable[[], float] = time.process_time


def _run_fitted(job: Job, ctx: SweepContext, path: Path, frames: FrameSet, fold: Fold, built, ident: str,
                method) -> dict:
    record: dict = {"job": job.to_dict(), "key": job.key, "method_label": job.method_label,
                    "data_identity": ident, "classes": list(method.classes), "numerics": numerics(),
                    "code": code_version()}
    # SCORELM_DEVICE is checked before any fit; a fitted record names the fit's own device (below)
    device = str(fit_device()) if method.trains_on_fit_device else None
    if built is None:
        if device is not None:
            record["fit_device"] = device
        record.update(done=True, skipped=f"fold {fold.target} has fewer than {job.budget} source windows in a class")
        write_json(path, record)
        return record
    data, src_windows, src_labels = built
    method.resume = ResumeFile(ctx.resume_path(job), {"job": job.to_dict(), "config": method.config_dict(),
                                                      "data_identity": ident})
    t0, c0 = wall_clock(), cpu_clock()
    method.fit(data, job.seed)
    record["fit_seconds"] = wall_clock() - t0
    # CPU time of this process during the fit (all its threads, this sitting): unlike the wall time,
    # it leaves out time the job was paused or waiting for a core, so fits on a shared machine compare
    record["fit_cpu_seconds"] = cpu_clock() - c0
    if method.trains_on_fit_device:                 # the device that trained the weights (a cached encoder's own; None: not stored)
        record["fit_device"] = method.fitted_on
    if method.resumed.epochs:                          # fit_seconds then covers only this sitting
        record["fit_resumed_from_epoch"] = int(method.resumed.epochs)
        earlier = method.resumed.seconds                # the earlier sittings' training, to their last saved epoch
        if earlier is not None:
            record["fit_seconds_earlier"] = float(earlier)
            record["fit_seconds_total"] = record["fit_seconds"] + float(earlier)
        cpu_earlier = method.resumed.cpu_seconds        # likewise in CPU seconds (None: not kept then)
        if cpu_earlier is not None:
            record["fit_cpu_seconds_earlier"] = float(cpu_earlier)
            record["fit_cpu_seconds_total"] = record["fit_cpu_seconds"] + float(cpu_earlier)
        if method.resumed.devices:                      # where the earlier sittings trained (fit_device: this one)
            record["fit_devices_earlier"] = list(method.resumed.devices)
    record["config"] = method.config_dict()
    record["config_hash"] = hashlib.sha256(json.dumps([job.to_dict(), record["config"], ident],
                                                      sort_keys=True, default=str).encode()).hexdigest()[:16]
    record["n_train_windows"] = len(data.windows)
    try:
        record["n_params"] = int(method.n_inference_params())
    except NotImplementedError:
        record["n_params"] = None
    tgt = frames.subset(frames.of_recording(fold.target))
    t0 = wall_clock()
    record["horizons"] = {str(h): _score_windows(method, tgt, make_windows(tgt, h)) for h in ctx.horizons}
    record["score_seconds"] = wall_clock() - t0
    if method.scores_source_windows:
        fault_src = [w for w, y in zip(src_windows, src_labels) if y != 0]
        record["source_windows"] = _score_windows(method, data.frames, fault_src)
    if job.gaps:
        all_t = np.arange(len(tgt))
        record["gaps"] = {f"{g:.2f}": _score_windows(method, tgt, make_windows(tgt, CENTRE_WINDOW,
                                                                                 remove_central_gap(tgt, all_t, g)))
                          for g in GAP_FRACTIONS}
    if job.keep_embeddings and hasattr(method, "window_embeddings"):
        tw = make_windows(tgt, CENTRE_WINDOW)
        record["embeddings"] = {
            "source": method.window_embeddings(data.frames, src_windows),
            "source_labels": src_labels.tolist(),
            "target": method.window_embeddings(tgt, tw),
            "target_labels": window_labels(tgt, tw).tolist(),
        }
    record["done"] = True
    write_json(path, record)
    return record


ARCHIVED_SUFFIX = ".gz"      # <key>.json.gz: the same record, gzip-compressed (archive.py)


def record_fit_seconds(record: dict) -> float | None:
    """A record's fit time over all its sittings (s): ``fit_seconds_total`` for a resumed fit (its
    ``fit_seconds`` counts only the last sitting), else ``fit_seconds``; None for a record without a fit
    (a skipped label budget)."""
    fit = record.get("fit_seconds_total", record.get("fit_seconds"))
    return None if fit is None else float(fit)


def record_fit_cpu_seconds(record: dict) -> float | None:
    """A record's fit CPU time over all its sittings (s; the process's threads, pauses left out):
    ``fit_cpu_seconds_total`` for a resumed fit, ``fit_cpu_seconds`` for one that ran in one sitting; None
    when not all of it is known (a record from before CPU time was kept, or a fit resumed from a state
    that did not keep it)."""
    if "fit_cpu_seconds_total" in record:
        return float(record["fit_cpu_seconds_total"])
    if "fit_resumed_from_epoch" in record or "fit_cpu_seconds" not in record:
        return None
    return float(record["fit_cpu_seconds"])


def record_file(path: Path) -> Path | None:
    """The file holding the record at ``path`` (``<key>.json``, else ``<key>.json.gz``), or None."""
    path = Path(path)
    for p in (path, path.with_name(path.name + ARCHIVED_SUFFIX)):
        if p.is_file():
            return p
    return None


def read_record(path: Path) -> dict:
    """A job record from ``<key>.json`` or ``<key>.json.gz``; DataError (a ValueError) naming the file if
    it is not one."""
    import gzip
    import zlib

    path = Path(path)
    try:
        raw = gzip.decompress(path.read_bytes()) if path.name.endswith(ARCHIVED_SUFFIX) else path.read_bytes()
        rec = json.loads(raw)
    except (OSError, EOFError, zlib.error, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(path, f"not a readable job record ({type(exc).__name__}: {exc})") from exc
    if not isinstance(rec, dict) or "job" not in rec:
        raise DataError(path, "not a job record (expected a JSON object with a 'job' key)")
    return rec


def is_done(path: Path) -> bool:
    """True when a done record exists at ``path`` (plain or archived); an unreadable one is not done."""
    p = record_file(path)
    if p is None:
        return False
    try:
        return bool(read_record(p).get("done"))
    except ValueError:
        return False


# --------------------------------------------------------------------------- executors
def _run_one(args):
    job, ctx, force = args
    return run_job(job, ctx, force=force)


def changed_recipes(records: dict[Job, dict | None]) -> dict[Job, list[str]]:
    """The done records among ``records`` that ran another recipe than their jobs would run now (the
    profile's recipe changed since): job -> ``recipe_changes`` lines. Jobs without a record are left out."""
    now: dict[tuple, dict | None] = {}
    out: dict[Job, list[str]] = {}
    for job, rec in records.items():
        if rec is None:
            continue
        key = (job.method, job.profile, tuple(map(tuple, job.overrides)))
        if key not in now:
            try:
                now[key] = registry.create(job.method, profile=job.profile, **dict(job.overrides)).config_dict()
            except (KeyError, TypeError, ValueError):
                now[key] = None
        changes = recipe_changes(rec.get("config"), now[key]) if now[key] is not None else []
        if changes:
            out[job] = changes
    return out


def reused_recipe_notes(changed: dict[Job, list[str]], refit: bool = False) -> list[str]:
    """One line per method label and profile among ``changed`` (:func:`changed_recipes`): how many done
    records ran another recipe than their jobs would run now, and what changed. ``refit``: the lines say
    those records are fitted again."""
    groups: dict[tuple[str, str], list] = {}
    for job, changes in changed.items():
        g = groups.setdefault((job.method_label, job.profile), [set(), 0])
        g[0].update(changes)
        g[1] += 1
    what = ("refitted with the current recipe (--refit-changed)" if refit else
            "reused; rerun them with --refit-changed, or use another --out")
    return [f"{label} ({profile}): {n} done record{'s' if n != 1 else ''} ran another recipe than the current "
            f"one ({'; '.join(sorted(ch))}); {what}"
            for (label, profile), (ch, n) in groups.items()]


def run_sweep(jobs: list[Job], ctx: SweepContext, executor: str = "local", workers: int = 1,
              address: str | None = None, progress: Callable[[Job, dict], None] | None = None,
              epoch_progress: EpochProgress | None = None, notice: Callable[[str], None] | None = None,
              refit_changed: bool = False) -> list[dict]:
    """Run every job not yet done; returns all records (old and new), in job order.

    ``progress(job, record)`` after each job; ``epoch_progress(job, epochs done, epochs)`` after each
    training epoch, with the local (in-process) executor only; ``notice(line)`` for each
    :func:`reused_recipe_notes` line, before any job runs. A done record is reused whatever recipe it
    ran (its record keeps that recipe, and the report prints it), unless ``refit_changed``: then the jobs
    whose done record ran another recipe than the current one are fitted again and their records replaced
    (each atomically, when its new record is complete)."""
    ident = frames_identity(ctx) if jobs else None
    # raises on a record of other token stores
    records: dict[Job, dict | None] = {j: done_record(j, ctx, ident) for j in jobs}
    changed = changed_recipes(records) if notice is not None or refit_changed else {}
    if notice is not None:
        for line in reused_recipe_notes(changed, refit=refit_changed):
            notice(line)
    refit = set(changed) if refit_changed else set()
    todo = [j for j, r in records.items() if r is None or j in refit]
    raw = sorted({j.method for j in todo if registry.get(j.method).reads_raw_iq})
    if raw and ctx.iq_factory is None:
        raise DataError(ctx.token_dir, f"{', '.join(raw)} read{'s' if len(raw) == 1 else ''} raw IQ frames, and "
                                       "this sweep has token stores only: give the input they were extracted from "
                                       "(evaluate --campaign: a campaign folder, an IQ store, a Rad-R cache or a TI "
                                       "capture folder)")
    Path(ctx.jobs_dir).mkdir(parents=True, exist_ok=True)
    if executor == "local" or (executor == "process" and workers <= 1):
        for j in todo:
            records[j] = rec = run_job(j, ctx, force=j in refit, epoch_progress=epoch_progress)
            if progress:
                progress(j, rec)
    elif executor == "process":
        import concurrent.futures as cf
        import multiprocessing as mp

        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
            futs = {pool.submit(_run_one, (j, ctx, j in refit)): j for j in todo}
            for fut in cf.as_completed(futs):
                records[futs[fut]] = rec = fut.result()
                if progress:
                    progress(futs[fut], rec)
    elif executor == "ray":
        try:
            import ray
        except ImportError as exc:
            raise RuntimeError("the ray executor needs `pip install 'ray[default]'`") from exc
        if not ray.is_initialized():
            if address:
                ray.init(address=address)
            else:
                ray.init(num_cpus=max(1, workers), include_dashboard=False)
        remote = ray.remote(_run_one)
        refs = {remote.remote((j, ctx, j in refit)): j for j in todo}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for r in done:
                records[refs[r]] = rec = ray.get(r)
                if progress:
                    progress(refs[r], rec)
    else:
        raise ValueError(f"unknown executor {executor!r}; choose local, process or ray")
    out = [records[j] for j in jobs]          # each record read or returned once, in job order
    write_results_jsonl(ctx, out)
    return out


def write_results_jsonl(ctx: SweepContext, records: list[dict]) -> Path:
    """All records of the sweep, one JSON line each (atomically replaced)."""
    from ..atomic import atomic_path

    target = Path(ctx.out_dir) / "results.jsonl"
    with atomic_path(target, ".jsonl.part") as tmp:
        with open(tmp, "w") as fh:
            for r in records:
                fh.write(json.dumps(r, sort_keys=True) + "\n")
    return target


def collect(out_dir: Path) -> list[dict]:
    """Every done record under ``<out_dir>/jobs``, plain or archived (a plain ``<key>.json`` wins over
    ``<key>.json.gz``). Records are written atomically, so an unreadable file is damage: DataError naming it."""
    return [r for _, r in collect_named(out_dir)]


def collect_named(out_dir: Path) -> list[tuple[str, dict]]:
    """:func:`collect`'s records with their file stems (``<stem>.json``: the job key, or
    ``<key>__<profile>``, :func:`record_stem`), in stem order."""
    jobs = Path(out_dir) / "jobs"
    files = {p.name[: -len(".json" + ARCHIVED_SUFFIX)]: p for p in jobs.glob("*.json" + ARCHIVED_SUFFIX)}
    files.update({p.name[: -len(".json")]: p for p in jobs.glob("*.json")})
    out = []
    for stem in sorted(files):
        r = read_record(files[stem])
        if r.get("done"):
            out.append((stem, r))
    return out


def primary_jobs(methods: list[str], targets: list[str], seeds: list[int], profile: str,
                 gaps_for: tuple[str, ...] = ("score",)) -> list[Job]:
    return [Job(m, t, s, profile, gaps=m in gaps_for, keep_embeddings=(m == "score" and t == "blockage1" and s == 0))
            for m in methods for t in targets for s in seeds]


def _safe(key: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "._-=[]," else "_" for ch in key)
