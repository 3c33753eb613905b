"""The demo's language step: train one fold's interface briefly and answer one operator question.

The fold's frozen SCORE scores come from the demo's own sweep records; the backbone is the
offline SmolLM2-135M-Instruct (or ``--backbone``). The full 75-question evaluation is
``scorelm lm evaluate``.
"""
from __future__ import annotations

import time
from pathlib import Path

from ..recordings import FAULT_NAMES, FAULT_RECORDINGS

DEMO_UPDATES = 12     # optimizer updates of the demo's single fold (the paper's recipe has 120)


def run_language_demo(out: Path, profile: str, seed: int, console, backbone: str | None = None,
                      fold: int = 0) -> dict:
    from .backbone import load_backbone
    from .evaluate import LanguageEvalConfig, fit_or_load, prepare
    from .generate import generate_answer
    from .guard import guard_answer
    from .judge import judge_fault
    from .projector import ProjectorConfig
    from .radar_link import fold_windows_from_run
    from .train import LMTrainConfig, lm_info

    out = Path(out)
    console.rule("language step")
    t0 = time.perf_counter()
    bb = load_backbone(backbone)
    console.print(f"backbone {bb.spec.key} (d_model {bb.d_model}) loaded in {time.perf_counter() - t0:.0f} s")
    fw = fold_windows_from_run(out / "eval", seed)
    ecfg = LanguageEvalConfig.for_profile(profile, n_folds=len(FAULT_RECORDINGS))
    from dataclasses import replace

    ecfg = replace(ecfg, folds=(fold,), n_questions=min(ecfg.n_questions, 3), n_diagnosis=min(ecfg.n_diagnosis, 3))
    prep = prepare(fw, ecfg)
    # the demo trains briefly (at most DEMO_UPDATES); `scorelm lm evaluate` runs the profile's full recipe
    tcfg = LMTrainConfig.for_profile(profile)
    tcfg = replace(tcfg, max_updates=min(tcfg.n_updates(len(prep.train_windows[fold]) * 6), DEMO_UPDATES))
    pcfg = ProjectorConfig(bb.d_model)
    with console.status(f"training fold {fold} ({FAULT_RECORDINGS[fold]}-excluded) interface, "
                        f"{tcfg.n_updates(len(prep.train_windows[fold]) * 6)} updates"):
        iface = fit_or_load(bb, prep.train_windows[fold], pcfg, tcfg, out / "language" / f"fold{fold}", f"fold{fold}")
    info = lm_info(iface)
    q = prep.questions[0]
    ans = generate_answer(iface, q.window.scores, q.text, ecfg.max_new_tokens)
    g = guard_answer(ans.text, q.window.decision, q.text)
    judged = judge_fault(ans.text)
    console.print(f"[bold]window[/bold] {q.window.recording} {q.window.window_id}: annotation "
                  f"{FAULT_NAMES[q.window.annotation - 1]}, SCORE decision {FAULT_NAMES[q.window.decision - 1]}, "
                  f"scores {[round(float(s), 3) for s in q.window.scores]}")
    console.print(f"[bold]question[/bold] {q.text}")
    console.print(f"[bold]answer[/bold] ({ans.n_new_tokens} tokens, {ans.seconds:.1f} s{', capped' if ans.capped else ''}, "
                  f"judged {judged.label and FAULT_NAMES[judged.label - 1] or judged.status}) {ans.text}")
    if g.fired:
        console.print(f"[yellow]guard fired ({'; '.join(g.reasons)}); deterministic guidance:[/yellow] {g.text}")
    iface.release()
    return {"info": info, "answer": ans.text, "guard_fired": g.fired}
