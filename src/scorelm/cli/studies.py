"""The studies beyond the paper: ``sessions``, ``severity``, ``geometry``, ``scaling``, ``compound``,
``detector-study``, ``session-ranking`` and ``antennas``."""
from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from ..profiles import DEFAULT_PROFILE_NAME
from .common import (RADR_KEY_HELP, _RecordingBars, _check_profile, _check_window, _emit_section, _fold_targets, _int_list,
                     _progress, _radr_keys, _workers, app, console, err_console)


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
    from ..methods.score.healthy_gate import GateConfig
    from ..protocol.sessions import SessionPaths, SessionsConfig, run_sessions
    from ..protocol.sessions_summary import section_markdown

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
    from ..protocol.severity import run_severity

    _fold_study(run_severity, "severity", tokens, run, out, profile, seeds, variants, folds, report_dir)


def _fold_study(run_study, name: str, tokens: Path, run: Path, out: Path, profile: str, seeds: str, variants: str,
                folds: str, report_dir: Optional[Path], config_cls=None, config_kw: Optional[dict] = None,
                **study_kw) -> None:
    """A per-fold study over SCORE's fold models (``protocol.fold_study``): run it, print and copy its section.

    ``config_cls`` (default FoldStudyConfig) takes ``config_kw`` besides profile and variant; ``study_kw``
    go to ``run_study``."""
    from ..io.stores import load_frameset
    from ..protocol.fold_study import FoldStudyConfig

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
    from ..protocol.geometry import run_geometry

    _fold_study(run_geometry, "geometry", tokens, run, out, profile, seeds, variants, folds, report_dir)


@app.command()
def scaling(tokens: StudyTokens = Path("runs/tokens"), run: StudyRun = Path("runs/eval"),
            out: StudyOut = Path("runs/scaling"), profile: StudyProfile = DEFAULT_PROFILE_NAME,
            seeds: StudySeeds = "0", variants: StudyVariants = "full", folds: StudyFolds = "all",
            scales: Optional[str] = typer.Option(None, help="comma-separated lengths, in units of the twin's input "
                                                            "displacement (default 0.5,0.75,1,1.25,1.5,2)"),
            report_dir: StudyReportDir = None) -> None:
    """Length against direction beyond the paper: does the encoder keep a fault's direction when its input displacement is scaled?"""
    from ..protocol.scaling import ScalingConfig, run_scaling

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
    from ..protocol.compound import CompoundConfig, run_compound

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
    from ..errors import DataError
    from ..protocol.detector_study import run_detector_study, section_markdown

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
    from ..errors import DataError
    from ..protocol.session_ranking import run_session_ranking, section_markdown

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
    from ..errors import DataError
    from ..io.stores import load_frameset
    from ..pipeline import open_source, source_identity
    from ..protocol.antennas import run_antenna_study, section_markdown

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
