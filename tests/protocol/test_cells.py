import math

from scorelm.protocol.cells import cell


def test_a_cell_scales_and_rounds_its_value():
    assert cell(0.4567, 1, 100) == "45.7" and cell(2.0) == "2.00" and cell(3.14159, 0) == "3"


def test_a_missing_or_non_finite_value_is_a_dash():
    assert cell(None) == cell(float("nan"), 1, 100) == cell(math.inf) == "-"
