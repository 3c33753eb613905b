"""Plain reference twin of :class:`scorelm.dsp.frontend.FrontEnd` (readable, not fast).

Every step follows the definitions documented in :mod:`.spectra`, :mod:`.detect`,
:mod:`.tokens` and :mod:`.quality`, written the straightforward way: ``np.fft`` in
double precision, the ADC mean subtracted literally, explicit loops over map cells
for the local maxima and over peaks for the tokens. ``tests/dsp`` checks that the
fast front end agrees with it.
"""
from __future__ import annotations

import numpy as np

from ..errors import DataError, check_shape
from ..radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE, CascadeGeometry, ChirpProfile
from .frontend import FrameTokens, FrontEndConfig, validate_radar_config


def _db(x: np.ndarray, floor: float) -> np.ndarray:
    return 20.0 * np.log10(np.maximum(x, floor))


def reference_spectra(frame: np.ndarray, geometry: CascadeGeometry, config: FrontEndConfig):
    """(range_cube (L,R,C), doppler_shifted (L,R,C), device_mag (D,L,R), detection_map (L,R)), float64/complex128."""
    x = frame.astype(np.complex128)
    x = x - x.mean(axis=1, keepdims=True)                       # ADC mean per chirp (loop, channel)
    range_spec = np.fft.fft(x, axis=1)                          # range FFT over samples, no window
    range_cube = range_spec[:, config.range_bin_lo:config.range_bin_hi, :]
    doppler = np.fft.fftshift(np.fft.fft(range_cube, axis=0), axes=0)   # zero Doppler at row L // 2
    magnitude = np.abs(doppler)
    device_mag = np.stack([magnitude[:, :, geometry.device_channels(d)].mean(axis=2)
                           for d in range(geometry.n_devices)])
    detection_map = magnitude.mean(axis=2)
    return range_cube, doppler, device_mag, detection_map


def reference_peaks(detection_map: np.ndarray, config: FrontEndConfig):
    """(peaks (P,2) int16, mask (P,), fallback_used, noise_db) by explicit neighbourhood loops."""
    n_l, n_r = detection_map.shape
    map_db = _db(detection_map, config.magnitude_floor)
    noise_db = float(np.percentile(map_db, config.noise_percentile))
    h = config.neighbourhood // 2
    maxima = []                                                 # (value, row, col) in row-major order
    for b in range(n_l):
        for r in range(n_r):
            v = detection_map[b, r]
            is_max = True
            for db_ in range(-h, h + 1):
                for dr in range(-h, h + 1):
                    rr = r + dr
                    if rr < 0 or rr >= n_r:                     # range: clipped to the kept bins
                        continue
                    if detection_map[(b + db_) % n_l, rr] > v:  # Doppler: circular
                        is_max = False
            if is_max:
                maxima.append((v, b, r))
    maxima.sort(key=lambda m: -m[0])                            # stable: ties keep row-major order
    passing = [m for m in maxima if map_db[m[1], m[2]] > noise_db + config.threshold_db]
    fallback = len(passing) == 0
    chosen = (maxima if fallback else passing)[: config.max_peaks]
    peaks = np.full((config.max_peaks, 2), -1, np.int16)
    mask = np.zeros(config.max_peaks, bool)
    for i, (_, b, r) in enumerate(chosen):
        peaks[i] = (b, r)
        mask[i] = True
    return peaks, mask, fallback, noise_db


def _spread_db(powers: list, floor: float) -> float:
    """10 log10(max / min) of powers in dB, clipped to [0, -floor]; a zero minimum gives the clip, all zero 0."""
    if max(powers) == 0:
        return 0.0
    if min(powers) == 0:
        return -floor
    return min(max(10 * np.log10(max(powers) / min(powers)), 0.0), -floor)


def reference_process(frame: np.ndarray, ego_speed_m_s: float, profile: ChirpProfile = DEFAULT_PROFILE,
                      geometry: CascadeGeometry = DEFAULT_GEOMETRY,
                      config: FrontEndConfig | None = None) -> FrameTokens:
    """Reference tokens of one frame (L, S, C) complex; same contract as ``FrontEnd.process``."""
    config = config if config is not None else FrontEndConfig()
    layout = validate_radar_config(profile, geometry, config)
    check_shape(frame, geometry.frame_shape(profile), "frame")
    if not np.all(np.isfinite(frame)):
        raise DataError("frame", "`frame` holds NaN/Inf values; expected finite samples")
    quality_ok = True
    for d in range(geometry.n_devices):
        if np.all(frame[:, :, geometry.device_channels(d)] == 0):
            quality_ok = False

    range_cube, doppler, device_mag, detection_map = reference_spectra(frame, geometry, config)
    peaks, mask, fallback, noise_db = reference_peaks(detection_map, config)
    map_db = _db(detection_map, config.magnitude_floor)
    rd_db = _db(device_mag, config.magnitude_floor)
    n_l, n_r = detection_map.shape
    n_dev, rpd, n_tx = geometry.n_devices, geometry.rx_per_device, geometry.n_tx
    half, floor = config.response_half_width, config.response_floor_db
    sl = layout.descriptor_slices
    valid_rows = [int(peaks[i, 0]) for i in range(config.max_peaks) if mask[i]]
    kd_all = np.array([b - n_l // 2 for b in valid_rows], float)
    gate = bool(np.isfinite(ego_speed_m_s) and abs(ego_speed_m_s) <= profile.max_speed_m_s(n_tx))

    def unit_phasors(cell):
        """Adjacent-receiver unit phasors of one peak cell (C,), device by device, receiver pair by pair."""
        units = []
        for d in range(n_dev):
            for i in range(rpd - 1):
                c = 0j
                for t in range(n_tx):
                    c += cell[geometry.channel(t, d * rpd + i + 1)] * np.conj(cell[geometry.channel(t, d * rpd + i)])
                units.append(c / abs(c) if abs(c) > 0 else 0j)
        return units

    ref_units = unit_phasors(doppler[int(peaks[0, 0]), int(peaks[0, 1]), :]) if mask.any() else []

    tokens = np.zeros((config.max_peaks, layout.token_width), np.float32)
    for k in range(config.max_peaks):
        if not mask[k]:
            continue
        b, r = int(peaks[k, 0]), int(peaks[k, 1])
        kd = b - n_l // 2
        # --- trajectory Q: loop samples at range bin r, device sums, demodulation, eq. (1)
        loops = np.arange(n_l)
        demod = np.exp(-2j * np.pi * kd * loops / n_l)
        q_cols = []
        for d in range(n_dev):
            a = range_cube[:, r, geometry.device_channel_index[d]].sum(axis=1) * demod
            q = a / (a.mean() + config.self_ref_eps)
            q_cols += [q.real, q.imag]
        tokens[k, : layout.temporal_width] = np.stack(q_cols, axis=1).reshape(-1)
        # --- descriptors
        p = np.zeros(layout.descriptor_width)
        peak_db = map_db[b, r]
        rng_resp = []
        for j in range(-half, half + 1):
            if 0 <= r + j < n_r:
                rng_resp.append(min(max(map_db[b, r + j] - peak_db, floor), -floor))
            else:
                rng_resp.append(floor)
        dop_resp = [min(max(map_db[(b + j) % n_l, r] - peak_db, floor), -floor) for j in range(-half, half + 1)]
        p[sl["range_response"]] = rng_resp
        p[sl["doppler_response"]] = dop_resp
        cell = doppler[b, r, :]
        phasors, unit_sum = [], 0j
        for j, u in enumerate(unit_phasors(cell)):
            if config.rx_phase_reference == "strongest_peak":       # the first valid peak is the strongest
                u = u * np.conj(ref_units[j])
            unit_sum += u
            phasors += [u.real, u.imag]
        p[sl["rx_phasors"]] = phasors
        amps = device_mag[:, b, r]
        rel = amps / amps.max() if amps.max() > 0 else np.zeros(n_dev)
        keep = (lambda v: list(v)) if config.device_order == "fixed" else (lambda v: sorted(v, reverse=True))
        p[sl["device_amplitudes"]] = keep(rel)
        p[sl["peak_contrast"]] = peak_db - noise_db
        p[sl["device_snr"]] = keep([rd_db[d, b, r] - np.median(rd_db[d]) for d in range(n_dev)])
        if "rx_spread" in sl:
            p[sl["rx_spread"]] = keep([_spread_db([np.mean([abs(cell[geometry.channel(t, d * rpd + i)]) ** 2
                                                           for t in range(n_tx)]) for i in range(rpd)], floor)
                                       for d in range(n_dev)])
        if "tx_spread" in sl:
            p[sl["tx_spread"]] = _spread_db([np.mean([abs(cell[geometry.channel(t, j)]) ** 2
                                                      for j in range(n_dev * rpd)]) for t in range(n_tx)], floor)
        g1 = abs(kd - np.median(kd_all)) / (n_l / 2)
        g2 = np.angle(unit_sum) / np.pi
        g3 = abs(g1 - abs(g2)) if gate else 0.0
        p[sl["legacy_geometry"]] = [g1, g2, g3]
        tokens[k, layout.temporal_width:] = p
    return FrameTokens(tokens=tokens, mask=mask, peaks=peaks, rd_maps=rd_db.astype(np.float32),
                       quality_ok=quality_ok, fallback_used=fallback, noise_floor_db=noise_db)


def token_discrepancy(fast: np.ndarray, ref: np.ndarray, temporal_width: int) -> tuple[float, float]:
    """Largest fast-vs-reference token differences, (temporal, descriptor).

    fast, ref: (P, W) tokens. The temporal part is compared relative to each peak's own
    scale, ``max|fast - ref| / (1 + max|ref|)`` over the peak's L x 2D coordinates:
    eq. (1) divides by the device's mean response, which for weak or sidelobe peaks is
    small, so single-precision spectra legitimately differ from double precision in
    proportion to the trajectory's magnitude. Descriptors are compared absolutely.
    """
    t_err = np.abs(fast[:, :temporal_width].astype(np.float64) - ref[:, :temporal_width])
    scale = 1.0 + np.abs(ref[:, :temporal_width]).max(axis=1)
    d_err = np.abs(fast[:, temporal_width:].astype(np.float64) - ref[:, temporal_width:])
    return float((t_err.max(axis=1) / scale).max()), float(d_err.max(initial=0.0))
