"""Save and load a fitted SCORE (encoder + standardiser + directional readout).

A bundle is a folder with two files, never a pickle:

    weights.safetensors   encoder.<name> (its state dict), standardiser.mean / .scale (W,),
                          readout.mu0 (128,), readout.directions (4, 128)
    config.json           ScoreConfig, EncoderConfig, readout classes, seed, profile, format version,
                          and the front-end settings of the tokens it was fitted on (``frontend``;
                          bundles written before that field read as the paper's settings), and the
                          device that pretrained the encoder (``fit_device``; null in older bundles)
    (fused bundles)       raw_readout.mu0 (k,), raw_readout.directions (4, k): the raw readout beside
                          SCORE's (``fused.py``); config.json then says ``"readout": "fused"``
                          (bundles without the key read as ``"score"``, SCORE's readout alone)
    antennas.json         optional: the healthy per-antenna reference of the evidence channel
                          (:class:`scorelm.dsp.antennas.AntennaReference`), present when the
                          bundle was trained on raw input with IQ

Every file is written atomically (temporary file + rename).
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.numpy import load_file, save_file

from ...atomic import atomic_path, read_json, write_json
from ...errors import DataError
from .encoder import EncoderConfig, ScoreEncoder
from .fused import READOUTS, FusedScore
from .method import ScoreConfig, ScoreMethod
from .pretrain import Standardiser
from .readout import DirectionalReadout

if TYPE_CHECKING:
    from ...dsp.antennas import AntennaReference
    from ...dsp.frontend import FrontEndConfig

FORMAT = "scorelm.score.bundle/1"
WEIGHTS = "weights.safetensors"
CONFIG = "config.json"
ANTENNAS = "antennas.json"


def save_bundle(model: ScoreMethod | FusedScore, folder: str | Path, frontend: "FrontEndConfig | None" = None) -> Path:
    """Write ``model``'s fitted parts (a :class:`ScoreMethod`, or a :class:`FusedScore` with its raw readout)
    to ``folder``, with the front-end settings of the tokens it was fitted on (default: the paper's);
    returns the folder."""
    from ...dsp.frontend import FrontEndConfig

    fused = isinstance(model, FusedScore)
    method = model.score if fused else model
    method._check_fitted()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    tensors = {f"encoder.{k}": v.detach().cpu().numpy().copy() for k, v in method.encoder.state_dict().items()}
    tensors["standardiser.mean"] = method.standardiser.mean
    tensors["standardiser.scale"] = method.standardiser.scale
    tensors["readout.mu0"] = method.readout.mu0
    tensors["readout.directions"] = method.readout.directions
    if fused:
        tensors["raw_readout.mu0"] = model.raw.mu0
        tensors["raw_readout.directions"] = model.raw.directions
    with atomic_path(folder / WEIGHTS, ".safetensors.part") as tmp:
        save_file({k: np.ascontiguousarray(v) for k, v in tensors.items()}, str(tmp))
    write_json(folder / CONFIG, {"format": FORMAT, "profile": method.profile, "seed": method.seed,
                                 "score_config": method.config.to_dict(),
                                 "encoder_config": method.encoder.cfg.to_dict(),
                                 "classes": list(method.readout.classes),
                                 "frontend": (frontend or FrontEndConfig()).to_dict(),
                                 "fit_device": method.fitted_on,
                                 "readout": "fused" if fused else "score"})
    return folder


def bundle_frontend(folder: str | Path) -> "FrontEndConfig":
    """The front-end settings a bundle was fitted on: what its input must be extracted with."""
    from ...dsp.frontend import recorded_config

    path = Path(folder) / CONFIG
    if not path.is_file():
        raise DataError(path, "missing; expected a SCORE bundle folder written by save_bundle")
    meta = read_json(path, "a bundle config")
    try:
        return recorded_config(meta)
    except (TypeError, ValueError) as exc:
        raise DataError(path, f"front-end settings are not valid: {exc}") from None


def load_bundle(folder: str | Path) -> ScoreMethod | FusedScore:
    """Rebuild a fitted :class:`ScoreMethod` from :func:`save_bundle`'s folder, or a :class:`FusedScore`
    when the bundle carries the raw readout (``"readout": "fused"``)."""
    folder = Path(folder)
    cfg_path, w_path = folder / CONFIG, folder / WEIGHTS
    for p in (cfg_path, w_path):
        if not p.is_file():
            raise DataError(p, "missing; expected a SCORE bundle folder written by save_bundle")
    meta = read_json(cfg_path, "a bundle config")
    if meta.get("format") != FORMAT:
        raise DataError(cfg_path, f"format must be {FORMAT!r}; got {meta.get('format')!r}")
    readout = meta.get("readout", "score")            # bundles written before fused ones carry SCORE's alone
    if readout not in READOUTS:
        raise DataError(cfg_path, f"readout must be one of {READOUTS}; got {readout!r}")
    absent = [k for k in ("score_config", "profile", "encoder_config", "classes") if k not in meta]
    if absent:
        raise DataError(cfg_path, f"missing keys {absent}; expected a config written by save_bundle")
    try:
        tensors = load_file(str(w_path))
    except (OSError, SafetensorError) as exc:
        raise DataError(w_path, f"not readable as safetensors ({type(exc).__name__}: {exc})") from None
    raw_keys = ("raw_readout.mu0", "raw_readout.directions") if readout == "fused" else ()
    absent = [k for k in ("standardiser.mean", "standardiser.scale", "readout.mu0", "readout.directions", *raw_keys)
              if k not in tensors]
    if absent:
        raise DataError(w_path, f"missing tensors {absent}; expected the weights written by save_bundle")
    score_cfg = ScoreConfig.from_dict(meta["score_config"])
    method = ScoreMethod(profile=meta["profile"], variant=score_cfg.variant)
    method.config = score_cfg
    encoder = ScoreEncoder(EncoderConfig(**meta["encoder_config"]))
    state = {k[len("encoder."):]: torch.from_numpy(v) for k, v in tensors.items() if k.startswith("encoder.")}
    try:
        encoder.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise DataError(w_path, f"encoder weights do not match the saved encoder config: {exc}") from exc
    encoder.eval()
    method.encoder = encoder
    method.standardiser = Standardiser(tensors["standardiser.mean"], tensors["standardiser.scale"])
    method.readout = DirectionalReadout(tensors["readout.mu0"], tensors["readout.directions"],
                                        tuple(int(c) for c in meta["classes"]))
    method.seed = meta.get("seed")
    method.fitted_on = meta.get("fit_device")          # None for a bundle written before it was recorded
    if readout == "score":
        return method
    try:
        return FusedScore(method, DirectionalReadout(tensors["raw_readout.mu0"], tensors["raw_readout.directions"],
                                                     method.readout.classes))
    except ValueError as exc:
        raise DataError(w_path, f"the raw readout does not fit the saved encoder: {exc}") from None


def save_antenna_reference(reference: "AntennaReference", folder: str | Path) -> Path:
    """Write the evidence channel's healthy reference into a bundle folder; returns the file."""
    path = Path(folder) / ANTENNAS
    write_json(path, {"format": FORMAT, **reference.to_dict()})
    return path


def remove_antenna_reference(folder: str | Path) -> None:
    """Remove a bundle folder's antenna reference, if any (the bundle was fitted again without one)."""
    (Path(folder) / ANTENNAS).unlink(missing_ok=True)


def load_antenna_reference(folder: str | Path) -> "AntennaReference | None":
    """The bundle's healthy per-antenna reference, or None when the bundle has none."""
    from ...dsp.antennas import AntennaReference

    path = Path(folder) / ANTENNAS
    if not path.is_file():
        return None
    meta = read_json(path, "an antenna reference")
    if meta.get("format") != FORMAT:
        raise DataError(path, f"format must be {FORMAT!r}; got {meta.get('format')!r}")
    return AntennaReference.from_dict(meta, where=str(path))
