"""``scorelm lm info`` and ``lm evaluate``: the score-to-language interface."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from ..profiles import DEFAULT_PROFILE_NAME
from .common import _check_profile, _int_list, console, lm_app


# --------------------------------------------------------------------------- language
@lm_app.command("info")
def lm_info_cmd(backbone: Optional[str] = typer.Option(None, help="local path or hub id (default: offline SmolLM2)"),
                projector: str = typer.Option("mlp", help="mlp | linear")) -> None:
    """Trainable projector and LoRA parameter counts for a backbone."""
    from ..language.backbone import load_backbone
    from ..language.projector import ProjectorConfig, ScoreProjector, parameter_count
    from ..language.train import LMTrainConfig, attach_adapter, release_adapter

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
    from ..language.backbone import load_backbone
    from ..language.evaluate import (PROJECTOR_ONLY, PROJECTOR_VARIANTS, RANK_QUESTION_SETS, VARIANTS,
                                    LanguageEvalConfig, rank_train_config, run_confirmation_evaluation,
                                    run_maintenance_evaluation, run_projector_study, run_rank_study)
    from ..language.projector import KINDS, TRANSFORMS, ProjectorConfig
    from ..language.radar_link import fold_windows_from_run
    from ..language.train import LMTrainConfig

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
