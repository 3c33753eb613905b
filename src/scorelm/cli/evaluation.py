"""``scorelm evaluate``, ``report``, ``archive`` and ``replay``: the capture-excluded protocol and its records."""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Optional

import typer
from rich.markup import escape
from rich.table import Table

from ..profiles import DEFAULT_PROFILE_NAME
from .common import (RADR_KEY_HELP, _EpochTasks, _check_profile, _fold_targets, _int_list, _progress, _radr_keys, app,
                     console)


# --------------------------------------------------------------------------- evaluation
EXPERIMENTS = ("primary", "labels", "ablations")
ABLATIONS = ("physical_only", "temporal_only", "no_legacy")    # the paper's component ablations of SCORE
MIXER_ABLATIONS = ("non_selective", "gru")     # beyond the paper: the temporal mixer swapped (see encoder.py)


def _jobs(methods: list[str], experiments: list[str], seeds: list[int], profile: str, targets: list[str],
          budgets: tuple | None = None, resamples: int | None = None, variants: tuple = ABLATIONS,
          recipe: tuple = ()):
    """Jobs of the experiments; ``budgets`` / ``resamples`` restrict the label-budget grid (default: the
    paper's 1/2/5/10/20/all windows per class, five resamples), ``variants`` the ablations (default: all three) of
    SCORE and of the raw readout (which reads the same input sets, without an encoder; no mixer swaps);
    ``recipe`` (``registry.recipe_overrides``) is added to every job's overrides, after its variant."""
    from ..methods import registry
    from ..protocol.budgets import BUDGETS, N_RESAMPLES
    from ..protocol.sweep import Job, primary_jobs

    jobs = []
    if "primary" in experiments:
        jobs += primary_jobs(methods, targets, seeds, profile)
    if "labels" in experiments:
        for m in methods:
            for b in (BUDGETS if budgets is None else budgets):
                for r in range((N_RESAMPLES if resamples is None else resamples) if b is not None else 1):
                    jobs += [Job(m, t, s, profile, budget=b, resample=r, experiment="labels")
                             for t in targets for s in seeds]
    if "ablations" in experiments:
        for m in methods:
            ran = [v for v in variants if v in registry.get(m).variants]      # the variants each method has
            jobs += [Job(m, t, s, profile, overrides=(("variant", v),)) for v in ran for t in targets for s in seeds]
    return [dataclasses.replace(j, overrides=j.overrides + tuple(recipe)) for j in jobs] if recipe else jobs


@app.command()
def evaluate(methods: str = typer.Option("score", help="comma-separated registered methods, or 'all'"),
             tokens: Path = typer.Option(Path("runs/tokens"), help="token-store folder"),
             out: Path = typer.Option(Path("runs/eval"), help="run folder (records, results.jsonl)"),
             profile: str = typer.Option(DEFAULT_PROFILE_NAME, help="ci | quick | paper"),
             seeds: str = typer.Option("0", help="comma-separated seeds, e.g. 0,1,2,3,4"),
             experiments: str = typer.Option("primary", help=f"comma-separated: {', '.join(EXPERIMENTS)}"),
             folds: str = typer.Option("all", help="comma-separated target recordings, or 'all'"),
             executor: str = typer.Option("local", help="local | process | ray"),
             workers: int = typer.Option(1, help="processes for the process/ray executors"),
             address: Optional[str] = typer.Option(None, help="Ray cluster address"),
             campaign: Optional[Path] = typer.Option(None, help="campaign/IQ input, for methods that read raw IQ"),
             budgets: str = typer.Option("1,2,5,10,20,all", help="label budgets (windows per class) of the labels "
                                                                  "experiment, 'all' = every window"),
             resamples: int = typer.Option(5, help="label-budget resamples (of the five stored selections)"),
             variants: str = typer.Option(",".join(ABLATIONS), help="SCORE variants of the ablations experiment: the paper's "
                                          f"{', '.join(ABLATIONS)} (default), and the alternative temporal mixers "
                                          f"{', '.join(MIXER_ABLATIONS)}; with --methods raw_readout, the "
                                          "paper's three input sets without an encoder, or single coordinate "
                                          "groups (only_loop_iq, only_device_amplitudes, ...)"),
             refit_changed: bool = typer.Option(False, "--refit-changed", help="fit again the jobs whose done "
                                                "record ran another recipe than the current one (by default "
                                                "they are reused, and named)"),
             radr_key: list[str] = typer.Option([], "--radr-key", help="with a Rad-R cache as --campaign: "
                                                + RADR_KEY_HELP),
             recipe: list[str] = typer.Option([], "--recipe", help="KEY=VALUE: a recipe setting changed for every "
                                              "job of this run (beyond the paper: a recipe-sensitivity study), "
                                              "e.g. ssl_weight=0 for SCORE's pretraining, epochs=20 or lr=1e-4 for a "
                                              "competitor (its training recipe, never its architecture); the jobs' labels name "
                                              "it (score[ssl_weight=0.0]), so they sit beside the paper "
                                              "recipe's; repeatable"),
             plan: bool = typer.Option(False, "--plan", help="fit nothing: print, per method, the jobs done, "
                                       "left and resumable in --out and the time left at the median of its done "
                                       "jobs"),
             times_from: Optional[Path] = typer.Option(None, help="with --plan: a run or archive folder whose "
                                                       "records time the methods --out has no done job of")) -> None:
    """Run the capture-excluded protocol for the given methods (resumable)."""
    from ..methods import registry
    from ..protocol.budgets import BUDGETS, N_RESAMPLES

    _check_profile(profile)
    known = registry.available()
    names = known if methods == "all" else [m.strip() for m in methods.split(",")]
    unknown = [n for n in names if n not in known]
    if unknown:
        raise typer.BadParameter(f"unknown methods {unknown}; registered: {', '.join(known)}")
    exps = [e.strip() for e in experiments.split(",")]
    bad = [e for e in exps if e not in EXPERIMENTS]
    if bad:
        raise typer.BadParameter(f"unknown experiments {bad}; choose from {EXPERIMENTS}")
    try:
        grid = tuple(None if b.strip() == "all" else int(b) for b in budgets.split(","))
    except ValueError:
        raise typer.BadParameter(f"--budgets must be integers or 'all'; got {budgets!r}")
    if any(b not in BUDGETS for b in grid) or not 1 <= resamples <= N_RESAMPLES:
        raise typer.BadParameter(f"--budgets must be among {BUDGETS} and --resamples in 1..{N_RESAMPLES}")
    ablations = tuple(v.strip() for v in variants.split(","))
    offered = tuple(dict.fromkeys(v for m in known for v in registry.get(m).variants))   # every method's variants
    if not ablations or any(v not in offered for v in ablations):
        raise typer.BadParameter(f"--variants must be among {offered}; got {variants!r}")
    run_evaluation(names, tokens, out, profile, _int_list(seeds, "--seeds"), exps,
                   _fold_targets(folds), executor=executor, workers=workers,
                   address=address, campaign=campaign, budgets=grid, resamples=resamples,
                   variants=ablations, refit_changed=refit_changed, radr_keys=_radr_keys(radr_key), plan=plan,
                   times_from=times_from, recipe=_recipe(recipe, names, profile))


def _recipe(items: list[str], methods: list[str], profile: str) -> tuple:
    """``--recipe`` items as job overrides (``registry.recipe_overrides``), each method built once with
    them so an out-of-range value is refused before any job starts."""
    from ..methods import registry
    from ..overrides import parse_assignments

    try:
        recipe = registry.recipe_overrides(methods, parse_assignments(items, "--recipe"))
        for m in methods:
            registry.create(m, profile=profile, **dict(recipe))
    except ValueError as exc:
        raise typer.BadParameter(str(exc))
    return recipe


def run_evaluation(methods: list[str], tokens: Path, out: Path, profile: str, seeds: list[int], experiments: list[str],
                   targets: Optional[list[str]] = None, executor: str = "local", workers: int = 1,
                   address: Optional[str] = None, campaign: Optional[Path] = None, budgets: tuple | None = None,
                   resamples: int | None = None, variants: tuple = ABLATIONS, refit_changed: bool = False,
                   radr_keys: Optional[dict] = None, plan: bool = False, times_from: Optional[Path] = None,
                   recipe: tuple = ()) -> None:
    """The sweep behind ``scorelm evaluate`` (validated arguments); ``targets=None`` runs every fold;
    ``refit_changed``: see :func:`protocol.sweep.run_sweep`; ``radr_keys``: the Rad-R dataset names of
    ``campaign`` (:func:`pipeline.open_source`); ``plan``: print :func:`protocol.plan.plan_sweep` instead
    of running (``times_from``: its ``reference``); ``recipe``: recipe overrides of every job (:func:`_recipe`)."""
    from ..methods.fit_device import fit_device
    from ..protocol.folds import make_folds
    from ..protocol.sweep import SweepContext, is_done, load_frames, run_sweep

    if times_from is not None and not plan:
        raise typer.BadParameter("--times-from goes with --plan")
    fit_device()                             # a bad SCORELM_DEVICE is refused before any job starts
    ctx = SweepContext(token_dir=tokens, out_dir=out, iq_factory=_IQFactory(campaign, radr_keys) if campaign else None)
    frames = load_frames(ctx)
    if targets is None:
        targets = [f.target for f in make_folds(frames.recordings())]
    jobs = _jobs(methods, experiments, seeds, profile, targets, budgets, resamples, variants, recipe)
    if plan:
        _print_plan(jobs, ctx, refit_changed, times_from)
        return
    with _progress() as p:
        counted = {j for j in jobs if is_done(ctx.record_path(j))}     # a refitted one stays counted once
        task = p.add_task(f"{len(jobs)} jobs", total=len(jobs), completed=len(counted))
        epochs = _EpochTasks(p)

        def job_done(j, r) -> None:
            epochs.close(j)
            p.update(task, advance=0 if j in counted else 1, description=f"{j.method_label} {j.target} s{j.seed}")
        run_sweep(jobs, ctx, executor=executor, workers=workers, address=address, progress=job_done,
                  epoch_progress=epochs, notice=lambda line: p.console.print(f"note: {line}", markup=False),
                  refit_changed=refit_changed)
    _print_primary(out)


def _print_plan(jobs, ctx, refit_changed: bool, reference: Optional[Path] = None) -> None:
    """One line per (experiment, method) group of :func:`protocol.plan.plan_sweep`, then the total
    (lines rather than a table, so that a log or a narrow terminal keeps every name)."""
    from ..protocol.plan import format_duration, plan_sweep, plan_total

    def say(line: str) -> None:
        console.print(line, markup=False, soft_wrap=True)

    rows = plan_sweep(jobs, ctx, refit_changed, reference)
    say(f"plan of {len(jobs)} jobs ({', '.join(sorted({j.profile for j in jobs}))} profile) in {ctx.out_dir}; "
        "nothing is fitted")
    for r in rows:
        changed = (f", {r.changed} of them ran another recipe ({'refitted' if r.refit else 'reused'})"
                   if r.changed else "")
        source = " (--times-from)" if r.timed_from == "reference" else ""
        cpu = (f" (CPU {format_duration(r.median_cpu_s)}, left {format_duration(r.estimate_cpu_s)})"
               if r.median_cpu_s is not None else "")
        shared = (f"; {r.shared_fits} fold encoder{'s' if r.shared_fits != 1 else ''} to pretrain first, "
                  f"{format_duration(r.shared_fit_s)} each (the primary jobs' median)" if r.shared_fits else "")
        say(f"  {r.experiment} {r.method}: {r.jobs} jobs, {r.done} done{changed}, {r.to_run} left "
            f"({r.resumable} resumable); median job {format_duration(r.median_job_s)}{source}{shared}, time left "
            f"{format_duration(r.estimate_s)}{cpu}")
    left, timed, untimed = plan_total(rows)
    more = f", and {untimed} jobs of methods with no timed record here" if untimed else ""
    say(f"{left} jobs to run: about {format_duration(timed)} at the median job times above{more}")
    raw = sorted({r.method for r in rows if r.reads_raw_iq and r.to_run})
    if raw and ctx.iq_factory is None:
        say(f"note: {', '.join(raw)} read raw IQ frames: the run needs --campaign")


class _IQFactory:
    """Picklable factory giving workers the raw-IQ source."""

    def __init__(self, path: Path, radr_keys: Optional[dict] = None):
        self.path = Path(path)
        self.radr_keys = dict(radr_keys or {})

    def __call__(self):
        from ..pipeline import open_source

        return open_source(self.path, radr_keys=self.radr_keys or None)


def _print_primary(run: Path) -> None:
    from ..protocol.report import format_cell, primary_rows, primary_table
    from ..protocol.sweep import collect

    rows = primary_rows(collect(run))
    if not rows:
        return
    _, header, cells = primary_table(rows)
    t = Table(title="Capture-mean recall (%), mean (population SD) over seeds")
    for c in header:
        t.add_column(c.replace("-frame recall", " fr").replace("10-frame ", "").replace("Method", "method"),
                     justify="right")
    for r in cells:
        t.add_row(*[escape(format_cell(x)) for x in r])
    console.print(t)


@app.command()
def report(run: Path = typer.Option(Path("runs/eval"), help="run folder"),
           out: Optional[Path] = typer.Option(None, help="report folder (default RUN/report)")) -> None:
    """Write the paper's tables (Markdown, CSV) and figures (PNG) from a run's records."""
    from ..protocol.report import write_report

    try:
        path = write_report(run, out)
    except (FileNotFoundError, ValueError) as exc:
        raise typer.BadParameter(str(exc))
    console.print(f"report: [bold]{path}[/bold]")


@app.command()
def archive(run: Path = typer.Option(Path("runs/eval"), help="run folder written by `scorelm evaluate`"),
            out: Path = typer.Option(Path("results/eval"), help="archive folder (records as jobs/<key>.json.gz)"),
            replace: bool = typer.Option(False, help="overwrite archived records that differ from the run's"),
            encoders: bool = typer.Option(False, help="also copy the run's pretrained fold encoders "
                                                      "(encoder_cache/*.safetensors)")) -> None:
    """Copy a run's done records into a compressed archive that `report` and `evaluate --out` read.

    With --out equal to --run, compress the plain records that `evaluate --out ARCHIVE` left there, in place.
    """
    from ..protocol.archive import archive_run

    try:
        s = archive_run(run, out, replace=replace, encoders=encoders)
    except (FileNotFoundError, ValueError) as exc:
        raise typer.BadParameter(str(exc))
    console.print(f"{out}: {len(s.added)} records added, {len(s.unchanged)} unchanged, {len(s.replaced)} replaced")
    if encoders:
        e = s.encoders
        console.print(f"{out / 'encoder_cache'}: {len(e['added'])} encoders added, {len(e['unchanged'])} unchanged, "
                      f"{len(e['replaced'])} replaced")


@app.command()
def replay(run: Path = typer.Option(..., help="run folder (or archive) holding the fresh jobs"),
           reference: Path = typer.Option(..., help="run folder or archive holding the same jobs from before"),
           out: Optional[Path] = typer.Option(None, help="write replay.json and replay.section.md here"),
           horizon: str = typer.Option("10", help="decision horizon in frames (1, 10, 50 or 100)")) -> None:
    """Fresh replay check: compare the jobs two runs share, decision by decision (recall difference, agreement)."""
    from ..protocol.replay import run_replay

    try:
        result = run_replay(run, reference, out, horizon)
    except (FileNotFoundError, ValueError) as exc:
        raise typer.BadParameter(str(exc))
    typer.echo(result["markdown"])
