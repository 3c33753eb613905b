"""TI MMWCAS raw captures (TDA2 capture card / mmWave Studio): reader and writer.

A capture folder holds, per device and per file segment ``NNNN``::

    master_0000_data.bin  master_0000_idx.bin  slave1_0000_data.bin ... slave3_0000_idx.bin
    <name>.mmwave.json    (optional; chirp configuration, gives the TX firing order)

Byte layout (``shared/spec/cascade-format.md``):

- data file: little-endian int16, I then Q. One device frame in C order
  ``[loop][chirp slot][sample][rx (rx_per_device)][I,Q]``; frame k starts at
  ``k * device_frame_bytes`` where ``device_frame_bytes = loops * n_tx * samples * rx_per_device * 2 * 2``
  (3,145,728 bytes for the MMWCAS profile).
- index file: 24-byte header ``<IIIIQ`` (tag ``b"bckt"``, version 1, flags, frames, data file size)
  followed by one 48-byte entry ``<HHIHH4IIQQ`` per frame (tag ``b"id"``, version, flags, width
  (int16 per chirp line), height (chirp lines), four pitch/meta words, size, timestamp, byte offset).
  Inferred, not documented by TI: the entry flags carry the device number in bits 8-9 and the
  timestamps count microseconds.

:class:`CascadeCapture` is the one place that maps this file order to the canonical frame
``complex64 (n_loops, n_samples, n_channels)`` with ``channel = slot * n_rx + rx`` and rx running
device by device, master first. Frames are read one at a time from the files (``np.fromfile`` at an
offset), never the whole recording.

Labels: a capture whose recording name is in the label table (``scorelm.recordings``, aliases
included) gets that fault and severity; any other capture is *unlabelled*: fault and severity
:data:`UNKNOWN_LABEL` (-1) unless ``fault=`` / ``severity=`` are given.
"""
from __future__ import annotations

import contextlib
import json
import re
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator, Sequence

import numpy as np

from ..atomic import atomic_path
from ..errors import DataError
from ..radar import CascadeGeometry, ChirpProfile
from ..recordings import FrameInfo, recording_spec

UNKNOWN_LABEL = -1
"""Fault id and severity of a capture whose recording name is not in the label table."""

HEADER_FORMAT = "<IIIIQ"
ENTRY_FORMAT = "<HHIHH4IIQQ"
HEADER_BYTES = struct.calcsize(HEADER_FORMAT)   # 24
ENTRY_BYTES = struct.calcsize(ENTRY_FORMAT)     # 48
HEADER_TAG = struct.unpack("<I", b"bckt")[0]
ENTRY_TAG = struct.unpack("<H", b"id")[0]
# Also accept the tags written with the opposite byte order (the ASCII reads backwards in a hex dump).
_HEADER_TAGS = (HEADER_TAG, struct.unpack(">I", b"bckt")[0])
_ENTRY_TAGS = (ENTRY_TAG, struct.unpack(">H", b"id")[0])
HEADER_VERSION = 1
DEVICE_FLAG_SHIFT = 8          # inferred: device number in bits 8-9 of an entry's flags
DEVICE_FLAG_MASK = 0x3 << DEVICE_FLAG_SHIFT

_SEGMENT_RE = re.compile(r"^(?P<device>[A-Za-z0-9]+)_(?P<segment>\d{4})_(?P<kind>data|idx)\.bin$")


def device_frame_bytes(profile: ChirpProfile, geometry: CascadeGeometry) -> int:
    """Bytes of one device's frame: loops * n_tx * samples * rx_per_device * (I, Q) * int16."""
    return profile.n_loops * geometry.n_tx * profile.n_samples * geometry.rx_per_device * 2 * 2


def _chirp_line(profile: ChirpProfile, geometry: CascadeGeometry) -> tuple[int, int]:
    """(width, height) of a frame as the index file describes it: int16 per chirp line, chirp lines."""
    return profile.n_samples * geometry.rx_per_device * 2, geometry.n_tx * profile.n_loops


@dataclass(frozen=True)
class IndexEntry:
    """One frame's record in an ``*_idx.bin`` file."""

    tag: int
    version: int
    flags: int
    width: int
    height: int
    meta: tuple[int, int, int, int]
    size: int
    timestamp: int
    offset: int

    @property
    def device(self) -> int:
        """Device number from bits 8-9 of ``flags`` (inferred meaning)."""
        return (self.flags & DEVICE_FLAG_MASK) >> DEVICE_FLAG_SHIFT


@dataclass(frozen=True)
class IndexFile:
    """A parsed ``*_idx.bin``: header fields plus entries."""

    path: Path
    tag: int
    version: int
    flags: int
    n_frames: int
    data_size: int
    entries: tuple[IndexEntry, ...]

    @property
    def timestamps(self) -> np.ndarray:
        """(n_frames,) uint64 entry timestamps (microseconds, inferred)."""
        return np.array([e.timestamp for e in self.entries], dtype=np.uint64)


def read_index(path: str | Path) -> IndexFile:
    """Parse an index file, checking its tag, version and entry count."""
    path = Path(path)
    raw = path.read_bytes()
    if len(raw) < HEADER_BYTES:
        raise DataError(path, f"index file must start with a {HEADER_BYTES}-byte header; file has {len(raw)} bytes")
    tag, version, flags, n_frames, data_size = struct.unpack_from(HEADER_FORMAT, raw, 0)
    if tag not in _HEADER_TAGS:
        raise DataError(path, f"index header tag must be {HEADER_TAG:#010x} (ASCII 'bckt'); found {tag:#010x}")
    if version != HEADER_VERSION:
        raise DataError(path, f"index header version must be {HEADER_VERSION}; found {version}")
    body = len(raw) - HEADER_BYTES
    if body != n_frames * ENTRY_BYTES:
        raise DataError(path, f"header announces {n_frames} frames = {n_frames * ENTRY_BYTES} bytes of "
                              f"{ENTRY_BYTES}-byte entries; found {body} bytes ({body / ENTRY_BYTES:g} entries)")
    entries = []
    for k in range(n_frames):
        f = struct.unpack_from(ENTRY_FORMAT, raw, HEADER_BYTES + k * ENTRY_BYTES)
        e = IndexEntry(f[0], f[1], f[2], f[3], f[4], tuple(f[5:9]), f[9], f[10], f[11])
        if e.tag not in _ENTRY_TAGS:
            raise DataError(path, f"entry {k}: tag must be {ENTRY_TAG:#06x} (ASCII 'id'); found {e.tag:#06x}")
        entries.append(e)
    return IndexFile(path, tag, version, flags, n_frames, data_size, tuple(entries))


# --------------------------------------------------------------------------------------------
# mmwave.json: TX firing order
# --------------------------------------------------------------------------------------------

def _as_int(v) -> int:
    return int(v, 0) if isinstance(v, str) else int(v)


def tx_order_from_json(path: str | Path, geometry: CascadeGeometry) -> tuple[int, ...]:
    """TX fired in each chirp slot (1-based physical TX ids), from an mmWave Studio ``*.mmwave.json``.

    Reads ``mmWaveDevices[].rfConfig.rlChirps[].rlChirpCfg_t.{chirpStartIdx, chirpEndIdx, txEnable}``.
    Bit ``b`` of device ``d``'s ``txEnable`` is physical TX ``d * tx_per_device + b + 1`` (TI's cascade
    numbering: master holds TX 1-3, slave3 TX 10-12). Each slot must fire exactly one TX (TDM-MIMO).
    When ``rlFrameCfg_t`` gives ``chirpStartIdx``/``chirpEndIdx``, only those slots count.
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DataError(path, f"cannot parse chirp configuration JSON: {exc}") from exc
    devices = doc.get("mmWaveDevices")
    if not isinstance(devices, list) or not devices:
        raise DataError(path, "expected a non-empty 'mmWaveDevices' list; found "
                              f"{type(devices).__name__ if devices is not None else 'no such key'}")
    n_phys = len(geometry.tx_az)
    if n_phys % geometry.n_devices:
        raise DataError(path, f"geometry has {n_phys} TX for {geometry.n_devices} devices; expected a multiple")
    tx_per_device = n_phys // geometry.n_devices
    fired: dict[int, list[int]] = {}
    frame_range: tuple[int, int] | None = None
    for pos, dev in enumerate(devices):
        d = _as_int(dev.get("mmWaveDeviceId", pos))
        if not 0 <= d < geometry.n_devices:
            raise DataError(path, f"mmWaveDeviceId {d} outside 0..{geometry.n_devices - 1}")
        rf = dev.get("rfConfig", {})
        fcfg = rf.get("rlFrameCfg_t")
        if isinstance(fcfg, dict) and "chirpStartIdx" in fcfg and "chirpEndIdx" in fcfg and frame_range is None:
            frame_range = (_as_int(fcfg["chirpStartIdx"]), _as_int(fcfg["chirpEndIdx"]))
        for item in rf.get("rlChirps", []):
            cfg = item.get("rlChirpCfg_t", item)
            try:
                start, end, tx = _as_int(cfg["chirpStartIdx"]), _as_int(cfg["chirpEndIdx"]), _as_int(cfg["txEnable"])
            except KeyError as exc:
                raise DataError(path, f"device {d}: rlChirpCfg_t lacks {exc}; expected chirpStartIdx, "
                                      "chirpEndIdx and txEnable") from exc
            for b in range(tx_per_device):
                if tx >> b & 1:
                    for slot in range(start, end + 1):
                        fired.setdefault(slot, []).append(d * tx_per_device + b + 1)
            if tx >> tx_per_device:
                raise DataError(path, f"device {d}: txEnable {tx:#x} sets bits beyond its {tx_per_device} TX")
    if frame_range is not None:
        lo, hi = frame_range
        fired = {s - lo: t for s, t in fired.items() if lo <= s <= hi}
    if not fired:
        raise DataError(path, "no chirp enables any TX; expected one TX per chirp slot")
    slots = sorted(fired)
    if slots != list(range(len(slots))):
        raise DataError(path, f"chirp slots firing a TX must be 0..{len(slots) - 1} without gaps; found {slots}")
    multi = {s: t for s, t in fired.items() if len(t) != 1}
    if multi:
        raise DataError(path, f"each chirp slot must fire exactly one TX (TDM-MIMO); found {multi}")
    order = tuple(fired[s][0] for s in slots)
    if len(set(order)) != len(order):
        raise DataError(path, f"a TX fires in several slots of one loop; found order {order}")
    return order


def _check_json_profile(path: Path, profile: ChirpProfile) -> None:
    """Check the json's loops per frame and ADC samples against ``profile`` where it states them."""
    try:
        doc = json.loads(path.read_text())
        rf = doc["mmWaveDevices"][0].get("rfConfig", {})
    except (OSError, ValueError, KeyError, IndexError, AttributeError):
        return
    fcfg = rf.get("rlFrameCfg_t", {})
    if isinstance(fcfg, dict) and "numLoops" in fcfg and _as_int(fcfg["numLoops"]) != profile.n_loops:
        raise DataError(path, f"rlFrameCfg_t.numLoops must match the profile's {profile.n_loops} loops; "
                              f"found {_as_int(fcfg['numLoops'])}")
    for item in rf.get("rlProfiles", []):
        cfg = item.get("rlProfileCfg_t", item) if isinstance(item, dict) else {}
        if "numAdcSamples" in cfg and _as_int(cfg["numAdcSamples"]) != profile.n_samples:
            raise DataError(path, f"rlProfileCfg_t.numAdcSamples must match the profile's {profile.n_samples} "
                                  f"samples; found {_as_int(cfg['numAdcSamples'])}")


# --------------------------------------------------------------------------------------------
# Reader
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Segment:
    number: int
    data: tuple[Path, ...]        # per device
    index: tuple[IndexFile, ...]  # per device
    n_frames: int


class CascadeCapture:
    """One raw MMWCAS capture folder as a :class:`~scorelm.recordings.FrameSource` of one recording.

    Args:
        folder: capture folder with ``<device>_<NNNN>_data.bin`` / ``_idx.bin`` per device and segment.
        profile: chirp profile the capture used (sets samples and loops per frame).
        geometry: array geometry; its TX order is replaced by the one in ``*.mmwave.json`` if present.
        skip_first_frame: drop the first frame of every segment (a capture-card artefact that TI's
            own processing skips); on by default.
        recording: recording name (default: the folder name). Looked up in the label table.
        fault, severity: labels for a capture whose name is not in the table (default -1, unknown).
        ego_speed_m_s: scalar or (n_frames,) ego speed in m/s for the kept frames; NaN if not given.

    Attributes:
        geometry: the geometry with the capture's TX order.
        tx_order_source: ``"json"`` or ``"geometry"``.
        time_source: ``"timestamps"`` (index timestamps, microseconds) or ``"nominal"`` (frame period,
            used when the timestamps do not increase).
    """

    def __init__(self, folder: str | Path, profile: ChirpProfile = ChirpProfile(),
                 geometry: CascadeGeometry = CascadeGeometry.mmwcas(), skip_first_frame: bool = True,
                 recording: str | None = None, fault: int | None = None, severity: int | None = None,
                 ego_speed_m_s: float | Sequence[float] | None = None):
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise DataError(self.folder, "expected a capture folder; found no such directory")
        self.profile = profile
        self.skip_first_frame = bool(skip_first_frame)
        self.recording = recording or self.folder.name
        jsons = sorted(self.folder.glob("*.mmwave.json"))
        if len(jsons) > 1:
            raise DataError(self.folder, f"expected at most one *.mmwave.json; found {[p.name for p in jsons]}")
        if jsons:
            _check_json_profile(jsons[0], profile)
            geometry = geometry.with_tx_order(tx_order_from_json(jsons[0], geometry))
            self.tx_order_source = "json"
        else:
            self.tx_order_source = "geometry"
        self.geometry = geometry
        self.frame_bytes = device_frame_bytes(profile, geometry)
        self._segments = self._find_segments()
        self._locations = [(si, k) for si, seg in enumerate(self._segments)
                           for k in range(1 if self.skip_first_frame else 0, seg.n_frames)]
        self._labels(fault, severity)
        self._infos = self._build_infos(ego_speed_m_s)

    # --- discovery and validation -------------------------------------------------------
    def _find_segments(self) -> list[_Segment]:
        names = self.geometry.device_names
        files: dict[tuple[str, int, str], Path] = {}
        for p in self.folder.iterdir():
            m = _SEGMENT_RE.match(p.name)
            if m and m["device"] in names:
                files[(m["device"], int(m["segment"]), m["kind"])] = p
        numbers = sorted({seg for (_, seg, _) in files})
        if not numbers:
            raise DataError(self.folder, f"expected {names[0]}_0000_data.bin and _idx.bin files for devices "
                                         f"{', '.join(names)}; found none")
        segments = []
        for n in numbers:
            data, index = [], []
            for dev in names:
                for kind in ("data", "idx"):
                    if (dev, n, kind) not in files:
                        raise DataError(self.folder / f"{dev}_{n:04d}_{kind}.bin",
                                        f"missing {kind} file of device {dev}, segment {n:04d}; "
                                        f"every device ({', '.join(names)}) needs one")
                data.append(files[(dev, n, "data")])
                index.append(self._validated_index(files[(dev, n, "idx")], files[(dev, n, "data")]))
            counts = {names[d]: ix.n_frames for d, ix in enumerate(index)}
            if len(set(counts.values())) != 1:
                raise DataError(self.folder, f"segment {n:04d}: every device must hold the same number of "
                                             f"frames; found {counts}")
            segments.append(_Segment(n, tuple(data), tuple(index), index[0].n_frames))
        return segments

    def _validated_index(self, idx_path: Path, data_path: Path) -> IndexFile:
        ix = read_index(idx_path)
        fb = self.frame_bytes
        actual = data_path.stat().st_size
        if ix.data_size != actual:
            raise DataError(data_path, f"index {idx_path.name} announces a {ix.data_size}-byte data file; "
                                       f"found {actual} bytes")
        if actual != ix.n_frames * fb:
            raise DataError(data_path, f"expected {ix.n_frames} frames x {fb} bytes = {ix.n_frames * fb} bytes "
                                       f"(profile: {self.profile.n_loops} loops x {self.geometry.n_tx} TX x "
                                       f"{self.profile.n_samples} samples x {self.geometry.rx_per_device} RX x "
                                       f"I/Q int16); found {actual} bytes")
        width, height = _chirp_line(self.profile, self.geometry)
        for k, e in enumerate(ix.entries):
            if e.size != fb:
                raise DataError(idx_path, f"entry {k}: frame size must be {fb} bytes; found {e.size}")
            if e.offset != k * fb:
                raise DataError(idx_path, f"entry {k}: frame offset must be {k * fb}; found {e.offset}")
            if (e.width, e.height) != (width, height):
                raise DataError(idx_path, f"entry {k}: frame must be {width} int16 x {height} chirp lines; "
                                          f"found {e.width} x {e.height}")
        return ix

    # --- labels and per-frame info --------------------------------------------------------
    def _labels(self, fault: int | None, severity: int | None) -> None:
        try:
            spec = recording_spec(self.recording)
            self.recording = spec.name
            known_fault, known_sev = int(spec.fault), int(spec.severity)
        except KeyError:
            known_fault, known_sev = UNKNOWN_LABEL, UNKNOWN_LABEL
        self.fault = known_fault if fault is None else int(fault)
        self.severity = known_sev if severity is None else int(severity)

    def _build_infos(self, ego_speed) -> list[FrameInfo]:
        n = len(self._locations)
        ts = np.array([float(self._segments[si].index[0].entries[k].timestamp) for si, k in self._locations])
        if n <= 1 or np.all(np.diff(ts) > 0):
            times = (ts - ts[0]) * 1e-6 if n else ts
            self.time_source = "timestamps"
        else:
            times = np.arange(n) * self.profile.frame_period_s
            self.time_source = "nominal"
        if ego_speed is None:
            speed = np.full(n, np.nan)
        else:
            speed = np.broadcast_to(np.asarray(ego_speed, float), (n,)) if np.ndim(ego_speed) == 0 \
                else np.asarray(ego_speed, float)
            if speed.shape != (n,):
                raise DataError("ego_speed_m_s", f"must be a scalar or have shape ({n},); got {speed.shape}")
        return [FrameInfo(self.recording, i, float(times[i]), float(speed[i]), self.fault, self.severity)
                for i in range(n)]

    # --- FrameSource --------------------------------------------------------------------
    def identity(self) -> str:
        """Content identity of the kept frames (:func:`~scorelm.io.fingerprint.files_fingerprint` of every
        data and index file, with the first-frame rule, chirp profile and TX order)."""
        from dataclasses import asdict

        from .fingerprint import files_fingerprint

        files = [p for seg in self._segments for p in seg.data] + \
                [ix.path for seg in self._segments for ix in seg.index]
        return "ti-cascade:" + files_fingerprint(files, self.skip_first_frame, sorted(asdict(self.profile).items()),
                                                 tuple(self.geometry.tx_order))

    def recordings(self) -> list[str]:
        return [self.recording]

    def frame_infos(self, recording: str | None = None) -> list[FrameInfo]:
        self._check_recording(recording)
        return list(self._infos)

    def __len__(self) -> int:
        return len(self._locations)

    @property
    def frame_shape(self) -> tuple[int, int, int]:
        return self.geometry.frame_shape(self.profile)

    def location(self, position: int) -> tuple[int, int]:
        """(segment number, frame within the segment's files) of kept frame ``position``."""
        si, k = self._locations[position]
        return self._segments[si].number, k

    def timestamps_us(self) -> np.ndarray:
        """(n_frames,) uint64 master index timestamps of the kept frames."""
        return np.array([self._segments[si].index[0].entries[k].timestamp for si, k in self._locations],
                        dtype=np.uint64)

    def read(self, recording: str | None, position: int) -> np.ndarray:
        """Frame ``position`` as complex64 (n_loops, n_samples, n_channels), read from disk."""
        self._check_recording(recording)
        if not 0 <= position < len(self._locations):
            raise IndexError(f"{self.folder}: frame position {position} outside 0..{len(self._locations) - 1}")
        si, k = self._locations[position]
        seg = self._segments[si]
        g, p = self.geometry, self.profile
        R = g.rx_per_device
        count = self.frame_bytes // 2
        # Gather devices side by side in file order (loop, slot, sample, device, rx, I/Q), then one
        # transpose to (loop, sample, slot, device, rx) = canonical (loop, sample, slot * n_rx + rx).
        buf = np.empty((p.n_loops, g.n_tx, p.n_samples, g.n_devices, R, 2), np.float32)
        for d, path in enumerate(seg.data):
            raw = np.fromfile(path, dtype="<i2", count=count, offset=seg.index[d].entries[k].offset)
            if raw.size != count:
                raise DataError(path, f"frame {k}: expected {count} int16 values; read {raw.size}")
            buf[:, :, :, d] = raw.reshape(p.n_loops, g.n_tx, p.n_samples, R, 2)
        out = np.ascontiguousarray(buf.view(np.complex64)[..., 0].transpose(0, 2, 1, 3, 4))
        return out.reshape(p.n_loops, p.n_samples, g.n_channels)

    def __iter__(self) -> Iterator[tuple[np.ndarray, FrameInfo]]:
        for i, info in enumerate(self._infos):
            yield self.read(self.recording, i), info

    def _check_recording(self, recording: str | None) -> None:
        if recording is not None and recording != self.recording:
            try:
                if recording_spec(recording).name == self.recording:
                    return
            except KeyError:
                pass
            raise KeyError(f"{self.folder}: holds recording {self.recording!r}; asked for {recording!r}")


# --------------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------------

def _to_int16(x: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(x), -32768, 32767).astype("<i2")


def frame_to_device_bytes(frame: np.ndarray, device: int, profile: ChirpProfile,
                          geometry: CascadeGeometry) -> bytes:
    """Device ``device``'s share of a canonical frame in TI file order, as int16 bytes.

    Args:
        frame: complex (n_loops, n_samples, n_channels) canonical frame, ADC counts.
    """
    g, p = geometry, profile
    R = g.rx_per_device
    f = frame.reshape(p.n_loops, p.n_samples, g.n_tx, g.n_rx)[:, :, :, device * R:(device + 1) * R]
    f = f.transpose(0, 2, 1, 3)                                  # (loop, slot, sample, rx)
    out = np.empty(f.shape + (2,), "<i2")
    out[..., 0] = _to_int16(f.real)
    out[..., 1] = _to_int16(f.imag)
    return out.tobytes()


def mmwave_json(profile: ChirpProfile, geometry: CascadeGeometry) -> dict:
    """A minimal mmWave Studio style configuration stating loops, samples and the TX order."""
    n_phys = len(geometry.tx_az)
    tpd = n_phys // geometry.n_devices
    devices = []
    for d in range(geometry.n_devices):
        chirps = []
        for slot, tx in enumerate(geometry.tx_order):
            dev, bit = divmod(tx - 1, tpd)
            chirps.append({"rlChirpCfg_t": {"chirpStartIdx": slot, "chirpEndIdx": slot, "profileId": 0,
                                            "txEnable": hex(1 << bit if dev == d else 0)}})
        devices.append({"mmWaveDeviceId": d, "rfConfig": {
            "rlProfiles": [{"rlProfileCfg_t": {"profileId": 0, "numAdcSamples": profile.n_samples,
                                               "digOutSampleRate": profile.sample_rate_hz / 1e3,
                                               "freqSlopeConst_MHz_usec": profile.slope_hz_per_s / 1e12,
                                               "startFreqConst_GHz": profile.start_freq_hz / 1e9,
                                               "idleTimeConst_usec": profile.idle_time_s * 1e6,
                                               "adcStartTimeConst_usec": profile.adc_start_s * 1e6,
                                               "rampEndTime_usec": profile.ramp_end_s * 1e6}}],
            "rlChirps": chirps,
            "rlFrameCfg_t": {"chirpStartIdx": 0, "chirpEndIdx": geometry.n_tx - 1, "numLoops": profile.n_loops,
                             "framePeriodicity_msec": profile.frame_period_s * 1e3}}})
    return {"mmWaveDevices": devices}


def write_cascade_capture(folder: str | Path, frames: Iterable[np.ndarray],
                          profile: ChirpProfile = ChirpProfile(),
                          geometry: CascadeGeometry = CascadeGeometry.mmwcas(),
                          timestamps_us: Sequence[int] | None = None, segment: int = 0,
                          write_json: bool = True, json_name: str = "capture.mmwave.json") -> int:
    """Write canonical frames as a raw capture segment that :class:`CascadeCapture` reads back.

    Args:
        folder: output folder (created).
        frames: iterable of complex (n_loops, n_samples, n_channels) frames in ADC counts; consumed one
            at a time. Real and imaginary parts are rounded to int16 and clipped to its range.
        timestamps_us: per-frame timestamps (microseconds); default ``i * frame_period``.
        segment: file segment number ``NNNN``.
        write_json: also write a minimal ``*.mmwave.json`` stating the TX order.

    Returns the number of frames written. Files appear only once complete (written beside, then renamed).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    shape = geometry.frame_shape(profile)
    fb = device_frame_bytes(profile, geometry)
    width, height = _chirp_line(profile, geometry)
    names = geometry.device_names
    if geometry.n_devices > 4:
        raise ValueError(f"write_cascade_capture: device number must fit 2 flag bits; got {geometry.n_devices} devices")
    stamps: list[int] = []
    with contextlib.ExitStack() as stack:
        data_tmp = [stack.enter_context(atomic_path(folder / f"{n}_{segment:04d}_data.bin")) for n in names]
        idx_tmp = [stack.enter_context(atomic_path(folder / f"{n}_{segment:04d}_idx.bin")) for n in names]
        handles = [stack.enter_context(open(p, "wb")) for p in data_tmp]
        n_frames = 0
        for i, frame in enumerate(frames):
            frame = np.asarray(frame)
            if frame.shape != shape:
                raise DataError("frames", f"frame {i} must have shape {shape}; got {frame.shape}")
            if not np.all(np.isfinite(frame)):
                raise DataError("frames", f"frame {i} holds NaN/Inf; expected finite ADC counts")
            for d, h in enumerate(handles):
                h.write(frame_to_device_bytes(frame, d, profile, geometry))
            n_frames += 1
        for h in handles:
            h.close()
        if timestamps_us is None:
            stamps = [int(round(i * profile.frame_period_s * 1e6)) for i in range(n_frames)]
        else:
            stamps = [int(t) for t in timestamps_us]
            if len(stamps) != n_frames:
                raise DataError("timestamps_us", f"expected {n_frames} timestamps (one per frame); got {len(stamps)}")
        for d, p in enumerate(idx_tmp):
            parts = [struct.pack(HEADER_FORMAT, HEADER_TAG, HEADER_VERSION, 0, n_frames, n_frames * fb)]
            for k in range(n_frames):
                parts.append(struct.pack(ENTRY_FORMAT, ENTRY_TAG, 1, d << DEVICE_FLAG_SHIFT, width, height,
                                         0, 0, 0, 0, fb, stamps[k], k * fb))
            p.write_bytes(b"".join(parts))
    if write_json:
        from ..atomic import write_json as _write_json
        _write_json(folder / json_name, mmwave_json(profile, geometry))
    return n_frames
