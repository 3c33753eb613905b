import numpy as np
import pytest

from scorelm.dsp import FrontEndConfig, compute_spectra, signed_doppler, unshifted_index
from scorelm.dsp.reference import reference_spectra

from .conftest import Scatterer, make_frame


@pytest.mark.parametrize("range_bin,doppler_bin", [(10, 0), (20, 3), (31, -5), (2, -8)])
def test_single_scatterer_lands_on_its_range_and_doppler_bins(small_profile, mmwcas, range_bin, doppler_bin):
    cfg = FrontEndConfig.for_radar(small_profile)
    frame = make_frame(small_profile, mmwcas, [Scatterer(range_bin, doppler_bin, 10.0, sin_az=0.3)], 0.01)
    spec = compute_spectra(frame, mmwcas, cfg.range_bin_lo, cfg.range_bin_hi, cfg.magnitude_floor)
    row, col = np.unravel_index(np.argmax(spec.detection_map), spec.detection_map.shape)
    assert col == range_bin - cfg.range_bin_lo
    assert signed_doppler(row, small_profile.n_loops) == doppler_bin
    # integer bins and no window: the whole response sits in one cell
    assert spec.detection_map[row, col] > 100 * np.median(spec.detection_map)
    # the unshifted cube holds the same cell at index kd mod L
    assert np.abs(spec.doppler_cube[unshifted_index(row, small_profile.n_loops), col]).mean() == pytest.approx(
        spec.detection_map[row, col], rel=1e-5)


def test_zero_doppler_is_the_centre_row(small_profile, mmwcas):
    cfg = FrontEndConfig.for_radar(small_profile)
    frame = make_frame(small_profile, mmwcas, [Scatterer(12, 0, 5.0)], 0.01)
    spec = compute_spectra(frame, mmwcas, cfg.range_bin_lo, cfg.range_bin_hi, cfg.magnitude_floor)
    assert np.argmax(spec.detection_map.max(axis=1)) == small_profile.n_loops // 2


def test_adc_offset_does_not_change_the_kept_spectra(small_profile, mmwcas):
    cfg = FrontEndConfig.for_radar(small_profile)
    frame = make_frame(small_profile, mmwcas, [Scatterer(12, 2, 5.0)], 0.1)
    offset = frame + (3.0 - 2.0j)
    a = compute_spectra(frame, mmwcas, cfg.range_bin_lo, cfg.range_bin_hi, cfg.magnitude_floor)
    b = compute_spectra(offset.astype(np.complex64), mmwcas, cfg.range_bin_lo, cfg.range_bin_hi, cfg.magnitude_floor)
    np.testing.assert_allclose(a.detection_map, b.detection_map, rtol=1e-4, atol=1e-4)


def test_keeping_bin_zero_matches_literal_mean_subtraction(small_profile, mmwcas):
    cfg = FrontEndConfig.for_radar(small_profile, range_bin_lo=0)
    frame = (make_frame(small_profile, mmwcas, [Scatterer(12, 2, 5.0)], 0.1) + 4.0).astype(np.complex64)
    fast = compute_spectra(frame, mmwcas, 0, cfg.range_bin_hi, cfg.magnitude_floor)
    _, _, _, ref_map = reference_spectra(frame, mmwcas, cfg)
    np.testing.assert_allclose(fast.detection_map, ref_map, rtol=1e-4, atol=1e-3)
    assert np.all(fast.range_cube[:, 0, :] == 0)


def test_device_maps_average_each_devices_own_channels(small_profile, mmwcas):
    cfg = FrontEndConfig.for_radar(small_profile)
    frame = make_frame(small_profile, mmwcas, [Scatterer(12, 2, 5.0)], 0.05)
    frame[:, :, mmwcas.device_channels(2)] *= 2.0
    spec = compute_spectra(frame, mmwcas, cfg.range_bin_lo, cfg.range_bin_hi, cfg.magnitude_floor)
    assert spec.rd_maps_db.shape == (mmwcas.n_devices, small_profile.n_loops, cfg.range_bin_hi - cfg.range_bin_lo)
    diff = spec.rd_maps_db[2] - spec.rd_maps_db[0]
    np.testing.assert_allclose(np.median(diff), 20 * np.log10(2.0), atol=0.5)
    np.testing.assert_allclose(spec.detection_map, spec.device_mag.mean(axis=0), rtol=1e-6)
