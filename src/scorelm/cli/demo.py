"""``scorelm demo``: the main job end to end."""
from __future__ import annotations

import json
import time
from pathlib import Path

import typer

from ..profiles import DEFAULT_PROFILE_NAME
from .common import _RecordingBars, _check_profile, _progress, _workers, app, console
from .data import _print_summary
from .evaluation import run_evaluation


# --------------------------------------------------------------------------- demo
@app.command()
def demo(profile: str = typer.Option(DEFAULT_PROFILE_NAME, help="ci | quick | paper"),
         out: Path = typer.Option(Path("runs/demo"), help="output folder"),
         seed: int = typer.Option(0, help="campaign and model seed"),
         workers: int = typer.Option(0, help="processes (0 = all cores)"),
         language: bool = typer.Option(True, help="run the language step")) -> None:
    """Main job: simulate -> extract -> summary and figures -> antenna evidence -> SCORE on all folds -> capture
    geometry -> simultaneous faults -> report -> language."""
    from ..pipeline import extract_tokens, write_campaign, load_campaign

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
    from ..io.stores import load_frameset
    from ..protocol.antennas import run_antenna_study

    tokens = load_frameset(out / "tokens")     # its stores carry the levels: no second read of the raw frames
    ant = run_antenna_study(src, src.identity(), out / "eval" / "antennas", frames=tokens)
    from ..protocol.antennas import headline

    console.print(headline(ant))
    try:
        from ..methods import registry

        registry.get("score")
    except (KeyError, ImportError):
        console.print("[yellow]SCORE is not available in this build; stopping after the front end[/yellow]")
        return
    run_evaluation(["score"], out / "tokens", out / "eval", profile, [seed], ["primary"],
                   executor="process" if _workers(workers) > 1 else "local", workers=_workers(workers))
    from ..protocol.geometry import GeometryConfig, headline as geometry_headline, run_geometry

    console.print(geometry_headline(run_geometry(tokens, [GeometryConfig(profile)], [seed],
                                                 out / "eval" / "geometry", out / "eval" / "encoder_cache")))
    _demo_compound(tokens, out, profile, seed, workers)
    from ..protocol.report import write_report

    console.print(f"report: [bold]{write_report(out / 'eval', out / 'report')}[/bold]")
    if language:
        _demo_language(out, profile, seed)
    console.print(f"demo finished in {time.perf_counter() - t0:.0f} s; results in [bold]{out}[/bold]")


def _demo_compound(tokens, out: Path, profile: str, seed: int, workers: int) -> None:
    """The demo's simultaneous-fault step: blockage1 and degradation1, alone and together, on an independent
    session, scored by the fresh fold encoders and read by the evidence channel."""
    from ..protocol.compound import CompoundConfig, headline, run_compound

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
        from ..language.demo import run_language_demo
    except ImportError as exc:
        console.print(f"[yellow]language step unavailable: {exc}[/yellow]")
        return
    run_language_demo(out, profile, seed, console)
