import pytest

from scorelm.language.judge import combined_error, judge_fault, summarize
from scorelm.language.qa_data import GUIDANCE
from scorelm.recordings import Fault


@pytest.mark.parametrize("text,expected", [
    ("The radar scores indicate vibration.", Fault.VIBRATION),
    ("The sensor is vibrating on its bracket.", Fault.VIBRATION),
    ("An oscillation of the mount is the likely cause.", Fault.VIBRATION),
    ("The radar appears misaligned.", Fault.MISALIGNMENT),
    ("The yaw of the sensor is off; correct the mounting angle.", Fault.MISALIGNMENT),
    ("The radome is covered by debris.", Fault.BLOCKAGE),
    ("An obstruction in front of the sensor blocks the view.", Fault.BLOCKAGE),
    ("The radar signal indicates degradation.", Fault.DEGRADATION),
    ("This points to a receiver fault.", Fault.DEGRADATION),
    ("The fault is vibration, not blockage.", Fault.VIBRATION),
    ("It is not blockage; the scores indicate misalignment.", Fault.MISALIGNMENT),
    ("The scores indicate degradation. If blockage is suspected, clean the radome.", Fault.DEGRADATION),
])
def test_judge_reads_synonyms_negations_and_conditionals(text, expected):
    assert judge_fault(text).label == int(expected)


def test_two_diagnosed_faults_are_contradictory_not_credited():
    j = judge_fault("The scores indicate vibration. On reflection, the radar is misaligned.")
    assert j.label is None and j.status == "contradictory" and set(j.diagnosed) == {1, 2}


def test_no_fault_word_is_unresolved():
    j = judge_fault("Please inspect the radar and repeat the measurement.")
    assert j.label is None and j.status == "unresolved"


def test_every_guidance_template_judges_as_its_own_fault():
    for fault, text in GUIDANCE.items():
        assert judge_fault(text).label == fault


def test_combined_error_counts_overlap_once():
    assert [combined_error(e, u) for e, u in [(0, 0), (1, 0), (0, 1), (1, 1)]] == [0, 1, 1, 1]


def test_summary_counts_canonical_inconsistent_and_per_class():
    recs = [
        dict(qid="Q001", window="a", annotation=1, decision=1, label=1, capped=False, unsupported=False, text="x"),
        dict(qid="Q002", window="a", annotation=1, decision=1, label=2, capped=True, unsupported=True, text="y"),
        dict(qid="Q003", window="b", annotation=3, decision=4, label=4, capped=False, unsupported=False, text="x"),
    ]
    s = summarize(recs, {"Q001", "Q003"})
    assert (s["n"], s["correct"], s["agree"]) == (3, 1, 2)
    assert (s["canonical_n"], s["canonical_correct"], s["canonical_agree"]) == (2, 1, 2)
    assert s["capped"] == 1 and s["unsupported"] == 1 and s["combined_error"] == 2
    assert s["windows_inconsistent"] == 1 and s["per_class_correct"]["vibration"] == "1/2"
    assert s["per_class_correct"]["blockage"] == "0/1" and s["unique_texts"] == 2
