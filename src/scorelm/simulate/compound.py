"""Simultaneous faults as a :class:`~scorelm.recordings.FrameSource` (beyond the paper).

Rad-R records one fault per capture, and SCORE's readout names one fault per window. The
paper's scope section lists simultaneous-fault diagnosis as future work. The simulator can
make such captures as counterfactuals: one session's healthy drive (scene, ego track,
calibration and every per-frame draw) rendered again with one or several faults acting on the
sensor at once (:func:`~scorelm.simulate.faults.combine_fault_states`). Every recording of a
:class:`CompoundSession` therefore shares the same frames up to the faults, so a difference
between "blockage1", "degradation1" and "blockage1+degradation1" is the faults' alone.

Recording names: ``"healthy"`` (the base drive as recorded) and, for each fault set, its
components' canonical names joined by ``+`` (a one-fault set is that fault's counterfactual on
the healthy drive). A FrameInfo carries the first component's fault id and severity (it is
single-labelled); :func:`components_of` gives the whole set.
"""
from __future__ import annotations

import hashlib
from dataclasses import replace

import numpy as np

from ..errors import DataError
from ..recordings import Fault, FrameInfo, canonical_name, recording_spec
from .campaign import SimulatedCampaign
from .faults import combine_fault_states

SEPARATOR = "+"
BASE = "healthy"


def compound_name(components) -> str:
    """'blockage1+degradation1' for ('blockage_1', 'rx1'): canonical names in the given order."""
    names = [canonical_name(c) for c in components]
    if not names:
        raise ValueError("a fault set needs at least one fault recording")
    if len(set(names)) != len(names):
        raise ValueError(f"a fault set names a recording twice: {names}")
    return SEPARATOR.join(names)


def components_of(name: str) -> tuple[str, ...]:
    """The fault recordings of a compound recording name ('healthy' has none)."""
    return () if name == BASE else tuple(name.split(SEPARATOR))


class CompoundSession:
    """Counterfactual recordings of one simulated session's healthy drive; implements ``FrameSource``.

    ``fault_sets``: sequences of fault recording names of ``campaign`` (each set at most one
    vibration, no healthy, no fault twice). ``read(name, i)`` is complex64 (L, S, C) like the
    campaign's own frames.
    """

    def __init__(self, campaign: SimulatedCampaign, fault_sets):
        self.campaign = campaign
        self._sets: dict[str, tuple[str, ...]] = {}
        for fs in fault_sets:
            name = compound_name(fs)
            comps = components_of(name)
            if any(recording_spec(c).fault == Fault.HEALTHY for c in comps):
                raise ValueError(f"fault set {name!r}: healthy is not a fault")
            faults = [recording_spec(c).fault for c in comps]
            if len(set(faults)) != len(faults):
                raise ValueError(f"fault set {name!r}: one fault at two severities cannot act at once")
            self._sets[name] = comps

    @property
    def profile(self):
        return self.campaign.profile

    @property
    def geometry(self):
        return self.campaign.geometry

    def identity(self) -> str:
        blob = "|".join([self.campaign.identity(), BASE, *self._sets])
        return "compound:" + hashlib.sha256(blob.encode()).hexdigest()[:16]

    def recordings(self) -> list[str]:
        return [BASE, *self._sets]

    def _components(self, recording: str) -> tuple[str, ...]:
        if recording == BASE:
            return ()
        if recording not in self._sets:
            raise DataError("recording", f"{recording!r} is not in this compound session "
                                         f"({', '.join(self.recordings())})")
        return self._sets[recording]

    def frame_infos(self, recording: str) -> list[FrameInfo]:
        comps = self._components(recording)
        base = self.campaign.frame_infos(BASE)
        if not comps:
            return base
        first = recording_spec(comps[0])
        return [replace(i, recording=recording, fault=int(first.fault), severity=int(first.severity)) for i in base]

    def recording_summary(self, recording: str) -> dict:
        """Ground truth of one recording: its components and the antennas under a blockage layer or foil
        (``covered_rx`` 0-based receivers, ``covered_tx`` 1-based physical transmitters, as
        ``SimulatedCampaign.recording_summary``)."""
        comps = self._components(recording)
        if not comps:
            return {"recording": BASE, "components": [], "covered_rx": [], "covered_tx": []}
        st = combine_fault_states([self.campaign.state(c).fault for c in comps])
        return {"recording": recording, "components": list(comps),
                "covered_rx": [int(r) for r in np.flatnonzero(st.covered_rx)],
                "covered_tx": [int(t) + 1 for t in np.flatnonzero(st.covered_tx)]}

    def read(self, recording: str, index: int, as_int16: bool = False) -> np.ndarray:
        comps = self._components(recording)
        if not comps:
            return self.campaign.read(BASE, index, as_int16)
        return self.campaign.read_with_faults(BASE, index, comps, as_int16)
