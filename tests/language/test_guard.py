import pytest

from scorelm.language.guard import guard_answer, unsupported_observations
from scorelm.language.qa_data import GUIDANCE
from scorelm.language.renderer import render_answer


@pytest.mark.parametrize("sentence,rule", [
    ("There is a complete absence of echoes from the scene.", "echo_absence"),
    ("The returns are missing in front of the vehicle.", "echo_absence"),
    ("The Doppler frequency increased sharply.", "doppler_phase"),
    ("An elevated phase variance was recorded.", "doppler_phase"),
    ("Receiver 3 has failed.", "numbered_receiver"),
    ("The third receiver is dead.", "numbered_receiver"),
    ("Receiver three is faulty.", "numbered_receiver"),
    ("The target shows an elliptical return pattern.", "return_shape"),
    ("A figure-eight pattern appears in the returns.", "return_shape"),
    ("The bracket has been tightened and the radar now works normally.", "verified_repair"),
    ("The repair was verified by the technician.", "verified_repair"),
    ("The sensor is tilted by 5 degrees.", "measured_value"),
    ("The noise floor is elevated.", "signal_level"),
    ("We observed strong clutter near the bumper.", "signal_level"),
])
def test_asserted_observations_are_flagged(sentence, rule):
    check = unsupported_observations(sentence)
    assert check.flagged and rule in {h[0] for h in check.hits}


@pytest.mark.parametrize("sentence", [
    "Check whether any echoes are missing in front of the vehicle.",
    "If the Doppler spectrum changes, inspect the mount.",
    "Blockage can reduce signal strength.",
    "Blockage reduces the signal strength reaching the receivers.",
    "A loose bracket may cause oscillation of the sensor.",
    "Inspect the receiver channels and their connections.",
    "Vibration typically spreads energy in Doppler.",
    "The radar scores indicate misalignment.",
    "Repeat a controlled measurement.",
])
def test_explanations_and_conditional_advice_are_not_flagged(sentence):
    assert not unsupported_observations(sentence).flagged


def test_guidance_templates_assert_no_unsupported_observation():
    for text in GUIDANCE.values():
        assert not unsupported_observations(text).flagged


def test_renderer_is_class_conditioned_and_ignores_wording():
    assert render_answer(3, "a") == render_answer(3, "b") == GUIDANCE[3]
    assert len({render_answer(f) for f in range(1, 5)}) == 4


def test_guard_keeps_a_faithful_answer():
    r = guard_answer(GUIDANCE[2], decision=2)
    assert not r.fired and r.text == GUIDANCE[2] and r.judged == 2


def test_guard_replaces_a_disagreeing_answer_with_the_decision_guidance():
    r = guard_answer("The radar scores indicate blockage. Clean the radome.", decision=4)
    assert r.fired and r.text == GUIDANCE[4] and "differs" in r.reasons[0]


def test_guard_replaces_an_unsupported_answer_even_with_the_right_fault():
    r = guard_answer("The radar scores indicate blockage. The echoes are absent.", decision=3)
    assert r.fired and r.text == GUIDANCE[3] and any("echo_absence" in x for x in r.reasons)
