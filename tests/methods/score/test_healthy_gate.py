import json

import numpy as np
import pytest

from scorelm.errors import DataError
from scorelm.methods.score.healthy_gate import GateConfig, HealthyGate, conformal_rank
from scorelm.methods.score.readout import DirectionalReadout

D = 64


def healthy(n, seed=0, d=D):
    return np.random.default_rng(seed).standard_normal((n, d))


def with_faults(h, seed=1):
    """Healthy windows plus four shifted fault clusters, labelled 0..4."""
    rng = np.random.default_rng(seed)
    faults = [rng.standard_normal((8, h.shape[1])) + 4.0 * rng.standard_normal(h.shape[1]) for _ in range(4)]
    z = np.concatenate([h, *faults])
    labels = np.concatenate([np.zeros(len(h), int), np.repeat(np.arange(1, 5), 8)])
    return z, labels


def test_a_shifted_cluster_is_flagged_and_fresh_healthy_windows_are_not():
    gate = HealthyGate.fit(healthy(200), np.zeros(200))
    shifted = healthy(500, seed=2) + 1.0                         # ||shift|| = 8, about one healthy radius
    assert gate.fault_present(shifted).mean() > 0.99
    assert gate.fault_present(healthy(500, seed=3)).mean() < 0.15


@pytest.mark.parametrize("q", [0.8, 0.95])
def test_in_distribution_healthy_windows_are_flagged_at_about_one_minus_q(q):
    gate = HealthyGate.fit(healthy(400), np.zeros(400), GateConfig(q))
    rate = gate.fault_present(healthy(20_000, seed=5)).mean()
    assert abs(rate - (1 - q)) < 0.03


def test_loo_threshold_exceeds_the_in_sample_one_by_n_over_n_minus_one():
    n = 12
    h = healthy(n)
    gate = HealthyGate.fit(h, np.zeros(n))
    in_sample = np.sort(gate.statistic(h))[gate.rank - 1]
    assert gate.threshold > in_sample
    np.testing.assert_allclose(gate.threshold / in_sample, n / (n - 1), rtol=1e-12)
    # the LOO statistics are the held-out distances: recompute one by hand
    i = 3
    other = np.delete(h, i, axis=0).mean(0)
    np.testing.assert_allclose(gate.loo_statistics[i] * gate.scale, np.linalg.norm(h[i] - other), rtol=1e-12)


def test_with_few_healthy_windows_the_loo_threshold_keeps_false_alarms_near_the_rank_bound():
    rng = np.random.default_rng(7)
    loo, in_sample = [], []
    for _ in range(150):
        h = rng.standard_normal((20, D))
        g = HealthyGate.fit(h, np.zeros(20))
        t = g.statistic(rng.standard_normal((1000, D)))
        loo.append(np.mean(t > g.threshold))
        in_sample.append(np.mean(t > np.sort(g.statistic(h))[g.rank - 1]))
    assert abs(np.mean(loo) - HealthyGate.fit(h, np.zeros(20)).nominal_false_alarm) < 0.03
    assert np.mean(in_sample) > 2 * np.mean(loo)


def test_conformal_rank_and_its_nominal_rate():
    assert conformal_rank(19, 0.95) == 19 and conformal_rank(10, 0.95) == 10 and conformal_rank(200, 0.95) == 191
    g = HealthyGate.fit(healthy(10), np.zeros(10))
    assert g.threshold == g.loo_statistics.max()
    assert g.nominal_false_alarm == pytest.approx(1 / 11)


def test_only_healthy_windows_shape_the_gate_and_its_centre_is_the_readouts_mu0():
    h = healthy(30)
    z, labels = with_faults(h)
    g = HealthyGate.fit(z, labels)
    alone = HealthyGate.fit(h, np.zeros(30))
    np.testing.assert_allclose(g.mu, alone.mu)
    assert g.threshold == alone.threshold and g.scale == alone.scale
    np.testing.assert_allclose(g.mu, DirectionalReadout.fit(z, labels).mu0, rtol=1e-12)
    assert g.fault_present(z[labels != 0]).all()


def test_dict_round_trip_through_json_keeps_every_statistic():
    z, labels = with_faults(healthy(25))
    g = HealthyGate.fit(z, labels, GateConfig(0.9))
    back = HealthyGate.from_dict(json.loads(json.dumps(g.to_dict())))
    np.testing.assert_array_equal(back.statistic(z), g.statistic(z))
    assert back.threshold == g.threshold and back.quantile == 0.9


def test_bad_input_raises_naming_the_argument():
    h = healthy(10)
    with pytest.raises(DataError, match="window_labels"):
        HealthyGate.fit(h, np.zeros(9))
    with pytest.raises(DataError, match="window_z"):
        HealthyGate.fit(h[0], np.zeros(1))
    bad = h.copy()
    bad[2, 5] = np.nan
    with pytest.raises(DataError, match="NaN"):
        HealthyGate.fit(bad, np.zeros(10))
    with pytest.raises(DataError, match="at least 2 healthy"):
        HealthyGate.fit(h, np.r_[np.zeros(1), np.ones(9)])
    with pytest.raises(DataError, match="identical"):
        HealthyGate.fit(np.ones((5, D)), np.zeros(5))
    g = HealthyGate.fit(h, np.zeros(10))
    with pytest.raises(DataError, match=r"\(n, 64\)"):
        g.statistic(np.zeros((3, 32)))
    with pytest.raises(DataError, match="NaN"):
        g.fault_present(np.full((1, D), np.inf))
    with pytest.raises(ValueError, match="quantile"):
        GateConfig(1.0)
    with pytest.raises(DataError, match="missing"):
        HealthyGate.from_dict({"mu": [0.0]})


def test_recentred_gate_moves_its_centre_and_widens_the_threshold_for_a_k_window_reference():
    rng = np.random.default_rng(5)
    z = rng.standard_normal((10, 6))
    gate = HealthyGate.fit(z, np.zeros(10, int))
    ref = rng.standard_normal((3, 6)) + 4.0
    moved = gate.recentred(ref)
    np.testing.assert_allclose(moved.mu, ref.mean(axis=0))
    assert moved.scale == gate.scale
    assert moved.threshold == pytest.approx(gate.threshold * np.sqrt((1 + 1 / 3) / (1 + 1 / 9)))
    assert not moved.fault_present(ref.mean(axis=0)[None])[0] and gate.fault_present(ref.mean(axis=0)[None])[0]
    with pytest.raises(DataError, match="reference_z"):
        gate.recentred(np.zeros((2, 5)))
