"""Independent-session evaluation: the fault-present gate and cross-session transfer (beyond the paper).

The paper's data hold one healthy recording, so false alarms on healthy driving cannot be
estimated from an independent session, and SCORE's decision assumes a fault is present.
The simulator can record independent sessions: a campaign with another seed has its own
board calibration, site and scene draws, ego tracks and mounting micro-offsets.

Per fold (leave-one-fault-recording-out, ``folds.py``) and SCORE seed:

1. fit SCORE exactly as the primary protocol does, on the fold's source recordings of the
   main token store (``sweep.source_fit_data``; the encoder cache of the evaluation run is
   used, so the fold's pretrained encoder is reused, and whether it was is recorded);
2. fit the :class:`~scorelm.methods.score.healthy_gate.HealthyGate` on the fold's source
   ten-frame windows (only source windows);
3. score ten-frame windows (non-overlapping, inside contiguous valid blocks, quality-masked,
   ``windows.make_windows``) of the main session's source healthy recording (in-sample, for
   contrast), the held-out target, and, in each independent session (campaign seeds 1..K),
   the healthy recording and the fold's target fault recording;
4. commissioning (beyond the paper's limitation): re-centre the gate and the readout on the first
   K healthy windows of each independent session and score the rest of that session again.

``SessionsConfig.method = "raw_readout"`` studies the encoder-free control instead: the same readout rule
on the pooled standardised raw tokens (``methods/raw_readout.py``), whose frame vectors also take the
embeddings' place in the gate; nothing is pretrained, so there is no encoder cache to reuse.

Layout under the output folder (every file atomic; reruns reuse what is complete):

    campaigns/seed<k>/campaign.json        session manifest (frames regenerate from it)
    campaigns/seed<k>/tokens/*.tokens.h5   session token stores (``pipeline.extract_tokens``)
    folds/<target>__s<seed>.json           one record per fold, ``"done": true`` when complete
    sessions.json, sessions.section.md     summary (``sessions_summary.py``)
"""
from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..atomic import write_json
from ..errors import DataError
from ..frameset import FrameSet
from ..io.stores import load_frameset
from ..methods import registry
from ..methods.score.healthy_gate import GateConfig, HealthyGate
from ..methods.score.readout import DirectionalReadout, window_means
from ..profiles import check_profile
from ..recordings import RECORDING_NAMES
from .fold_study import reusable
from .folds import Fold, get_fold, make_folds
from .sweep import data_identity, encoder_cache, set_job_threads, source_fit_data, variant_label
from .windows import CENTRE_WINDOW, make_windows, window_labels

STUDIED_METHODS = ("score", "raw_readout")      # fold models with frame embeddings (``embed``) and a directional readout
StoreProgress = Callable[[str, int, int], None]   # (session/recording, frames done, frames total)
FoldProgress = Callable[[str, str], None]         # (target recording, what happened)


@dataclass(frozen=True)
class SessionsConfig:
    """One independent-session study."""

    profile: str = "quick"                   # campaign size and SCORE settings (ci | quick | paper)
    seed: int = 0                            # SCORE seed: the primary protocol's first seed
    variant: str = "full"                    # variant whose fold models are studied (VARIANTS of encoder.py; for the
                                             # raw readout its input sets and coordinate groups)
    sessions: int = 2                        # K independent sessions, campaign seeds 1..K; two give a spread
                                             # across sessions at the cost of 2 x 9 simulated recordings
    folds: tuple[str, ...] | None = None     # target recordings; None = all eight folds
    gate: GateConfig = field(default_factory=GateConfig)
    window: int = CENTRE_WINDOW              # the readout's own window length (paper: ten-frame centres)
    workers: int = 1                         # front-end processes for the session stores
    commission_windows: int = 3              # K: the first K healthy windows of a session (30 frames at the
                                             # ten-frame window, a few seconds of driving after installation)
                                             # re-centre the gate and the readout; 0 = no commissioning
    method: str = "score"                    # the fold models: SCORE, or (beyond the paper) the encoder-free
                                             # raw readout, whose gate and readout read the pooled raw tokens

    def __post_init__(self) -> None:
        check_profile(self.profile)
        if self.sessions < 1:
            raise ValueError(f"SessionsConfig.sessions must be >= 1; got {self.sessions}")
        if self.window < 1 or self.workers < 1:
            raise ValueError("SessionsConfig: window and workers must be >= 1")
        if self.commission_windows < 0:
            raise ValueError(f"SessionsConfig.commission_windows must be >= 0; got {self.commission_windows}")
        if self.method not in STUDIED_METHODS:
            raise ValueError(f"SessionsConfig.method must be one of {STUDIED_METHODS}; got {self.method!r}")
        offered = ("full", *registry.get(self.method).variants)
        if self.variant not in offered:
            raise ValueError(f"SessionsConfig.variant must be one of {offered} for {self.method}; got {self.variant!r}")

    @property
    def session_seeds(self) -> tuple[int, ...]:
        """Campaign seeds of the independent sessions (the main campaign is seed 0)."""
        return tuple(range(1, self.sessions + 1))

    def to_dict(self) -> dict:
        d = {"profile": self.profile, "seed": self.seed, "session_seeds": list(self.session_seeds),
             "quantile": self.gate.quantile, "window": self.window, "commission_windows": self.commission_windows}
        if self.variant != "full":          # added later: full-SCORE studies keep their configuration hashes
            d["variant"] = self.variant
        if self.method != "score":          # likewise
            d["method"] = self.method
        return d

    @property
    def method_label(self) -> str:
        """``score``, ``score[variant=v]``, ``raw_readout``, ... as the sweep's records name the fold models."""
        return variant_label(self.method, self.variant)

    def method_overrides(self) -> dict:
        """Keyword overrides of the fold models' SCORE configuration."""
        return {} if self.variant == "full" else {"variant": self.variant}


@dataclass(frozen=True)
class SessionPaths:
    """Where a study reads and writes."""

    tokens: Path                  # main-session token stores (the primary protocol's)
    out: Path                     # study folder
    run: Path | None = None       # evaluation run folder whose encoder_cache holds the fold encoders

    @property
    def encoder_cache(self) -> Path:
        return Path(self.run if self.run is not None else self.out) / "encoder_cache"

    def campaign_dir(self, campaign_seed: int) -> Path:
        return Path(self.out) / "campaigns" / f"seed{campaign_seed}"

    def session_tokens(self, campaign_seed: int) -> Path:
        return self.campaign_dir(campaign_seed) / "tokens"

    def record_path(self, target: str, seed: int, variant: str = "full", method: str = "score") -> Path:
        tail = ("" if variant == "full" else f"__{variant}") + ("" if method == "score" else f"__{method}")
        return Path(self.out) / "folds" / f"{target}__s{seed}{tail}.json"


# --------------------------------------------------------------------------- session stores
def _frontend_of(frames: FrameSet):
    """The front-end configuration the main token stores were built with (default if not stored)."""
    from ..dsp.frontend import recorded_config

    return recorded_config(frames.meta)


def build_session_stores(paths: SessionPaths, config: SessionsConfig, recordings: list[str], main: FrameSet,
                         progress: StoreProgress | None = None) -> dict[int, Path]:
    """Simulate and extract ``recordings`` of every independent session once (resumable, atomic).

    The front end is the main stores' own. Raises DataError if a session would reproduce the
    main session (same front-end hash, i.e. the same campaign seed and configuration).
    Returns {campaign seed: token folder}.
    """
    from ..pipeline import extract_tokens, frontend_hash, load_campaign, write_campaign

    fe = _frontend_of(main)
    main_hash = str(main.meta.get("config_hash", ""))
    out = {}
    for s in config.session_seeds:
        folder = paths.campaign_dir(s)
        write_campaign(folder, config.profile, s)          # manifest only; frames regenerate from it
        source = load_campaign(folder)
        if frontend_hash(fe, source) == main_hash:
            raise DataError(paths.tokens, f"independent session seed {s} reproduces the main session's stores "
                                          f"(config_hash {main_hash}); choose other session seeds")
        say = (lambda rec, done, total, s=s: progress(f"seed{s}/{rec}", done, total)) if progress else None
        extract_tokens(source, paths.session_tokens(s), recordings=recordings, workers=config.workers,
                       progress=say, fe_config=fe)
        out[s] = paths.session_tokens(s)
    return out


def session_placements(paths: SessionPaths, config: SessionsConfig, recordings: list[str]) -> dict:
    """Simulator ground truth of where each session's faults lie (beyond the records' scores):
    {"seed<k>": {recording: {"covered_rx": [...], "covered_tx": [...], "foil_rx": [...], "devices": [...]}}}
    for the fault recordings whose fault covers antennas (blockage, degradation); 0-based receivers,
    1-based transmitters as ``SimulatedCampaign.recording_summary`` gives them; ``devices`` are the
    receiving devices owning a covered receiver."""
    from ..pipeline import load_campaign

    out: dict = {}
    for s in config.session_seeds:
        source = load_campaign(paths.campaign_dir(s))
        per_device = source.geometry.rx_per_device
        entry = {}
        for rec in recordings:
            summary = source.recording_summary(rec)
            if summary["covered_rx"] or summary["covered_tx"]:
                entry[rec] = {k: summary[k] for k in ("covered_rx", "covered_tx", "foil_rx")}
                entry[rec]["devices"] = sorted({r // per_device for r in summary["covered_rx"]})
        out[f"seed{s}"] = entry
    return out


# --------------------------------------------------------------------------- one fold
def _entry(method, gate: HealthyGate, frames: FrameSet, session: str, role: str, window: int,
           windows: list[np.ndarray] | None = None, frame_z: np.ndarray | None = None,
           readout: DirectionalReadout | None = None) -> dict:
    """Per-window SCORE scores (n, 4), decisions, gate statistics and gate decisions of one recording.

    ``readout`` defaults to the fold model's own (source-centred) readout.
    """
    readout = method.readout if readout is None else readout
    windows = make_windows(frames, window) if windows is None else windows
    rec = str(frames.recording[windows[0][0]]) if windows else (str(frames.recording[0]) if len(frames) else "")
    base = {"session": session, "role": role, "recording": rec, "n_windows": len(windows)}
    if not windows:
        return {**base, "true": [], "start_index": [], "scores": [], "pred": [], "gate_statistic": [],
                "gate_fault_present": []}
    z = method.embed(frames) if frame_z is None else frame_z
    zw = window_means(z, windows)
    s = readout.scores(zw)
    if not np.all(np.isfinite(s)):
        raise FloatingPointError(f"fold-model scores of {session}/{rec} are not finite")
    t = gate.statistic(zw)
    return {**base, "true": window_labels(frames, windows).tolist(),
            "start_index": [int(frames.index[w[0]]) for w in windows],
            "scores": s.round(7).tolist(), "pred": np.asarray(readout.classes)[np.argmax(s, axis=1)].tolist(),
            "gate_statistic": t.round(7).tolist(), "gate_fault_present": (t > gate.threshold).tolist()}


def _config_hash(config: SessionsConfig, target: str, main_ident: str, session_idents: dict, score_cfg: dict) -> str:
    blob = json.dumps([config.to_dict(), target, main_ident, session_idents, score_cfg], sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _recording(frames: FrameSet, name: str) -> FrameSet:
    return frames.subset(frames.of_recording(name))


def _recordings(frames: FrameSet, names: list[str]) -> FrameSet:
    return frames.subset(np.flatnonzero(np.isin(frames.recording, names)))


def run_fold(fold: Fold, main: FrameSet, sessions: dict[int, FrameSet], config: SessionsConfig,
             paths: SessionPaths, force: bool = False) -> tuple[dict, bool]:
    """Fit SCORE and the gate on ``fold``'s source recordings; score every (session, recording); write the record.

    Returns (record, whether this call computed it); a complete record with the same configuration
    hash is returned as it is unless ``force``.
    """
    path = paths.record_path(fold.target, config.seed, config.variant, config.method)
    method = registry.create(config.method, profile=config.profile, **config.method_overrides())
    main_ident = data_identity(main)
    # identities of just the recordings this fold scores, so adding folds to a study keeps done records current
    session_idents = {str(s): {"data_identity": data_identity(_recordings(f, ["healthy", fold.target])),
                               "config_hash": str(f.meta.get("config_hash", ""))} for s, f in sessions.items()}
    chash = _config_hash(config, fold.target, main_ident, session_idents, method.config_dict())
    done = None if force else reusable(path, chash, "sessions fold")
    if done is not None:
        return done, False
    set_job_threads()
    data, src_windows, src_labels = source_fit_data(main, fold)
    cache = paths.encoder_cache
    t0 = time.perf_counter()
    with encoder_cache(cache):
        method.fit(data, config.seed)
    fit_s = time.perf_counter() - t0
    hit = method.encoder_from_cache

    src_z = method.embed(data.frames)
    gate = HealthyGate.fit(window_means(src_z, src_windows), src_labels, config.gate)
    src_healthy = [w for w, y in zip(src_windows, src_labels) if y == 0]
    entries = [_entry(method, gate, data.frames, "main", "source_healthy", config.window, src_healthy, src_z),
               _entry(method, gate, _recording(main, fold.target), "main", "target", config.window)]
    for s, frames in sessions.items():
        entries += _session_entries(method, gate, frames, fold.target, f"seed{s}", config)
    record = {"key": f"sessions__{config.method_label}__{fold.target}__s{config.seed}", "target": fold.target,
              "source": list(fold.source), "config": config.to_dict(), "config_hash": chash,
              "score_config": method.config_dict(), "classes": list(method.classes),
              "main_identity": main_ident, "main_config_hash": str(main.meta.get("config_hash", "")),
              "sessions": session_idents,
              "encoder_cache": {"folder": str(cache), "hit": bool(hit), "fit_seconds": fit_s},
              "gate": {**gate.to_dict(), "rank": gate.rank, "n_healthy": gate.n_healthy,
                       "nominal_false_alarm": gate.nominal_false_alarm},
              "entries": entries, "done": True}
    write_json(path, record)
    return record, True


def _session_entries(method, gate: HealthyGate, frames: FrameSet, target: str, session: str,
                     config: SessionsConfig) -> list[dict]:
    """Entries of one independent session: its healthy and fault recordings as the source model sees them,
    and, with a commissioning reference, as the re-centred gate and readout see the windows after it.

    Commissioning: the first K = ``config.commission_windows`` healthy windows (in time order) give the
    session's healthy centre; the gate and the readout are re-centred on it (``HealthyGate.recentred``,
    ``DirectionalReadout.recentred``: source directions, source spread); those K windows are left out of
    the commissioned healthy rates.
    """
    healthy, fault = _recording(frames, "healthy"), _recording(frames, target)
    wh, wf = make_windows(healthy, config.window), make_windows(fault, config.window)
    zh, zf = method.embed(healthy), method.embed(fault)
    out = [_entry(method, gate, healthy, session, "session_healthy", config.window, wh, zh),
           _entry(method, gate, fault, session, "session_fault", config.window, wf, zf)]
    k = config.commission_windows
    if k and len(wh) > k:
        gate_s = gate.recentred(window_means(zh, wh[:k]))
        readout_s = method.readout.recentred(gate_s.mu)        # the same session centre
        out += [_entry(method, gate_s, healthy, session, "session_healthy_commissioned", config.window, wh[k:], zh,
                       readout_s),
                _entry(method, gate_s, fault, session, "session_fault_commissioned", config.window, wf, zf,
                       readout_s)]
    return out


# --------------------------------------------------------------------------- the study
def study_folds(main: FrameSet, config: SessionsConfig) -> list[Fold]:
    if config.folds is None:
        return make_folds(main.recordings())
    return [get_fold(t, main.recordings()) for t in config.folds]


def run_sessions(config: SessionsConfig, paths: SessionPaths, store_progress: StoreProgress | None = None,
                 fold_progress: FoldProgress | None = None, force: bool = False,
                 seeds: Sequence[int] | None = None) -> dict:
    """Build the session stores, run every (fold, SCORE seed) not yet done, write the summary; returns it.

    ``seeds`` (default: ``config.seed`` alone) are the SCORE seeds whose fold models are studied;
    the session stores are built once and shared by all of them.
    """
    from .sessions_summary import write_summary

    main = load_frameset(paths.tokens)
    folds = study_folds(main, config)
    needed = [r for r in RECORDING_NAMES if r == "healthy" or r in {f.target for f in folds}]
    stores = build_session_stores(paths, config, needed, main, store_progress)
    sessions = {s: load_frameset(d, recordings=needed) for s, d in stores.items()}
    records = []
    for seed in (config.seed,) if seeds is None else tuple(seeds):
        seed_config = replace(config, seed=int(seed))
        for fold in folds:
            name = fold.target if seeds is None else f"{fold.target} (seed {seed})"
            if fold_progress:
                fold_progress(name, "fitting")
            rec, ran = run_fold(fold, main, sessions, seed_config, paths, force=force)
            records.append(rec)
            if fold_progress:
                how = ("no encoder" if config.method != "score" else
                       "encoder from cache" if rec["encoder_cache"]["hit"] else "encoder pretrained")
                fold_progress(name, f"done ({how})" if ran else "already done")
    return write_summary(paths.out, records, placements=session_placements(paths, config, needed))
