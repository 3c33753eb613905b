import math

from scorelm.protocol.fold_study import mean_or_none


def test_the_mean_leaves_out_missing_and_non_finite_values_and_is_none_without_numbers():
    assert mean_or_none([1.0, None, 3.0, math.nan]) == 2.0
    assert mean_or_none(x for x in [None, math.inf]) is None and mean_or_none([]) is None
