import numpy as np
import pytest
from scorelm.errors import DataError
from scorelm.methods.score.readout import DirectionalReadout, certified_radius, margins, window_means


def fitted(seed=0, d=16):
    rng = np.random.default_rng(seed)
    centres = rng.standard_normal((5, d)) * 3
    labels = np.repeat(np.arange(5), 6)
    wz = centres[labels] + 0.3 * rng.standard_normal((30, d))
    return DirectionalReadout.fit(wz, labels), wz, labels, rng


def test_scores_match_an_independent_numpy_computation():
    ro, wz, labels, rng = fitted()
    mu = [wz[labels == c].mean(0) for c in range(5)]
    q = rng.standard_normal((7, wz.shape[1]))
    expected = np.zeros((7, 4))
    for j in range(7):
        v = (q[j] - mu[0]) / (np.linalg.norm(q[j] - mu[0]) + 1e-9)
        for c in range(1, 5):
            dc = (mu[c] - mu[0]) / (np.linalg.norm(mu[c] - mu[0]) + 1e-9)
            expected[j, c - 1] = dc @ v
    np.testing.assert_allclose(ro.scores(q), expected, rtol=1e-12, atol=1e-12)
    assert ro.n_coefficients == 5 * wz.shape[1]


def test_scores_are_radially_invariant_about_the_healthy_centre():
    ro, wz, labels, rng = fitted(1)
    q = rng.standard_normal((5, wz.shape[1]))
    for scale in (0.01, 0.5, 3.0, 1e3):
        np.testing.assert_allclose(ro.scores(ro.mu0 + scale * (q - ro.mu0)), ro.scores(q), rtol=1e-7, atol=1e-9)


def test_a_perturbation_smaller_than_the_certified_radius_keeps_the_decision():
    ro, wz, labels, rng = fitted(2)
    q = rng.standard_normal((200, wz.shape[1])) * 3
    s = ro.scores(q)
    radius = certified_radius(s)
    v = ro.query_directions(q)
    pred = np.argmax(s, axis=1)
    for _ in range(20):
        noise = rng.standard_normal(v.shape)
        noise *= (0.999 * radius * rng.random(len(v)))[:, None] / np.linalg.norm(noise, axis=1, keepdims=True)
        assert np.array_equal(np.argmax((v + noise) @ ro.directions.T, axis=1), pred)
    np.testing.assert_allclose(margins(s), 2 * radius)


def test_readout_decides_among_faults_only_and_recovers_separated_classes():
    ro, wz, labels, rng = fitted(3)
    fault = labels > 0
    assert set(np.unique(ro.predict(wz))) <= {1, 2, 3, 4}
    assert np.mean(ro.predict(wz[fault]) == labels[fault]) > 0.95


def test_window_means_average_frame_embeddings():
    z = np.arange(12, dtype=float).reshape(6, 2)
    np.testing.assert_allclose(window_means(z, [np.array([0, 1]), np.array([5])]), [[1, 2], [10, 11]])
    with pytest.raises(DataError):
        window_means(z, [np.array([], int)])


def test_fit_names_missing_classes():
    with pytest.raises(DataError, match="classes \\[3\\]"):
        DirectionalReadout.fit(np.random.default_rng(0).standard_normal((4, 3)), np.array([0, 1, 2, 4]))


def test_recentred_readout_keeps_the_source_directions_and_measures_from_the_new_centre():
    rng = np.random.default_rng(3)
    mu0, dirs = rng.standard_normal(8), rng.standard_normal((4, 8))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    ro = DirectionalReadout(mu0, dirs)
    shift = rng.standard_normal(8) * 5
    moved = ro.recentred(mu0 + shift)
    np.testing.assert_array_equal(moved.directions, ro.directions)
    z = rng.standard_normal((5, 8))
    np.testing.assert_allclose(moved.scores(z + shift), ro.scores(z))     # a shared session offset cancels
    assert ro.mu0 is not moved.mu0 and np.array_equal(ro.mu0, mu0)
