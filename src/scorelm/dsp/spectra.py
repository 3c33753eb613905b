"""Range and Doppler spectra of one canonical frame (paper, "Scatterer-conditioned tokens").

Fixed processing, no learning::

    frame (L, S, C) complex64        L loops, S ADC samples per chirp, C virtual channels
      - ADC mean                     per (loop, channel) chirp, over its S samples
      range FFT over samples         S-point, no window
      keep bins lo..hi-1             paper: "retains bins 8--127" (lo=8, hi=128 for S=256)
      Doppler FFT over loops         L-point, no window, zero Doppler centred (fftshift)
      |.| averaged over channels     detection map (L, R), R = hi - lo kept range bins
      |.| averaged per device        device RD maps (D, L, R), reported in dB

Choices the paper leaves open, stated here once:

* **ADC mean.** Subtracted per chirp: for every (loop, channel) the mean over the
  S samples. Without a window this changes range bin 0 only (it sets it to zero),
  so the fast path does not subtract it explicitly: it zeroes bin 0 when bin 0 is
  kept and otherwise has nothing to do. The reference twin subtracts it literally.
* **Windows.** None, in range or Doppler. The paper names no window; its range
  and Doppler *responses* (descriptors) and its self-referenced trajectories are
  defined on the plain transforms, and a window would change the 12 dB contrast
  the detector thresholds. Keeping none also makes integer-bin scatterers land on
  a single bin, which the tests use as ground truth.
* **Kept range bins.** 8..127 of 256: the lowest bins hold DC residue and antenna
  coupling (under about 0.5 m); bins 128 and above are the upper half of the
  complex IF band that the paper discards.
* **Doppler axis.** Maps are fftshifted so that row ``L // 2`` is zero Doppler;
  row ``b`` has signed Doppler bin ``b - L // 2`` (see :func:`signed_doppler`).
  The Doppler-FFT cube itself is kept unshifted (index ``k mod L``).
* **dB.** ``20 log10(max(magnitude, magnitude_floor))``; magnitudes are in ADC
  units of the input frame.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft as sfft

from ..radar import CascadeGeometry

try:  # numba is a declared dependency; the NumPy path below is the fallback
    import numba as _nb
except ImportError:  # pragma: no cover - exercised only without numba
    _nb = None


def signed_doppler(row: np.ndarray | int, n_loops: int) -> np.ndarray | int:
    """Signed Doppler bin (cycles per frame) of shifted map row ``row``: ``row - n_loops // 2``."""
    return row - n_loops // 2


def unshifted_index(row: np.ndarray | int, n_loops: int) -> np.ndarray | int:
    """Index into the unshifted Doppler FFT of shifted map row ``row``."""
    return (row - n_loops // 2) % n_loops


def to_db(magnitude: np.ndarray, floor: float) -> np.ndarray:
    """``20 log10(max(magnitude, floor))`` in the input's float dtype, dB."""
    m = np.maximum(magnitude, magnitude.dtype.type(floor))
    out = np.log10(m)
    out *= 20.0
    return out


def range_fft(frame: np.ndarray) -> np.ndarray:
    """Range FFT of every chirp over all samples: (L, S, C) complex64 -> (L, S, C) complex64, ADC units
    (no window, no mean removal)."""
    return sfft.fft(frame, axis=1, workers=1)


def kept_bins(range_full: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """The kept range bins ``lo..hi-1`` of a full range spectrum (L, S, C): a (L, hi-lo, C) *view*. With
    ``lo == 0`` bin 0 is zeroed in place (the ADC-mean subtraction's exact equivalent, see the module
    docstring)."""
    if lo == 0:
        range_full[:, 0, :] = 0
    return range_full[:, lo:hi, :]


def range_fft_kept(frame: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Range FFT of every chirp, restricted to range bins ``lo..hi-1``.

    frame: (L, S, C) complex64 ADC samples. Returns a (L, hi-lo, C) complex64 *view*
    into the full (L, S, C) range-FFT output (the ADC-mean subtraction is applied as
    its exact equivalent, zeroing bin 0, see the module docstring).
    """
    return kept_bins(range_fft(frame), lo, hi)


def doppler_fft(range_cube: np.ndarray) -> np.ndarray:
    """Unshifted Doppler FFT over loops. range_cube: (L, R, C) complex64 -> (L, R, C) complex64."""
    return sfft.fft(range_cube, axis=0, workers=1)


if _nb is not None:
    # fast-math without "no NaN/Inf" assumptions: a non-finite sample must reach the map
    @_nb.njit(cache=True, fastmath={"nsz", "arcp", "contract", "afn", "reassoc"}, nogil=True)
    def _device_mag_kernel(x, n_tx, n_dev, rpd):  # pragma: no cover - compiled
        # channel c = slot * n_rx + device * rpd + k: accumulate |x| per physical RX over
        # the slots (contiguous, vectorisable), then sum each device's rpd receivers.
        n_l, n_r, _ = x.shape
        n_rx = n_dev * rpd
        half = n_l // 2
        out = np.empty((n_dev, n_l, n_r), np.float32)
        acc = np.empty(n_rx, np.float32)
        scale = np.float32(1.0 / (n_tx * rpd))
        for l in range(n_l):
            row = (l + half) % n_l           # fftshift fused into the write
            for r in range(n_r):
                acc[:] = 0.0
                for t in range(n_tx):
                    base = t * n_rx
                    for j in range(n_rx):
                        z = x[l, r, base + j]
                        acc[j] += np.sqrt(z.real * z.real + z.imag * z.imag)
                for d in range(n_dev):
                    s = np.float32(0.0)
                    for k in range(rpd):
                        s += acc[d * rpd + k]
                    out[d, row, r] = s * scale
        return out


def device_magnitude(doppler_cube: np.ndarray, geometry: CascadeGeometry) -> np.ndarray:
    """Channel-averaged magnitude per receiving device, zero Doppler centred.

    doppler_cube: (L, R, C) complex64 unshifted Doppler FFT. Returns (D, L, R) float32,
    linear ADC units: the mean of ``|X|`` over the ``channels_per_device`` virtual
    channels of each device, rows fftshifted.
    """
    n_l, n_r, n_c = doppler_cube.shape
    if n_c != geometry.n_channels:
        raise ValueError(f"doppler_cube has {n_c} channels; geometry {geometry.name} has {geometry.n_channels}")
    if _nb is not None and doppler_cube.dtype == np.complex64:
        return _device_mag_kernel(doppler_cube, geometry.n_tx, geometry.n_devices, geometry.rx_per_device)
    mag = np.abs(doppler_cube).astype(np.float32, copy=False)
    mag = mag.reshape(n_l, n_r, geometry.n_tx, geometry.n_devices, geometry.rx_per_device).mean(axis=(2, 4))
    return np.ascontiguousarray(np.fft.fftshift(mag, axes=0).transpose(2, 0, 1))


@dataclass
class Spectra:
    """Spectra of one frame.

    range_full:    (L, S, C) complex64  range-FFT output over all samples' bins, ADC units (bin 0 zeroed
                                        when the kept bins start at 0)
    range_cube:    (L, R, C) complex64  its kept bins (a view; before Doppler), ADC units
    doppler_cube:  (L, R, C) complex64  unshifted Doppler FFT of ``range_cube``
    device_mag:    (D, L, R) float32    per-device channel-averaged magnitude, shifted, linear
    detection_map: (L, R)    float32    channel-averaged magnitude over all channels, shifted, linear
    detection_db:  (L, R)    float32    ``detection_map`` in dB
    rd_maps_db:    (D, L, R) float32    ``device_mag`` in dB
    """

    range_full: np.ndarray
    range_cube: np.ndarray
    doppler_cube: np.ndarray
    device_mag: np.ndarray
    detection_map: np.ndarray
    detection_db: np.ndarray
    rd_maps_db: np.ndarray


def compute_spectra(frame: np.ndarray, geometry: CascadeGeometry, lo: int, hi: int,
                    magnitude_floor: float) -> Spectra:
    """All spectra of ``frame`` (L, S, C) complex64; see :class:`Spectra` for shapes and units."""
    range_full = range_fft(frame)
    range_cube = kept_bins(range_full, lo, hi)
    doppler_cube = doppler_fft(range_cube)
    device_mag = device_magnitude(doppler_cube, geometry)
    # every device owns the same number of channels, so the all-channel mean is the device mean's mean
    detection_map = device_mag.mean(axis=0, dtype=np.float32)
    return Spectra(range_full=range_full, range_cube=range_cube, doppler_cube=doppler_cube, device_mag=device_mag,
                   detection_map=detection_map, detection_db=to_db(detection_map, magnitude_floor),
                   rd_maps_db=to_db(device_mag, magnitude_floor))
