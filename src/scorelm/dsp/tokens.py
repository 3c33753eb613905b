"""Per-peak SCORE tokens: device trajectories Q and the 54 descriptors p (paper eq. (1)).

A token is ``x_k = [vec(Q_k) ; p_k]`` (float32, width ``TokenLayout.token_width``, 566
for MMWCAS). Padded peaks (mask False) are all-zero rows.

**Trajectory Q** (``TokenLayout.temporal_width`` = L x 2D coordinates). For peak k at
shifted Doppler row b (signed bin ``kd = b - L//2``) and kept range bin r:

1. the L loop samples of the range-FFT output at bin r (before the Doppler FFT), every channel;
2. coherent sum over the ``channels_per_device`` virtual channels of each receiving
   device (``CascadeGeometry.device_channel_index``): ``s[t, d]``;
3. Doppler demodulation ``a[t, d] = s[t, d] * exp(-j 2 pi kd t / L)``;
4. self-referencing (eq. (1)) ``q[t, d] = a[t, d] / (mean_t a[t, d] + eps)``, ``eps`` a
   real constant in ADC units (default 1e-6: far below any non-empty device response,
   it only keeps an all-zero device at q = 0 instead of dividing by zero);
5. ``Q[t] = [re q[t,0], im q[t,0], re q[t,1], im q[t,1], ...]`` (re/im interleaved
   per device), and ``vec(Q)`` is row-major: loop by loop, ``Q.reshape(-1)``.

**Descriptors p** in the paper's order (``TokenLayout.descriptor_slices``). The paper
names them (and says the device amplitudes and SNRs are sorted); the definitions below are
this implementation's, with units:

* ``range_response`` (2h+1, h=4): detection-map dB at the peak's Doppler row over range
  bins r-h..r+h, minus the peak's dB (dB relative to the peak; 0 at the centre).
  Clipped to [floor, -floor] with floor = ``response_floor_db`` (-60 dB); bins outside
  the kept range get ``floor``.
* ``doppler_response`` (2h+1): the same along Doppler rows b-h..b+h at range bin r,
  wrapping around the circular Doppler axis.
* ``rx_phasors`` (2 D (rx_per_device-1)): per device, adjacent-receiver unit phasors
  ``u[d,i] = c/|c|``, ``c = sum_slots X[slot,d,i+1] conj(X[slot,d,i])`` where X is the
  Doppler-FFT value at the peak cell for each TX slot and RX of the device. Summing the
  cross products over TX slots is coherent accumulation that cancels each slot's
  common TX phase. Stored (re, im) pair by pair, device by device. Dimensionless;
  0 when ``c`` is exactly 0. With ``FrontEndConfig.rx_phase_reference="strongest_peak"`` (beyond
  the paper) every peak's ``u[d,i]`` is multiplied by ``conj(u_ref[d,i])`` of the frame's strongest
  valid peak (the detector's first). Physics: for a point scatterer at azimuth theta the cross
  product is ``|g_i g_{i+1}| exp(j (phi_{i+1} - phi_i)) exp(j pi sin theta)`` (half-wavelength
  spacing), ``g, phi`` the receivers' complex calibration gains; the calibration factor is common
  to every peak of the frame and cancels in the product, leaving ``exp(j pi (sin theta_k - sin
  theta_ref))``, dimensionless. A mounting yaw (all azimuths shifted by delta) survives only to
  first order in the spread of cos theta over the two peaks.
* ``device_amplitudes`` (D): per-device channel-averaged magnitude at the peak cell,
  divided by the largest device's, sorted descending (first is 1; all 0 if all are 0), as the
  paper's "sorted relative device amplitudes". ``FrontEndConfig.device_order="fixed"`` (beyond
  the paper) keeps the cascade's device order here and in ``device_snr``.
* ``peak_contrast`` (1): peak detection-map dB minus the map's 5th-percentile dB (the
  detector's own noise level), dB.
* ``device_snr`` (D): per-device RD-map dB at the peak cell minus the median of that
  device's RD map (its noise level), dB, sorted descending.
* ``rx_spread`` (D; only with ``FrontEndConfig.rx_spread``, beyond the paper): per device, the
  receivers' powers at the peak cell averaged over TX slots, ``P[d,i] = mean_slots |X[slot,d,i]|^2``,
  and ``10 log10(max_i P[d,i] / min_i P[d,i])`` in dB, clipped to [0, -floor] (floor =
  ``response_floor_db``; a receiver at zero gives the clip), sorted descending (device order with
  ``device_order="fixed"``). A point scatterer reaches the receivers of one device (a few mm
  apart) with the same magnitude, so the healthy spread is the few dB of noise and element
  patterns; a loss over some receivers of a device (foil, a failed receiver) adds its loss, while
  a loss over all of a device's receivers or over a transmitter (a radome layer) is common to
  them and cancels. Measured on the simulated paper campaign (median top spread over valid
  peaks): healthy 2.8 dB, blockage 2.9-5.7 dB, receiver degradation 27-28 dB.
* ``tx_spread`` (1; only with ``FrontEndConfig.tx_spread``, beyond the paper, after ``rx_spread``):
  the TX slots' powers at the peak cell averaged over every receiver,
  ``P[slot] = mean_{d,i} |X[slot,d,i]|^2``, and ``10 log10(max P / min P)`` in dB with the same
  clip. The transmitters of a point scatterer's return differ in position by a few cm and share
  the element pattern, so the healthy spread is again noise-level; a TX-side loss (a radome layer
  over some transmitters) adds its loss, while every receiver-side loss, partial or over a whole
  device, multiplies all slots alike and cancels. Measured on the simulated paper campaign
  (median over valid peaks of five frames per recording): healthy 1.7 dB, receiver degradation
  1.7-1.9 dB, blockage 10.6 dB where the layer covers transmitters and 1.6 dB where it covers
  receivers only (blockage1 of that session). That last case is its limit: a layer over receivers
  alone is a receiver-side loss to this descriptor, so a model whose only source blockage covered
  transmitters sends it to degradation (physical-only variant, 5 seeds, with ``rx_spread``: 10-frame
  recall 88.7 % against 99.3 % without it, blockage1 fold 30 %; ``results/detector/tx_spread``).
* ``legacy_geometry`` (3), uncalibrated scene-relative heuristics:
  ``g1`` scene-relative Doppler extent: ``|kd - median of kd over the frame's valid
  peaks| / (L/2)`` (fraction of the unambiguous half-band); ``g2`` adjacent-receiver
  phase summary: the circular mean of all adjacent-receiver phase differences of the
  peak (angle of the sum of the ``rx_phasors`` unit phasors) divided by pi, in
  [-1, 1] (about sin(azimuth) for half-wavelength spacing); ``g3`` their mismatch
  ``| g1 - |g2| |``. The paper says one legacy descriptor uses ego-speed availability
  in a threshold gate: ``g3`` is reported only when the frame's ego speed is
  available (finite) and within the unambiguous Doppler speed
  ``ChirpProfile.max_speed_m_s(n_tx)``; otherwise it is 0.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..radar import CascadeGeometry, ChirpProfile, TokenLayout
from .detect import Detection
from .spectra import Spectra, signed_doppler, unshifted_index

if TYPE_CHECKING:  # pragma: no cover
    from .frontend import FrontEndConfig

try:  # numba is a declared dependency; the NumPy expression below is the fallback
    import numba as _nb
except ImportError:  # pragma: no cover
    _nb = None

if _nb is not None:
    @_nb.njit(cache=True, nogil=True)
    def _device_sum_kernel(cube, cols, n_tx, n_dev, rpd):  # pragma: no cover - compiled
        n_l = cube.shape[0]
        n_rx = n_dev * rpd
        out = np.zeros((n_l, cols.size, n_dev), np.complex128)
        for p in range(cols.size):
            r = cols[p]
            for l in range(n_l):
                for t in range(n_tx):
                    for d in range(n_dev):
                        base = t * n_rx + d * rpd
                        acc = 0j
                        for k in range(rpd):
                            acc += cube[l, r, base + k]
                        out[l, p, d] += acc
        return out


def device_trajectories(range_cube: np.ndarray, rows: np.ndarray, cols: np.ndarray,
                        geometry: CascadeGeometry) -> np.ndarray:
    """Doppler-demodulated device responses ``a`` of n peaks.

    range_cube: (L, R, C) complex range-FFT output at the kept bins, ADC units.
    rows, cols: (n,) shifted Doppler rows and kept range indices of the peaks.
    Returns (n, L, D) complex128.
    """
    n_l = range_cube.shape[0]
    g = geometry
    if _nb is not None and range_cube.dtype == np.complex64:
        dev = _device_sum_kernel(range_cube, cols, g.n_tx, g.n_devices, g.rx_per_device)   # (L, n, D)
    else:
        samples = range_cube[:, cols, :].astype(np.complex128)                            # (L, n, C)
        dev = samples.reshape(n_l, cols.size, g.n_tx, g.n_devices, g.rx_per_device).sum(axis=(2, 4))
    kd = signed_doppler(rows.astype(np.int64), n_l)
    demod = np.exp(-2j * np.pi * np.outer(np.arange(n_l), kd) / n_l)   # (L, n)
    return (dev * demod[:, :, None]).transpose(1, 0, 2)


def self_reference(a: np.ndarray, eps: float) -> np.ndarray:
    """Eq. (1): ``q[.., t, d] = a[.., t, d] / (mean_t a[.., t, d] + eps)``; a: (..., L, D) complex."""
    return a / (a.mean(axis=-2, keepdims=True) + eps)


def trajectory_sequence(q: np.ndarray) -> np.ndarray:
    """(..., L, D) complex -> (..., L, 2D) float32, columns [re d0, im d0, re d1, im d1, ...]."""
    return np.stack([q.real, q.imag], axis=-1).reshape(*q.shape[:-1], 2 * q.shape[-1]).astype(np.float32)


def peak_cells(doppler_cube: np.ndarray, rows: np.ndarray, cols: np.ndarray, geometry: CascadeGeometry) -> np.ndarray:
    """Doppler-FFT values of n peaks per channel, (n, n_tx slots, D, rx_per_device) complex128."""
    g = geometry
    x = doppler_cube[unshifted_index(rows.astype(np.int64), doppler_cube.shape[0]), cols, :].astype(np.complex128)
    return x.reshape(cols.size, g.n_tx, g.n_devices, g.rx_per_device)


def rx_cross_phasors(x: np.ndarray) -> np.ndarray:
    """Adjacent-receiver unit phasors of n peaks, (n, D, rx_per_device - 1) complex128 (see module doc).

    ``x``: the peaks' cells, (n, n_tx slots, D, rx_per_device) complex (:func:`peak_cells`).
    """
    cross = (x[..., 1:] * np.conj(x[..., :-1])).sum(axis=1)
    mag = np.abs(cross)
    return np.divide(cross, mag, out=np.zeros_like(cross), where=mag > 0)


def power_spread_db(power: np.ndarray, axis: int, floor_db: float) -> np.ndarray:
    """``10 log10(max / min)`` of non-negative powers along ``axis``, dB clipped to [0, -floor_db]:
    a zero minimum gives the clip, an all-zero set 0."""
    hi, lo = power.max(axis=axis), power.min(axis=axis)
    ceiling = -float(floor_db)
    with np.errstate(divide="ignore", invalid="ignore"):
        spread = 10.0 * np.log10(hi / lo)
    spread = np.where(hi > 0, np.where(lo > 0, spread, ceiling), 0.0)    # one silent member: the clip; all silent: 0
    return np.clip(spread, 0.0, ceiling)


def rx_spreads(power: np.ndarray, floor_db: float) -> np.ndarray:
    """Per-device receiver spreads of n peaks, (n, D) float64 dB in [0, -floor_db], unsorted (module doc).

    ``power``: |cells|^2 of the peaks, (n, n_tx slots, D, rx_per_device) (:func:`peak_cells`).
    """
    return power_spread_db(power.mean(axis=1), 2, floor_db)                 # per receiver (n, D, rpd)


def tx_spread(power: np.ndarray, floor_db: float) -> np.ndarray:
    """Transmitter spread of n peaks, (n,) float64 dB in [0, -floor_db] (module doc).

    ``power``: |cells|^2 of the peaks, (n, n_tx slots, D, rx_per_device) (:func:`peak_cells`).
    """
    return power_spread_db(power.mean(axis=(2, 3)), 1, floor_db)            # per TX slot (n, n_tx)


def _responses(det_db: np.ndarray, rows: np.ndarray, cols: np.ndarray, half: int, floor_db: float):
    n_l, n_r = det_db.shape
    off = np.arange(-half, half + 1)
    peak = det_db[rows, cols].astype(np.float64)[:, None]
    rc = cols[:, None] + off
    inside = (rc >= 0) & (rc < n_r)
    rng = det_db[rows[:, None], np.clip(rc, 0, n_r - 1)] - peak
    rng = np.where(inside, np.clip(rng, floor_db, -floor_db), floor_db)
    dop = det_db[(rows[:, None] + off) % n_l, cols[:, None]] - peak
    dop = np.clip(dop, floor_db, -floor_db)
    return rng, dop


def peak_descriptors(spectra: Spectra, detection: Detection, ego_speed_m_s: float, profile: ChirpProfile,
                     geometry: CascadeGeometry, layout: TokenLayout, config: "FrontEndConfig") -> np.ndarray:
    """(n, descriptor_width) float64 descriptors of the n valid peaks (see module doc for units)."""
    n = detection.n_peaks
    rows = detection.peaks[:n, 0].astype(np.int64)
    cols = detection.peaks[:n, 1].astype(np.int64)
    n_l = spectra.detection_db.shape[0]
    sl = layout.descriptor_slices
    p = np.zeros((n, layout.descriptor_width))
    if n == 0:
        return p
    rng, dop = _responses(spectra.detection_db, rows, cols, config.response_half_width, config.response_floor_db)
    p[:, sl["range_response"]] = rng
    p[:, sl["doppler_response"]] = dop
    cells = peak_cells(spectra.doppler_cube, rows, cols, geometry)                # (n, n_tx, D, rpd)
    unit = rx_cross_phasors(cells)                                                # (n, D, rpd-1)
    if config.rx_phase_reference == "strongest_peak":                            # beyond the paper (frontend.py)
        unit = unit * np.conj(unit[0])[None]
    p[:, sl["rx_phasors"]] = np.stack([unit.real, unit.imag], axis=-1).reshape(n, -1)
    amp = spectra.device_mag[:, rows, cols].T.astype(np.float64)                  # (n, D)
    top = amp.max(axis=1, keepdims=True)
    rel = np.divide(amp, top, out=np.zeros_like(amp), where=top > 0)
    fixed = config.device_order == "fixed"                                        # beyond the paper (frontend.py)
    p[:, sl["device_amplitudes"]] = rel if fixed else -np.sort(-rel, axis=1)
    p[:, sl["peak_contrast"]] = (spectra.detection_db[rows, cols].astype(np.float64) - detection.noise_floor_db)[:, None]
    noise = np.median(spectra.rd_maps_db.reshape(geometry.n_devices, -1), axis=1).astype(np.float64)
    snr = spectra.rd_maps_db[:, rows, cols].T.astype(np.float64) - noise[None, :]
    p[:, sl["device_snr"]] = snr if fixed else -np.sort(-snr, axis=1)
    power = np.abs(cells) ** 2 if ("rx_spread" in sl or "tx_spread" in sl) else None
    if "rx_spread" in sl:                                                         # beyond the paper (frontend.py)
        spread = rx_spreads(power, config.response_floor_db)
        p[:, sl["rx_spread"]] = spread if fixed else -np.sort(-spread, axis=1)
    if "tx_spread" in sl:                                                         # beyond the paper (frontend.py)
        p[:, sl["tx_spread"]] = tx_spread(power, config.response_floor_db)[:, None]
    p[:, sl["legacy_geometry"]] = legacy_geometry(rows, unit, n_l, ego_speed_m_s, profile, geometry)
    return p


def ego_gate_open(ego_speed_m_s: float, profile: ChirpProfile, geometry: CascadeGeometry) -> bool:
    """True when the ego speed is available and within the unambiguous Doppler speed."""
    v = float(ego_speed_m_s)
    return bool(np.isfinite(v) and abs(v) <= profile.max_speed_m_s(geometry.n_tx))


def legacy_geometry(rows: np.ndarray, unit: np.ndarray, n_loops: int, ego_speed_m_s: float,
                    profile: ChirpProfile, geometry: CascadeGeometry) -> np.ndarray:
    """(n, 3) legacy heuristics [g1, g2, g3] of n valid peaks (module doc), dimensionless.

    rows: (n,) shifted Doppler rows; unit: (n, D, rx_per_device-1) adjacent-RX unit phasors.
    """
    kd = signed_doppler(rows.astype(np.float64), n_loops)
    g1 = np.abs(kd - np.median(kd)) / (n_loops / 2.0)
    s = unit.reshape(unit.shape[0], -1).sum(axis=1)
    g2 = np.angle(s) / np.pi
    g3 = np.abs(g1 - np.abs(g2)) if ego_gate_open(ego_speed_m_s, profile, geometry) else np.zeros_like(g1)
    return np.stack([g1, g2, g3], axis=1)


def build_tokens(spectra: Spectra, detection: Detection, ego_speed_m_s: float, profile: ChirpProfile,
                 geometry: CascadeGeometry, layout: TokenLayout, config: "FrontEndConfig") -> np.ndarray:
    """(P, token_width) float32 tokens; rows beyond the valid peaks are zero."""
    tokens = np.zeros((layout.max_peaks, layout.token_width), np.float32)
    n = detection.n_peaks
    if n == 0:
        return tokens
    rows = detection.peaks[:n, 0].astype(np.int64)
    cols = detection.peaks[:n, 1].astype(np.int64)
    q = self_reference(device_trajectories(spectra.range_cube, rows, cols, geometry), config.self_ref_eps)
    tokens[:n, : layout.temporal_width] = trajectory_sequence(q).reshape(n, -1)
    tokens[:n, layout.temporal_width:] = peak_descriptors(spectra, detection, ego_speed_m_s, profile, geometry,
                                                         layout, config)
    return tokens
