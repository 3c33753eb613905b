import numpy as np
import pytest

from scorelm.dsp import frame_quality_ok, reference_process, zero_devices
from scorelm.errors import DataError

from .conftest import Scatterer, make_frame


def test_all_zero_receiving_device_sets_quality_false(small_frontend, small_profile, mmwcas):
    frame = make_frame(small_profile, mmwcas, [Scatterer(12, 1, 10.0)], 0.1)
    frame[:, :, mmwcas.device_channels(3)] = 0
    out = small_frontend.process(frame)
    assert not out.quality_ok
    assert zero_devices(frame, mmwcas).tolist() == [False, False, False, True]
    assert not frame_quality_ok(frame, mmwcas)
    ref = reference_process(frame, np.nan, small_profile, mmwcas, small_frontend.config)
    assert not ref.quality_ok
    assert out.mask.any()   # the frame still yields tokens; the protocol excludes it


def test_zero_channels_short_of_a_whole_device_keep_quality(small_frontend, small_profile, mmwcas):
    frame = make_frame(small_profile, mmwcas, [Scatterer(12, 1, 10.0)], 0.1)
    chans = mmwcas.device_channels(0)
    frame[:, :, chans[:-1]] = 0
    frame[:, :, chans[-1]] = 0
    frame[0, 0, chans[-1]] = 1e-3          # one non-zero sample keeps the device alive
    assert small_frontend.process(frame).quality_ok
    assert frame_quality_ok(frame, mmwcas)


def test_device_with_only_a_dc_offset_is_not_all_zero(small_frontend, small_profile, mmwcas):
    frame = make_frame(small_profile, mmwcas, [Scatterer(12, 1, 10.0)], 0.1)
    frame[:, :, mmwcas.device_channels(1)] = 2.0   # kept bins of this device are exactly zero
    assert small_frontend.process(frame).quality_ok


@pytest.mark.parametrize("bad", [np.nan, np.inf, complex(0, np.nan)])
def test_non_finite_input_raises_data_error(small_frontend, small_profile, mmwcas, bad):
    frame = make_frame(small_profile, mmwcas, [Scatterer(12, 1, 10.0)], 0.1)
    frame[3, 5, 7] = bad
    with pytest.raises(DataError, match="NaN/Inf"):
        small_frontend.process(frame)
    with pytest.raises(DataError):
        reference_process(frame, np.nan, small_profile, mmwcas, small_frontend.config)


def test_wrong_shape_names_the_argument_and_both_shapes(small_frontend, small_profile, mmwcas):
    frame = np.zeros((small_profile.n_loops, small_profile.n_samples, 96), np.complex64)
    with pytest.raises(DataError) as err:
        small_frontend.process(frame, where="slave2_0000_data.bin")
    msg = str(err.value)
    assert f"`frame` must have shape ({small_profile.n_loops}, {small_profile.n_samples}, 192)" in msg
    assert f"got ({small_profile.n_loops}, {small_profile.n_samples}, 96)" in msg and "slave2_0000_data.bin" in msg


def test_all_zero_frame_is_bad_quality_but_finite_and_matches_reference(small_frontend, small_profile, mmwcas):
    frame = np.zeros(mmwcas.frame_shape(small_profile), np.complex64)
    out = small_frontend.process(frame, None)
    ref = reference_process(frame, np.nan, small_profile, mmwcas, small_frontend.config)
    assert not out.quality_ok and not ref.quality_ok
    assert out.fallback_used and ref.fallback_used
    assert np.array_equal(out.peaks, ref.peaks)
    assert np.all(np.isfinite(out.tokens))
    np.testing.assert_allclose(out.tokens, ref.tokens, atol=1e-6)
