"""Recordings, frames and labels: the one label table and its name aliases.

Class ids (``Fault``): 0 healthy, 1 vibration, 2 misalignment, 3 blockage, 4 degradation.
SCORE's readout outputs the four faults (ids 1..4); competitors output all five.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from enum import IntEnum
from typing import Iterator, Protocol, runtime_checkable

import numpy as np


class Fault(IntEnum):
    HEALTHY = 0
    VIBRATION = 1
    MISALIGNMENT = 2
    BLOCKAGE = 3
    DEGRADATION = 4

    @property
    def label(self) -> str:
        return self.name.lower()


CLASS_NAMES: tuple[str, ...] = tuple(f.label for f in Fault)      # 5 classes
FAULT_NAMES: tuple[str, ...] = CLASS_NAMES[1:]                     # the 4 faults, r_w order


@dataclass(frozen=True)
class RecordingSpec:
    """One row of the label table."""

    name: str                     # canonical name (SCORE paper spelling)
    fault: Fault
    severity: int                 # 0 healthy, 1 or 2
    setting: str                  # human-readable acquisition setting
    aliases: tuple[str, ...] = ()


# The nine Rad-R captures; aliases cover Rad-R's own spellings (yaw0/yaw2, degrade0/1, vib1/2).
RECORDINGS: tuple[RecordingSpec, ...] = (
    RecordingSpec("healthy", Fault.HEALTHY, 0, "no fault", ("normal", "baseline")),
    RecordingSpec("vibration1", Fault.VIBRATION, 1, "20 Hz vibration", ("vib1", "vibration_1")),
    RecordingSpec("vibration2", Fault.VIBRATION, 2, "40 Hz vibration", ("vib2", "vibration_2")),
    RecordingSpec("misalignment1", Fault.MISALIGNMENT, 1, "5 deg yaw", ("yaw0", "yaw1", "misalignment_1")),
    RecordingSpec("misalignment2", Fault.MISALIGNMENT, 2, "10 deg yaw", ("yaw2", "misalignment_2")),
    RecordingSpec("blockage1", Fault.BLOCKAGE, 1, "30% radome blockage", ("block1", "blockage_1")),
    RecordingSpec("blockage2", Fault.BLOCKAGE, 2, "60% radome blockage", ("block2", "blockage_2")),
    RecordingSpec("degradation1", Fault.DEGRADATION, 1, "6/16 RX covered", ("degrade0", "degradation_1", "rx1")),
    RecordingSpec("degradation2", Fault.DEGRADATION, 2, "10/16 RX covered", ("degrade1", "degradation_2", "rx2")),
)
RECORDING_NAMES: tuple[str, ...] = tuple(r.name for r in RECORDINGS)
FAULT_RECORDINGS: tuple[str, ...] = tuple(r.name for r in RECORDINGS if r.fault != Fault.HEALTHY)

_ALIASES: dict[str, RecordingSpec] = {}
for _r in RECORDINGS:
    for _a in (_r.name, *_r.aliases):
        _ALIASES[_a.lower()] = _r


def recording_spec(name: str) -> RecordingSpec:
    """Look up a recording by canonical name or alias (case-insensitive)."""
    key = str(name).strip().lower()
    if key not in _ALIASES:
        raise KeyError(f"unknown recording {name!r}; known names: {', '.join(RECORDING_NAMES)} "
                       f"(aliases: {', '.join(sorted(a for a in _ALIASES if a not in RECORDING_NAMES))})")
    return _ALIASES[key]


def canonical_name(name: str) -> str:
    return recording_spec(name).name


def other_severity(name: str) -> str:
    """The same fault's recording at the other acquisition setting."""
    spec = recording_spec(name)
    if spec.fault == Fault.HEALTHY:
        raise ValueError("healthy has no other severity")
    return next(r.name for r in RECORDINGS if r.fault == spec.fault and r.severity != spec.severity)


@dataclass(frozen=True)
class FrameInfo:
    """Per-frame metadata carried beside every canonical frame."""

    recording: str
    index: int                    # frame index within the recording (0-based, in store order)
    time_s: float                 # acquisition time since recording start, s
    ego_speed_m_s: float          # ego speed, m/s; NaN when no speed stream is available
    fault: int                    # Fault id
    severity: int                 # 0, 1, 2
    quality_ok: bool = True       # False when a receiving device is all zero

    def to_dict(self) -> dict:
        return asdict(self)


FRAME_TABLE_DTYPE = np.dtype([("index", "<i8"), ("time_s", "<f8"), ("ego_speed_m_s", "<f8"),
                              ("fault", "<i2"), ("severity", "<i2"), ("quality_ok", "?")])


def frame_table(infos: list[FrameInfo]) -> np.ndarray:
    """Structured array (F,) of FRAME_TABLE_DTYPE for storing FrameInfos."""
    out = np.zeros(len(infos), FRAME_TABLE_DTYPE)
    for i, f in enumerate(infos):
        out[i] = (f.index, f.time_s, f.ego_speed_m_s, f.fault, f.severity, f.quality_ok)
    return out


def infos_from_table(recording: str, table: np.ndarray) -> list[FrameInfo]:
    return [FrameInfo(recording, int(r["index"]), float(r["time_s"]), float(r["ego_speed_m_s"]),
                      int(r["fault"]), int(r["severity"]), bool(r["quality_ok"])) for r in table]


@runtime_checkable
class FrameSource(Protocol):
    """Anything that yields canonical frames: TI raw captures, the Rad-R cache, IQ stores, the simulator.

    ``read(recording, i)`` returns complex64 (n_loops, n_samples, n_channels).
    """

    def recordings(self) -> list[str]: ...

    def frame_infos(self, recording: str) -> list[FrameInfo]: ...

    def read(self, recording: str, index: int) -> np.ndarray: ...

    def identity(self) -> str:
        """A content identity: equal for the same frames, different for other inputs or reader settings."""
        ...


def iter_frames(source: FrameSource, recording: str) -> Iterator[tuple[np.ndarray, FrameInfo]]:
    """Stream (frame, info) pairs of one recording, one frame in memory at a time."""
    for pos, info in enumerate(source.frame_infos(recording)):
        yield source.read(recording, pos), info
