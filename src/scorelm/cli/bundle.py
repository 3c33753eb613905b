"""A model to take home: ``scorelm train``, ``diagnose`` and ``ask``."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer
from rich.markup import escape
from rich.table import Table

from ..profiles import DEFAULT_PROFILE_NAME
from .common import (RADR_KEY_HELP, _RecordingBars, _check_profile, _check_window, _progress, _radr_keys, _workers, app,
                     console)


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
    from ..dsp.frontend import recorded_config
    from ..methods.base import FitData
    from ..methods.fit_device import fit_device
    from ..methods.score.bundle import save_bundle
    from ..methods.score.fused import READOUTS, FusedScore
    from ..methods.score.method import ScoreMethod
    from ..pipeline import open_frames
    from ..protocol.windows import CENTRE_WINDOW, make_windows, window_labels
    from ..recordings import FAULT_NAMES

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
    from ..errors import DataError
    from ..methods.score.bundle import remove_antenna_reference, save_antenna_reference
    from ..protocol.antennas import reference_from_frames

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

    from ..methods.score.bundle import bundle_frontend, load_antenna_reference, load_bundle
    from ..methods.score.fused import FusedScore
    from ..methods.score.readout import certified_radius, margins
    from ..pipeline import open_frames
    from ..protocol.windows import make_windows
    from ..recordings import FAULT_NAMES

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
    from ..errors import DataError

    _check_window(window)
    try:
        rows = _diagnose_rows(bundle, input, window, workers, recording, quiet=as_json, antennas=antennas,
                              radr_keys=_radr_keys(radr_key))
    except DataError as exc:
        raise typer.BadParameter(str(exc))
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    from ..recordings import FAULT_NAMES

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

    from ..language.backbone import load_backbone
    from ..language.generate import generate_answer
    from ..language.guard import guard_answer
    from ..language.prompts import check_prompt_clean
    from ..language.train import load_interface, read_interface_meta
    from ..recordings import FAULT_NAMES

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
        from ..language.renderer import evidence_step

        step = evidence_step(decision, r["antennas"])
        if step:
            console.print(f"[bold]measured, not generated:[/bold] {escape(step)}")
