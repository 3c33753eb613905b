"""fast_math: the kernels' float32 exponential and logarithm against float64 numpy, edge arguments included."""
import numba as nb
import numpy as np

from scorelm.methods.fast_math import exp, exp_f32, log, log_f32


@nb.njit(fastmath=True, error_model="numpy")
def _apply_exp(x, out):
    for i in range(x.shape[0]):
        out[i] = exp_f32(x[i])


@nb.njit(fastmath=True, error_model="numpy")
def _apply_log(x, out):
    for i in range(x.shape[0]):
        out[i] = log_f32(x[i])


@nb.njit(fastmath=True, error_model="numpy")
def _apply_dispatched(x, out_exp, out_log):
    for i in range(x.shape[0]):
        out_exp[i] = exp(x[i])
        out_log[i] = log(x[i])


def test_float32_exponential_is_within_3e7_relative_to_20_and_5e7_to_its_clamps_including_floor_boundaries():
    ln2 = np.log(2.0)
    grid = np.linspace(-87.0, 88.0, 20001)
    # arguments where x log2(e) + 0.5 is an integer, and one float32 step either side: where the floor
    # correction of the truncation decides the reduction (negative arguments truncate upwards)
    k = np.arange(-125, 127)
    edges = ((k - 0.5) * ln2).astype(np.float32)
    x = np.concatenate([grid.astype(np.float32), edges, np.nextafter(edges, np.float32(-np.inf)),
                        np.nextafter(edges, np.float32(np.inf)), np.float32([0.0, -1e-30, 1e-30])])
    out = np.empty_like(x)
    _apply_exp(x, out)
    exact = np.exp(x.astype(np.float64))
    rel = np.abs(out.astype(np.float64) / exact - 1.0)
    near = np.abs(x) <= 20.0
    assert rel[near].max() < 3e-7, f"worst relative error {rel[near].max():.2e} for |x| <= 20"
    assert rel.max() < 5e-7, f"worst relative error {rel.max():.2e} at x = {x[np.argmax(rel)]}"


def test_float32_logarithm_is_within_3e7_relative_away_from_one_and_3e8_absolute_near_it_over_all_normal_floats():
    # every binade of the normal range, the mantissa switch at sqrt(2) and its neighbours, and the
    # float32 neighbours of 1, where log is tiny and only an absolute bound makes sense
    grid = np.exp(np.linspace(np.log(1.2e-38), np.log(3.0e38), 400001)).astype(np.float32)
    powers = np.float32(2.0) ** np.arange(-126, 128, dtype=np.float32)
    switch = (np.float32(1.4142135) * powers[1:-1]).astype(np.float32)
    near_one = np.float32(1.0) + np.arange(-2000, 2001, dtype=np.float32) * np.float32(2.0 ** -23)
    x = np.concatenate([grid, powers, switch, np.nextafter(switch, np.float32(0)), np.nextafter(switch, np.float32(np.inf)),
                        near_one, np.float32([np.finfo(np.float32).tiny, np.finfo(np.float32).max])])
    x = x[np.isfinite(x) & (x >= np.finfo(np.float32).tiny)]
    out = np.empty_like(x)
    _apply_log(x, out)
    exact = np.log(x.astype(np.float64))
    err = np.abs(out.astype(np.float64) - exact)
    far = np.abs(exact) >= 0.1
    assert (err[far] / np.abs(exact[far])).max() < 3e-7, f"worst relative error {(err[far] / np.abs(exact[far])).max():.2e}"
    assert err[~far].max() < 3e-8, f"worst absolute error {err[~far].max():.2e} near 1"


def test_dispatched_forms_use_the_polynomials_in_float32_and_libm_in_float64():
    x32 = np.float32([0.5, 1.0, 3.0, 7.25])
    e32, l32 = np.empty_like(x32), np.empty_like(x32)
    _apply_dispatched(x32, e32, l32)
    p_exp, p_log = np.empty_like(x32), np.empty_like(x32)
    _apply_exp(x32, p_exp)
    _apply_log(x32, p_log)
    assert np.array_equal(e32, p_exp) and np.array_equal(l32, p_log)
    x64 = x32.astype(np.float64)
    e64, l64 = np.empty_like(x64), np.empty_like(x64)
    _apply_dispatched(x64, e64, l64)
    np.testing.assert_allclose(e64, np.exp(x64), rtol=1e-15)
    np.testing.assert_allclose(l64, np.log(x64), rtol=1e-15, atol=1e-300)
