"""FrameSet: the frames a method sees, concatenated over recordings.

Built from token stores (``scorelm.io.stores``). All arrays share the leading
frame axis F. Shapes for the MMWCAS geometry (derived from ``TokenLayout``):

    tokens    (F, P, W)  float32   P = max peaks (16), W = token width (566); unstandardised
    mask      (F, P)     bool      valid peaks m_{f,k}
    peaks     (F, P, 2)  int16     (doppler bin, range bin within the kept range bins), -1 if empty
    rd_maps   (F, D, L, R) float32 per-device range-Doppler maps, dB (D devices, L loops, R kept range bins)
    labels    (F,)       int64     Fault id of the frame's recording
    severity  (F,)       int64
    recording (F,)       object    recording name
    index     (F,)       int64     frame index inside its recording
    time_s    (F,)       float64
    ego_speed (F,)       float64   m/s, NaN if unavailable
    quality   (F,)       bool      False for an all-zero receiving device
    antenna_levels (F, n_rx + n_tx) float64 or None  per-antenna evidence levels, dB (``dsp.antennas``),
                                   when the front end measured them (``meta["antenna_levels"]`` says how)
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np


@dataclass
class FrameSet:
    tokens: np.ndarray
    mask: np.ndarray
    peaks: np.ndarray
    rd_maps: np.ndarray
    labels: np.ndarray
    severity: np.ndarray
    recording: np.ndarray
    index: np.ndarray
    time_s: np.ndarray
    ego_speed: np.ndarray
    quality: np.ndarray
    antenna_levels: Optional[np.ndarray] = None
    # Optional raw-IQ access for methods that need it (RadrNet): (recording, index) -> (L, S, C) complex64.
    iq_reader: Optional[Callable[[str, int], np.ndarray]] = field(default=None, repr=False, compare=False)
    meta: dict = field(default_factory=dict, repr=False, compare=False)

    _ARRAY_FIELDS = ("tokens", "mask", "peaks", "rd_maps", "labels", "severity", "recording", "index",
                     "time_s", "ego_speed", "quality")

    def __post_init__(self) -> None:
        n = len(self.labels)
        for name in self._ARRAY_FIELDS:
            a = getattr(self, name)
            if len(a) != n:
                raise ValueError(f"FrameSet.{name} has {len(a)} frames; expected {n}")
        if self.antenna_levels is not None and (self.antenna_levels.ndim != 2 or len(self.antenna_levels) != n):
            raise ValueError(f"FrameSet.antenna_levels must be ({n}, n_rx + n_tx); got {self.antenna_levels.shape}")

    def __len__(self) -> int:
        return len(self.labels)

    def subset(self, idx: np.ndarray) -> "FrameSet":
        """Frames ``idx`` (int positions or a boolean mask), as a new FrameSet."""
        idx = np.asarray(idx)
        kw = {name: getattr(self, name)[idx] for name in self._ARRAY_FIELDS}
        levels = None if self.antenna_levels is None else self.antenna_levels[idx]
        return FrameSet(**kw, antenna_levels=levels, iq_reader=self.iq_reader, meta=dict(self.meta))

    def recordings(self) -> list[str]:
        """Recording names in order of first appearance."""
        seen: dict[str, None] = {}
        for r in self.recording:
            seen.setdefault(str(r), None)
        return list(seen)

    def of_recording(self, name: str) -> np.ndarray:
        """Positions of the frames of recording ``name``."""
        return np.flatnonzero(self.recording == name)

    def iq(self, position: int) -> np.ndarray:
        if self.iq_reader is None:
            raise RuntimeError("this FrameSet has no raw-IQ reader; build it with an IQ store or the simulator")
        return self.iq_reader(str(self.recording[position]), int(self.index[position]))

    @staticmethod
    def concat(sets: list["FrameSet"]) -> "FrameSet":
        if not sets:
            raise ValueError("FrameSet.concat needs at least one FrameSet")
        kw = {name: np.concatenate([getattr(s, name) for s in sets]) for name in FrameSet._ARRAY_FIELDS}
        # levels only when every part has them, measured the same way
        same = all(s.antenna_levels is not None and s.meta.get("antenna_levels") == sets[0].meta.get("antenna_levels")
                   for s in sets)
        levels = np.concatenate([s.antenna_levels for s in sets]) if same else None
        meta = dict(sets[0].meta)
        if not same:
            meta.pop("antenna_levels", None)
        return FrameSet(**kw, antenna_levels=levels, iq_reader=sets[0].iq_reader, meta=meta)
