"""Radar constants: the one source of truth for the chirp profile and array geometry.

Nothing else in the package hard-codes 192, 64 or 256: every module derives its
shapes from a :class:`ChirpProfile` and a :class:`CascadeGeometry`.

Canonical frame layout (see ``shared/spec/cascade-format.md``)::

    frame[loop, sample, channel]   complex64, shape (n_loops, n_samples, n_channels)
    channel = tx_slot * n_rx + rx  rx runs device by device (master first)

so "receiving device d" owns rx indices ``d*rx_per_device ... (d+1)*rx_per_device-1``
and, through all TX slots, ``n_tx * rx_per_device`` virtual channels.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

SPEED_OF_LIGHT_M_S = 299_792_458.0


@dataclass(frozen=True)
class ChirpProfile:
    """FMCW chirp and frame timing.

    Defaults are TI's reference cascade imaging profile used by Rad-R
    (cascade-format page, "Hardware").
    """

    start_freq_hz: float = 77e9          # chirp start frequency, Hz
    slope_hz_per_s: float = 78.986e12    # 78.986 MHz/us
    n_samples: int = 256                 # complex ADC samples per chirp
    sample_rate_hz: float = 8e6          # 8 Msps
    idle_time_s: float = 5e-6            # idle before each chirp, s
    adc_start_s: float = 6e-6            # ADC start after ramp start, s
    ramp_end_s: float = 40e-6            # ramp duration, s
    n_loops: int = 64                    # loops (one chirp per TX slot) per frame
    frame_period_s: float = 0.1          # nominal frame period, s

    def __post_init__(self) -> None:
        for name in ("start_freq_hz", "slope_hz_per_s", "sample_rate_hz", "ramp_end_s", "frame_period_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"ChirpProfile.{name} must be positive; got {getattr(self, name)!r}")
        if self.n_samples < 8 or self.n_loops < 2:
            raise ValueError(f"ChirpProfile needs n_samples >= 8 and n_loops >= 2; got {self.n_samples}, {self.n_loops}")
        if self.adc_start_s + self.n_samples / self.sample_rate_hz > self.ramp_end_s + 1e-12:
            raise ValueError("ChirpProfile: ADC sampling window runs past the ramp end")

    @property
    def wavelength_m(self) -> float:
        """Carrier wavelength at the sampled band centre, m."""
        return SPEED_OF_LIGHT_M_S / self.centre_freq_hz

    @property
    def centre_freq_hz(self) -> float:
        """Frequency at the middle of the ADC window, Hz."""
        t_mid = self.adc_start_s + 0.5 * self.n_samples / self.sample_rate_hz
        return self.start_freq_hz + self.slope_hz_per_s * t_mid

    @property
    def sampled_bandwidth_hz(self) -> float:
        """Bandwidth swept while the ADC samples, Hz (about 2.53 GHz)."""
        return self.slope_hz_per_s * self.n_samples / self.sample_rate_hz

    @property
    def range_resolution_m(self) -> float:
        """Range bin spacing of an n_samples-point range FFT, m (about 0.059 m)."""
        return SPEED_OF_LIGHT_M_S / (2.0 * self.sampled_bandwidth_hz)

    @property
    def max_range_m(self) -> float:
        """Maximum range for complex sampling, m (about 15.2 m)."""
        return self.sample_rate_hz * SPEED_OF_LIGHT_M_S / (2.0 * self.slope_hz_per_s)

    @property
    def slot_time_s(self) -> float:
        """Duration of one TX slot (idle + ramp), s (45 us)."""
        return self.idle_time_s + self.ramp_end_s

    def loop_time_s(self, n_tx: int) -> float:
        """Duration of one loop of n_tx TDM slots, s (540 us for 12 TX)."""
        return n_tx * self.slot_time_s

    def max_speed_m_s(self, n_tx: int) -> float:
        """Maximum unambiguous radial speed, m/s (about 1.8 m/s for 12 TX)."""
        return self.wavelength_m / (4.0 * self.loop_time_s(n_tx))

    def speed_resolution_m_s(self, n_tx: int) -> float:
        """Doppler bin spacing in radial speed, m/s (about 0.056 m/s)."""
        return self.wavelength_m / (2.0 * self.n_loops * self.loop_time_s(n_tx))

    def beat_frequency_hz(self, range_m: np.ndarray | float) -> np.ndarray | float:
        """IF beat frequency of a target at ``range_m`` metres, Hz."""
        return 2.0 * self.slope_hz_per_s * np.asarray(range_m) / SPEED_OF_LIGHT_M_S

    def range_of_bin(self, bin_index: np.ndarray | float) -> np.ndarray | float:
        """Range (m) at the centre of range-FFT bin ``bin_index``."""
        return np.asarray(bin_index) * self.range_resolution_m


# MMWCAS constants from cascade-format.md ("Hardware"); positions in half-wavelength units.
_MMWCAS_RX_AZ = (11, 12, 13, 14, 50, 51, 52, 53, 46, 47, 48, 49, 0, 1, 2, 3)
_MMWCAS_TX_AZ = (11, 10, 9, 32, 28, 24, 20, 16, 12, 8, 4, 0)
_MMWCAS_TX_EL = (6, 4, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0)
_MMWCAS_TX_ORDER = (12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1)  # slot 0 fires TX 12
DEVICE_NAMES_MMWCAS = ("master", "slave1", "slave2", "slave3")


@dataclass(frozen=True)
class CascadeGeometry:
    """Devices, TX/RX layout, TDM order and virtual positions.

    Physical RX ``r`` (0-based) belongs to device ``r // rx_per_device``. Positions are
    in half-wavelength units at ``design_freq_hz``.
    """

    n_devices: int = 4
    rx_per_device: int = 4
    rx_az: tuple[float, ...] = _MMWCAS_RX_AZ
    rx_el: tuple[float, ...] = (0,) * 16
    tx_az: tuple[float, ...] = _MMWCAS_TX_AZ
    tx_el: tuple[float, ...] = _MMWCAS_TX_EL
    tx_order: tuple[int, ...] = _MMWCAS_TX_ORDER   # 1-based physical TX fired in each slot
    device_names: tuple[str, ...] = DEVICE_NAMES_MMWCAS
    design_freq_hz: float = 76.8e9
    name: str = "mmwcas"

    def __post_init__(self) -> None:
        n_rx = self.n_devices * self.rx_per_device
        if len(self.rx_az) != n_rx or len(self.rx_el) != n_rx:
            raise ValueError(f"CascadeGeometry: need {n_rx} RX positions; got {len(self.rx_az)} azimuth, {len(self.rx_el)} elevation")
        if len(self.tx_az) != len(self.tx_el):
            raise ValueError("CascadeGeometry: tx_az and tx_el differ in length")
        n_tx_phys = len(self.tx_az)
        if sorted(self.tx_order) != sorted(set(self.tx_order)) or not all(1 <= t <= n_tx_phys for t in self.tx_order):
            raise ValueError(f"CascadeGeometry.tx_order must list distinct TX ids in 1..{n_tx_phys}; got {self.tx_order}")
        if len(self.device_names) != self.n_devices:
            raise ValueError(f"CascadeGeometry: need {self.n_devices} device names; got {self.device_names}")

    # --- counts -------------------------------------------------------------------------
    @property
    def n_rx(self) -> int:
        return self.n_devices * self.rx_per_device

    @property
    def n_tx(self) -> int:
        """TX slots per loop (= TX fired)."""
        return len(self.tx_order)

    @property
    def n_channels(self) -> int:
        return self.n_tx * self.n_rx

    @property
    def channels_per_device(self) -> int:
        return self.n_tx * self.rx_per_device

    # --- index maps ---------------------------------------------------------------------
    def channel(self, tx_slot: int, rx: int) -> int:
        return tx_slot * self.n_rx + rx

    @cached_property
    def channel_slot(self) -> np.ndarray:
        """(n_channels,) TX slot of each canonical channel."""
        return np.repeat(np.arange(self.n_tx), self.n_rx)

    @cached_property
    def channel_rx(self) -> np.ndarray:
        """(n_channels,) physical RX (0-based) of each canonical channel."""
        return np.tile(np.arange(self.n_rx), self.n_tx)

    @cached_property
    def channel_device(self) -> np.ndarray:
        """(n_channels,) receiving device of each canonical channel."""
        return self.channel_rx // self.rx_per_device

    def device_channels(self, device: int) -> np.ndarray:
        """Indices of the ``channels_per_device`` virtual channels that device ``device`` receives."""
        return np.flatnonzero(self.channel_device == device)

    @cached_property
    def device_channel_index(self) -> np.ndarray:
        """(n_devices, channels_per_device) channel indices, ordered (slot, rx within device)."""
        return np.stack([self.device_channels(d) for d in range(self.n_devices)])

    @cached_property
    def virtual_positions(self) -> np.ndarray:
        """(n_channels, 2) virtual (azimuth, elevation) positions in half-wavelength units."""
        tx = np.asarray(self.tx_order) - 1
        az = np.asarray(self.tx_az, float)[tx][self.channel_slot] + np.asarray(self.rx_az, float)[self.channel_rx]
        el = np.asarray(self.tx_el, float)[tx][self.channel_slot] + np.asarray(self.rx_el, float)[self.channel_rx]
        return np.stack([az, el], axis=1)

    def frame_shape(self, profile: ChirpProfile) -> tuple[int, int, int]:
        """Canonical frame shape (loops, samples, channels)."""
        return (profile.n_loops, profile.n_samples, self.n_channels)

    def with_tx_order(self, tx_order: tuple[int, ...]) -> "CascadeGeometry":
        from dataclasses import replace
        return replace(self, tx_order=tuple(int(t) for t in tx_order))

    def to_dict(self) -> dict:
        from dataclasses import asdict
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "CascadeGeometry":
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})

    # --- named geometries ---------------------------------------------------------------
    @classmethod
    def mmwcas(cls) -> "CascadeGeometry":
        """TI MMWCAS-RF-EVM: 4 x AWR1243, 16 RX, 12 TX, 192 virtual channels."""
        return cls()

    @classmethod
    def single_chip(cls, n_tx: int = 3) -> "CascadeGeometry":
        """One AWR-class chip: 4 RX at half-wavelength spacing, 2 or 3 TX (TX3 raised one unit)."""
        if n_tx not in (2, 3):
            raise ValueError(f"single_chip: n_tx must be 2 or 3; got {n_tx}")
        tx_az = (0, 4, 2)[:n_tx] if n_tx == 3 else (0, 4)
        tx_el = (0, 0, 1)[:n_tx] if n_tx == 3 else (0, 0)
        return cls(n_devices=1, rx_per_device=4, rx_az=(0, 1, 2, 3), rx_el=(0, 0, 0, 0),
                   tx_az=tx_az, tx_el=tx_el, tx_order=tuple(range(1, n_tx + 1)),
                   device_names=("chip",), name=f"single_chip_{n_tx}tx")


@dataclass(frozen=True)
class TokenLayout:
    """Widths of SCORE's per-peak token, derived from the geometry (paper "Scatterer-conditioned tokens").

    token = [vec(Q) (n_loops * 2 * n_devices) ; p (descriptor_width)]; 512 + 54 = 566 for MMWCAS.
    """

    n_loops: int
    n_devices: int
    rx_per_device: int
    max_peaks: int = 16           # "retaining at most 16"
    n_range_samples: int = 9      # range-response samples
    n_doppler_samples: int = 9    # Doppler-response samples
    n_legacy: int = 3             # legacy geometry heuristics
    n_rx_spread: int = 0          # beyond the paper: per-device receiver spreads (0, or n_devices; dsp/tokens.py)
    n_tx_spread: int = 0          # beyond the paper: the transmitter spread (0 or 1; dsp/tokens.py)

    def __post_init__(self) -> None:
        for name in ("n_loops", "n_devices", "rx_per_device", "max_peaks"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"TokenLayout.{name} must be at least 1; got {getattr(self, name)}")
        for name in ("n_range_samples", "n_doppler_samples", "n_legacy"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"TokenLayout.{name} must not be negative; got {getattr(self, name)}")
        if self.n_rx_spread not in (0, self.n_devices):
            raise ValueError(f"TokenLayout.n_rx_spread must be 0 or n_devices ({self.n_devices}): one receiver "
                             f"spread per device; got {self.n_rx_spread}")
        if self.n_tx_spread not in (0, 1):
            raise ValueError(f"TokenLayout.n_tx_spread must be 0 or 1 (one transmitter spread); got {self.n_tx_spread}")

    @classmethod
    def for_radar(cls, profile: ChirpProfile, geometry: CascadeGeometry, max_peaks: int = 16,
                  rx_spread: bool = False, tx_spread: bool = False) -> "TokenLayout":
        """The layout of ``profile`` and ``geometry``; ``rx_spread`` adds the D receiver-spread descriptors,
        ``tx_spread`` the transmitter spread."""
        return cls(profile.n_loops, geometry.n_devices, geometry.rx_per_device, max_peaks,
                   n_rx_spread=geometry.n_devices if rx_spread else 0, n_tx_spread=1 if tx_spread else 0)

    @property
    def seq_width(self) -> int:
        """Real width of one loop step of Q: re/im per device (8)."""
        return 2 * self.n_devices

    @property
    def temporal_width(self) -> int:
        return self.n_loops * self.seq_width

    @property
    def n_phasor(self) -> int:
        """Within-device receiver-phasor coordinates: (rx_per_device - 1) re/im pairs per device (24)."""
        return 2 * self.n_devices * (self.rx_per_device - 1)

    @property
    def descriptor_slices(self) -> dict[str, slice]:
        """Named slices of the descriptor vector p, in the paper's order.

        With ``n_rx_spread`` > 0 the receiver spreads, and with ``n_tx_spread`` > 0 then the transmitter
        spread, come just before the legacy geometry, which stays last (the no-legacy ablation drops
        the last ``n_legacy`` coordinates).
        """
        sizes = [("range_response", self.n_range_samples), ("doppler_response", self.n_doppler_samples),
                 ("rx_phasors", self.n_phasor), ("device_amplitudes", self.n_devices), ("peak_contrast", 1),
                 ("device_snr", self.n_devices)]
        if self.n_rx_spread:
            sizes.append(("rx_spread", self.n_rx_spread))
        if self.n_tx_spread:
            sizes.append(("tx_spread", self.n_tx_spread))
        sizes.append(("legacy_geometry", self.n_legacy))
        out, start = {}, 0
        for name, n in sizes:
            out[name] = slice(start, start + n)
            start += n
        return out

    @property
    def token_slices(self) -> dict[str, slice]:
        """Named slices of the whole token: ``loop_iq`` (the flattened Q, the first ``temporal_width``
        coordinates), then :attr:`descriptor_slices` shifted past it."""
        t = self.temporal_width
        return {"loop_iq": slice(0, t), **{k: slice(t + v.start, t + v.stop) for k, v in self.descriptor_slices.items()}}

    @property
    def descriptor_width(self) -> int:
        return (self.n_range_samples + self.n_doppler_samples + self.n_phasor + 2 * self.n_devices + 1
                + self.n_rx_spread + self.n_tx_spread + self.n_legacy)

    @property
    def token_width(self) -> int:
        return self.temporal_width + self.descriptor_width


DEFAULT_PROFILE = ChirpProfile()
DEFAULT_GEOMETRY = CascadeGeometry.mmwcas()
