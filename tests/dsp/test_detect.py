import numpy as np

from scorelm.dsp import local_maxima, select_peaks


def _db(m):
    return 20 * np.log10(m)


def test_local_maxima_wrap_around_in_doppler():
    m = np.ones((8, 10), np.float32)
    m[0, 5] = 5.0
    m[7, 5] = 6.0          # row 7 neighbours row 0 on the circular Doppler axis
    is_max = local_maxima(m)
    assert is_max[7, 5] and not is_max[0, 5]


def test_edge_range_bin_can_be_a_peak():
    m = np.ones((8, 10), np.float32)
    m[3, 0] = 9.0
    m[4, 9] = 7.0
    is_max = local_maxima(m)
    assert is_max[3, 0] and is_max[4, 9]


def test_only_peaks_more_than_twelve_db_over_p5_pass_strongest_first():
    rng = np.random.default_rng(0)
    m = (1.0 + 0.01 * rng.random((16, 30))).astype(np.float32)
    m[3, 4] = 10 ** (20 / 20)     # +20 dB
    m[9, 20] = 10 ** (15 / 20)    # +15 dB
    m[12, 10] = 10 ** (11 / 20)   # +11 dB: below the threshold
    det = select_peaks(m, _db(m).astype(np.float32), max_peaks=4, threshold_db=12.0, percentile=5.0)
    assert not det.fallback_used
    assert det.mask.tolist() == [True, True, False, False]
    assert det.peaks[:2].tolist() == [[3, 4], [9, 20]]
    assert np.all(det.peaks[2:] == -1)
    assert det.peaks.dtype == np.int16


def test_at_most_max_peaks_are_kept_in_descending_strength():
    m = np.ones((16, 40), np.float32)
    cells = [(r, c) for r in range(0, 16, 3) for c in range(0, 40, 4)]
    for i, (r, c) in enumerate(cells):
        m[r, c] = 100.0 + i
    det = select_peaks(m, _db(m).astype(np.float32), max_peaks=16, threshold_db=12.0, percentile=5.0)
    assert det.mask.all()
    vals = m[det.peaks[:, 0], det.peaks[:, 1]]
    assert np.all(np.diff(vals) < 0)
    assert vals[0] == 100.0 + len(cells) - 1


def test_no_peak_over_threshold_falls_back_to_strongest_local_maxima():
    rng = np.random.default_rng(1)
    m = (1.0 + 0.1 * rng.random((16, 30))).astype(np.float32)
    det = select_peaks(m, _db(m).astype(np.float32), max_peaks=16, threshold_db=12.0, percentile=5.0)
    assert det.fallback_used
    assert det.mask.all()
    vals = m[det.peaks[:, 0], det.peaks[:, 1]]
    assert np.all(np.diff(vals) <= 0)
    assert local_maxima(m)[det.peaks[:, 0], det.peaks[:, 1]].all()
    assert vals[0] == m[local_maxima(m)].max()
