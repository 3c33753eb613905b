"""Peak detection on the range-Doppler detection map (paper, "Scatterer-conditioned tokens").

"A 3x3 local-maximum detector selects peaks more than 12 dB above the map's
fifth-percentile level, retaining at most 16. If no peak passes the threshold, it
falls back to local maxima."

Choices the paper leaves open:

* **Neighbourhood boundary.** The Doppler axis is circular (the DFT over loops wraps),
  so the 3x3 window wraps around in Doppler (``mode='wrap'``). The range axis is not
  circular after bins are discarded; there the window is clipped to the kept bins
  (``mode='nearest'``, which repeats the edge value and is the same as ignoring the
  missing neighbours), so an edge bin can be a peak.
* **Local maximum.** A cell equal to the maximum of its window (ties all count).
* **Threshold.** ``map_db > percentile(map_db, 5) + 12`` (strictly more than 12 dB).
* **Order.** Strongest first; equal values keep row-major (Doppler, range) order.
* **Fallback.** If no local maximum passes the threshold, the strongest local maxima
  (up to the peak budget) are kept instead and ``fallback_used`` is set. Fallback
  peaks are valid peaks (mask True): the frame still yields tokens.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter


@dataclass
class Detection:
    """Selected peaks of one detection map.

    peaks:          (P, 2) int16  (Doppler row in the shifted map, range index within kept bins); -1 padding
    mask:           (P,)   bool   True for a selected peak
    fallback_used:  bool          no local maximum passed the threshold
    noise_floor_db: float         the map's percentile level, dB
    """

    peaks: np.ndarray
    mask: np.ndarray
    fallback_used: bool
    noise_floor_db: float

    @property
    def n_peaks(self) -> int:
        return int(self.mask.sum())


def local_maxima(map_values: np.ndarray, size: int = 3) -> np.ndarray:
    """(L, R) bool: cells equal to the maximum of their ``size`` x ``size`` window.

    map_values: (L, R) float, Doppler rows by range columns; wraps in Doppler, clips in range.
    """
    filt = maximum_filter(map_values, size=size, mode=("wrap", "nearest"))
    return map_values >= filt


def select_peaks(map_values: np.ndarray, map_db: np.ndarray, max_peaks: int, threshold_db: float,
                 percentile: float, size: int = 3) -> Detection:
    """Detect up to ``max_peaks`` peaks, strongest first.

    map_values: (L, R) float32 linear detection map (used for maxima and ordering).
    map_db:     (L, R) float32 the same map in dB (used for the threshold).
    """
    noise_db = float(np.percentile(map_db, percentile))
    is_max = local_maxima(map_values, size)
    flat_max = np.flatnonzero(is_max.ravel())
    vals = map_values.ravel()[flat_max]
    order = np.argsort(-vals, kind="stable")
    cand = flat_max[order]
    passing = cand[map_db.ravel()[cand] > noise_db + threshold_db]
    fallback = passing.size == 0
    chosen = (cand if fallback else passing)[:max_peaks]
    n_r = map_values.shape[1]
    peaks = np.full((max_peaks, 2), -1, np.int16)
    peaks[: chosen.size, 0] = chosen // n_r
    peaks[: chosen.size, 1] = chosen % n_r
    mask = np.zeros(max_peaks, bool)
    mask[: chosen.size] = True
    return Detection(peaks=peaks, mask=mask, fallback_used=bool(fallback), noise_floor_db=noise_db)
