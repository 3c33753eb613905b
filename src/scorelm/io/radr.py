"""The Rad-R ML cache (``training_cache.h5``) as a :class:`~scorelm.recordings.FrameSource`.

The cache holds per-frame datasets along one leading axis N (1,800 frames, 200 sampled from each
of the nine captures; paper "Cache and capture exclusions"):

    capture    (N,)                   capture name (Rad-R spelling: yaw0, degrade1, vib2, ...)
    frame_idx  (N,)                   frame number inside the capture
    rd_map     (N, 224, 224)          range-Doppler image, dB, min-max normalised (not used for tokens)
    <iq>       (N, L, S, C) complex   raw IQ frame, canonical layout (64, 256, 192), ADC counts
               or (N, L, S, C, 2) real with a trailing (real, imag) axis
    <fault>, <severity>  (N,)         labels (names or integer codes)

Only ``capture``, ``frame_idx`` and ``rd_map`` are known names; the others are found through a key
map (:data:`DEFAULT_KEYS`, overridable) and a missing key raises :class:`DataError` listing every
dataset the file holds.

Frames are grouped per capture (canonical recording names through ``scorelm.recordings``), sorted
by ``frame_idx``, and numbered 0.. in that order (``FrameInfo.index``; the original frame numbers
stay available through :meth:`RadRCache.source_frame_index`). Time is ``position / (10/3 Hz)``,
the cache's nominal sampling rate (paper "Observation units"), unless the file has a time dataset.

Labels come from the project's label table when the capture name is known to it (the file's own
labels are then only checked for consistency); otherwise from the file's labels, else -1.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..atomic import atomic_path
from ..errors import DataError
from ..radar import CascadeGeometry, ChirpProfile
from ..recordings import RECORDING_NAMES, Fault, FrameInfo, recording_spec

CACHE_RATE_HZ = 10.0 / 3.0
"""Nominal frame rate of the cache's sampled frames (paper "Observation units": 10/3 Hz)."""

UNKNOWN_LABEL = -1

DEFAULT_KEYS: dict[str, tuple[str, ...]] = {
    "capture": ("capture",),
    "frame_idx": ("frame_idx",),
    "iq": ("iq", "raw_iq", "adc", "frames", "radar_cube"),
    "rd_map": ("rd_map",),
    "fault": ("fault", "fault_label", "label"),
    "severity": ("severity", "severity_label"),
    "time": ("time_s", "time", "timestamp"),
    "ego_speed": ("ego_speed_m_s", "ego_speed", "speed"),
}
REQUIRED_KEYS: tuple[str, ...] = ("capture", "frame_idx", "iq")


def _decode(values: np.ndarray) -> list[str]:
    return [v.decode() if isinstance(v, bytes) else str(v) for v in values.tolist()]


def _fault_id(value) -> int:
    """A fault label from the file (a class name, alias or integer id) as an int."""
    if isinstance(value, (bytes, str)):
        s = value.decode() if isinstance(value, bytes) else value
        s = s.strip().lower()
        for f in Fault:
            if f.label == s:
                return int(f)
        try:
            return int(recording_spec(s).fault)
        except KeyError:
            pass
        try:
            return int(s)
        except ValueError:
            return UNKNOWN_LABEL
    return int(value)


class RadRCache:
    """Frames of a Rad-R ``training_cache.h5``, grouped per capture.

    Args:
        path: the HDF5 cache file.
        key_map: role -> dataset name or list of candidate names, overriding :data:`DEFAULT_KEYS`
            (roles: capture, frame_idx, iq, rd_map, fault, severity, time, ego_speed). A role the
            caller names explicitly must exist in the file.
        profile, geometry: expected radar (frame shape ``geometry.frame_shape(profile)``).
    """

    def __init__(self, path: str | Path, key_map: Mapping[str, str | Sequence[str]] | None = None,
                 profile: ChirpProfile = ChirpProfile(), geometry: CascadeGeometry = CascadeGeometry.mmwcas()):
        import h5py

        self.path = Path(path)
        if not self.path.is_file():
            raise DataError(self.path, "expected a Rad-R HDF5 cache file; found no such file")
        self.profile, self.geometry = profile, geometry
        self.frame_shape = geometry.frame_shape(profile)
        key_map = dict(key_map or {})
        unknown = set(key_map) - set(DEFAULT_KEYS)
        if unknown:
            raise ValueError(f"key_map: unknown roles {sorted(unknown)}; known roles: {', '.join(DEFAULT_KEYS)}")
        self._h5 = None
        try:
            f = h5py.File(self.path, "r")
        except OSError as exc:
            raise DataError(self.path, f"cannot open as HDF5: {exc}") from exc
        with f:
            self.file_keys = self._dataset_names(f)
            self.keys: dict[str, str | None] = {}
            for role, defaults in DEFAULT_KEYS.items():
                given = key_map.get(role)
                cands = (given,) if isinstance(given, str) else tuple(given) if given is not None else defaults
                found = next((k for k in cands if k in self.file_keys), None)
                if found is None and (role in REQUIRED_KEYS or given is not None):
                    raise DataError(self.path, f"no dataset for {role!r}: looked for {list(cands)}; the file holds "
                                               f"{self.file_keys} (pass key_map={{{role!r}: <name>}}, on the command "
                                               f"line --radr-key {role}=<name>)")
                self.keys[role] = found
            self._load_index(f)

    # --- file structure ----------------------------------------------------------------
    @staticmethod
    def _dataset_names(f) -> list[str]:
        import h5py

        names: list[str] = []
        f.visititems(lambda name, obj: names.append(name) if isinstance(obj, h5py.Dataset) else None)
        return sorted(names)

    def _load_index(self, f) -> None:
        cap_ds = f[self.keys["capture"]]
        n = cap_ds.shape[0] if cap_ds.shape else 0
        self.n_rows = n
        for role, key in self.keys.items():
            if key is not None and (not f[key].shape or f[key].shape[0] != n):
                shape = f[key].shape
                raise DataError(self.path, f"dataset {key!r} ({role}) must have {n} rows like {self.keys['capture']!r}; "
                                           f"found shape {shape}")
        raw_caps = cap_ds[()]
        if raw_caps.dtype.kind in "iu":
            names = cap_ds.attrs.get("names", f.attrs.get("capture_names"))
            if names is None:
                raise DataError(self.path, f"dataset {self.keys['capture']!r} holds integer codes and no 'names' "
                                           "attribute; expected capture names")
            names = _decode(np.asarray(names))
            captures = [names[int(c)] for c in raw_caps]
        else:
            captures = _decode(np.asarray(raw_caps))
        frame_idx = np.asarray(f[self.keys["frame_idx"]][()]).astype(np.int64).reshape(n)

        iq = f[self.keys["iq"]]
        tail = tuple(iq.shape[1:])
        if iq.dtype.kind == "c" and tail == self.frame_shape:
            self._split = False
        elif iq.dtype.kind in "fiu" and tail == self.frame_shape + (2,):
            self._split = True
        else:
            raise DataError(self.path, f"dataset {self.keys['iq']!r} must be complex (N, {', '.join(map(str, self.frame_shape))}) "
                                       f"or real (N, {', '.join(map(str, self.frame_shape))}, 2); "
                                       f"found {iq.dtype} {tuple(iq.shape)}")

        fault = f[self.keys["fault"]][()] if self.keys["fault"] else None
        severity = f[self.keys["severity"]][()] if self.keys["severity"] else None
        times = np.asarray(f[self.keys["time"]][()], float).reshape(n) if self.keys["time"] else None
        speed = np.asarray(f[self.keys["ego_speed"]][()], float).reshape(n) if self.keys["ego_speed"] else None

        # Group rows per canonical recording, sorted by frame_idx.
        groups: dict[str, list[int]] = {}
        for row, cap in enumerate(captures):
            try:
                name = recording_spec(cap).name
            except KeyError:
                name = cap
            groups.setdefault(name, []).append(row)
        order = [r for r in RECORDING_NAMES if r in groups] + sorted(r for r in groups if r not in RECORDING_NAMES)
        self._rows: dict[str, np.ndarray] = {}
        self._infos: dict[str, list[FrameInfo]] = {}
        self.file_labels: dict[str, tuple[int, int] | None] = {}
        for name in order:
            rows = np.asarray(groups[name])
            rows = rows[np.argsort(frame_idx[rows], kind="stable")]
            self._rows[name] = rows
            fid, sev = self._labels_of(name, rows, fault, severity)
            if times is not None:
                t = times[rows] - times[rows[0]]
            else:
                t = np.arange(len(rows)) / CACHE_RATE_HZ
            v = speed[rows] if speed is not None else np.full(len(rows), np.nan)
            self._infos[name] = [FrameInfo(name, i, float(t[i]), float(v[i]), fid, sev) for i in range(len(rows))]
        self._frame_idx = frame_idx

    def _labels_of(self, name: str, rows: np.ndarray, fault, severity) -> tuple[int, int]:
        file_f = file_s = None
        file_f_is_name = False
        if fault is not None:
            vals = {_fault_id(v) for v in np.asarray(fault)[rows].tolist()}
            if len(vals) != 1:
                raise DataError(self.path, f"dataset {self.keys['fault']!r}: capture {name!r} must carry one fault "
                                           f"label; found {sorted(vals)}")
            file_f = vals.pop()
            file_f_is_name = isinstance(np.asarray(fault).flat[0], (bytes, str))
        if severity is not None:
            vals = {int(v) for v in np.asarray(severity)[rows].tolist()}
            if len(vals) != 1:
                raise DataError(self.path, f"dataset {self.keys['severity']!r}: capture {name!r} must carry one "
                                           f"severity; found {sorted(vals)}")
            file_s = vals.pop()
        self.file_labels[name] = (file_f, file_s) if (file_f is not None or file_s is not None) else None
        try:
            spec = recording_spec(name)
        except KeyError:
            return (UNKNOWN_LABEL if file_f is None else file_f, UNKNOWN_LABEL if file_s is None else file_s)
        if file_f is not None and file_f_is_name and file_f != int(spec.fault):
            raise DataError(self.path, f"dataset {self.keys['fault']!r}: capture {name!r} is labelled "
                                       f"{Fault(file_f).label if file_f in Fault._value2member_map_ else file_f}; "
                                       f"the label table says {spec.fault.label}")
        return int(spec.fault), int(spec.severity)

    # --- open handle (lazy; dropped when pickled) --------------------------------------
    @property
    def _file(self):
        if self._h5 is None:
            import h5py
            self._h5 = h5py.File(self.path, "r")
        return self._h5

    def close(self) -> None:
        if self._h5 is not None:
            self._h5.close()
            self._h5 = None

    def __enter__(self) -> "RadRCache":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_h5"] = None
        return state

    # --- FrameSource --------------------------------------------------------------------
    def identity(self) -> str:
        """Content identity of the cache file with the dataset roles read from it
        (:func:`~scorelm.io.fingerprint.files_fingerprint`)."""
        from .fingerprint import files_fingerprint

        return "radr:" + files_fingerprint([self.path], sorted(self.keys.items()))

    def recordings(self) -> list[str]:
        return list(self._rows)

    def _name(self, recording: str) -> str:
        if recording in self._rows:
            return recording
        try:
            name = recording_spec(recording).name
        except KeyError:
            name = recording
        if name not in self._rows:
            raise KeyError(f"{self.path}: no capture {recording!r}; the cache holds {', '.join(self._rows)}")
        return name

    def frame_infos(self, recording: str) -> list[FrameInfo]:
        return list(self._infos[self._name(recording)])

    def source_frame_index(self, recording: str) -> np.ndarray:
        """(n_frames,) the cache's ``frame_idx`` of each frame of ``recording``, in position order."""
        return self._frame_idx[self._rows[self._name(recording)]].copy()

    def row(self, recording: str, position: int) -> int:
        """Row of the cache file holding frame ``position`` of ``recording``."""
        return int(self._rows[self._name(recording)][position])

    def read(self, recording: str, position: int) -> np.ndarray:
        """Frame ``position`` of ``recording`` as complex64 (n_loops, n_samples, n_channels)."""
        name = self._name(recording)
        row = self.row(name, position)
        key = self.keys["iq"]
        a = self._file[key][row]
        frame = (a[..., 0] + 1j * a[..., 1]).astype(np.complex64) if self._split else np.asarray(a, np.complex64)
        bad = ~np.isfinite(frame)
        if bad.any():
            raise DataError(self.path, f"dataset {key!r} frame {row} (capture {name!r}, frame_idx "
                                       f"{int(self._frame_idx[row])}) holds {int(bad.sum())} NaN/Inf values; "
                                       "expected finite samples")
        return frame

    def rd_map(self, recording: str, position: int) -> np.ndarray:
        """The cache's own range-Doppler image of a frame (dB, min-max normalised), float32."""
        if self.keys["rd_map"] is None:
            raise DataError(self.path, f"no dataset for 'rd_map'; the file holds {self.file_keys}")
        return np.asarray(self._file[self.keys["rd_map"]][self.row(recording, position)], np.float32)


def write_radr_cache(path: str | Path, iq: np.ndarray, capture: Sequence[str], frame_idx: Sequence[int],
                     fault: Sequence | None = None, severity: Sequence[int] | None = None,
                     rd_map: np.ndarray | None = None, time_s: Sequence[float] | None = None,
                     iq_key: str = "iq", split_complex: bool = False, fault_key: str = "fault",
                     severity_key: str = "severity") -> Path:
    """Write a cache file in the Rad-R layout (for fixtures and for exporting simulated data).

    Args:
        iq: complex (N, L, S, C) frames, ADC counts.
        capture: (N,) capture names; frame_idx: (N,) frame numbers.
        fault: optional (N,) labels (names or ints); severity: optional (N,) ints.
        rd_map: optional (N, H, W) float32 images; time_s: optional (N,) seconds.
        split_complex: store IQ as real (N, L, S, C, 2) instead of complex.
    """
    import h5py

    iq = np.asarray(iq)
    n = iq.shape[0]
    for name, v in (("capture", capture), ("frame_idx", frame_idx), ("fault", fault), ("severity", severity),
                    ("rd_map", rd_map), ("time_s", time_s)):
        if v is not None and len(v) != n:
            raise DataError(name, f"must have {n} rows like `iq`; got {len(v)}")
    path = Path(path)
    with atomic_path(path, ".h5.part") as tmp:
        with h5py.File(tmp, "w") as f:
            f.create_dataset("capture", data=np.array([str(c) for c in capture], dtype=object),
                             dtype=h5py.string_dtype())
            f.create_dataset("frame_idx", data=np.asarray(frame_idx, np.int64))
            chunk = (1,) + iq.shape[1:] + ((2,) if split_complex else ())
            if split_complex:
                f.create_dataset(iq_key, data=np.stack([iq.real, iq.imag], axis=-1).astype(np.float32), chunks=chunk)
            else:
                f.create_dataset(iq_key, data=iq.astype(np.complex64), chunks=chunk)
            if fault is not None:
                fa = np.asarray(fault)
                if fa.dtype.kind in "US":
                    f.create_dataset(fault_key, data=np.array([str(x) for x in fa], dtype=object),
                                     dtype=h5py.string_dtype())
                else:
                    f.create_dataset(fault_key, data=fa.astype(np.int64))
            if severity is not None:
                f.create_dataset(severity_key, data=np.asarray(severity, np.int64))
            if rd_map is not None:
                f.create_dataset("rd_map", data=np.asarray(rd_map, np.float32))
            if time_s is not None:
                f.create_dataset("time_s", data=np.asarray(time_s, np.float64))
    return path
