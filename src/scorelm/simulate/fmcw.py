"""FMCW IF-signal synthesis for a TDM-MIMO cascade: point scatterers -> canonical ADC frame.

Signal model (complex baseband IF, one virtual channel ``c = slot * n_rx + rx``, loop ``l``,
ADC sample ``n``) for a point at range ``R`` (m), radial speed ``v`` (m/s, positive = receding),
radar-frame azimuth ``az`` and elevation ``el`` (rad)::

    y[l, n, c] = sum_k a_k H(f_b,k) exp(j 2 pi tau_k (f_c + slope (n / fs - t_mid)))     (fast time)
                       * exp(j 4 pi (v_k t[l, c] + u_k x[l, c]) / lambda)            (slow time)
                       * exp(j pi rho (p_az[c] sin(az_k) cos(el_k) + p_el[c] sin(el_k)))  (array)
                       * g[c]                                                        (calibration)

with ``tau = 2 R / c0`` (so the fast-time frequency is ``profile.beat_frequency_hz(R)`` and the
sample-centre phase is the fixed range phase ``4 pi R / lambda``), ``t[l, c] = l * loop_time +
slot(c) * slot_time`` the true firing time of each TDM chirp (no TDM motion compensation:
a moving point's phase advances by ``2 pi f_d slot_time`` from slot to slot), ``x[l, c]`` an
optional displacement of the radar along boresight (vibration; ``u_k = -cos(az) cos(el)`` the
projection on the path), ``p`` the virtual positions in half-wavelength units at the design
frequency and ``rho = f_c / f_design`` (the positions are half a *design* wavelength apart).
``H`` is the receiver's IF high-pass response. Range migration within a frame (at most
``1.8 m/s * 34.6 ms = 6 cm``, about one range bin) is neglected, as is the ``tau^2`` term.

The frame factorises per scatterer into a sample vector ``s_k[n]`` times a ``(loop, channel)``
matrix ``M_k[l, c]``, so the sum over K scatterers is one batched complex64 product
``(S, K) @ (L, K, C) -> (L, S, C)``, already in the canonical ``frame[loop, sample, channel]``
order. :func:`synthesize_reference` is the plain loop-over-scatterers twin used by the tests.

Amplitude chain (:class:`LinkBudget`): the radar equation gives received power, thermal noise is
``k T B F`` over the complex IF bandwidth (= the complex sample rate), and the receiver gain is
fixed by stating the resulting noise standard deviation in ADC counts. The ADC is int16 with
clipping at full scale.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..radar import SPEED_OF_LIGHT_M_S, CascadeGeometry, ChirpProfile

BOLTZMANN_J_PER_K = 1.380649e-23


# --------------------------------------------------------------------------------------------
# Scatterers
# --------------------------------------------------------------------------------------------
@dataclass
class Scatterers:
    """K point scatterers as seen by the radar (radar frame).

    range_m        (K,) float   one-way range, m
    velocity_m_s   (K,) float   radial speed, m/s, positive = range increasing (receding)
    azimuth_rad    (K,) float   radar-frame azimuth, rad (0 = boresight, positive = towards +y/left)
    elevation_rad  (K,) float   radar-frame elevation, rad
    amplitude      (K,) complex IF amplitude at the ADC, counts (includes the reflection phase)
    kind           (K,) int8    object class code (see ``scene.KIND_NAMES``); ground truth only
    mount_fixed    (K,) bool    True for returns that move with the radar (radome): no vibration
    """

    range_m: np.ndarray
    velocity_m_s: np.ndarray
    azimuth_rad: np.ndarray
    elevation_rad: np.ndarray
    amplitude: np.ndarray
    kind: np.ndarray | None = None
    mount_fixed: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.range_m = np.asarray(self.range_m, float).reshape(-1)
        k = self.range_m.size
        self.velocity_m_s = np.broadcast_to(np.asarray(self.velocity_m_s, float), (k,)).copy()
        self.azimuth_rad = np.broadcast_to(np.asarray(self.azimuth_rad, float), (k,)).copy()
        self.elevation_rad = np.broadcast_to(np.asarray(self.elevation_rad, float), (k,)).copy()
        self.amplitude = np.broadcast_to(np.asarray(self.amplitude, complex), (k,)).copy()
        self.kind = (np.zeros(k, np.int8) if self.kind is None
                     else np.broadcast_to(np.asarray(self.kind, np.int8), (k,)).copy())
        self.mount_fixed = (np.zeros(k, bool) if self.mount_fixed is None
                            else np.broadcast_to(np.asarray(self.mount_fixed, bool), (k,)).copy())

    def __len__(self) -> int:
        return self.range_m.size

    def subset(self, index) -> "Scatterers":
        return Scatterers(self.range_m[index], self.velocity_m_s[index], self.azimuth_rad[index],
                          self.elevation_rad[index], self.amplitude[index], self.kind[index],
                          self.mount_fixed[index])

    @staticmethod
    def concat(parts: list["Scatterers"]) -> "Scatterers":
        parts = [p for p in parts if len(p)]
        if not parts:
            return Scatterers(np.zeros(0), 0.0, 0.0, 0.0, 0.0)
        cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
        return Scatterers(cat("range_m"), cat("velocity_m_s"), cat("azimuth_rad"), cat("elevation_rad"),
                          cat("amplitude"), cat("kind"), cat("mount_fixed"))


@dataclass(frozen=True)
class NearFieldReturn:
    """A return that is not a far-field plane wave (radome reflection, TX-RX coupling).

    range_m            float       apparent range of the return, m (a few cm: range bin 0-1)
    channel_amplitude  (C,) complex per-virtual-channel IF amplitude at the ADC, counts
    It is static relative to the radar: no Doppler, no vibration phase, no array phase.
    """

    range_m: float
    channel_amplitude: np.ndarray


# --------------------------------------------------------------------------------------------
# Link budget: radar equation, thermal noise, ADC
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LinkBudget:
    """Radar-equation amplitudes and thermal noise in ADC counts.

    Chain (all defaults for an AWR1243-class front end):
      received power   P_r = P_t G_t G_r lambda^2 sigma / ((4 pi)^3 R^4) * pattern^2
      noise power      P_n = k T0 B F,  B = complex IF bandwidth = sample rate (8 MHz)
                       -> -174 dBm/Hz + 69.0 dB + 15 dB = -90.0 dBm
      ADC noise        the RX gain maps P_n to ``noise_std_counts`` per I and Q component
      IF amplitude     |a| = sqrt(2) * noise_std_counts * sqrt(P_r / P_n)  (counts)
    Example: sigma = 1 m^2 at 5 m on boresight -> P_r = -77 dBm, per-sample SNR about 13 dB,
    |a| about 50 counts; after the 256 x 64 range-Doppler FFT that point stands about 55 dB over
    the noise floor of one channel.
    """

    tx_power_dbm: float = 12.0            # AWR1243 datasheet TX output power, 12 dBm
    antenna_gain_dbi: float = 10.0        # boresight gain of one MMWCAS series-fed patch TX/RX antenna, dBi
    noise_figure_db: float = 15.0         # AWR1243 RX noise figure (77-81 GHz band), dB
    temperature_k: float = 290.0          # reference noise temperature T0, K
    noise_std_counts: float = 8.0         # thermal noise per I/Q component at the ADC, counts (RX gain set
                                          # so thermal noise spans ~3 LSB bits, leaving ~12 bits headroom)
    adc_full_scale: int = 32767           # int16 ADC, counts
    az_pattern_exponent: float = 2.0      # one-way power pattern cos(az)^n: -6 dB at +-60 deg (patch element)
    el_beamwidth_deg: float = 30.0        # one-way -3 dB elevation beamwidth of the series-fed columns, deg
    hpf_corners_hz: tuple[float, ...] = (175e3, 350e3)  # AWR1243 IF high-pass HPF1/HPF2 (TI cascade defaults)

    def __post_init__(self) -> None:
        if not self.noise_std_counts > 0:
            raise ValueError(f"LinkBudget.noise_std_counts must be positive; got {self.noise_std_counts}")
        if not 0 < self.adc_full_scale <= 32767:
            raise ValueError(f"LinkBudget.adc_full_scale must be in 1..32767; got {self.adc_full_scale}")

    def noise_power_w(self, profile: ChirpProfile) -> float:
        """Thermal noise power k T0 B F over the complex IF bandwidth, W."""
        return BOLTZMANN_J_PER_K * self.temperature_k * profile.sample_rate_hz * 10 ** (self.noise_figure_db / 10)

    def pattern_amplitude(self, azimuth_rad, elevation_rad) -> np.ndarray:
        """Two-way antenna amplitude pattern (1 on boresight), same shape as the inputs."""
        az = np.clip(np.abs(np.asarray(azimuth_rad, float)), 0, np.pi / 2)
        # one-way power cos^n -> two-way amplitude cos^n
        p_az = np.cos(az) ** self.az_pattern_exponent
        # Gaussian one-way power beam with -3 dB at +-bw/2 -> two-way amplitude = one-way power
        half = np.deg2rad(self.el_beamwidth_deg) / 2
        p_el = 10 ** (-3.0 / 10 * (np.asarray(elevation_rad, float) / half) ** 2)
        return p_az * p_el

    def amplitude_counts(self, profile: ChirpProfile, range_m, rcs_m2, azimuth_rad=0.0, elevation_rad=0.0) -> np.ndarray:
        """|a| in ADC counts for RCS ``rcs_m2`` (m^2) at ``range_m`` (m): shape of the broadcast inputs."""
        r = np.maximum(np.asarray(range_m, float), 1e-3)
        lam = profile.wavelength_m
        g = 10 ** (self.antenna_gain_dbi / 10)
        p_t = 10 ** ((self.tx_power_dbm - 30) / 10)
        p_r = p_t * g * g * lam ** 2 * np.asarray(rcs_m2, float) / ((4 * np.pi) ** 3 * r ** 4)
        snr = p_r / self.noise_power_w(profile)
        return np.sqrt(2.0) * self.noise_std_counts * np.sqrt(snr) * self.pattern_amplitude(azimuth_rad, elevation_rad)

    def coupling_amplitude_counts(self, profile: ChirpProfile, coupling_db) -> np.ndarray:
        """|a| (counts, before the IF high-pass) of a return at ``coupling_db`` relative to the TX power."""
        p_r = 10 ** ((self.tx_power_dbm - 30 + np.asarray(coupling_db, float)) / 10)
        return np.sqrt(2.0) * self.noise_std_counts * np.sqrt(p_r / self.noise_power_w(profile))

    def hpf_response(self, beat_hz) -> np.ndarray:
        """Complex response of the cascaded first-order IF high-pass filters at ``beat_hz`` (Hz)."""
        f = np.asarray(beat_hz, float)
        h = np.ones_like(f, dtype=complex)
        for fc in self.hpf_corners_hz:
            h = h * (1j * f / (fc + 1j * f))
        return h


# --------------------------------------------------------------------------------------------
# Synthesis
# --------------------------------------------------------------------------------------------
@dataclass
class _Grids:
    t_fast: np.ndarray       # (S,) s, sample time minus the ADC-window centre
    t_chirp: np.ndarray      # (L, n_tx) s, firing time of slot s in loop l
    pos_az: np.ndarray       # (n_tx, n_rx) half-wavelength units
    pos_el: np.ndarray       # (n_tx, n_rx)


class FMCWSynthesizer:
    """Noise-free IF frames for one (profile, geometry); grids are computed once.

    ``clean_frame`` is the fast factorised path; ``synthesize_reference`` the plain twin.
    """

    def __init__(self, profile: ChirpProfile, geometry: CascadeGeometry, link: LinkBudget | None = None):
        self.profile = profile
        self.geometry = geometry
        self.link = link or LinkBudget()
        p, g = profile, geometry
        n = np.arange(p.n_samples)
        t_fast = n / p.sample_rate_hz - 0.5 * p.n_samples / p.sample_rate_hz
        loop_t = p.loop_time_s(g.n_tx)
        t_chirp = np.arange(p.n_loops)[:, None] * loop_t + np.arange(g.n_tx)[None, :] * p.slot_time_s
        vp = g.virtual_positions
        self.grids = _Grids(t_fast, t_chirp, vp[:, 0].reshape(g.n_tx, g.n_rx), vp[:, 1].reshape(g.n_tx, g.n_rx))
        self.rho = p.centre_freq_hz / g.design_freq_hz

    @property
    def frame_shape(self) -> tuple[int, int, int]:
        return self.geometry.frame_shape(self.profile)

    def chirp_times(self) -> np.ndarray:
        """(L, n_tx) true firing time of each TDM chirp relative to the frame start, s."""
        return self.grids.t_chirp.copy()

    # -- per-scatterer factors ---------------------------------------------------------------
    def sample_vectors(self, range_m: np.ndarray, amplitude: np.ndarray) -> np.ndarray:
        """(S, K) complex64 fast-time vectors a_k H(f_b) exp(j 2 pi tau (f_c + slope t_fast))."""
        p = self.profile
        tau = 2.0 * np.asarray(range_m, float) / SPEED_OF_LIGHT_M_S
        f_b = p.beat_frequency_hz(range_m)
        a = np.asarray(amplitude, complex) * self.link.hpf_response(f_b)
        ph = 2 * np.pi * tau[None, :] * (p.centre_freq_hz + p.slope_hz_per_s * self.grids.t_fast[:, None])
        # reduce the large carrier phase in float64 before going to float32
        ph = np.mod(ph, 2 * np.pi)
        out = np.empty(ph.shape, np.complex64)
        out.real = np.cos(ph)
        out.imag = np.sin(ph)
        out *= a[None, :].astype(np.complex64)
        return out

    def slow_phase(self, sc: Scatterers, displacement_m: np.ndarray | None) -> np.ndarray:
        """(L, K, n_tx) float slow-time phase: Doppler at the true chirp times plus vibration."""
        lam = self.profile.wavelength_m
        t = self.grids.t_chirp                                      # (L, T)
        ph = (4 * np.pi / lam) * sc.velocity_m_s[None, :, None] * t[:, None, :]
        if displacement_m is not None:
            x = np.asarray(displacement_m, float)
            if x.shape != t.shape:
                raise ValueError(f"displacement_m must have shape {t.shape} (loops, tx slots); got {x.shape}")
            # radar moving by +x along boresight shortens the path to a point ahead by x cos(az) cos(el)
            u = -np.cos(sc.azimuth_rad) * np.cos(sc.elevation_rad) * (~sc.mount_fixed)
            ph = ph + (4 * np.pi / lam) * u[None, :, None] * x[:, None, :]
        return ph

    def array_factor(self, sc: Scatterers) -> np.ndarray:
        """(K, n_tx, n_rx) complex array phase exp(j pi rho (p_az sin az cos el + p_el sin el))."""
        g = self.grids
        su = np.sin(sc.azimuth_rad) * np.cos(sc.elevation_rad)
        se = np.sin(sc.elevation_rad)
        ph = np.pi * self.rho * (su[:, None, None] * g.pos_az[None] + se[:, None, None] * g.pos_el[None])
        return np.exp(1j * ph)

    def clean_frame(self, sc: Scatterers, channel_gain: np.ndarray | None = None,
                    displacement_m: np.ndarray | None = None,
                    near_field: list[NearFieldReturn] | tuple = ()) -> np.ndarray:
        """Noise-free frame, complex64 (L, S, C), counts.

        sc              K scatterers (radar frame)
        channel_gain    (C,) complex per-virtual-channel gain of far-field paths (calibration, blockage,
                        foil); default 1
        displacement_m  (L, n_tx) radar displacement along boresight at each chirp time, m; default none
        near_field      returns fixed to the radar; their per-channel amplitudes are used as given
                        (``channel_gain`` is not applied to them)
        """
        p, geo = self.profile, self.geometry
        L, S, C, T, R = p.n_loops, p.n_samples, geo.n_channels, geo.n_tx, geo.n_rx
        gain = np.ones(C, complex) if channel_gain is None else np.asarray(channel_gain, complex).reshape(C)
        sv_parts, m_parts = [], []
        if len(sc):
            sv_parts.append(self.sample_vectors(sc.range_m, sc.amplitude))          # (S, K)
            ph = self.slow_phase(sc, displacement_m)                                # (L, K, T)
            slow = np.empty(ph.shape, np.complex64)
            ph32 = np.mod(ph, 2 * np.pi).astype(np.float32)
            slow.real = np.cos(ph32)
            slow.imag = np.sin(ph32)
            arr = (self.array_factor(sc) * gain.reshape(T, R)[None]).astype(np.complex64)  # (K, T, R)
            m = slow[:, :, :, None] * arr[None]                                      # (L, K, T, R)
            m_parts.append(m.reshape(L, len(sc), C))
        for nf in near_field:
            amp = np.asarray(nf.channel_amplitude, complex).reshape(C)
            sv_parts.append(self.sample_vectors(np.array([nf.range_m]), np.array([1.0])))
            m_parts.append(np.broadcast_to(amp.astype(np.complex64)[None, None, :], (L, 1, C)))
        if not sv_parts:
            return np.zeros((L, S, C), np.complex64)
        sv = np.concatenate(sv_parts, axis=1) if len(sv_parts) > 1 else sv_parts[0]
        mm = np.concatenate(m_parts, axis=1) if len(m_parts) > 1 else m_parts[0]
        return np.matmul(sv, mm)                                                     # (L, S, C)


def synthesize_reference(synth: FMCWSynthesizer, sc: Scatterers, channel_gain=None, displacement_m=None,
                         near_field=()) -> np.ndarray:
    """Plain twin of :meth:`FMCWSynthesizer.clean_frame`: one scatterer and one channel at a time (float64)."""
    p, geo, link = synth.profile, synth.geometry, synth.link
    L, S, C = synth.frame_shape
    gain = np.ones(C, complex) if channel_gain is None else np.asarray(channel_gain, complex)
    lam = p.wavelength_m
    n = np.arange(S)
    t_fast = n / p.sample_rate_hz - 0.5 * S / p.sample_rate_hz
    vp = geo.virtual_positions
    out = np.zeros((L, S, C), complex)
    for k in range(len(sc)):
        tau = 2 * sc.range_m[k] / SPEED_OF_LIGHT_M_S
        a = sc.amplitude[k] * link.hpf_response(p.beat_frequency_hz(sc.range_m[k]))
        fast = a * np.exp(1j * 2 * np.pi * tau * (p.centre_freq_hz + p.slope_hz_per_s * t_fast))
        for c in range(C):
            slot = geo.channel_slot[c]
            t = np.arange(L) * p.loop_time_s(geo.n_tx) + slot * p.slot_time_s
            path = sc.velocity_m_s[k] * t
            if displacement_m is not None and not sc.mount_fixed[k]:
                path = path - np.cos(sc.azimuth_rad[k]) * np.cos(sc.elevation_rad[k]) * displacement_m[:, slot]
            arr = np.pi * synth.rho * (vp[c, 0] * np.sin(sc.azimuth_rad[k]) * np.cos(sc.elevation_rad[k])
                                       + vp[c, 1] * np.sin(sc.elevation_rad[k]))
            slow = np.exp(1j * (4 * np.pi * path / lam + arr)) * gain[c]
            out[:, :, c] += slow[:, None] * fast[None, :]
    for nf in near_field:
        tau = 2 * nf.range_m / SPEED_OF_LIGHT_M_S
        fast = link.hpf_response(p.beat_frequency_hz(nf.range_m)) * np.exp(
            1j * 2 * np.pi * tau * (p.centre_freq_hz + p.slope_hz_per_s * t_fast))
        out += fast[None, :, None] * np.asarray(nf.channel_amplitude)[None, None, :]
    return out.astype(np.complex64)


# --------------------------------------------------------------------------------------------
# Noise and ADC
# --------------------------------------------------------------------------------------------
_IRWIN_HALL_SCALE = np.float32(1.0 / np.sqrt(4 * (256 ** 2 - 1) / 12.0))   # 1 / std of a sum of 4 int8 uniforms
_IRWIN_HALL_SHIFT = np.float32(2.0)                                         # minus the sum's mean (4 x -0.5)


def _raw_int8(rng: np.random.Generator, size: int) -> np.ndarray:
    """(4, size) int8 uniform values from the generator's raw 64-bit output (the cheapest draw)."""
    n_raw = (4 * size + 7) // 8
    return rng.bit_generator.random_raw(n_raw).view(np.int8)[: 4 * size].reshape(4, size)


def gaussian_noise_fast(rng: np.random.Generator, size: int) -> np.ndarray:
    """(size,) float32 approximately standard-normal samples from the generator's raw 64-bit output.

    Sum of four independent uniform int8 values (Irwin-Hall, n = 4), scaled to unit variance:
    exact mean and variance, excess kurtosis -0.3, tails cut at 3.46 sigma. After the 256 x 64
    range-Doppler FFT every noise bin is a sum of 16k such samples and is Gaussian to high accuracy.
    About 4x cheaper than ``Generator.standard_normal`` (the reference twin, ``exact_noise=True``).
    """
    b = _raw_int8(rng, size)
    s = np.add(b[0], b[1], dtype=np.int16)
    s += b[2]
    s += b[3]
    out = s.astype(np.float32)
    out += _IRWIN_HALL_SHIFT
    out *= _IRWIN_HALL_SCALE
    return out


try:  # one fused pass over the frame (noise, DC, rounding, clipping); numpy twin below
    import numba as _numba

    @_numba.njit(cache=True, nogil=True)
    def _noise_adc_kernel(f, raw, std, dc, lo, hi, shift, scale):  # pragma: no cover - compiled
        n_rows, n_cols = f.shape
        for i in range(n_rows):
            base = i * n_cols
            for j in range(n_cols):
                k = base + j
                s = np.int16(np.int16(raw[0, k]) + np.int16(raw[1, k]))
                s = np.int16(s + np.int16(raw[2, k]))
                s = np.int16(s + np.int16(raw[3, k]))
                v = (np.float32(s) + shift) * scale
                v = v * std[j]
                x = f[i, j] + v
                x = x + dc[j]
                x = np.float32(np.rint(x))
                if x < lo:
                    x = lo
                elif x > hi:
                    x = hi
                f[i, j] = x
except ImportError:  # pragma: no cover - numba is a declared dependency
    _noise_adc_kernel = None


def add_noise_and_quantize(frame: np.ndarray, noise_std_counts: np.ndarray | float, rng: np.random.Generator,
                           dc_offset: np.ndarray | None = None, full_scale: int = 32767,
                           exact_noise: bool = False, as_int16: bool = False, fused: bool | None = None) -> np.ndarray:
    """Add thermal noise and DC offset, round to integers and clip at the ADC full scale, in place.

    frame            complex64 (L, S, C) noise-free IF, counts (modified in place)
    noise_std_counts scalar or (C,) noise std per I/Q component, counts
    dc_offset        (C,) complex per-channel ADC DC offset, counts
    exact_noise      draw Gaussian noise with ``Generator.standard_normal`` (reference) instead of the
                     four-uniform sum
    fused            use the one-pass compiled kernel (default: whenever available and not exact_noise);
                     it gives the same values as the numpy path
    Returns the quantised frame as complex64 (L, S, C), or int16 (L, S, C, 2) [I, Q] if ``as_int16``.
    """
    if frame.dtype != np.complex64 or not frame.flags.c_contiguous:
        frame = np.ascontiguousarray(frame, np.complex64)
    L, S, C = frame.shape
    f = frame.view(np.float32).reshape(L, S, C, 2)
    std = np.broadcast_to(np.asarray(noise_std_counts, np.float32), (C,))
    dc = np.zeros((C, 2), np.float32)
    if dc_offset is not None:
        d = np.asarray(dc_offset, complex).reshape(C)
        dc = np.stack([d.real, d.imag], axis=1).astype(np.float32)
    lo, hi = np.float32(-full_scale - 1), np.float32(full_scale)
    if fused is None:
        fused = _noise_adc_kernel is not None and not exact_noise
    if fused:
        if exact_noise or _noise_adc_kernel is None:
            raise ValueError("add_noise_and_quantize: the fused kernel needs numba and the fast noise")
        std2 = np.repeat(std, 2).astype(np.float32)
        _noise_adc_kernel(f.reshape(L * S, 2 * C), _raw_int8(rng, f.size), std2, dc.reshape(-1),
                          lo, hi, _IRWIN_HALL_SHIFT, _IRWIN_HALL_SCALE)
    else:
        n = rng.standard_normal(f.size, dtype=np.float32) if exact_noise else gaussian_noise_fast(rng, f.size)
        n = n.reshape(L, S, C, 2)
        n *= std[None, None, :, None]
        f += n
        f += dc[None, None]
        np.rint(f, out=f)
        np.clip(f, lo, hi, out=f)
    if as_int16:
        return f.astype(np.int16)
    return frame
