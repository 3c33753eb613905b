"""Capture-excluded folds (paper, "Cache and capture exclusions").

Eight leave-one-fault-recording-out folds: each withholds one whole fault
recording as the target; its counterpart at the other severity stays source,
and the single healthy recording is always source. Normalisation,
representation fitting and readout calibration see source recordings only.
"""
from __future__ import annotations

from dataclasses import dataclass

from ..recordings import FAULT_RECORDINGS, RECORDING_NAMES, canonical_name, recording_spec


@dataclass(frozen=True)
class Fold:
    target: str                   # the held-out fault recording
    source: tuple[str, ...]       # every other recording present

    def __post_init__(self) -> None:
        if self.target in self.source:
            raise ValueError(f"fold {self.target!r}: the target recording is also a source recording")
        if recording_spec(self.target).fault == 0:
            raise ValueError("the healthy recording is always source; it cannot be a target")

    @property
    def name(self) -> str:
        return f"{self.target}-excluded"


def make_folds(recordings: list[str] | tuple[str, ...] = RECORDING_NAMES) -> list[Fold]:
    """One fold per fault recording present, in label-table order.

    Args:
        recordings: recording names available (canonical or aliases).
    """
    present = [canonical_name(r) for r in recordings]
    if "healthy" not in present:
        raise ValueError(f"the protocol needs the healthy recording as source; got {present}")
    order = [r for r in RECORDING_NAMES if r in present] + sorted(r for r in present if r not in RECORDING_NAMES)
    return [Fold(t, tuple(r for r in order if r != t)) for t in order if t in FAULT_RECORDINGS]


def get_fold(target: str, recordings: list[str] | tuple[str, ...] = RECORDING_NAMES) -> Fold:
    target = canonical_name(target)
    for f in make_folds(recordings):
        if f.target == target:
            return f
    raise KeyError(f"no fold holds out {target!r}")
