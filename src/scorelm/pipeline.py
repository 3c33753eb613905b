"""Stage runners: open any input as a FrameSource, simulate a campaign, extract token stores.

Token extraction runs once per recording, in parallel over frames, and is
resumable: a recording whose complete store already exists with the same
configuration hash is skipped; a store is only ever visible under its final
name once every frame is written.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

from .atomic import write_json
from .errors import DataError
from .recordings import FrameSource

CAMPAIGN_MANIFEST = "campaign.json"

ProgressFn = Callable[[str, int, int], None]   # (recording, frames done, frames total)


# --------------------------------------------------------------------------- inputs
def open_source(path: str | Path, skip_first_frame: bool | None = None,
                radr_keys: Mapping[str, str] | None = None) -> FrameSource:
    """A FrameSource for a simulated campaign folder, an IQ store, a Rad-R cache or a TI capture folder.

    ``radr_keys`` (role -> dataset name, ``io.radr.DEFAULT_KEYS``'s roles) names a Rad-R cache's
    datasets; it is refused for any other input."""
    path = Path(path)
    if radr_keys and path.is_dir():                  # a Rad-R cache is one file: refused before a folder is read
        raise DataError(path, f"{_named(radr_keys)} apply to a Rad-R cache only (a training_cache.h5 file); this "
                              "input is a folder")
    source = _open_source(path, skip_first_frame, radr_keys)
    from .io.radr import RadRCache

    if radr_keys and not isinstance(source, RadRCache):
        raise DataError(path, f"{_named(radr_keys)} apply to a Rad-R cache only; this input is read as "
                              f"{type(source).__name__}")
    return source


def _named(radr_keys: Mapping[str, str]) -> str:
    return f"dataset names ({', '.join(f'{k}={v}' for k, v in radr_keys.items())})"


def _open_source(path: Path, skip_first_frame: bool | None, radr_keys: Mapping[str, str] | None) -> FrameSource:
    if not path.exists():
        raise DataError(path, "input does not exist; expected a campaign folder, an IQ store, "
                              "a Rad-R training_cache.h5 or a TI capture folder")
    if path.is_dir() and (path / CAMPAIGN_MANIFEST).exists():
        iq_dir = path / "iq"
        if iq_dir.is_dir() and any(iq_dir.glob("*.h5")):
            from .io.stores import IQStore

            return IQStore(iq_dir)
        return load_campaign(path)
    if path.is_dir() and any(path.glob("*_data.bin")):
        from .io.cascade import CascadeCapture

        kw = {} if skip_first_frame is None else {"skip_first_frame": skip_first_frame}
        return CascadeCapture(path, **kw)
    if path.is_dir() and any(path.glob("*.h5")):
        from .io.stores import IQStore

        return IQStore(path)
    if path.is_file() and path.suffix in (".h5", ".hdf5"):
        import h5py

        try:
            with h5py.File(path, "r") as fh:
                keys = set(fh.keys())
        except OSError as exc:
            raise DataError(path, f"cannot open as HDF5 ({exc}); expected an IQ store or a Rad-R "
                                  "training_cache.h5") from None
        if "iq" in keys and "frames" in keys:
            from .io.stores import IQStore

            return IQStore(path)
        from .io.radr import RadRCache

        return RadRCache(path, key_map=radr_keys)
    raise DataError(path, "unrecognised input; expected a folder with campaign.json, *_data.bin + *_idx.bin, "
                          "IQ-store .h5 files, or a Rad-R training_cache.h5")


def source_identity(source: FrameSource) -> str:
    """The content identity of ``source`` (its ``identity()``), which keys token stores and level caches.

    A source without one is refused: a class-name stand-in would give two different inputs of the
    same reader one identity, and a store extracted from one could be reused for the other.
    """
    ident = getattr(source, "identity", None)
    if callable(ident):
        ident = ident()
    if not isinstance(ident, str) or not ident:
        raise TypeError(f"{type(source).__name__} has no content identity: a frame source needs an identity() "
                        "that returns a non-empty string naming what it reads")
    return ident


# --------------------------------------------------------------------------- simulation
def write_campaign(out_dir: str | Path, profile: str, seed: int, store_iq: bool = False, workers: int = 1,
                   progress: ProgressFn | None = None, recordings: list[str] | None = None,
                   overrides: dict[str, object] | None = None) -> Path:
    """Write a campaign manifest (and optionally its IQ stores) to ``out_dir``.

    The manifest alone is enough to regenerate every frame deterministically. ``overrides`` are
    dotted-path physics settings (``overrides.apply_overrides``), recorded in the manifest.
    """
    from .overrides import apply_overrides
    from .simulate.campaign import CampaignConfig, SimulatedCampaign

    out_dir = Path(out_dir)
    from dataclasses import replace

    cfg = apply_overrides(CampaignConfig.for_profile(profile), dict(overrides or {}))
    if recordings:
        cfg = replace(cfg, recording_names=tuple(recordings))
    camp = SimulatedCampaign(cfg, seed=seed)
    names = camp.recordings()
    write_json(out_dir / CAMPAIGN_MANIFEST, {"profile": profile, "seed": seed, "recordings": list(names),
                                             "frames_per_recording": cfg.frames_per_recording,
                                             "overrides": {k: v for k, v in (overrides or {}).items()},
                                             "identity": camp.identity()})
    if store_iq:
        from .io.stores import IQStoreWriter, iq_store_path, is_complete

        for rec in names:
            target = iq_store_path(out_dir / "iq", rec)
            if is_complete(target):
                continue
            infos = camp.frame_infos(rec)
            shape = camp.geometry.frame_shape(camp.profile)
            frames_iter = _parallel_map(_sim_chunk, camp, rec, len(infos), workers)
            with IQStoreWriter(target, rec, len(infos), shape, {"source": source_identity(camp)}) as w:
                for pos, frame in frames_iter:
                    w.write(pos, frame, infos[pos])
                    if progress:
                        progress(rec, pos + 1, len(infos))
    return out_dir


def load_campaign(folder: str | Path):
    from .overrides import apply_overrides
    from .simulate.campaign import CampaignConfig, SimulatedCampaign

    from dataclasses import replace

    path = Path(folder) / CAMPAIGN_MANIFEST
    try:
        m = json.loads(path.read_text())
        cfg = apply_overrides(CampaignConfig.for_profile(m["profile"]), dict(m.get("overrides") or {}))
        seed = int(m["seed"])
    except (KeyError, ValueError, TypeError, json.JSONDecodeError) as exc:
        raise DataError(path, f"campaign manifest needs 'profile', 'seed' and valid 'overrides'; "
                              f"could not read it ({exc})") from None
    if m.get("recordings"):
        cfg = replace(cfg, recording_names=tuple(m["recordings"]))
    return SimulatedCampaign(cfg, seed=seed)


# --------------------------------------------------------------------------- extraction
# The context of one pass over one recording, in each worker process (or in this process when
# workers <= 1). :func:`_init_worker` replaces all of it at the start of every pass, so nothing of
# an earlier source (its frame infos, its level settings) can reach a later one.
_WORKER: dict = {}


def _init_worker(source, fe_args, levels_args=None) -> None:
    """Set this process's pass context: the source, a front end built from ``fe_args`` (profile,
    geometry, FrontEndConfig) and the antenna-level settings ``levels_args`` (n_bins, geometry,
    FrontEndConfig), each None when the pass does not need it."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from .dsp.frontend import FrontEnd

    _WORKER.clear()
    _WORKER.update(source=source, frontend=FrontEnd(*fe_args) if fe_args is not None else None,
                   levels_args=levels_args, infos={})


def _extract_chunk(args):
    """Front end and per-antenna levels (:mod:`.dsp.antennas`, from the front end's own range FFT) over one
    chunk of a recording's frames, each frame read once, in a worker: [(position, FrameTokens)]."""
    rec, positions = args
    src, fe = _WORKER["source"], _WORKER["frontend"]
    infos = _WORKER["infos"]
    if rec not in infos:
        infos[rec] = src.frame_infos(rec)
    n_bins = _WORKER["levels_args"][0]          # the front end's geometry and config
    res = []
    for p in positions:
        try:
            res.append((p, fe.process(src.read(rec, p), infos[rec][p].ego_speed_m_s, antenna_bins=n_bins)))
        except DataError as exc:
            raise DataError(exc.where, f"{exc.problem} (recording {rec}, frame {p})") from None
    return res


def _levels_chunk(args):
    """Per-antenna levels over one chunk of a recording's frames, in a worker:
    [(position, ((n_rx + n_tx,) dB, quality ok))]."""
    from .dsp.antennas import antenna_levels
    from .dsp.quality import frame_quality_ok

    rec, positions = args
    src, (n_bins, geometry, fe_config) = _WORKER["source"], _WORKER["levels_args"]
    out = []
    for p in positions:
        frame = src.read(rec, p)
        out.append((p, (antenna_levels(frame, n_bins, geometry, fe_config, where=f"{rec} frame {p}"),
                        frame_quality_ok(frame, geometry))))
    return out


def antenna_levels_of(source: FrameSource, rec: str, n_bins: int | None = None, workers: int = 1,
                      progress: ProgressFn | None = None, fe_config=None) -> tuple[np.ndarray, np.ndarray]:
    """Per-antenna levels of every frame of ``rec`` (see :mod:`.dsp.antennas`): ((n_frames, n_rx + n_tx) dB,
    (n_frames,) bool quality, False where a receiving device is all zero, the paper's exclusion)."""
    from .dsp.antennas import DEFAULT_BINS
    from .dsp.frontend import FrontEndConfig
    from .radar import DEFAULT_GEOMETRY

    geometry = getattr(source, "geometry", DEFAULT_GEOMETRY)
    n = len(source.frame_infos(rec))
    if n == 0:
        raise DataError(rec, "recording has no frames")
    out, ok = np.empty((n, geometry.n_rx + geometry.n_tx)), np.empty(n, bool)
    levels_args = (DEFAULT_BINS if n_bins is None else n_bins, geometry, fe_config or FrontEndConfig())
    for pos, (lv, good) in _parallel_map(_levels_chunk, source, rec, n, workers, levels_args=levels_args):
        out[pos], ok[pos] = lv, good
        if progress:
            progress(rec, pos + 1, n)
    return out, ok


def _sim_chunk(args):
    rec, positions = args
    return [(p, _WORKER["source"].read(rec, p)) for p in positions]


def _parallel_map(fn, source, rec: str, n: int, workers: int, fe_args=None, levels_args=None):
    """Yield (position, result) in position order, computing chunks of ``fn`` in a process pool
    whose workers each hold the pass context of :func:`_init_worker`."""
    chunk = 4
    tasks = [(rec, list(range(i, min(n, i + chunk)))) for i in range(0, n, chunk)]
    if workers <= 1:
        _init_worker(source, fe_args, levels_args)
        for t in tasks:
            yield from fn(t)
        return
    import concurrent.futures as cf
    import multiprocessing as mp

    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork"),
                                initializer=_init_worker, initargs=(source, fe_args, levels_args)) as pool:
        yield from (item for res in pool.map(fn, tasks) for item in res)


def frontend_hash(fe_config, source: FrameSource) -> str:
    payload = json.dumps({"frontend": fe_config.to_dict(), "source": source_identity(source)}, sort_keys=True,
                         default=str)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def extract_tokens(source: FrameSource, out_dir: str | Path, recordings: list[str] | None = None,
                   workers: int = 1, progress: ProgressFn | None = None, profile=None, geometry=None,
                   fe_config=None) -> list[Path]:
    """Build one token store per recording under ``out_dir`` (resumable, atomic); every store also carries
    each frame's per-antenna levels (:mod:`.dsp.antennas`, from the same range FFT).

    Args:
        source: any FrameSource.
        workers: processes for the front end (frames are independent).
        profile, geometry: radar description (default: the source's own ``profile``/``geometry``).
    Returns:
        paths of the complete token stores, in recording order.
    """
    from .dsp.antennas import DEFAULT_BINS, levels_definition
    from .dsp.frontend import FrontEndConfig, validate_radar_config
    from .io.stores import TokenStoreWriter, is_complete, token_store_path
    from .numerics import numerics
    from .radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE

    profile = profile or getattr(source, "profile", DEFAULT_PROFILE)
    geometry = geometry or getattr(source, "geometry", DEFAULT_GEOMETRY)
    fe_config = fe_config or FrontEndConfig()
    layout = validate_radar_config(profile, geometry, fe_config)      # the front end's own layout
    n_range = fe_config.range_bin_hi - fe_config.range_bin_lo
    chash = frontend_hash(fe_config, source)
    out_dir = Path(out_dir)
    paths = []
    for rec in recordings or source.recordings():
        target = token_store_path(out_dir, rec)
        paths.append(target)
        if is_complete(target, chash):
            if progress:
                n = len(source.frame_infos(rec))
                progress(rec, n, n)
            continue
        infos = source.frame_infos(rec)
        meta = {"config_hash": chash, "frontend": json.dumps(fe_config.to_dict(), default=str),
                "source": source_identity(source), "geometry": json.dumps(geometry.to_dict()),
                "numerics": json.dumps(numerics())}           # the machine's rounding make-up (provenance only)
        with TokenStoreWriter(target, rec, len(infos), layout, geometry.n_devices, profile.n_loops, n_range,
                              meta, levels=(geometry.n_rx + geometry.n_tx, levels_definition(DEFAULT_BINS, geometry.n_rx))) as w:
            for pos, ft in _parallel_map(_extract_chunk, source, rec, len(infos), workers,
                                         (profile, geometry, fe_config), (DEFAULT_BINS, geometry, fe_config)):
                info = infos[pos]
                if not ft.quality_ok and info.quality_ok:
                    from dataclasses import replace

                    info = replace(info, quality_ok=False)
                w.write(pos, ft.tokens, ft.mask, ft.peaks, ft.rd_maps, info, levels=ft.antenna_levels)
                if progress:
                    progress(rec, pos + 1, len(infos))
    return paths


def frames_from_source(source: FrameSource, recordings: list[str] | None = None, workers: int = 1,
                       progress: ProgressFn | None = None, fe_config=None, n_bins: int | None = None):
    """Run the front end over ``source`` in memory and return a FrameSet (no stores written), with every
    frame's per-antenna levels over ``n_bins`` strongest range bins (default ``dsp.antennas.DEFAULT_BINS``)
    from the same read and range FFT of each frame.

    For diagnosing a capture on the spot; use :func:`extract_tokens` to build reusable stores.
    """
    from dataclasses import replace

    from .dsp.antennas import DEFAULT_BINS, levels_definition
    from .dsp.frontend import FrontEndConfig
    from .frameset import FrameSet
    from .radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE

    profile = getattr(source, "profile", DEFAULT_PROFILE)
    geometry = getattr(source, "geometry", DEFAULT_GEOMETRY)
    fe_config = fe_config or FrontEndConfig()
    n_bins = DEFAULT_BINS if n_bins is None else int(n_bins)
    parts = []
    for rec in recordings or source.recordings():
        infos = source.frame_infos(rec)
        if not infos:
            raise DataError(rec, "recording has no frames")
        outs = [None] * len(infos)
        for pos, ft in _parallel_map(_extract_chunk, source, rec, len(infos), workers, (profile, geometry, fe_config),
                                     (n_bins, geometry, fe_config)):
            outs[pos] = ft
            if progress:
                progress(rec, pos + 1, len(infos))
        infos = [replace(i, quality_ok=i.quality_ok and o.quality_ok) for i, o in zip(infos, outs)]
        n = len(infos)
        parts.append(FrameSet(
            tokens=np.stack([o.tokens for o in outs]), mask=np.stack([o.mask for o in outs]),
            peaks=np.stack([o.peaks for o in outs]), rd_maps=np.stack([o.rd_maps for o in outs]),
            labels=np.array([i.fault for i in infos], np.int64), severity=np.array([i.severity for i in infos], np.int64),
            recording=np.array([rec] * n, dtype=object), index=np.array([i.index for i in infos], np.int64),
            time_s=np.array([i.time_s for i in infos]), ego_speed=np.array([i.ego_speed_m_s for i in infos]),
            quality=np.array([i.quality_ok for i in infos], bool),
            antenna_levels=np.stack([o.antenna_levels for o in outs]),
            meta={"antenna_levels": levels_definition(n_bins, geometry.n_rx),
                  "frontend": json.dumps(fe_config.to_dict(), default=str)}))
    return FrameSet.concat(parts)


def is_token_folder(path: str | Path) -> bool:
    """True for a folder of token stores (no raw IQ behind it)."""
    path = Path(path)
    return path.is_dir() and any(path.glob("*.tokens.h5"))


def open_frames(path: str | Path, workers: int = 1, progress: ProgressFn | None = None,
                recordings: list[str] | None = None, n_bins: int | None = None, fe_config=None,
                radr_keys: Mapping[str, str] | None = None):
    """A FrameSet from a token-store folder, or by running the front end over any raw input (with
    per-antenna levels over ``n_bins`` strongest bins, default ``dsp.antennas.DEFAULT_BINS``). A token
    store's levels are its own; with an ``n_bins`` they do not match, the FrameSet carries none.

    ``fe_config`` (default: the paper's settings) is the front end that raw input runs through; token
    stores must have been extracted with it, else DataError names the folder and both settings.
    ``radr_keys``: see :func:`open_source` (refused for token stores too)."""
    path = Path(path)
    if is_token_folder(path):
        if radr_keys:
            raise DataError(path, "dataset names apply to a Rad-R cache only; this input is a token-store folder")
        from .dsp.frontend import recorded_config
        from .io.stores import load_frameset

        frames = load_frameset(path, recordings=recordings)
        recorded = recorded_config(frames.meta) if fe_config is not None else None
        if recorded is not None and recorded != fe_config:
            from dataclasses import asdict

            stored, wanted = asdict(recorded), asdict(fe_config)
            show = lambda d: ", ".join(f"{k}={d[k]}" for k in sorted(d) if stored[k] != wanted[k])  # noqa: E731
            raise DataError(path, f"token stores extracted with front-end settings {show(stored)}; expected "
                                  f"{show(wanted)} (extract again with those settings, or give the raw input)")
        stored = frames.meta.get("antenna_levels")
        if n_bins is not None and stored is not None and int(stored["n_bins"]) != int(n_bins):
            frames.antenna_levels = None
            frames.meta["antenna_levels_stale"] = stored
            frames.meta.pop("antenna_levels")
        return frames
    return frames_from_source(open_source(path, radr_keys=radr_keys), recordings=recordings, workers=workers, progress=progress,
                              n_bins=n_bins, fe_config=fe_config)
