"""What a sweep would do, before it does it (``scorelm evaluate --plan``).

A sweep over methods x folds x seeds (x label budgets) runs for hours on a CPU. Its plan says, per
(experiment, method, profile): how many jobs it holds, how many are done in the run folder, how many
of those ran another recipe than the current one (refitted under ``--refit-changed``, else reused),
how many of the jobs left have a saved training state to resume from, and an estimate of the time
left. The plan reads the run folder's records only: it fits nothing and writes nothing.

The estimate is the median job time (``fit_seconds_total`` or ``fit_seconds``, plus ``score_seconds``)
of the same group's done records in this run folder, times the jobs left. A group without a timed
record there takes the median of the same group's records in a ``reference`` run or archive when one
is given (say ``results/paper_regen`` for a new run folder), else has none. The records' times are
wall times of the machine and sitting that ran them, so the estimate holds for the same machine
under the same load; a job that resumes a saved fit takes less than its group's median. Beside it,
the median CPU time of the records that kept all of theirs (``record_fit_cpu_seconds`` plus the
scoring): what a job takes on a core of its own, whatever else shared the machine when it ran.

Label-budget jobs of a method whose (fold, seed) jobs share one label-free fit kept in a cache (SCORE's
pretrained encoder, ``Method.shared_fit_cached``) take their group's median only where that fit is
cached; the records of such jobs mostly time the readout alone. The plan therefore counts the (fold,
seed) pairs left whose fit the cache lacks (``shared_fits``) and adds, for each, the median job time of
the method's primary records of the same label and profile (its full fit) to the estimate.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from ..errors import DataError
from ..methods import registry
from ..methods.base import Method
from .folds import get_fold
from .sweep import (Job, SweepContext, changed_recipes, collect, done_record, encoder_cache, frames_identity, load_frames,
                    record_fit_cpu_seconds, record_fit_seconds, source_fit_data)


@dataclass(frozen=True)
class PlanRow:
    """One (experiment, method label, profile) group of a sweep's jobs."""

    experiment: str
    method: str
    profile: str
    jobs: int
    done: int
    changed: int                   # done records whose recipe differs from the current one
    refit: bool                    # whether ``changed`` records are fitted again (``--refit-changed``)
    resumable: int                 # jobs left with a saved training state (ctx.resume_path)
    median_job_s: float | None     # of the group's timed done records (seconds); None: none timed
    reads_raw_iq: bool
    timed_from: str = "run"        # whose records gave ``median_job_s``: "run", "reference" or "" (none)
    median_cpu_s: float | None = None   # CPU time of the same records where all of it was kept; None: none
    # label jobs whose (fold, seed) share one cached fit: the pairs left whose fit the cache lacks (None: no
    # such fit), and the median full-fit time (wall, CPU) of the method's primary records that each adds
    shared_fits: int | None = None
    shared_fit_s: float | None = None
    shared_fit_cpu_s: float | None = None

    @property
    def to_run(self) -> int:
        return self.jobs - self.done + (self.changed if self.refit else 0)

    def _estimate(self, per_job: float | None, per_fit: float | None) -> float | None:
        if self.to_run == 0:
            return 0.0
        if per_job is None or (self.shared_fits and per_fit is None):
            return None
        return per_job * self.to_run + (per_fit * self.shared_fits if self.shared_fits else 0.0)

    @property
    def estimate_s(self) -> float | None:
        """Seconds left at the group's median job time (plus the shared fits the cache lacks); 0 with nothing
        to run, None when untimed."""
        return self._estimate(self.median_job_s, self.shared_fit_s)

    @property
    def estimate_cpu_s(self) -> float | None:
        """CPU seconds left at the group's median CPU job time (plus the shared fits); 0 with nothing to run,
        None when unknown."""
        return self._estimate(self.median_cpu_s, self.shared_fit_cpu_s)


def job_seconds(record: dict, cpu: bool = False) -> float | None:
    """A done record's fit (all sittings) plus scoring time (s); None for a record without them
    (a skipped label budget). ``cpu``: the fit's CPU time instead (None where not all of it was kept);
    the scoring is timed in wall seconds only and added as it is."""
    fit = record_fit_cpu_seconds(record) if cpu else record_fit_seconds(record)
    return None if fit is None else fit + float(record.get("score_seconds", 0.0))


def group_times(records: Iterable[dict], cpu: bool = False) -> dict[tuple[str, str, str], list[float]]:
    """Job times (s, :func:`job_seconds`) of done records, per (experiment, method label, profile)."""
    out: dict[tuple[str, str, str], list[float]] = {}
    for r in records:
        t, job = job_seconds(r, cpu), r.get("job")
        if t is not None and r.get("done") and isinstance(job, dict) and "method_label" in r:
            key = (job.get("experiment", "primary"), r["method_label"], job.get("profile", ""))
            out.setdefault(key, []).append(t)
    return out


def plan_sweep(jobs: Sequence[Job], ctx: SweepContext, refit_changed: bool = False,
               reference: str | Path | None = None) -> list[PlanRow]:
    """The plan of ``run_sweep(jobs, ctx, refit_changed=...)``, grouped in first-seen job order;
    ``reference``: a run or archive folder whose records time the groups this run has no timed record of.

    Reads the records as the sweep does, so a done record of other token stores raises the sweep's
    DataError here too, before any time is spent (another profile's record has its own file and
    leaves the job to run)."""
    if reference is not None and not (Path(reference) / "jobs").is_dir():
        raise DataError(reference, "no jobs/ folder; expected a run or archive folder of `scorelm evaluate` "
                                   "records to take job times from")
    ident = frames_identity(ctx) if jobs else None
    records = {j: done_record(j, ctx, ident) for j in jobs}
    changed = set(changed_recipes(records))
    ref = collect(reference) if reference is not None else []
    ref_times, ref_cpu = group_times(ref), group_times(ref, cpu=True)
    groups: dict[tuple[str, str, str], list[Job]] = {}
    for j in jobs:
        groups.setdefault((j.experiment, j.method_label, j.profile), []).append(j)
    folder: dict[bool, dict] = {}        # the run folder's job times (wall, CPU), read once where a shared fit needs them

    def full_fit_times(key: tuple[str, str, str], cpu: bool) -> list[float]:
        """Job times of ``key``'s primary records: the run folder's, else the reference's."""
        if cpu not in folder:
            folder[cpu] = group_times(collect(ctx.out_dir), cpu=cpu)
        return folder[cpu].get(key) or (ref_cpu if cpu else ref_times).get(key, [])
    rows = []
    for key, members in groups.items():
        done = [records[j] for j in members if records[j] is not None]
        left = [j for j in members if records[j] is None or (refit_changed and j in changed)]
        times, source = [t for t in (job_seconds(r) for r in done) if t is not None], "run"
        cpu = [t for t in (job_seconds(r, cpu=True) for r in done) if t is not None]
        if not times:
            times, cpu, source = ref_times.get(key, []), ref_cpu.get(key, []), "reference"
        shared = shared_fits_left(left, ctx) if key[0] == "labels" and left else None
        full = ("primary", key[1], key[2])
        fit_s = full_fit_times(full, cpu=False) if shared else []
        fit_cpu = full_fit_times(full, cpu=True) if shared else []
        rows.append(PlanRow(*key, len(members), len(done), sum(1 for j in members if j in changed), refit_changed,
                            sum(1 for j in left if ctx.resume_path(j).is_file()),
                            float(np.median(times)) if times else None,
                            registry.get(members[0].method).reads_raw_iq, source if times else "",
                            median_cpu_s=float(np.median(cpu)) if cpu else None, shared_fits=shared,
                            shared_fit_s=float(np.median(fit_s)) if shared and fit_s else None,
                            shared_fit_cpu_s=float(np.median(fit_cpu)) if shared and fit_cpu else None))
    return rows


def shared_fits_left(jobs: Sequence[Job], ctx: SweepContext) -> int | None:
    """How many distinct (fold, seed) pairs of ``jobs`` (label-budget jobs of one method label and profile)
    would first run their shared label-free fit, which the run folder's encoder cache lacks; None when the
    method has no such fit (``Method.shared_fit_cached``). Hashes each fold's source tokens once per seed;
    fits nothing."""
    first = jobs[0]
    probe = registry.create(first.method, profile=first.profile, **dict(first.overrides))
    if type(probe).shared_fit_cached is Method.shared_fit_cached:
        return None                                      # the base class's: no shared fit
    frames = load_frames(ctx)
    missing = 0
    with encoder_cache(Path(ctx.out_dir) / "encoder_cache"):
        for target in sorted({j.target for j in jobs}):
            data = source_fit_data(frames, get_fold(target, frames.recordings()))[0]   # every budget's frames
            for seed in sorted({j.seed for j in jobs if j.target == target}):
                method = registry.create(first.method, profile=first.profile, **dict(first.overrides))
                cached = method.shared_fit_cached(data, seed)
                if cached is None:
                    return None
                missing += not cached
    return missing


def format_duration(seconds: float | None) -> str:
    """'1h05m', '12m', '40s', or '?' for None."""
    if seconds is None:
        return "?"
    s = int(round(seconds))
    if s >= 3600:
        return f"{s // 3600}h{(s % 3600) // 60:02d}m"
    return f"{s // 60}m" if s >= 60 else f"{s}s"


def plan_total(rows: Sequence[PlanRow]) -> tuple[int, float, int]:
    """(jobs left, seconds of the timed groups, jobs left in untimed groups)."""
    left = sum(r.to_run for r in rows)
    timed = sum(r.estimate_s for r in rows if r.estimate_s is not None)
    untimed = sum(r.to_run for r in rows if r.estimate_s is None)
    return left, timed, untimed
