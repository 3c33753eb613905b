"""The project's HDF5 stores: raw-IQ stores and token stores, one file per recording.

Both are written through a temporary file beside the target and renamed on success
(:func:`scorelm.atomic.atomic_path`), with the attribute ``complete=True`` set last, so a
half-written store never exists under its final name.

IQ store (``<recording>.iq.h5``)::

    iq       (F, L, S, C) complex64   canonical frames, ADC counts; one frame per chunk
    frames   (F,)  FRAME_TABLE_DTYPE  per-frame FrameInfo (index, time_s, ego_speed_m_s, fault, severity, quality_ok)
    attrs    kind, format_version, recording, n_frames, profile_json, geometry_json, source, meta_json, complete

Token store (``<recording>.tokens.h5``)::

    tokens   (F, P, W) float32        per-peak tokens (P = layout.max_peaks, W = layout.token_width)
    mask     (F, P)    bool           valid peaks
    peaks    (F, P, 2) int16          (doppler bin, range bin), -1 where empty
    rd_maps  (F, D, L, R) float32     per-device range-Doppler maps, dB
    frames   (F,)  FRAME_TABLE_DTYPE  per-frame FrameInfo, quality_ok included
    antenna_levels (F, n_rx + n_tx) float64  optional: per-antenna evidence levels, dB (``dsp.antennas``),
             with attribute antenna_levels_json (``dsp.antennas.levels_definition``); stores written
             before the levels have neither and read with ``FrameSet.antenna_levels = None``
    attrs    kind, format_version, recording, n_frames, layout_json, geometry_json, profile_json,
             frontend_json, meta_json, config_hash, complete
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from ..atomic import atomic_path
from ..errors import DataError
from ..frameset import FrameSet
from ..radar import TokenLayout
from ..recordings import (FRAME_TABLE_DTYPE, RECORDING_NAMES, FrameInfo, FrameSource, frame_table,
                          infos_from_table, recording_spec)

IQ_KIND = "scorelm-iq-store"
TOKEN_KIND = "scorelm-token-store"
FORMAT_VERSION = 1
IQ_SUFFIX = ".iq.h5"
TOKEN_SUFFIX = ".tokens.h5"


def iq_store_path(folder: str | Path, recording: str) -> Path:
    """Conventional IQ store file of ``recording`` inside ``folder``."""
    return Path(folder) / f"{recording}{IQ_SUFFIX}"


def token_store_path(folder: str | Path, recording: str) -> Path:
    """Conventional token store file of ``recording`` inside ``folder``."""
    return Path(folder) / f"{recording}{TOKEN_SUFFIX}"


def _jsonable(obj: Any) -> Any:
    if is_dataclass(obj) and not isinstance(obj, type):
        return _jsonable(asdict(obj))
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj


def to_json(obj: Any) -> str:
    """Canonical JSON (sorted keys) of dataclasses, dicts, arrays and scalars."""
    return json.dumps(_jsonable(obj), sort_keys=True)


def config_hash(obj: Any) -> str:
    """Short stable hash of a configuration (its canonical JSON)."""
    return hashlib.sha256(to_json(obj).encode()).hexdigest()[:16]


def _recording_order(names: Iterable[str]) -> list[str]:
    names = list(dict.fromkeys(names))
    return [r for r in RECORDING_NAMES if r in names] + sorted(r for r in names if r not in RECORDING_NAMES)


# --------------------------------------------------------------------------------------------
# Shared writer machinery
# --------------------------------------------------------------------------------------------

class _StoreWriter:
    """Atomic HDF5 writer: datasets in a temporary file; ``complete`` and the rename happen last."""

    kind = ""

    def __init__(self, path: str | Path, recording: str, n_frames: int):
        if n_frames < 0:
            raise ValueError(f"n_frames must be >= 0; got {n_frames}")
        self.path = Path(path)
        self.recording = str(recording)
        self.n_frames = int(n_frames)
        self._written = np.zeros(self.n_frames, bool)
        self._infos: list[FrameInfo | None] = [None] * self.n_frames
        self._ctx = None
        self._h5 = None

    def _create(self, f) -> None:  # datasets and attributes of the store kind
        raise NotImplementedError

    def __enter__(self):
        import h5py

        self._ctx = atomic_path(self.path, ".h5.part")
        tmp = self._ctx.__enter__()
        try:
            self._h5 = h5py.File(tmp, "w")
            self._h5.attrs["kind"] = self.kind
            self._h5.attrs["format_version"] = FORMAT_VERSION
            self._h5.attrs["recording"] = self.recording
            self._h5.attrs["n_frames"] = self.n_frames
            self._h5.attrs["complete"] = False
            self._create(self._h5)
        except BaseException as exc:
            self._abort(exc)
            raise
        return self

    def _abort(self, exc: BaseException) -> None:
        if self._h5 is not None:
            self._h5.close()
            self._h5 = None
        ctx, self._ctx = self._ctx, None
        if ctx is not None:
            try:
                ctx.__exit__(type(exc), exc, exc.__traceback__)
            except BaseException:
                pass

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc is not None:
            self._abort(exc)
            return False
        missing = np.flatnonzero(~self._written)
        if missing.size:
            err = DataError(self.path, f"store of {self.recording!r} needs all {self.n_frames} frames; "
                                       f"{missing.size} never written (first: {missing[:10].tolist()})")
            self._abort(err)
            raise err
        try:
            self._h5.create_dataset("frames", data=frame_table(self._infos), dtype=FRAME_TABLE_DTYPE)
            self._h5.attrs["complete"] = True
            self._h5.flush()
            self._h5.close()
            self._h5 = None
        except BaseException as e:
            self._abort(e)
            raise
        ctx, self._ctx = self._ctx, None
        ctx.__exit__(None, None, None)
        return False

    def _check_position(self, position: int, info: FrameInfo) -> None:
        if self._h5 is None:
            raise RuntimeError(f"{self.path}: write() must be called inside the writer's `with` block")
        if not 0 <= position < self.n_frames:
            raise DataError(self.path, f"position must be in 0..{self.n_frames - 1}; got {position}")
        if not isinstance(info, FrameInfo):
            raise DataError(self.path, f"info must be a FrameInfo; got {type(info).__name__}")
        if info.recording != self.recording:
            raise DataError(self.path, f"frame {position} belongs to recording {info.recording!r}; "
                                       f"this store holds {self.recording!r}")

    def _check_array(self, a: np.ndarray, shape: tuple[int, ...], name: str, position: int,
                     finite: bool = True) -> np.ndarray:
        a = np.asarray(a)
        if tuple(a.shape) != tuple(shape):
            raise DataError(self.path, f"`{name}` of frame {position} must have shape {tuple(shape)}; "
                                       f"got {tuple(a.shape)}")
        if finite and a.dtype.kind in "fc":
            bad = ~np.isfinite(a)
            if bad.any():
                raise DataError(self.path, f"`{name}` of frame {position} holds {int(bad.sum())} NaN/Inf values; "
                                           "expected finite values")
        return a


# --------------------------------------------------------------------------------------------
# IQ store
# --------------------------------------------------------------------------------------------

class IQStoreWriter(_StoreWriter):
    """Write one recording's canonical frames to an IQ store.

    Args:
        path: target file (``iq_store_path(folder, recording)`` by convention).
        recording: recording name.
        n_frames: number of frames F; every position 0..F-1 must be written.
        frame_shape: (L, S, C) canonical frame shape.
        meta: optional ``profile`` (ChirpProfile or dict), ``geometry`` (CascadeGeometry or dict),
            ``source`` (identity string of where the frames came from) and anything else JSON-able.

    Use as a context manager; ``write(position, frame, info)`` with frame complex (L, S, C).
    """

    kind = IQ_KIND

    def __init__(self, path: str | Path, recording: str, n_frames: int, frame_shape: tuple[int, int, int],
                 meta: Mapping[str, Any] | None = None):
        super().__init__(path, recording, n_frames)
        self.frame_shape = tuple(int(x) for x in frame_shape)
        if len(self.frame_shape) != 3:
            raise ValueError(f"frame_shape must be (loops, samples, channels); got {frame_shape}")
        self.meta = dict(meta or {})

    def _create(self, f) -> None:
        f.create_dataset("iq", shape=(self.n_frames, *self.frame_shape), dtype=np.complex64,
                         chunks=(1, *self.frame_shape) if self.n_frames else None)
        f.attrs["profile_json"] = to_json(self.meta.get("profile"))
        f.attrs["geometry_json"] = to_json(self.meta.get("geometry"))
        f.attrs["source"] = str(self.meta.get("source", ""))
        f.attrs["meta_json"] = to_json(self.meta)

    def write(self, position: int, frame: np.ndarray, info: FrameInfo) -> None:
        """Store ``frame`` (complex (L, S, C), ADC counts) and its ``info`` at ``position``."""
        self._check_position(position, info)
        frame = self._check_array(frame, self.frame_shape, "frame", position)
        self._h5["iq"][position] = frame.astype(np.complex64, copy=False)
        self._written[position] = True
        self._infos[position] = info


def write_iq_store(path: str | Path, source: FrameSource, recording: str,
                   meta: Mapping[str, Any] | None = None) -> Path:
    """Stream every frame of ``recording`` from ``source`` into an IQ store at ``path``."""
    infos = source.frame_infos(recording)
    first = source.read(recording, 0) if infos else None
    shape = tuple(first.shape) if first is not None else (0, 0, 0)
    with IQStoreWriter(path, infos[0].recording if infos else recording, len(infos), shape, meta) as w:
        for pos, info in enumerate(infos):
            w.write(pos, first if pos == 0 else source.read(recording, pos), info)
    return Path(path)


def _open_checked(path: Path, kind: str):
    import h5py

    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise DataError(path, f"cannot open as HDF5: {exc}") from exc
    k = f.attrs.get("kind")
    k = k.decode() if isinstance(k, bytes) else k
    if k != kind:
        f.close()
        raise DataError(path, f"attribute kind must be {kind!r}; found {k!r}")
    if not bool(f.attrs.get("complete", False)):
        f.close()
        raise DataError(path, "store is incomplete (attribute complete is not True); rerun the step that writes it")
    return f


def _store_files(folder_or_files, suffix: str, kind: str) -> list[Path]:
    import h5py

    if isinstance(folder_or_files, (str, Path)):
        p = Path(folder_or_files)
        if p.is_dir():
            out = []
            for c in sorted(p.glob("*.h5")):
                if c.name.startswith("."):
                    continue
                try:
                    with h5py.File(c, "r") as f:
                        k = f.attrs.get("kind")
                except OSError:
                    continue
                if (k.decode() if isinstance(k, bytes) else k) == kind:
                    out.append(c)
            return out
        if p.is_file():
            return [p]
        raise DataError(p, f"expected a folder of {suffix} stores or a store file; found nothing there")
    return [Path(x) for x in folder_or_files]


class IQStore:
    """IQ stores (a folder, one file, or a list of files) as a :class:`FrameSource`; reads are lazy."""

    def __init__(self, folder_or_files: str | Path | Iterable[str | Path]):
        files = _store_files(folder_or_files, IQ_SUFFIX, IQ_KIND)
        self._paths: dict[str, Path] = {}
        self._infos: dict[str, list[FrameInfo]] = {}
        self.attrs: dict[str, dict] = {}
        for p in files:
            with _open_checked(p, IQ_KIND) as f:
                if "iq" not in f or "frames" not in f:
                    raise DataError(p, f"IQ store needs datasets 'iq' and 'frames'; found {sorted(f.keys())}")
                rec = str(f.attrs["recording"])
                if rec in self._paths:
                    raise DataError(p, f"recording {rec!r} is already stored in {self._paths[rec]}")
                self._paths[rec] = p
                self._infos[rec] = infos_from_table(rec, f["frames"][()])
                self.attrs[rec] = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
        if not self._paths:
            where = folder_or_files if isinstance(folder_or_files, (str, Path)) else "IQStore"
            raise DataError(where, f"expected IQ stores (*{IQ_SUFFIX}, HDF5 with kind {IQ_KIND!r}); found none")
        self._handles: dict[str, Any] = {}

    def identity(self) -> str:
        """What the frames are: the identity of the source the stores were written from when every file
        records the same one (``IQStoreWriter`` meta ``source``, e.g. a simulated campaign's), else the
        content fingerprint of the files (:func:`~scorelm.io.fingerprint.files_fingerprint`)."""
        from .fingerprint import files_fingerprint

        sources = {str(a.get("source", "")) for a in self.attrs.values()}
        if len(sources) == 1 and "" not in sources:
            return sources.pop()
        return "iq-store:" + files_fingerprint(self._paths.values())

    def recordings(self) -> list[str]:
        return _recording_order(self._paths)

    def _name(self, recording: str) -> str:
        if recording in self._paths:
            return recording
        try:
            name = recording_spec(recording).name
        except KeyError:
            name = recording
        if name not in self._paths:
            raise KeyError(f"no IQ store for recording {recording!r}; stored: {', '.join(self.recordings())}")
        return name

    def frame_infos(self, recording: str) -> list[FrameInfo]:
        return list(self._infos[self._name(recording)])

    def path(self, recording: str) -> Path:
        return self._paths[self._name(recording)]

    def read(self, recording: str, position: int) -> np.ndarray:
        """Frame ``position`` of ``recording``: complex64 (L, S, C)."""
        import h5py

        name = self._name(recording)
        if name not in self._handles:
            self._handles[name] = h5py.File(self._paths[name], "r")
        ds = self._handles[name]["iq"]
        if not 0 <= position < ds.shape[0]:
            raise IndexError(f"{self._paths[name]}: position {position} outside 0..{ds.shape[0] - 1}")
        return np.asarray(ds[position], np.complex64)

    def close(self) -> None:
        for h in self._handles.values():
            h.close()
        self._handles.clear()

    def __enter__(self) -> "IQStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_handles"] = {}
        return state


# --------------------------------------------------------------------------------------------
# Token store
# --------------------------------------------------------------------------------------------

TOKEN_DATASETS = ("tokens", "mask", "peaks", "rd_maps", "frames")


class TokenStoreWriter(_StoreWriter):
    """Write one recording's front-end output to a token store.

    Args:
        path: target file (``token_store_path(folder, recording)`` by convention).
        recording: recording name.
        n_frames: F; every position must be written before the store is marked complete.
        layout: token layout (P = layout.max_peaks peaks, W = layout.token_width).
        n_devices, n_loops, n_range_bins: rd_maps shape (D, L, R) per frame.
        meta: ``frontend`` (front-end config), ``geometry``, ``profile``, optional ``config_hash``
            (default: hash of the rest of ``meta`` and the layout) and anything else JSON-able.
        levels: optional ``(n_levels, definition)``: every frame then carries n_levels per-antenna
            levels (dB), measured as ``definition`` says (``dsp.antennas.levels_definition``).

    ``write(position, tokens, mask, peaks, rd_maps, info, levels=None)``: tokens float (P, W), mask
    bool (P,), peaks int (P, 2), rd_maps float (D, L, R) in dB, levels float (n_levels,) dB when the
    store has levels; tokens, rd_maps and levels must be finite.
    """

    kind = TOKEN_KIND

    def __init__(self, path: str | Path, recording: str, n_frames: int, layout: TokenLayout,
                 n_devices: int, n_loops: int, n_range_bins: int, meta: Mapping[str, Any] | None = None,
                 levels: tuple[int, Mapping[str, Any]] | None = None):
        super().__init__(path, recording, n_frames)
        self.levels = None if levels is None else (int(levels[0]), dict(levels[1]))
        if n_devices != layout.n_devices:
            raise ValueError(f"n_devices={n_devices} disagrees with layout.n_devices={layout.n_devices}")
        self.layout = layout
        self.rd_shape = (int(n_devices), int(n_loops), int(n_range_bins))
        self.meta = dict(meta or {})
        self.config_hash = str(self.meta.get("config_hash") or
                               config_hash({"layout": layout, **{k: v for k, v in self.meta.items()
                                                                 if k != "config_hash"}}))

    def _create(self, f) -> None:
        F, P, W = self.n_frames, self.layout.max_peaks, self.layout.token_width
        f.create_dataset("tokens", shape=(F, P, W), dtype=np.float32)
        f.create_dataset("mask", shape=(F, P), dtype=bool)
        f.create_dataset("peaks", shape=(F, P, 2), dtype=np.int16, fillvalue=-1)
        f.create_dataset("rd_maps", shape=(F, *self.rd_shape), dtype=np.float32,
                         chunks=(1, *self.rd_shape) if F else None)
        f.attrs["layout_json"] = to_json(self.layout)
        f.attrs["geometry_json"] = to_json(self.meta.get("geometry"))
        f.attrs["profile_json"] = to_json(self.meta.get("profile"))
        f.attrs["frontend_json"] = to_json(self.meta.get("frontend"))
        f.attrs["meta_json"] = to_json(self.meta)
        f.attrs["config_hash"] = self.config_hash
        if self.levels is not None:
            f.create_dataset("antenna_levels", shape=(F, self.levels[0]), dtype=np.float64)
            f.attrs["antenna_levels_json"] = to_json(self.levels[1])

    def write(self, position: int, tokens: np.ndarray, mask: np.ndarray, peaks: np.ndarray,
              rd_maps: np.ndarray, info: FrameInfo, levels: np.ndarray | None = None) -> None:
        self._check_position(position, info)
        P, W = self.layout.max_peaks, self.layout.token_width
        tokens = self._check_array(tokens, (P, W), "tokens", position)
        mask = self._check_array(mask, (P,), "mask", position)
        peaks = self._check_array(peaks, (P, 2), "peaks", position)
        rd_maps = self._check_array(rd_maps, self.rd_shape, "rd_maps", position)
        if (levels is None) != (self.levels is None):
            raise DataError(self.path, f"frame {position}: this store {'needs' if self.levels else 'has no'} "
                                       "antenna levels")
        f = self._h5
        if levels is not None:
            f["antenna_levels"][position] = self._check_array(levels, (self.levels[0],), "antenna levels", position)
        f["tokens"][position] = tokens.astype(np.float32, copy=False)
        f["mask"][position] = mask.astype(bool, copy=False)
        f["peaks"][position] = peaks.astype(np.int16, copy=False)
        f["rd_maps"][position] = rd_maps.astype(np.float32, copy=False)
        self._written[position] = True
        self._infos[position] = info


def is_complete(path: str | Path, config_hash: str | None = None) -> bool:
    """True when ``path`` is a finished store (and, if given, was written with ``config_hash``)."""
    import h5py

    path = Path(path)
    if not path.is_file():
        return False
    try:
        with h5py.File(path, "r") as f:
            if not bool(f.attrs.get("complete", False)):
                return False
            if config_hash is not None:
                h = f.attrs.get("config_hash")
                h = h.decode() if isinstance(h, bytes) else h
                return h == config_hash
            return True
    except OSError:
        return False


def _attr_json(f, name: str):
    v = f.attrs.get(name)
    if v is None:
        return None
    return json.loads(v.decode() if isinstance(v, bytes) else v)


def read_token_store(path: str | Path) -> FrameSet:
    """One token store as a :class:`FrameSet` (labels = fault ids, quality = FrameInfo.quality_ok)."""
    path = Path(path)
    with _open_checked(path, TOKEN_KIND) as f:
        missing = [k for k in TOKEN_DATASETS if k not in f]
        if missing:
            raise DataError(path, f"token store lacks datasets {missing}; found {sorted(f.keys())}")
        rec = str(f.attrs.get("recording", ""))
        table = f["frames"][()]
        n = len(table)
        arrays = {k: f[k][()] for k in ("tokens", "mask", "peaks", "rd_maps")}
        for k, a in arrays.items():
            if a.shape[0] != n:
                raise DataError(path, f"dataset {k!r} must have {n} frames like 'frames'; found shape {a.shape}")
        meta = {"recording": rec, "path": str(path), "layout": _attr_json(f, "layout_json"),
                "geometry": _attr_json(f, "geometry_json"), "profile": _attr_json(f, "profile_json"),
                "frontend": _attr_json(f, "frontend_json"),
                "config_hash": str(f.attrs.get("config_hash", ""))}
        levels = _stored_levels(f, path, n, meta)
    return FrameSet(tokens=arrays["tokens"].astype(np.float32, copy=False),
                    mask=arrays["mask"].astype(bool, copy=False),
                    peaks=arrays["peaks"].astype(np.int16, copy=False),
                    rd_maps=arrays["rd_maps"].astype(np.float32, copy=False),
                    labels=table["fault"].astype(np.int64), severity=table["severity"].astype(np.int64),
                    recording=np.array([rec] * n, dtype=object), index=table["index"].astype(np.int64),
                    time_s=table["time_s"].astype(np.float64), ego_speed=table["ego_speed_m_s"].astype(np.float64),
                    quality=table["quality_ok"].astype(bool), antenna_levels=levels, meta=meta)


def _stored_levels(f, path: Path, n: int, meta: dict) -> np.ndarray | None:
    """A token store's antenna levels (n, n_levels) dB, or None when it has none or they were measured
    by another level definition than ``dsp.antennas``'s (then ``meta["antenna_levels_stale"]`` says which)."""
    from ..dsp.antennas import levels_definition

    if "antenna_levels" not in f:
        return None
    definition = _attr_json(f, "antenna_levels_json") or {}
    current = levels_definition(definition.get("n_bins", 0), definition.get("n_rx", 0))
    if definition != current:
        meta["antenna_levels_stale"] = definition
        return None
    levels = f["antenna_levels"][()]
    if levels.shape[0] != n or levels.ndim != 2:
        raise DataError(path, f"dataset 'antenna_levels' must have {n} frames like 'frames'; found shape {levels.shape}")
    if not np.isfinite(levels).all():
        raise DataError(path, f"dataset 'antenna_levels' holds {int((~np.isfinite(levels)).sum())} NaN/Inf values; "
                              "expected finite levels (dB)")
    meta["antenna_levels"] = definition
    return levels.astype(np.float64, copy=False)


def _iq_reader(source: FrameSource):
    """(recording, FrameInfo.index) -> frame, through ``source``'s positions."""
    positions: dict[str, dict[int, int]] = {}

    def read(recording: str, index: int) -> np.ndarray:
        if recording not in positions:
            positions[recording] = {info.index: pos for pos, info in enumerate(source.frame_infos(recording))}
        pos = positions[recording].get(int(index))
        if pos is None:
            raise KeyError(f"IQ source has no frame with index {index} in recording {recording!r}")
        return source.read(recording, pos)

    return read


def load_frameset(token_dir: str | Path, recordings: Iterable[str] | None = None,
                  iq_source: FrameSource | None = None) -> FrameSet:
    """Concatenate the token stores in ``token_dir`` into one FrameSet.

    Recordings come in ``RECORDING_NAMES`` order, any others after, sorted. ``recordings`` limits the
    set (names or aliases). All stores must share one ``config_hash`` and token shape. With
    ``iq_source``, the FrameSet's ``iq_reader`` reads raw frames from it.
    """
    token_dir = Path(token_dir)
    files = _store_files(token_dir, TOKEN_SUFFIX, TOKEN_KIND)
    sets = {}
    for p in files:
        fs = read_token_store(p)
        rec = fs.meta["recording"]
        if rec in sets:
            raise DataError(p, f"recording {rec!r} is already stored in {sets[rec].meta['path']}")
        sets[rec] = fs
    if not sets:
        raise DataError(token_dir, f"expected token stores (*{TOKEN_SUFFIX}); found none")
    if recordings is not None:
        wanted = []
        for r in recordings:
            name = r if r in sets else _canonical_or_self(r)
            if name not in sets:
                raise DataError(token_dir, f"no token store for recording {r!r}; stored: "
                                           f"{', '.join(_recording_order(sets))}")
            wanted.append(name)
        sets = {r: sets[r] for r in wanted}
    order = _recording_order(sets)
    first = sets[order[0]]
    for r in order[1:]:
        s = sets[r]
        if s.meta["config_hash"] != first.meta["config_hash"]:
            raise DataError(s.meta["path"], f"config_hash must match {first.meta['path']} "
                                            f"({first.meta['config_hash']}); found {s.meta['config_hash']}")
        if s.tokens.shape[1:] != first.tokens.shape[1:] or s.rd_maps.shape[1:] != first.rd_maps.shape[1:]:
            raise DataError(s.meta["path"], f"tokens/rd_maps per frame must be {first.tokens.shape[1:]} / "
                                            f"{first.rd_maps.shape[1:]}; found {s.tokens.shape[1:]} / "
                                            f"{s.rd_maps.shape[1:]}")
    out = FrameSet.concat([sets[r] for r in order])
    levels_meta = out.meta.get("antenna_levels")        # FrameSet.concat keeps it only when every store has levels
    out.meta = {k: v for k, v in first.meta.items()
                if k not in ("recording", "path", "antenna_levels", "antenna_levels_stale")}
    if out.antenna_levels is not None:
        out.meta["antenna_levels"] = levels_meta
    stale = [sets[r].meta["antenna_levels_stale"] for r in order if "antenna_levels_stale" in sets[r].meta]
    if stale:
        out.meta["antenna_levels_stale"] = stale[0]
    out.meta["recordings"] = order
    out.meta["paths"] = {r: sets[r].meta["path"] for r in order}
    if iq_source is not None:
        out.iq_reader = _iq_reader(iq_source)
    return out


def _canonical_or_self(name: str) -> str:
    try:
        return recording_spec(name).name
    except KeyError:
        return name
