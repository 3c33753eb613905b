"""``scorelm info``, ``simulate``, ``extract`` and ``summary``: the radar constants and the data stores."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from ..profiles import DEFAULT_PROFILE_NAME
from .common import RADR_KEY_HELP, _RecordingBars, _check_profile, _progress, _radr_keys, _workers, app, console


# --------------------------------------------------------------------------- info
@app.command()
def info(avx2_env: bool = typer.Option(False, "--avx2-env", help="only print the shell exports that hold this "
                                       "machine to AVX2 numerics (nothing on a machine without AVX-512); "
                                       "eval them before simulate/extract/evaluate to regenerate an AVX2 "
                                       "machine's campaign identity")) -> None:
    """Radar constants, token layout and model parameter counts."""
    if avx2_env:
        import shlex

        from ..numerics import avx2_environment

        for k, v in avx2_environment().items():
            typer.echo(f"export {k}={shlex.quote(v)}")
        return
    from ..radar import DEFAULT_GEOMETRY as g, DEFAULT_PROFILE as p, TokenLayout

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
    from ..numerics import numerics

    t = Table(title="Numerics of this machine (set the last bits of simulated and extracted data) and the code")
    t.add_column("item"), t.add_column("value")
    for k, v in numerics().items():
        t.add_row(k, " ".join(v) if isinstance(v, list) else str(v))
    from ..provenance import code_version

    for k, v in code_version().items():            # job records carry both, as "numerics" and "code"
        t.add_row(f"code {k}", str(v))
    import torch

    from ..errors import ConfigError
    from ..methods.fit_device import ENV, fit_device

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
        from ..methods.score.encoder import VARIANTS, EncoderConfig, ScoreEncoder, count_parameters
        from ..radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE, TokenLayout as _TL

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
        from ..methods import registry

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
    from ..overrides import apply_overrides, parse_assignments
    from ..pipeline import write_campaign
    from ..simulate.campaign import CampaignConfig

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
    from ..dsp.frontend import FrontEndConfig
    from ..overrides import apply_overrides, parse_assignments
    from ..pipeline import extract_tokens, open_source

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
    from ..io.stores import load_frameset
    from ..summary import rd_figure, recording_summary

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
