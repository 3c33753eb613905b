"""The ``scorelm`` command.

    scorelm info                                 radar constants, token layout, parameter counts
    scorelm simulate --profile quick --seed 0 --out runs/campaign [--store-iq]
    scorelm extract --input runs/campaign --out runs/tokens
    scorelm summary --tokens runs/tokens [--figures DIR]
    scorelm evaluate --methods score --tokens runs/tokens --out runs/eval --profile quick --seeds 0
    scorelm report --run runs/eval
    scorelm sessions --tokens runs/tokens --run runs/eval --out runs/sessions
    scorelm severity --tokens runs/tokens --run runs/eval --out runs/severity
    scorelm geometry --tokens runs/tokens --run runs/eval --out runs/geometry
    scorelm scaling --tokens runs/tokens --run runs/eval --out runs/scaling
    scorelm compound --tokens runs/tokens --run runs/eval --out runs/compound
    scorelm antennas --input runs/campaign --out runs/antennas
    scorelm train --recordings runs/tokens --out bundle
    scorelm diagnose --bundle bundle INPUT [--json]
    scorelm lm info | lm evaluate ...
    scorelm ask --bundle bundle INPUT "question"
    scorelm demo --profile quick --out runs/demo
"""
from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import Progress
from rich.table import Table

from .console_progress import LineProgress, make_progress
from .profiles import DEFAULT_PROFILE_NAME, check_profile


class CommandLine(typer.Typer):
    """The ``scorelm`` application: bad input ends a command with its message, not a traceback.

    A :class:`~scorelm.errors.ScoreLMError` (bad or missing input, whose message names the file and
    what was expected) reaching the top is printed as ``Error: <message>`` on stderr and exits with
    status 1; every other exception keeps its traceback (a fault of the program, not of the input).
    """

    def __call__(self, *args, **kwargs):
        from .errors import ScoreLMError

        try:
            return super().__call__(*args, **kwargs)
        except ScoreLMError as exc:
            Console(stderr=True).print(f"[bold red]Error:[/bold red] {escape(str(exc))}")
            raise SystemExit(1) from None


app = CommandLine(add_completion=False, no_args_is_help=True, help="Radar hardware-fault diagnosis (SCORE) "
                  "and maintenance guidance through a local language model (SCORE-LM).")
lm_app = typer.Typer(no_args_is_help=True, help="The score-to-language interface.")
app.add_typer(lm_app, name="lm")
console = Console()


@app.callback()
def _process_setup() -> None:
    """Before any command: keep freed memory in the process (``allocator``; SCORELM_MALLOC=system opts out)."""
    from .allocator import keep_freed_memory

    keep_freed_memory()


err_console = Console(stderr=True)


def _progress(to_stderr: bool = False):
    """Progress on the console (stderr when stdout carries machine-readable output): bars on a
    terminal, timestamped lines in a log (``console_progress.make_progress``)."""
    return make_progress(err_console if to_stderr else console)


class _RecordingBars:
    """A progress task (bar or log lines) per recording for ``(recording, done, total)`` callbacks.

    Callbacks come after work is done, so a recording's task starts at its first report with that
    work counted as done: the ETA is the rate of the frames timed since (as in :class:`_EpochTasks`)."""

    def __init__(self, progress: "Progress | LineProgress", verb: str):
        self.p, self.verb, self.tasks = progress, verb, {}

    def __call__(self, rec: str, done: int, total: int) -> None:
        if rec not in self.tasks:
            self.tasks[rec] = self.p.add_task(f"{self.verb} {rec}", total=total, completed=done)
        self.p.update(self.tasks[rec], completed=done)


def _workers(workers: int) -> int:
    return workers if workers > 0 else max(1, os.cpu_count() or 1)


def _int_list(text: str, option: str) -> list[int]:
    """'0,1,2' -> [0, 1, 2]; a BadParameter naming the option otherwise."""
    try:
        values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        values = []
    if not values:
        raise typer.BadParameter(f"{option} takes comma-separated integers such as 0,1,2; got {text!r}")
    return values


def _check_profile(name: str) -> str:
    """:func:`profiles.check_profile` for a ``--profile`` option: an unknown name is a BadParameter."""
    try:
        return check_profile(name)
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None


def _check_window(window: int, option: str = "--window") -> int:
    """A window length option: at least one frame, else BadParameter."""
    if window < 1:
        raise typer.BadParameter(f"{option} must be at least 1 frame; got {window}")
    return window


def _fold_targets(folds: str) -> Optional[list[str]]:
    """``--folds``: None for 'all', else the canonical held-out recordings; BadParameter naming an unknown one."""
    from .protocol.folds import make_folds
    from .recordings import canonical_name

    if folds == "all":
        return None
    faults = {f.target for f in make_folds()}
    out = []
    for name in (f.strip() for f in folds.split(",")):
        try:
            canon = canonical_name(name)
        except KeyError as exc:
            raise typer.BadParameter(str(exc.args[0]) if exc.args else str(exc)) from None
        if canon not in faults:
            raise typer.BadParameter(f"--folds: {name!r} is not a held-out fault recording; choose among "
                                     f"{', '.join(sorted(faults))}, or 'all'")
        out.append(canon)
    return out


# --------------------------------------------------------------------------- raw-input options
RADR_KEY_HELP = ("ROLE=NAME: the Rad-R cache's dataset for ROLE (capture, frame_idx, iq, rd_map, fault, severity, "
                 "time, ego_speed) when it is not among the names tried by default; repeatable")


def _radr_keys(values: Optional[list[str]]) -> Optional[dict]:
    """``--radr-key ROLE=NAME`` options as a key map (None when none is given); BadParameter naming a bad one."""
    from .io.radr import DEFAULT_KEYS

    if not values:
        return None
    out = {}
    for v in values:
        role, sep, name = v.partition("=")
        role, name = role.strip(), name.strip()
        if not sep or not name or role not in DEFAULT_KEYS:
            raise typer.BadParameter(f"--radr-key must be ROLE=NAME with ROLE one of {', '.join(DEFAULT_KEYS)}; "
                                     f"got {v!r}")
        out[role] = name
    return out


# --------------------------------------------------------------------------- info
@app.command()
def info(avx2_env: bool = typer.Option(False, "--avx2-env", help="only print the shell exports that hold this "
                                       "machine to AVX2 numerics (nothing on a machine without AVX-512); "
                                       "eval them before simulate/extract/evaluate to regenerate an AVX2 "
                                       "machine's campaign identity")) -> None:
    """Radar constants, token layout and model parameter counts."""
    if avx2_env:
        import shlex

        from .numerics import avx2_environment

        for k, v in avx2_environment().items():
            typer.echo(f"export {k}={shlex.quote(v)}")
        return
    from .radar import DEFAULT_GEOMETRY as g, DEFAULT_PROFILE as p, TokenLayout

    lay = TokenLayout.for_radar(p, g)
    t = Table(title="Radar (MMWCAS cascade)")
    t.add_column("quantity"), t.add_column("value")
    for k, v in [("frame (loops, samples, channels)", g.frame_shape(p)), ("devices x RX / TX", f"{g.n_devices} x {g.rx_per_device} / {g.n_tx}"),
                 ("range resolution", f"{p.range_resolution_m:.4f} m"), ("max range", f"{p.max_range_m:.2f} m"),
                 ("loop time", f"{p.loop_time_s(g.n_tx) * 1e6:.0f} us"), ("max speed", f"{p.max_speed_m_s(g.n_tx):.2f} m/s"),
                 ("token width (temporal + descriptors)", f"{lay.token_width} = {lay.temporal_width} + {lay.descriptor_width}")]:
        t.add_row(k, str(v))
    console.print(t)
    t = Table(title="Parameter counts (inference)")
    t.add_column("model"), t.add_column("parameters", justify="right")
    for label, count in _model_counts():
        t.add_row(label, f"{count:,}" if isinstance(count, int) else str(count))
    console.print(t)
    from .numerics import numerics

    t = Table(title="Numerics of this machine (set the last bits of simulated and extracted data) and the code")
    t.add_column("item"), t.add_column("value")
    for k, v in numerics().items():
        t.add_row(k, " ".join(v) if isinstance(v, list) else str(v))
    from .provenance import code_version

    for k, v in code_version().items():            # job records carry both, as "numerics" and "code"
        t.add_row(f"code {k}", str(v))
    import torch

    from .errors import ConfigError
    from .methods.fit_device import ENV, fit_device

    try:                                            # SCORE's pretraining and RadrNet train there
        device = str(fit_device())
    except ConfigError as exc:
        device = f"unusable: {exc}"
    cuda = f"{torch.cuda.device_count()} CUDA device(s)" if torch.cuda.is_available() else "no CUDA device"
    t.add_row(f"fit device ({ENV})", f"{device} (torch {torch.__version__}, {cuda})")
    console.print(t)


def _model_counts() -> list[tuple[str, object]]:
    rows: list[tuple[str, object]] = []
    try:
        from .methods.score.encoder import VARIANTS, EncoderConfig, ScoreEncoder, count_parameters
        from .radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE, TokenLayout as _TL

        layout = _TL.for_radar(DEFAULT_PROFILE, DEFAULT_GEOMETRY)
        for variant in VARIANTS:
            enc = ScoreEncoder(EncoderConfig.from_layout(layout, variant=variant))
            rows.append((f"SCORE encoder ({variant})", count_parameters(enc)))
        rows.append(("SCORE readout (5 x 128 centre/direction coefficients)", 640))
        rows.append(("SCORE deployed (full encoder + readout)", rows[0][1] + 640))
        for tokens, tx in (("rx_spread", False), ("rx_spread + tx_spread", True)):    # extract --frontend ...=true
            spread = _TL.for_radar(DEFAULT_PROFILE, DEFAULT_GEOMETRY, rx_spread=True, tx_spread=tx)
            for variant in ("full", "physical_only"):
                enc = ScoreEncoder(EncoderConfig.from_layout(spread, variant=variant))
                rows.append((f"SCORE encoder ({variant}, {tokens} tokens: {spread.descriptor_width} descriptors)",
                             count_parameters(enc)))
    except ImportError as exc:
        rows.append(("SCORE", f"unavailable: {exc}"))
    try:
        from .methods import registry

        for name in registry.available():
            if name == "score":
                continue
            m = registry.create(name, profile="paper")
            try:
                rows.append((f"{name} (paper input size)", int(m.n_inference_params())))
            except (NotImplementedError, RuntimeError, AttributeError):
                continue
    except Exception as exc:  # a competitor failing to build must not hide the rest
        rows.append(("competitors", f"unavailable: {exc}"))
    return rows


# --------------------------------------------------------------------------- data
@app.command()
def simulate(profile: str = typer.Option(DEFAULT_PROFILE_NAME, help="ci | quick | paper"),
             seed: int = typer.Option(0, help="campaign seed"),
             out: Path = typer.Option(Path("runs/campaign"), help="output folder"),
             store_iq: bool = typer.Option(False, help="also store every IQ frame (HDF5); otherwise frames are "
                                                       "regenerated deterministically on demand"),
             workers: int = typer.Option(0, help="processes (0 = all cores)"),
             set_: list[str] = typer.Option([], "--set", help="physics override KEY=VALUE on the campaign "
                                                              "configuration, repeatable, e.g. scene.stop_prob=1.0 "
                                                              "(sensitivity studies; recorded in the manifest)")) -> None:
    """Simulate the nine-recording Rad-R-like campaign."""
    from .overrides import apply_overrides, parse_assignments
    from .pipeline import write_campaign
    from .simulate.campaign import CampaignConfig

    _check_profile(profile)
    try:
        overrides = parse_assignments(set_, "--set")
        apply_overrides(CampaignConfig.for_profile(profile), overrides)
    except ValueError as exc:
        raise typer.BadParameter(str(exc))
    with _progress() as p:
        write_campaign(out, profile, seed, store_iq=store_iq, workers=_workers(workers),
                       progress=_RecordingBars(p, "simulate"), overrides=overrides)
    console.print(f"campaign written to [bold]{out}[/bold]")


@app.command()
def extract(input: Path = typer.Option(..., "--input", help="campaign folder, IQ store, Rad-R cache or TI capture"),
            out: Path = typer.Option(Path("runs/tokens"), help="token-store folder"),
            workers: int = typer.Option(0, help="processes (0 = all cores)"),
            frontend: list[str] = typer.Option([], "--frontend", help="beyond the paper: a detector setting "
                                               "KEY=VALUE of the front end, repeatable, e.g. threshold_db=15, "
                                               "neighbourhood=5, device_order=fixed, rx_spread=true (four more descriptors: each "
                                               "device's receiver spread; widens the token to 570) or tx_spread=true (one more: "
                                               "the transmitter spread), rx_phase_reference=strongest_peak (the RX phasors relative to the "
                                               "frame's strongest peak: receiver calibration phases cancel); sensitivity studies, recorded in the stores, "
                                               "and the tokens' data identity changes with them"),
            radr_key: list[str] = typer.Option([], "--radr-key", help=RADR_KEY_HELP)) -> None:
    """Run SCORE's fixed front end once and write one token store per recording (resumable)."""
    from .dsp.frontend import FrontEndConfig
    from .overrides import apply_overrides, parse_assignments
    from .pipeline import extract_tokens, open_source

    try:
        fe_config = apply_overrides(FrontEndConfig(), parse_assignments(frontend, "--frontend"))
    except ValueError as exc:
        raise typer.BadParameter(str(exc))
    if fe_config != FrontEndConfig():
        console.print(f"front end: {', '.join(frontend)} (the paper's fixed settings otherwise)")
    src = open_source(input, radr_keys=_radr_keys(radr_key))
    t0 = time.perf_counter()
    with _progress() as p:
        paths = extract_tokens(src, out, workers=_workers(workers), progress=_RecordingBars(p, "extract"),
                               fe_config=fe_config)
    console.print(f"{len(paths)} token stores in [bold]{out}[/bold] ({time.perf_counter() - t0:.1f} s)")


@app.command()
def summary(tokens: Path = typer.Option(Path("runs/tokens"), help="token-store folder"),
            figures: Optional[Path] = typer.Option(None, help="write one RD-map PNG per recording here")) -> None:
    """Per-recording table of frames, valid frames, peaks and fault-signature statistics."""
    _print_summary(tokens, figures)


def _print_summary(tokens: Path, figures: Optional[Path]) -> list[dict]:
    from .io.stores import load_frameset
    from .summary import rd_figure, recording_summary

    frames = load_frameset(tokens)
    rows = recording_summary(frames)
    t = Table(title=f"Recordings in {tokens}")
    cols = [("recording", "recording", "{}"), ("frames", "frames", "{}"), ("valid", "valid_frames", "{}"),
            ("peaks", "mean_peaks", "{:.1f}"), ("floor dB", "noise_floor_db", "{:.1f}"),
            ("peak-floor dB", "peak_level_db", "{:.1f}"), ("Dop. spread", "doppler_spread_bins", "{:.2f}"),
            ("dev. spread dB", "device_spread_db", "{:.2f}")]
    for i, (c, _, _) in enumerate(cols):
        t.add_column(c, justify="left" if i == 0 else "right", no_wrap=True)
    t.caption = ("floor: 5th percentile of the device-mean RD map (dB re 1 ADC count); Dop. spread: power-weighted "
                 "RMS Doppler offset (bins) around the strongest range bins; dev. spread: max-min per-device median level")
    for r in rows:
        t.add_row(*[f.format(r[k]) for _, k, f in cols])
    console.print(t)
    if figures:
        for r in rows:
            rd_figure(frames, r["recording"], Path(figures) / f"rd_{r['recording']}.png")
        console.print(f"RD-map figures in [bold]{figures}[/bold]")
    return rows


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
    from .methods import registry
    from .protocol.budgets import BUDGETS, N_RESAMPLES
    from .protocol.sweep import Job, primary_jobs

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
    from .methods import registry
    from .protocol.budgets import BUDGETS, N_RESAMPLES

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
    from .methods import registry
    from .overrides import parse_assignments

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
    from .methods.fit_device import fit_device
    from .protocol.folds import make_folds
    from .protocol.sweep import SweepContext, is_done, load_frames, run_sweep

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
    from .protocol.plan import format_duration, plan_sweep, plan_total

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
        say(f"  {r.experiment} {r.method}: {r.jobs} jobs, {r.done} done{changed}, {r.to_run} left "
            f"({r.resumable} resumable); median job {format_duration(r.median_job_s)}{source}, time left "
            f"{format_duration(r.estimate_s)}{cpu}")
    left, timed, untimed = plan_total(rows)
    more = f", and {untimed} jobs of methods with no timed record here" if untimed else ""
    say(f"{left} jobs to run: about {format_duration(timed)} at the median job times above{more}")
    raw = sorted({r.method for r in rows if r.reads_raw_iq and r.to_run})
    if raw and ctx.iq_factory is None:
        say(f"note: {', '.join(raw)} read raw IQ frames: the run needs --campaign")


class _EpochTasks:
    """One progress task per fitting job, advanced after each training epoch.

    A fit reports after each epoch, so the task starts at its first report with those epochs done
    (a resumed fit's also counts the epochs it restored): the ETA is the rate of the epochs timed
    since, not of an epoch whose start the task never saw."""

    def __init__(self, progress):
        self.p, self.tasks = progress, {}

    def __call__(self, job, done: int, total: int) -> None:
        if job not in self.tasks:
            self.tasks[job] = self.p.add_task(f"fit {job.method_label} {job.target} s{job.seed}: epoch", total=total,
                                              completed=done)
        self.p.update(self.tasks[job], completed=done)

    def close(self, job) -> None:
        task = self.tasks.pop(job, None)
        if task is not None and hasattr(self.p, "remove_task"):
            self.p.remove_task(task)                 # a live bar leaves the terminal; log lines stay


class _IQFactory:
    """Picklable factory giving workers the raw-IQ source."""

    def __init__(self, path: Path, radr_keys: Optional[dict] = None):
        self.path = Path(path)
        self.radr_keys = dict(radr_keys or {})

    def __call__(self):
        from .pipeline import open_source

        return open_source(self.path, radr_keys=self.radr_keys or None)


def _print_primary(run: Path) -> None:
    from .protocol.report import format_cell, primary_rows, primary_table
    from .protocol.sweep import collect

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
    from .protocol.report import write_report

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
    from .protocol.archive import archive_run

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
    from .protocol.replay import run_replay

    try:
        result = run_replay(run, reference, out, horizon)
    except (FileNotFoundError, ValueError) as exc:
        raise typer.BadParameter(str(exc))
    typer.echo(result["markdown"])


def _emit_section(section: str, report_dir: Optional[Path], name: str) -> None:
    """Print a study's Markdown section (plain, unwrapped) and, when asked, copy it into ``report_dir``."""
    if report_dir is not None:
        from .atomic import atomic_path

        with atomic_path(Path(report_dir) / name, ".md.part") as tmp:
            tmp.write_text(section)
    typer.echo(section)


@app.command()
def sessions(tokens: Path = typer.Option(Path("runs/tokens"), help="main-session token-store folder"),
             run: Optional[Path] = typer.Option(None, help="evaluation run folder whose encoder_cache holds the "
                                                           "fold encoders (default: OUT/encoder_cache)"),
             out: Path = typer.Option(Path("runs/sessions"), help="study folder (session stores, fold records)"),
             profile: str = typer.Option(DEFAULT_PROFILE_NAME, help="ci | quick | paper (campaign and SCORE)"),
             seeds: str = typer.Option("0", "--seeds", "--seed", help="comma-separated SCORE seeds whose fold models "
                                                                      "are studied (the session stores are shared)"),
             variant: str = typer.Option("full", help="SCORE variant of the fold models (e.g. physical_only; its "
                                                      "encoders are reused from that variant's evaluation run)"),
             method: str = typer.Option("score", help="fold models: score, or raw_readout (beyond the paper: the "
                                                      "readout on the raw tokens, no encoder; --variant then names "
                                                      "its input set or coordinate group)"),
             n_sessions: int = typer.Option(2, "--sessions", help="independent sessions K (campaign seeds 1..K)"),
             folds: str = typer.Option("all", help="comma-separated target recordings, or 'all'"),
             quantile: float = typer.Option(0.95, help="gate threshold quantile q (false-alarm budget 1 - q)"),
             report_dir: Optional[Path] = typer.Option(None, help="also copy sessions.section.md here (e.g. "
                                                                  "RUN/report) so `scorelm report` includes it"),
             workers: int = typer.Option(1, help="front-end processes for the session stores"),
             commission: int = typer.Option(3, help="first K healthy windows of each session that re-centre the "
                                                    "gate and the readout (0 = none)")) -> None:
    """Fault-present gate and SCORE on independent simulated sessions, per fold (resumable)."""
    from .methods.score.healthy_gate import GateConfig
    from .protocol.sessions import SessionPaths, SessionsConfig, run_sessions
    from .protocol.sessions_summary import section_markdown

    _check_profile(profile)
    seed_list = _int_list(seeds, "--seeds")
    try:
        cfg = SessionsConfig(profile=profile, seed=seed_list[0], variant=variant, sessions=n_sessions,
                             folds=None if folds == "all" else tuple(_fold_targets(folds)),
                             gate=GateConfig(quantile), workers=_workers(workers), commission_windows=commission,
                             method=method)
    except ValueError as e:
        raise typer.BadParameter(str(e))
    paths = SessionPaths(tokens=tokens, out=out, run=run)
    err_console.print(f"encoder cache: {paths.encoder_cache}")
    with _progress(to_stderr=True) as p:
        bars = _RecordingBars(p, "session")
        summary = run_sessions(cfg, paths, store_progress=bars, seeds=seed_list if len(seed_list) > 1 else None,
                               fold_progress=lambda t, what: p.console.print(f"fold {t}-excluded: {what}"))
    _emit_section(section_markdown(summary), report_dir, "sessions.section.md")
    console.print(f"records in [bold]{out / 'folds'}[/bold]; summary [bold]{out / 'sessions.json'}[/bold]")


# The options every per-fold study (severity, geometry, scaling, compound) takes, declared once.
StudyTokens = Annotated[Path, typer.Option(help="token-store folder of the evaluation campaign")]
StudyRun = Annotated[Path, typer.Option(help="evaluation run folder whose encoder_cache holds the fold encoders "
                                             "(a fold without one is pretrained)")]
StudyOut = Annotated[Path, typer.Option(help="study folder (fold records, summary)")]
StudyProfile = Annotated[str, typer.Option(help="ci | quick | paper (SCORE's recipe)")]
StudySeeds = Annotated[str, typer.Option(help="comma-separated SCORE seeds")]
StudyVariants = Annotated[str, typer.Option(help="comma-separated: full, or SCORE variants such as physical_only")]
StudyFolds = Annotated[str, typer.Option(help="comma-separated held-out fault recordings, or 'all'")]
StudyReportDir = Annotated[Optional[Path], typer.Option(help="also copy the study's section (COMMAND.section.md) "
                                                             "here, e.g. RUN/report, so `scorelm report` includes it")]


@app.command()
def severity(tokens: StudyTokens = Path("runs/tokens"), run: StudyRun = Path("runs/eval"),
             out: StudyOut = Path("runs/severity"), profile: StudyProfile = DEFAULT_PROFILE_NAME,
             seeds: StudySeeds = "0", variants: StudyVariants = "full", folds: StudyFolds = "all",
             report_dir: StudyReportDir = None) -> None:
    """Severity ordering beyond the paper: is each held-out capture more or less severe than its source twin?"""
    from .protocol.severity import run_severity

    _fold_study(run_severity, "severity", tokens, run, out, profile, seeds, variants, folds, report_dir)


def _fold_study(run_study, name: str, tokens: Path, run: Path, out: Path, profile: str, seeds: str, variants: str,
                folds: str, report_dir: Optional[Path], config_cls=None, config_kw: Optional[dict] = None,
                **study_kw) -> None:
    """A per-fold study over SCORE's fold models (``protocol.fold_study``): run it, print and copy its section.

    ``config_cls`` (default FoldStudyConfig) takes ``config_kw`` besides profile and variant; ``study_kw``
    go to ``run_study``."""
    from .io.stores import load_frameset
    from .protocol.fold_study import FoldStudyConfig

    _check_profile(profile)
    config_cls = config_cls or FoldStudyConfig
    try:
        configs = [config_cls(profile=profile, variant=None if v.strip() == "full" else v.strip(), **(config_kw or {}))
                   for v in variants.split(",")]
        frames = load_frameset(tokens)
        run_study(frames, configs, _int_list(seeds, "--seeds"), out, Path(run) / "encoder_cache",
                  _fold_targets(folds),
                  progress=lambda label, t, seed, new: err_console.print(
                      f"{label} seed {seed} {t}-excluded: {'computed' if new else 'reused'}", markup=False),
                  **study_kw)
    except (KeyError, ValueError) as exc:
        raise typer.BadParameter(str(exc))
    _emit_section((Path(out) / f"{name}.section.md").read_text(), report_dir, f"{name}.section.md")
    console.print(f"records in [bold]{out / 'folds'}[/bold]; summary [bold]{out / (name + '.json')}[/bold]")


@app.command()
def geometry(tokens: StudyTokens = Path("runs/tokens"), run: StudyRun = Path("runs/eval"),
             out: StudyOut = Path("runs/geometry"), profile: StudyProfile = DEFAULT_PROFILE_NAME,
             seeds: StudySeeds = "0", variants: StudyVariants = "full", folds: StudyFolds = "all",
             report_dir: StudyReportDir = None) -> None:
    """Capture geometry beyond the paper: does each held-out capture point towards its source twin, before and after encoding?"""
    from .protocol.geometry import run_geometry

    _fold_study(run_geometry, "geometry", tokens, run, out, profile, seeds, variants, folds, report_dir)


@app.command()
def scaling(tokens: StudyTokens = Path("runs/tokens"), run: StudyRun = Path("runs/eval"),
            out: StudyOut = Path("runs/scaling"), profile: StudyProfile = DEFAULT_PROFILE_NAME,
            seeds: StudySeeds = "0", variants: StudyVariants = "full", folds: StudyFolds = "all",
            scales: Optional[str] = typer.Option(None, help="comma-separated lengths, in units of the twin's input "
                                                            "displacement (default 0.5,0.75,1,1.25,1.5,2)"),
            report_dir: StudyReportDir = None) -> None:
    """Length against direction beyond the paper: does the encoder keep a fault's direction when its input displacement is scaled?"""
    from .protocol.scaling import ScalingConfig, run_scaling

    try:
        kw = {} if scales is None else {"scales": tuple(float(a) for a in scales.split(","))}
    except ValueError:
        raise typer.BadParameter(f"--scales must be comma-separated numbers; got {scales!r}")
    _fold_study(run_scaling, "scaling", tokens, run, out, profile, seeds, variants, folds, report_dir,
                config_cls=ScalingConfig, config_kw=kw)


@app.command()
def compound(tokens: StudyTokens = Path("runs/tokens"), run: StudyRun = Path("runs/eval"),
             out: Path = typer.Option(Path("runs/compound"), help="study folder (session stores, fold records, summary)"),
             profile: str = typer.Option(DEFAULT_PROFILE_NAME, help="ci | quick | paper (SCORE's recipe, session size)"),
             seeds: StudySeeds = "0", variants: StudyVariants = "full", folds: StudyFolds = "all",
             session_seed: int = typer.Option(1, help="campaign seed of the independent session (not 0)"),
             severity: int = typer.Option(1, help="acquisition setting of the fault pairs (1 or 2)"),
             pairs: Optional[str] = typer.Option(None, help="only these pairs, e.g. 'blockage1+degradation1,"
                                                             "vibration1+misalignment1' (default: all six)"),
             commission: int = typer.Option(3, help="session healthy windows that re-centre the commissioned readout"),
             frames: Optional[int] = typer.Option(None, help="frames per counterfactual recording (default: the "
                                                              "profile's)"),
             workers: int = typer.Option(0, help="front-end processes (0 = all cores)"),
             report_dir: StudyReportDir = None) -> None:
    """Simultaneous faults beyond the paper: SCORE's fold models on one fault and on two faults at once."""
    from .protocol.compound import CompoundConfig, run_compound

    kw = dict(session_seed=session_seed, severity=severity, commission_windows=commission, frames=frames,
              pairs=None if pairs is None else tuple(tuple(p.split("+")) for p in pairs.split(",")))
    with _progress(to_stderr=True) as p:
        _fold_study(run_compound, "compound", tokens, run, out, profile, seeds, variants, folds, report_dir,
                    config_cls=CompoundConfig, config_kw=kw, workers=_workers(workers),
                    store_progress=_RecordingBars(p, "session"))


@app.command(name="detector-study")
def detector_study(entry: list[str] = typer.Option(..., "--entry", help="NAME=RUN_DIR,TOKEN_DIR, repeatable; the "
                                                    "first is the reference (the paper's detector settings)"),
                   method: str = typer.Option("score[variant=physical_only]", help="method label of the rows"),
                   seeds: str = typer.Option("0,1,2", help="comma-separated seeds that every entry ran"),
                   out: Path = typer.Option(Path("runs/detector"), help="folder for detector.json and "
                                                                      "detector.section.md"),
                   report_dir: Optional[Path] = typer.Option(None, help="also copy detector.section.md here")) -> None:
    """Detector settings beyond the paper: the protocol on tokens extracted with other detector settings
    (`extract --frontend`), against the paper's settings, over the same seeds."""
    from .errors import DataError
    from .protocol.detector_study import run_detector_study, section_markdown

    entries = []
    for item in entry:
        name, eq, paths = item.partition("=")
        run_dir, comma, token_dir = paths.partition(",")
        if not (eq and comma and name.strip() and run_dir and token_dir):
            raise typer.BadParameter(f"--entry takes NAME=RUN_DIR,TOKEN_DIR; got {item!r}")
        entries.append((name.strip(), Path(run_dir), Path(token_dir)))
    try:
        summary = run_detector_study(entries, method, _int_list(seeds, "--seeds"), out)
    except DataError as exc:
        raise typer.BadParameter(str(exc))
    _emit_section(section_markdown(summary["rows"], method), report_dir, "detector.section.md")


@app.command(name="session-ranking")
def session_ranking(entry: list[str] = typer.Option(..., "--entry", help="NAME=RUN_DIR, repeatable, at least two: "
                                                     "one evaluate run or archive per independent session"),
                    seeds: str = typer.Option("0", help="comma-separated seeds; a method enters a session's column "
                                                        "only when every one of them covers every fold there"),
                    out: Path = typer.Option(Path("runs/session_ranking"), help="folder for session_ranking.json "
                                                                              "and session_ranking.section.md"),
                    report_dir: Optional[Path] = typer.Option(None, help="also copy session_ranking.section.md "
                                                                         "here")) -> None:
    """Rankings across sessions beyond the paper: each method's 10-frame recall on independent sessions, its
    spread over sessions beside its spread over seeds, and how far the sessions agree on the order."""
    from .errors import DataError
    from .protocol.session_ranking import run_session_ranking, section_markdown

    entries = []
    for item in entry:
        name, eq, run_dir = item.partition("=")
        if not (eq and name.strip() and run_dir):
            raise typer.BadParameter(f"--entry takes NAME=RUN_DIR; got {item!r}")
        entries.append((name.strip(), Path(run_dir)))
    try:
        summary = run_session_ranking(entries, _int_list(seeds, "--seeds"), out)
    except (DataError, ValueError) as exc:
        raise typer.BadParameter(str(exc))
    _emit_section(section_markdown(summary), report_dir, "session_ranking.section.md")


@app.command()
def antennas(input: Path = typer.Option(..., "--input", help="raw input with a 'healthy' recording: campaign "
                                                              "folder, IQ store, TI capture folder"),
             out: Path = typer.Option(Path("runs/antennas"), help="study folder (level caches, summary)"),
             window: int = typer.Option(10, help="frames per evidence window"),
             threshold_db: float = typer.Option(3.0, help="deficit (dB below the healthy reference) that flags "
                                                          "an antenna"),
             max_frames: Optional[int] = typer.Option(None, help="only the first N frames of each recording"),
             tokens: Optional[Path] = typer.Option(None, help="token stores extracted from INPUT: their antenna "
                                                              "levels are used instead of reading the raw frames"),
             workers: int = typer.Option(0, help="reading processes"),
             radr_key: list[str] = typer.Option([], "--radr-key", help=RADR_KEY_HELP)) -> None:
    """Per-antenna evidence beyond the paper: which receivers and transmitters read below the healthy
    reference, scored against the known covered antennas."""
    from .errors import DataError
    from .io.stores import load_frameset
    from .pipeline import open_source, source_identity
    from .protocol.antennas import run_antenna_study, section_markdown

    _check_window(window)
    try:
        source = open_source(input, radr_keys=_radr_keys(radr_key))
        frames = load_frameset(tokens) if tokens is not None else None
        with _progress(to_stderr=True) as p:
            result = run_antenna_study(source, source_identity(source), out, window, threshold_db, max_frames=max_frames,
                                       workers=_workers(workers), progress=_RecordingBars(p, "antenna levels"),
                                       frames=frames)
    except DataError as exc:
        raise typer.BadParameter(str(exc))
    _emit_section(section_markdown(result), None, "antennas.section.md")
    console.print(f"summary [bold]{out / 'antennas.json'}[/bold]")


# --------------------------------------------------------------------------- a model to take home
@app.command()
def train(recordings: Path = typer.Option(..., "--recordings", help="token-store folder, or any raw input"),
          out: Path = typer.Option(Path("runs/bundle"), help="bundle folder"),
          profile: str = typer.Option(DEFAULT_PROFILE_NAME, help="ci | quick | paper"),
          seed: int = typer.Option(0, help="training seed"),
          workers: int = typer.Option(0, help="front-end processes when RECORDINGS is raw input"),
          readout: str = typer.Option("score", help="score: SCORE's directional readout (the paper's); fused: beyond "
                                                    "the paper, the mean of SCORE's cosines and those of the raw "
                                                    "readout on the same standardised coordinates (no encoder), the "
                                                    "report's late fusion"),
          radr_key: list[str] = typer.Option([], "--radr-key", help=RADR_KEY_HELP)) -> None:
    """Fit SCORE on every given recording and save encoder, standardiser and centres (safetensors + JSON), and the
    evidence channel's antenna reference from the healthy frames' levels."""
    from .dsp.frontend import recorded_config
    from .methods.base import FitData
    from .methods.fit_device import fit_device
    from .methods.score.bundle import save_bundle
    from .methods.score.fused import READOUTS, FusedScore
    from .methods.score.method import ScoreMethod
    from .pipeline import open_frames
    from .protocol.windows import CENTRE_WINDOW, make_windows, window_labels
    from .recordings import FAULT_NAMES

    _check_profile(profile)
    if readout not in READOUTS:
        raise typer.BadParameter(f"--readout must be one of {', '.join(READOUTS)}; got {readout!r}")
    fit_device()                             # a bad SCORELM_DEVICE is refused before the input is read
    with _progress() as p:
        frames = open_frames(recordings, workers=_workers(workers), progress=_RecordingBars(p, "front end"),
                             radr_keys=_radr_keys(radr_key))
    windows = make_windows(frames, CENTRE_WINDOW)
    labels = window_labels(frames, windows)
    missing = [n for c, n in zip(range(1, 5), FAULT_NAMES) if not (labels == c).any()]
    if missing or not (labels == 0).any():
        raise typer.BadParameter(f"{recordings}: SCORE's readout needs ten-frame windows of healthy and of all four "
                                 f"faults; none for {', '.join(missing + ([] if (labels == 0).any() else ['healthy']))}")
    m = ScoreMethod(profile=profile)
    with _progress() as p:
        task = p.add_task("pretraining", total=m.config.pretrain.epochs)
        m.progress = lambda epoch, n_epochs, stats: p.update(task, completed=epoch,
                                                             description=f"pretraining (loss {stats.get('loss', float('nan')):.3f})")
        data = FitData(frames, windows, labels)
        m.fit(data, seed)
    model = FusedScore.fit(m, data) if readout == "fused" else m
    save_bundle(model, out, frontend=recorded_config(frames.meta))
    kind = "SCORE + raw readout (fused)" if readout == "fused" else "SCORE"
    console.print(f"{kind} bundle ({model.n_inference_params():,} inference coefficients, {len(windows)} ten-frame "
                  f"windows from {len(frames.recordings())} recordings) written to [bold]{out}[/bold]")
    from .errors import DataError
    from .methods.score.bundle import remove_antenna_reference, save_antenna_reference
    from .protocol.antennas import reference_from_frames

    try:
        ref = reference_from_frames(frames, where=str(recordings))
        why = "the input has no healthy recording"
    except DataError as exc:
        ref, why = None, str(exc)
    if ref is None:
        remove_antenna_reference(out)          # a reference of an earlier fit must not outlive it
        console.print(f"no antenna reference: {why}")
        return
    save_antenna_reference(ref, out)
    console.print(f"antenna reference ({ref.n_frames} healthy frames, {ref.n_rx} receivers, {ref.n_tx} "
                  f"transmitters, flag above {ref.threshold_db:.0f} dB) written to [bold]{out}[/bold]")


def _diagnose_rows(bundle: Path, input: Path, window: int, workers: int, recording: Optional[str] = None,
                   quiet: bool = False, antennas: bool = True, radr_keys: Optional[dict] = None):
    """Per-window rows; with ``antennas``, a bundle antenna reference and frames with levels, each row also
    carries the evidence channel's per-antenna deficits (``"antennas"``)."""
    import numpy as np

    from .methods.score.bundle import bundle_frontend, load_antenna_reference, load_bundle
    from .methods.score.fused import FusedScore
    from .methods.score.readout import certified_radius, margins
    from .pipeline import open_frames
    from .protocol.windows import make_windows
    from .recordings import FAULT_NAMES

    m = load_bundle(bundle)
    fe_config = bundle_frontend(bundle)             # raw input runs through the front end the bundle was fitted on
    ref = load_antenna_reference(bundle) if antennas else None
    recs = [recording] if recording else None
    with _progress(to_stderr=quiet) as p:   # raw input: one read of each frame feeds tokens and antenna levels
        frames = open_frames(input, workers=_workers(workers), progress=_RecordingBars(p, "front end"),
                             recordings=recs, n_bins=None if ref is None else ref.n_bins, fe_config=fe_config,
                             radr_keys=radr_keys)
    if ref is not None and frames.antenna_levels is None:
        ref = None                          # token stores written before the stores held levels
        if not quiet:
            console.print("[yellow]no antenna evidence: these token stores carry no per-antenna levels of this "
                          "definition; extract them again (or diagnose the raw input)[/yellow]")
    rows = []
    for rec in frames.recordings():
        sub = frames.subset(frames.of_recording(rec))
        wins = make_windows(sub, window)
        if not wins:
            rows.append({"recording": rec, "error": f"no valid {window}-frame window "
                                                    f"({int(sub.quality.sum())}/{len(sub)} frames pass the quality check)"})
            continue
        parts = m.part_scores(sub, wins) if isinstance(m, FusedScore) else None
        s = m.scores(sub, wins) if parts is None else FusedScore.combine(*parts)
        lv = sub.antenna_levels if ref is not None else None

        def named(sc):
            return {FAULT_NAMES[c - 1]: float(v) for c, v in zip(m.classes, sc)}

        for j, (w, sc, mg, rad) in enumerate(zip(wins, s, margins(s), certified_radius(s))):
            row = {"recording": rec, "first_frame": int(sub.index[w[0]]), "frames": len(w),
                   "scores": named(sc),
                   "decision": FAULT_NAMES[int(m.classes[int(np.argmax(sc))]) - 1],
                   "margin": float(mg), "certified_radius": float(rad)}
            if parts is not None:               # the fused scores' two parts, each with its own decision
                row["readout"] = "fused"
                row["parts"] = {name: {"scores": named(p[j]), "decision": FAULT_NAMES[int(m.classes[int(np.argmax(p[j]))]) - 1]}
                                for name, p in zip(("score", "raw_readout"), parts)}
            if lv is not None:
                row["antennas"] = ref.window_evidence(lv[w])
            rows.append(row)
    return rows


@app.command()
def diagnose(input: Path = typer.Argument(..., help="TI capture folder, Rad-R cache, IQ store, campaign or token stores"),
             bundle: Path = typer.Option(Path("runs/bundle"), help="bundle from `scorelm train`"),
             window: int = typer.Option(10, help="frames per decision (1, 10, 50, 100)"),
             recording: Optional[str] = typer.Option(None, help="only this recording"),
             as_json: bool = typer.Option(False, "--json", help="print JSON instead of a table"),
             antennas: bool = typer.Option(True, help="per-antenna evidence (needs a bundle with an antenna "
                                                      "reference, and raw input or token stores with levels)"),
             workers: int = typer.Option(0, help="front-end processes"),
             radr_key: list[str] = typer.Option([], "--radr-key", help=RADR_KEY_HELP)) -> None:
    """Per-window fault scores, the decision, the top-two margin and the perturbation radius it certifies;
    with per-antenna levels, also the receivers and transmitters that read below the bundle's healthy reference."""
    from .errors import DataError

    _check_window(window)
    try:
        rows = _diagnose_rows(bundle, input, window, workers, recording, quiet=as_json, antennas=antennas,
                              radr_keys=_radr_keys(radr_key))
    except DataError as exc:
        raise typer.BadParameter(str(exc))
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    from .recordings import FAULT_NAMES

    evidence = any("antennas" in r for r in rows)
    fused = any("parts" in r for r in rows)
    kind = "SCORE + raw readout (fused)" if fused else "SCORE"
    t = Table(title=f"{kind} diagnosis ({window}-frame windows); radius = margin / 2 (Cauchy-Schwarz)")
    part_cols = ["SCORE alone", "raw readout alone"] if fused else []
    for c in ["recording", "first frame", *FAULT_NAMES, "decision", *part_cols, "margin", "radius",
              *(["RX below ref.", "TX below ref."] if evidence else [])]:
        t.add_column(c, justify="right")
    for r in rows:
        if "error" in r:
            t.add_row(r["recording"], "-", *["-"] * 4, r["error"], *["-"] * len(part_cols), "-", "-",
                      *(["-", "-"] if evidence else []))
            continue
        cells = [_antenna_cell(r["antennas"], side) for side in ("rx", "tx")] if evidence else []
        parts = [r["parts"][k]["decision"] for k in ("score", "raw_readout")] if fused else []
        t.add_row(r["recording"], str(r["first_frame"]), *[f"{r['scores'][f]:+.3f}" for f in FAULT_NAMES],
                  r["decision"], *parts, f"{r['margin']:.3f}", f"{r['certified_radius']:.3f}", *cells)
    console.print(t)
    if fused:
        console.print("Fused scores: the mean of SCORE's cosines and the raw readout's on the same standardised "
                      "coordinates (beyond the paper); the radius bounds a perturbation of both readouts' query "
                      "vectors at once.")
    console.print("SCORE has no Healthy output: its decision assumes a fault is present.")
    if evidence:
        console.print("RX/TX below ref.: antennas (1-based) reading more than the bundle's threshold below its "
                      "healthy reference, with the range of their deficits in dB; measured evidence, independent "
                      "of the decision.")


def _antenna_cell(evidence: dict, side: str) -> str:
    """'2,3,4 (20-24 dB)' for one side of a window's antenna evidence, or 'none'."""
    k = sorted(evidence[f"attenuated_{side}"])
    if not k:
        return "none"
    d = [evidence[f"deficit_{side}_db"][i - 1] for i in k]
    return f"{','.join(map(str, k))} ({min(d):.0f}-{max(d):.0f} dB)"


# --------------------------------------------------------------------------- language
@lm_app.command("info")
def lm_info_cmd(backbone: Optional[str] = typer.Option(None, help="local path or hub id (default: offline SmolLM2)"),
                projector: str = typer.Option("mlp", help="mlp | linear")) -> None:
    """Trainable projector and LoRA parameter counts for a backbone."""
    from .language.backbone import load_backbone
    from .language.projector import ProjectorConfig, ScoreProjector, parameter_count
    from .language.train import LMTrainConfig, attach_adapter, release_adapter

    bb = load_backbone(backbone)
    proj = ScoreProjector(ProjectorConfig(bb.d_model, kind=projector))
    attach_adapter(bb, "info", LMTrainConfig())
    lora = sum(p.numel() for n, p in bb.peft.named_parameters() if "lora_" in n)
    release_adapter(bb, "info")
    t = Table(title=f"Trainable alignment parameters ({bb.spec.key}, d_model {bb.d_model})")
    t.add_column("module"), t.add_column("parameters", justify="right")
    t.add_row(f"projector ({projector}, 4 -> 5 x {bb.d_model})", f"{parameter_count(proj):,}")
    t.add_row("LoRA (rank 8, alpha 32, attention + MLP projections)", f"{lora:,}")
    t.add_row("total", f"{parameter_count(proj) + lora:,}")
    console.print(t)


@lm_app.command("evaluate")
def lm_evaluate(run: Path = typer.Option(Path("runs/eval"), help="radar run folder with SCORE primary records"),
                out: Optional[Path] = typer.Option(None, help="language output folder (default RUN/language)"),
                backbone: Optional[str] = typer.Option(None, help="local path or hub id (default: offline SmolLM2)"),
                profile: str = typer.Option(DEFAULT_PROFILE_NAME, help="ci | quick | paper"),
                seed: int = typer.Option(0, help="SCORE seed whose fold models are frozen"),
                projector_study: bool = typer.Option(False, help="also run the five-variant projector study"),
                projector_variants: str = typer.Option("paper", help="the projector study's variants: 'paper' (its "
                                                                     "five) or comma-separated TRANSFORM-KIND, e.g. "
                                                                     "standardised-mlp,raw-mlp (transforms raw, "
                                                                     "softmax, sigmoid, and standardised beyond the "
                                                                     "paper; kinds mlp, linear)"),
                projector_only: bool = typer.Option(False, help="beyond the paper: also train each fold's projector "
                                                                "alone (adapter untrained) and answer the same "
                                                                "questions, the separately trained projector-only "
                                                                "comparison of the paper's Discussion"),
                maintenance: bool = typer.Option(True, help="run the maintenance evaluation (off: only the "
                                                            "projector study and/or the confirmation set)"),
                confirmation: bool = typer.Option(False, help="beyond the paper: also answer the untouched "
                                                              "confirmation set (75 questions on 24 further windows, "
                                                              "wordings used nowhere else) with the same fold "
                                                              "interfaces"),
                transform: str = typer.Option("raw", help="score transform of the maintenance interface: raw (the "
                                                          "paper's), softmax, sigmoid, or standardised (beyond the "
                                                          "paper); give each transform its own --out"),
                rank_study: bool = typer.Option(False, help="beyond the paper: retrain each fold's interface at every "
                                                            "--ranks LoRA rank, alpha / r, windows, updates and "
                                                            "projector unchanged (the isolated rank ablation the "
                                                            "paper's Discussion says its rank-eight revision is not)"),
                ranks: str = typer.Option("2,4,8,16", help="the rank study's LoRA ranks, comma-separated"),
                rank_questions: str = typer.Option("diagnosis", help="the rank study's questions: diagnosis (the "
                                                                     "projector study's 25) or maintenance (the 75)")
                ) -> None:
    """Train each fold's interface and answer the 75 maintenance questions (adapted, LoRA removed,
    renderer, guarded); optionally the projector study, the confirmation set and the rank study.
    Resumes from saved fold checkpoints and answers."""
    from .language.backbone import load_backbone
    from .language.evaluate import (PROJECTOR_ONLY, PROJECTOR_VARIANTS, RANK_QUESTION_SETS, VARIANTS,
                                    LanguageEvalConfig, rank_train_config, run_confirmation_evaluation,
                                    run_maintenance_evaluation, run_projector_study, run_rank_study)
    from .language.projector import KINDS, TRANSFORMS, ProjectorConfig
    from .language.radar_link import fold_windows_from_run
    from .language.train import LMTrainConfig

    _check_profile(profile)
    out = out or Path(run) / "language"
    fw = fold_windows_from_run(run, seed)
    ecfg = LanguageEvalConfig.for_profile(profile)
    tcfg = LMTrainConfig.for_profile(profile)
    if not (maintenance or projector_study or confirmation or rank_study):
        raise typer.BadParameter("nothing to run: give --maintenance, --projector-study, --confirmation and/or "
                                 "--rank-study")
    rank_list = _int_list(ranks, "--ranks")
    if len(set(rank_list)) != len(rank_list):
        raise typer.BadParameter(f"--ranks must be distinct; got {ranks!r}")
    if rank_questions not in RANK_QUESTION_SETS:
        raise typer.BadParameter(f"--rank-questions must be one of {RANK_QUESTION_SETS}; got {rank_questions!r}")
    try:
        for r in rank_list:
            rank_train_config(tcfg, r)
    except ValueError as exc:
        raise typer.BadParameter(f"--ranks: {exc}")
    study = PROJECTOR_VARIANTS if projector_variants == "paper" else \
        tuple(tuple(v.strip().rsplit("-", 1)) for v in projector_variants.split(","))
    if any(len(v) != 2 or v[0] not in TRANSFORMS or v[1] not in KINDS for v in study):
        raise typer.BadParameter(f"--projector-variants must be 'paper' or TRANSFORM-KIND pairs with transforms "
                                 f"{TRANSFORMS} and kinds {KINDS}; got {projector_variants!r}")
    if transform not in TRANSFORMS:
        raise typer.BadParameter(f"--transform must be one of {TRANSFORMS}; got {transform!r}")
    bb = load_backbone(backbone)
    pcfg = ProjectorConfig(bb.d_model, transform=transform)
    say = lambda msg: console.print(msg)
    variants = VARIANTS + ((PROJECTOR_ONLY,) if projector_only else ())
    summary = run_maintenance_evaluation(bb, fw, out, tcfg, ecfg, pcfg, variants=variants, progress=say) \
        if maintenance else None
    if projector_study:
        run_projector_study(bb, fw, out, tcfg, ecfg, variants=study, progress=say, maintenance_config=pcfg)
    if confirmation:
        run_confirmation_evaluation(bb, fw, out, tcfg, ecfg, pcfg, progress=say)
    if rank_study:
        run_rank_study(bb, fw, out, tcfg, ecfg, ranks=rank_list, proj_config=pcfg, questions=rank_questions,
                       progress=say)
    console.print((Path(out) / "language_tables.md").read_text())
    for v, s in (summary["variants"] if summary else {}).items():
        if v == "guarded":
            console.print(f"guard fired on {s.get('guard_fired', '?')} answers")


@app.command()
def ask(input: Path = typer.Argument(..., help="recording input (as for diagnose)"),
        question: str = typer.Argument(..., help="the operator's question (no fault names needed)"),
        bundle: Path = typer.Option(Path("runs/bundle"), help="SCORE bundle"),
        interface: Path = typer.Option(..., help="trained language interface folder (from lm evaluate / demo)"),
        backbone: Optional[str] = typer.Option(None, help="the backbone the interface was trained on"),
        recording: Optional[str] = typer.Option(None, help="recording to diagnose (default: the first)"),
        first_frame: Optional[int] = typer.Option(None, help="window's first frame index (default: the first window)"),
        max_new_tokens: int = typer.Option(384, help="generation cap"),
        workers: int = typer.Option(0, help="front-end processes"),
        radr_key: list[str] = typer.Option([], "--radr-key", help=RADR_KEY_HELP)) -> None:
    """Diagnose one ten-frame window and answer one operator question, guarded."""
    import numpy as np

    from .language.backbone import load_backbone
    from .language.generate import generate_answer
    from .language.guard import guard_answer
    from .language.prompts import check_prompt_clean
    from .language.train import load_interface, read_interface_meta
    from .recordings import FAULT_NAMES

    check_prompt_clean(question)
    read_interface_meta(interface)              # a missing or partial checkpoint is named before any long step
    rows = [r for r in _diagnose_rows(bundle, input, 10, workers, recording, radr_keys=_radr_keys(radr_key))
            if "error" not in r]
    if first_frame is not None:
        rows = [r for r in rows if r["first_frame"] == first_frame]
    if not rows:
        raise typer.BadParameter("no valid ten-frame window matches the request")
    r = rows[0]
    scores = np.array([r["scores"][f] for f in FAULT_NAMES], np.float32)
    decision = FAULT_NAMES.index(r["decision"]) + 1
    iface = load_interface(interface, load_backbone(backbone))
    ans = generate_answer(iface, scores, question, max_new_tokens)
    g = guard_answer(ans.text, decision, question)
    kind = "fused (SCORE + raw readout)" if r.get("readout") == "fused" else "SCORE"
    console.print(f"window {r['recording']} from frame {r['first_frame']}: {kind} decision {r['decision']} "
                  f"(margin {r['margin']:.3f})")
    if r.get("readout") == "fused":
        console.print("[yellow]the language interface reads these fused scores as it reads SCORE's cosines (same "
                      "range, one per fault); it was trained on SCORE's own, and the guard keeps the decision[/yellow]")
    console.print(g.text)
    if g.fired:
        console.print(f"[yellow](generated answer replaced by the deterministic guidance: {'; '.join(g.reasons)})[/yellow]")
    if "antennas" in r:
        from .language.renderer import evidence_step

        step = evidence_step(decision, r["antennas"])
        if step:
            console.print(f"[bold]measured, not generated:[/bold] {escape(step)}")


# --------------------------------------------------------------------------- demo
@app.command()
def demo(profile: str = typer.Option(DEFAULT_PROFILE_NAME, help="ci | quick | paper"),
         out: Path = typer.Option(Path("runs/demo"), help="output folder"),
         seed: int = typer.Option(0, help="campaign and model seed"),
         workers: int = typer.Option(0, help="processes (0 = all cores)"),
         language: bool = typer.Option(True, help="run the language step")) -> None:
    """Main job: simulate -> extract -> summary and figures -> antenna evidence -> SCORE on all folds -> capture
    geometry -> simultaneous faults -> report -> language."""
    from .pipeline import extract_tokens, write_campaign, load_campaign

    _check_profile(profile)
    out = Path(out)
    t0 = time.perf_counter()
    console.rule(f"[bold]SCORE-LM demo[/bold] (profile {profile}, seed {seed})")
    write_campaign(out / "campaign", profile, seed)
    src = load_campaign(out / "campaign")
    with _progress() as p:
        extract_tokens(src, out / "tokens", workers=_workers(workers), progress=_RecordingBars(p, "simulate+extract"))
    console.print(f"front end done in {time.perf_counter() - t0:.0f} s")
    _print_summary(out / "tokens", out / "figures")
    from .io.stores import load_frameset
    from .protocol.antennas import run_antenna_study

    tokens = load_frameset(out / "tokens")     # its stores carry the levels: no second read of the raw frames
    ant = run_antenna_study(src, src.identity(), out / "eval" / "antennas", frames=tokens)
    from .protocol.antennas import headline

    console.print(headline(ant))
    try:
        from .methods import registry

        registry.get("score")
    except (KeyError, ImportError):
        console.print("[yellow]SCORE is not available in this build; stopping after the front end[/yellow]")
        return
    run_evaluation(["score"], out / "tokens", out / "eval", profile, [seed], ["primary"],
                   executor="process" if _workers(workers) > 1 else "local", workers=_workers(workers))
    from .protocol.geometry import GeometryConfig, headline as geometry_headline, run_geometry

    console.print(geometry_headline(run_geometry(tokens, [GeometryConfig(profile)], [seed],
                                                 out / "eval" / "geometry", out / "eval" / "encoder_cache")))
    _demo_compound(tokens, out, profile, seed, workers)
    from .protocol.report import write_report

    console.print(f"report: [bold]{write_report(out / 'eval', out / 'report')}[/bold]")
    if language:
        _demo_language(out, profile, seed)
    console.print(f"demo finished in {time.perf_counter() - t0:.0f} s; results in [bold]{out}[/bold]")


def _demo_compound(tokens, out: Path, profile: str, seed: int, workers: int) -> None:
    """The demo's simultaneous-fault step: blockage1 and degradation1, alone and together, on an independent
    session, scored by the fresh fold encoders and read by the evidence channel."""
    from .protocol.compound import CompoundConfig, headline, run_compound

    # a ci recording holds two ten-frame windows: one commissions, one is scored
    cfg = CompoundConfig(profile, pairs=(("blockage1", "degradation1"),), commission_windows=1 if profile == "ci" else 3)
    with _progress() as p:
        summary = run_compound(tokens, [cfg], [seed], out / "eval" / "compound", out / "eval" / "encoder_cache",
                               workers=_workers(workers), store_progress=_RecordingBars(p, "compound session"))
    console.print(headline(summary))
    done = json.loads((out / "eval" / "compound" / "compound.json").read_text())
    for name, per in done.get("guidance_names_both", {}).items():
        v = per["source"]
        console.print(f"{name}: both faults named by the scores alone {100 * v['scores_top2']:.0f} %, with the "
                      f"evidence step {100 * v['with_evidence']:.0f} % of windows")


def _demo_language(out: Path, profile: str, seed: int) -> None:
    try:
        from .language.demo import run_language_demo
    except ImportError as exc:
        console.print(f"[yellow]language step unavailable: {exc}[/yellow]")
        return
    run_language_demo(out, profile, seed, console)


def main() -> None:  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
