"""The deterministic guidance and its located step from measured antenna evidence."""
from scorelm.language.renderer import evidence_step, render_answer
from scorelm.recordings import Fault


def _ev(rx=(), tx=()):
    d_rx = [21.0 if k + 1 in rx else 0.0 for k in range(16)]
    d_tx = [7.0 if k + 1 in tx else 0.0 for k in range(12)]
    return {"attenuated_rx": list(rx), "deficit_rx_db": d_rx, "attenuated_tx": list(tx), "deficit_tx_db": d_tx}


def test_render_answer_is_the_decisions_guidance_whatever_the_question():
    assert render_answer(4, "anything?") == render_answer(4) and "degradation" in render_answer(4)


def test_a_degradation_decision_with_attenuated_receivers_names_them_as_the_first_step():
    step = evidence_step(int(Fault.DEGRADATION), _ev(rx=(2, 3)))
    assert "RX2" in step and "RX3" in step and "Start the receiver inspection with those receivers" in step


def test_transmitter_deficits_under_a_receiver_decision_point_to_a_second_fault_on_the_radome():
    step = evidence_step(int(Fault.DEGRADATION), _ev(rx=(2, 3), tx=(9, 10)))
    assert "Start the receiver inspection" in step and "TX9-TX10" in step
    assert "a receiver fault cannot cause: inspect the radome over them for a blockage too" in step
    assert "blockage too" not in evidence_step(int(Fault.DEGRADATION), _ev(rx=(2, 3)))
    assert "blockage too" in evidence_step(int(Fault.DEGRADATION), _ev(tx=(4,)))


def test_a_blockage_decision_points_the_radome_inspection_at_the_attenuated_antennas():
    step = evidence_step(int(Fault.BLOCKAGE), _ev(rx=(5,), tx=(4,)))
    assert "RX5" in step and "TX4" in step and "radome inspection over those antennas" in step
    assert "whole radome" in evidence_step(int(Fault.BLOCKAGE), _ev())


def test_attenuation_that_the_decision_does_not_explain_is_flagged_and_silence_adds_nothing():
    step = evidence_step(int(Fault.VIBRATION), _ev(rx=(7,)))
    assert "not explained by the vibration decision" in step
    assert evidence_step(int(Fault.VIBRATION), _ev()) is None and evidence_step(4, None) is None
