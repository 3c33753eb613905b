"""Deterministic class-conditioned renderer of the maintenance guidance.

Beyond the paper (its Discussion asks for this comparison): the answer is the guidance template
of SCORE's decision, independent of the question wording. It is its own evaluation row and the
fallback of guarded answering (:mod:`scorelm.language.guard`).
"""
from __future__ import annotations

from scorelm.language.qa_data import guidance


def render_answer(decision: int, question: str | None = None) -> str:
    """Guidance for fault id ``decision`` (1..4); ``question`` is accepted and ignored by design."""
    return guidance(decision)


def radome_also(decision: int, transmitters_low: bool) -> bool:
    """Whether the guidance sends the inspection to the radome besides ``decision``'s own: a receiver
    (degradation) decision whose transmitters read low. Foil covers receivers only, so a transmitter
    deficit is a second fault's (a layer on the radome over them)."""
    from scorelm.recordings import Fault

    return int(decision) == Fault.DEGRADATION and bool(transmitters_low)


def evidence_step(decision: int, evidence: dict | None) -> str | None:
    """A located inspection step from the measured antenna evidence (:mod:`scorelm.dsp.antennas`), or None.

    Beyond the paper: the four scores cannot say which antenna is at fault, the evidence channel can.
    ``evidence`` is one window's ``AntennaReference.window_evidence``; ``decision`` is SCORE's fault id.
    The sentence is measured, never generated, and says so when it does not fit the decision (the
    place a second, simultaneous fault would show).
    """
    from scorelm.dsp.antennas import describe
    from scorelm.recordings import Fault

    if evidence is None:
        return None
    flagged = bool(evidence["attenuated_rx"] or evidence["attenuated_tx"])
    measured = describe(evidence)
    decision = int(decision)
    if decision == Fault.DEGRADATION:
        second = (" Transmitters read low as well, which a receiver fault cannot cause: inspect the radome over "
                  "them for a blockage too.") if radome_also(decision, evidence["attenuated_tx"]) else ""
        if evidence["attenuated_rx"]:
            return (f"{measured} Start the receiver inspection with those receivers: check their patches and "
                    f"feed lines for covering foil, tape or damage.{second}")
        return f"{measured} The evidence does not localise the receiver fault; inspect every receiver channel.{second}"
    if decision == Fault.BLOCKAGE:
        if flagged:
            return f"{measured} Start the radome inspection over those antennas."
        return f"{measured} No local attenuation confirms the blockage; inspect the whole radome."
    if flagged:
        return (f"{measured} This attenuation is not explained by the {Fault(decision).label} decision: inspect "
                f"those antennas for blockage or receiver damage as well.")
    return None
