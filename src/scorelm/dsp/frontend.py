"""SCORE's fixed signal front end: one canonical frame -> per-peak tokens.

``FrontEnd(profile, geometry, config).process(frame, ego_speed_m_s)`` runs, on one
thread, the steps of the paper's "Scatterer-conditioned tokens" section:
spectra (:mod:`.spectra`), peak detection (:mod:`.detect`), tokens (:mod:`.tokens`)
and the quality flag (:mod:`.quality`). :mod:`.reference` is its plain twin.

Where the time goes (one thread, MMWCAS frame): the range FFT of all 12,288 chirps
(``scipy.fft``, complex64, about 60%) and the Doppler FFT of the 120 kept bins (about
25%) dominate; the ADC-mean subtraction is folded into the discarded bin 0, the
per-device magnitude sums and the fftshift are one fused numba pass over the Doppler
cube, trajectories reuse the range-FFT cube, and the quality and finiteness checks are
screened on the spectra instead of rescanning the raw frame.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from typing import Iterable, Sequence

import numpy as np

from ..errors import DataError, check_shape
from ..profiles import check_profile
from ..radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE, CascadeGeometry, ChirpProfile, TokenLayout
from .detect import select_peaks
from .quality import require_finite, screened_quality_ok
from .spectra import compute_spectra
from .tokens import build_tokens

#: Bumped whenever the front end's numerical definition changes (part of ``config_hash``).
FRONTEND_VERSION = 1

#: Orders of the per-device descriptors (``FrontEndConfig.device_order``); the first is the paper's.
DEVICE_ORDERS: tuple[str, ...] = ("sorted", "fixed")
#: References of the adjacent-receiver phasors (``FrontEndConfig.rx_phase_reference``); the first is the paper's.
RX_PHASE_REFERENCES: tuple[str, ...] = ("absolute", "strongest_peak")
#: Settings added after FRONTEND_VERSION 1 (left out of ``to_dict`` at the paper's value, the field's default).
LATER_SETTINGS: tuple[str, ...] = ("device_order", "rx_spread", "tx_spread", "rx_phase_reference")
#: Settings that only move coordinates within a token (invisible to a sum of the token values);
#: ``protocol.sweep.data_identity`` adds them to the hash when they differ from the paper's.
REORDERING_SETTINGS: tuple[str, ...] = ("device_order",)


@dataclass(frozen=True)
class FrontEndConfig:
    """Fixed front-end settings (paper, "Scatterer-conditioned tokens"), the same for every profile."""

    range_bin_lo: int = 8               # "retains bins 8--127": first kept range bin
    range_bin_hi: int = 128             # ... exclusive end (bin 127 is the last kept)
    neighbourhood: int = 3              # "a 3x3 local-maximum detector"
    threshold_db: float = 12.0          # "more than 12 dB above ..."
    noise_percentile: float = 5.0       # "... the map's fifth-percentile level"
    max_peaks: int = 16                 # "retaining at most 16"
    response_half_width: int = 4        # nine range / nine Doppler response samples = 2*4+1
    response_floor_db: float = -60.0    # not in the paper: clip of the relative responses, dB
    self_ref_eps: float = 1e-6          # eq. (1) epsilon, ADC units (not given in the paper)
    magnitude_floor: float = 1e-12      # not in the paper: magnitude floor before 20 log10, ADC units
    # Beyond the paper: the order of the device-amplitude and device-SNR descriptors. "sorted" is the
    # paper's ("four sorted relative device amplitudes", "four sorted device SNR descriptors"): invariant
    # to which device is strong. "fixed" keeps the cascade's device order, so a fault tied to particular
    # receivers (foil over some RX) keeps where it is; a sensitivity study, like the detector settings.
    device_order: str = "sorted"
    # Beyond the paper: D more descriptors, each device's receiver spread at the peak cell (dB between its
    # strongest and weakest receiver; dsp/tokens.py), sorted descending. The paper's descriptors carry no
    # receiver-level magnitude (the RX phasors are unit phasors, the amplitudes per device), so a foil over
    # some receivers of a device and a layer over all of it look alike once sorted; the spread tells them
    # apart without learning where the fault lies. Widens the token by D coordinates (TokenLayout.n_rx_spread).
    rx_spread: bool = False
    # Beyond the paper: one more descriptor, the transmitter spread at the peak cell (dB between the
    # strongest and weakest TX slot, each averaged over every receiver; dsp/tokens.py). The mirror of
    # rx_spread: a radome layer over some transmitters adds its loss, while any receiver-side loss (a
    # foil or a failed receiver, over some or all of a device's receivers) is common to every slot and
    # cancels, so a foil over a whole device can be told from a layer over transmitters (not from one
    # over receivers only; the measured cost is in dsp/tokens.py). Widens the token by one coordinate
    # (TokenLayout.n_tx_spread).
    tx_spread: bool = False
    # Beyond the paper: what the adjacent-receiver phasors are measured against. "absolute" is the paper's
    # (each peak's phasor as measured). "strongest_peak" multiplies every peak's phasors by the conjugate of
    # the frame's strongest valid peak's (the detector's first), so each is the phase of its scatterer
    # relative to that one. A receiver's calibration phase (board calibration plus a capture's drift, several
    # degrees per antenna) multiplies every peak's phasor of that receiver pair alike and cancels; a mounting
    # yaw of delta rad moves each relative phase by only about pi delta (cos theta_k - cos theta_ref)
    # instead of pi delta cos theta_k. The legacy g2 summary is computed from the same phasors. The token
    # width is unchanged (the reference peak's own phasors become 1). A test of whether the phasors carry
    # the capture's calibration rather than its fault (dsp/tokens.py).
    rx_phase_reference: str = "absolute"

    def __post_init__(self) -> None:
        if not 0 <= self.range_bin_lo < self.range_bin_hi:
            raise ValueError(f"FrontEndConfig: need 0 <= range_bin_lo < range_bin_hi; got {self.range_bin_lo}, {self.range_bin_hi}")
        if self.neighbourhood < 1 or self.neighbourhood % 2 == 0:
            raise ValueError(f"FrontEndConfig.neighbourhood must be odd and positive; got {self.neighbourhood}")
        if self.max_peaks < 1:
            raise ValueError(f"FrontEndConfig.max_peaks must be >= 1; got {self.max_peaks}")
        if not 0 <= self.noise_percentile <= 100:
            raise ValueError(f"FrontEndConfig.noise_percentile must be in [0, 100]; got {self.noise_percentile}")
        if self.response_half_width < 0:
            raise ValueError(f"FrontEndConfig.response_half_width must be >= 0; got {self.response_half_width}")
        if not self.response_floor_db < 0:
            raise ValueError(f"FrontEndConfig.response_floor_db must be negative; got {self.response_floor_db}")
        if not (self.self_ref_eps > 0 and self.magnitude_floor > 0):
            raise ValueError("FrontEndConfig: self_ref_eps and magnitude_floor must be positive")
        for name in ("rx_spread", "tx_spread"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"FrontEndConfig.{name} must be true or false; got {getattr(self, name)!r}")
        for name, choices in (("device_order", DEVICE_ORDERS), ("rx_phase_reference", RX_PHASE_REFERENCES)):
            if getattr(self, name) not in choices:
                raise ValueError(f"FrontEndConfig.{name} must be one of {choices}; got {getattr(self, name)!r}")

    @classmethod
    def for_profile(cls, name: str) -> "FrontEndConfig":
        """The front end is fixed processing: every profile uses the paper's settings."""
        check_profile(name)
        return cls()

    @classmethod
    def for_radar(cls, profile: ChirpProfile, **overrides) -> "FrontEndConfig":
        """Paper settings with the kept range band scaled to ``profile.n_samples`` (8..127 of 256).

        For the paper's 256 samples this is exactly the default; it lets small test
        profiles and other chips keep the same fraction of the range spectrum.
        """
        scale = profile.n_samples / 256
        kw = dict(range_bin_lo=max(0, int(round(8 * scale))), range_bin_hi=max(1, int(round(128 * scale))))
        kw.update(overrides)
        return cls(**kw)

    def to_dict(self) -> dict:
        """The settings as a dict. Settings added after the first version (:data:`LATER_SETTINGS`) appear
        only when they differ from the paper's, so stores extracted with the paper's settings keep
        their recorded settings and ``config_hash``."""
        d = asdict(self)
        paper = paper_settings()
        for name in LATER_SETTINGS:
            if d[name] == paper[name]:
                del d[name]
        return d

    def config_hash(self) -> str:
        """12-hex-digit digest of the settings and ``FRONTEND_VERSION`` (names token stores)."""
        blob = json.dumps({"version": FRONTEND_VERSION, **self.to_dict()}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:12]


def paper_settings() -> dict:
    """Every front-end setting at the paper's value (the defaults of :class:`FrontEndConfig`)."""
    return asdict(FrontEndConfig())


def recorded_settings(meta: dict) -> dict | None:
    """The front-end settings a FrameSet's stores (or a bundle) record: ``meta["frontend"]``, JSON text or a
    dict. None when nothing readable is recorded."""
    raw = meta.get("frontend") if isinstance(meta, dict) else None
    if isinstance(raw, str):
        try:
            raw = json.loads(raw)
        except ValueError:
            return None
    return dict(raw) if isinstance(raw, dict) else None


def recorded_config(meta: dict) -> FrontEndConfig:
    """The :class:`FrontEndConfig` recorded in ``meta`` (the paper's settings when none is recorded;
    settings a later version dropped are ignored, settings added later take their paper value)."""
    rec = recorded_settings(meta) or {}
    return FrontEndConfig(**{k: v for k, v in rec.items() if k in FrontEndConfig.__dataclass_fields__})


@dataclass
class FrameTokens:
    """Front-end output of one frame (P = max peaks, W = token width, D devices, L loops, R kept bins).

    tokens:        (P, W)    float32  [vec(Q) ; p] per peak, zero rows for padding
    mask:          (P,)      bool     valid peaks
    peaks:         (P, 2)    int16    (shifted Doppler row, kept range index); -1 padding
    rd_maps:       (D, L, R) float32  per-device RD maps, dB (zero Doppler at row L // 2)
    quality_ok:    bool               False when a receiving device is all zero
    fallback_used: bool               no local maximum passed the 12 dB threshold
    noise_floor_db: float             detection map's 5th-percentile level, dB
    antenna_levels: (n_rx + n_tx,) float64 or None  per-antenna evidence levels, dB (``dsp.antennas``),
                                      when :meth:`FrontEnd.process` was asked for them
    """

    tokens: np.ndarray
    mask: np.ndarray
    peaks: np.ndarray
    rd_maps: np.ndarray
    quality_ok: bool
    fallback_used: bool
    noise_floor_db: float = float("nan")
    antenna_levels: np.ndarray | None = None


@dataclass
class BatchTokens:
    """Front-end output of F frames: the :class:`FrameTokens` fields stacked on a leading axis F."""

    tokens: np.ndarray          # (F, P, W) float32
    mask: np.ndarray            # (F, P) bool
    peaks: np.ndarray           # (F, P, 2) int16
    rd_maps: np.ndarray         # (F, D, L, R) float32 dB
    quality_ok: np.ndarray      # (F,) bool
    fallback_used: np.ndarray   # (F,) bool
    noise_floor_db: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (F,) dB

    def __len__(self) -> int:
        return len(self.tokens)

    @staticmethod
    def stack(items: Sequence[FrameTokens]) -> "BatchTokens":
        return BatchTokens(
            tokens=np.stack([t.tokens for t in items]), mask=np.stack([t.mask for t in items]),
            peaks=np.stack([t.peaks for t in items]), rd_maps=np.stack([t.rd_maps for t in items]),
            quality_ok=np.array([t.quality_ok for t in items], bool),
            fallback_used=np.array([t.fallback_used for t in items], bool),
            noise_floor_db=np.array([t.noise_floor_db for t in items], float))


def validate_radar_config(profile: ChirpProfile, geometry: CascadeGeometry, config: FrontEndConfig) -> TokenLayout:
    """Check ``config`` against the radar; returns the token layout."""
    if config.range_bin_hi > profile.n_samples:
        raise ValueError(f"FrontEndConfig.range_bin_hi={config.range_bin_hi} exceeds the profile's "
                         f"{profile.n_samples} range bins; use FrontEndConfig.for_radar(profile)")
    layout = TokenLayout.for_radar(profile, geometry, max_peaks=config.max_peaks, rx_spread=config.rx_spread,
                                   tx_spread=config.tx_spread)
    n_resp = 2 * config.response_half_width + 1
    if n_resp != layout.n_range_samples or n_resp != layout.n_doppler_samples:
        raise ValueError(f"FrontEndConfig.response_half_width={config.response_half_width} gives {n_resp} "
                         f"response samples; TokenLayout expects {layout.n_range_samples}")
    return layout


class FrontEnd:
    """The fast front end for one radar (profile + geometry)."""

    def __init__(self, profile: ChirpProfile = DEFAULT_PROFILE, geometry: CascadeGeometry = DEFAULT_GEOMETRY,
                 config: FrontEndConfig | None = None):
        self.profile = profile
        self.geometry = geometry
        self.config = config if config is not None else FrontEndConfig()
        self.layout = validate_radar_config(profile, geometry, self.config)
        self.frame_shape = geometry.frame_shape(profile)

    @property
    def n_range_bins(self) -> int:
        return self.config.range_bin_hi - self.config.range_bin_lo

    def process(self, frame: np.ndarray, ego_speed_m_s: float | None = float("nan"), where: str = "",
                antenna_bins: int | None = None) -> FrameTokens:
        """Tokens of one frame.

        frame:         (L, S, C) complex ADC samples (complex64 preferred; others are cast).
        ego_speed_m_s: the frame's ego speed, m/s; NaN (or None) when unavailable.
        where:         optional source name for error messages (file, recording).
        antenna_bins:  when given, also the per-antenna evidence levels over that many strongest range
                       bins (``dsp.antennas.levels_from_spectrum``), from this frame's range FFT.
        """
        check_shape(frame, self.frame_shape, "frame", where)
        if frame.dtype != np.complex64:
            if not np.issubdtype(frame.dtype, np.number):
                raise DataError(where or "frame", f"`frame` must be complex; got dtype {frame.dtype}")
            frame = frame.astype(np.complex64)
        ego = float("nan") if ego_speed_m_s is None else float(ego_speed_m_s)
        cfg = self.config
        spec = compute_spectra(frame, self.geometry, cfg.range_bin_lo, cfg.range_bin_hi, cfg.magnitude_floor)
        if not np.isfinite(spec.detection_map).all():
            require_finite(frame, "frame", where)
            raise DataError(where or "frame", "`frame` overflows float32 in its range-Doppler spectrum; "
                            "expected ADC-scale samples")
        det = select_peaks(spec.detection_map, spec.detection_db, cfg.max_peaks, cfg.threshold_db,
                           cfg.noise_percentile, cfg.neighbourhood)
        tokens = build_tokens(spec, det, ego, self.profile, self.geometry, self.layout, cfg)
        levels = None
        if antenna_bins is not None:
            from .antennas import levels_from_spectrum     # antennas imports this module

            levels = levels_from_spectrum(spec.range_full, antenna_bins, self.geometry, cfg, where, frame=frame)
        return FrameTokens(tokens=tokens, mask=det.mask, peaks=det.peaks, rd_maps=spec.rd_maps_db,
                           quality_ok=screened_quality_ok(frame, self.geometry, spec.device_mag),
                           fallback_used=det.fallback_used, noise_floor_db=det.noise_floor_db, antenna_levels=levels)

    def process_many(self, frames: Iterable[np.ndarray], ego_speeds_m_s: Iterable[float] | None = None,
                     where: str = "") -> BatchTokens:
        """Loop :meth:`process` over frames ((F, L, S, C) array or any iterable of frames)."""
        frames = list(frames) if not isinstance(frames, np.ndarray) else frames
        n = len(frames)
        speeds = np.full(n, np.nan) if ego_speeds_m_s is None else np.asarray(list(ego_speeds_m_s), float)
        if speeds.shape != (n,):
            raise DataError(where or "ego_speeds_m_s", f"`ego_speeds_m_s` must have shape ({n},); got {speeds.shape}")
        if n == 0:
            raise DataError(where or "frames", "`frames` is empty; expected at least one frame")
        return BatchTokens.stack([self.process(frames[i], speeds[i], f"{where}[{i}]" if where else f"frames[{i}]")
                                  for i in range(n)])
