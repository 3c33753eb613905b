"""Per-receiver evidence: which physical receivers read below a healthy reference, and by how much.

SCORE's language interface sees four fault scores, so an answer cannot say *which* receiver
is at fault (paper, "What the language results support"). This module is the separate,
deterministic evidence channel for that statement, computed from raw IQ only.

Per frame (complex64 (L, S, C), C = n_tx x n_rx virtual channels, channel = slot x n_rx + rx):

1. range FFT of every chirp over the front end's kept bins ``lo..hi-1`` (the same transform
   as the front end, no window): X[l, r, c];
2. power per (range bin, physical RX), averaged over loops and TX slots:
   P[r, k] = mean_{l, slot} |X[l, r, slot x n_rx + k]|^2   (ADC counts^2);
   averaging over slots makes a TX-side loss (a blockage layer over TX antennas) common to
   every RX, so it cancels in step 4;
3. the receiver level over the frame's ``n_bins`` strongest range bins of sum_k P (the
   scatterer returns, so the level is signal-dominated rather than thermal noise):
   level[k] = 10 log10(mean_{r in top bins} P[r, k] + floor)   (dB re 1 count^2);
4. deficit against a healthy reference ``ref[k]`` (the mean healthy level of each RX):
   raw[k] = ref[k] - level[k]; the scene's common power change (a nearer or stronger
   scatterer raises every RX alike) is removed as the lower quartile of raw over the
   receivers, so deficit[k] = raw[k] - quartile_25(raw). This assumes at least a quarter of
   the receivers (4 of 16) are unattenuated; a loss common to every receiver is
   indistinguishable from a weaker scene and is left to the fault scores.

A window's evidence is the mean deficit over its frames; a receiver is reported as attenuated
when that mean exceeds ``threshold_db``. The default 3 dB is the half-power criterion. It
sits far above the healthy scatter of a receiver's level between recordings (gain drift
0.3 dB, noise figure 0.3 dB in the simulator's calibration model). It sits below the losses the
channel exists to see: conductive foil costs 20-30 dB, a radome layer 6-10 dB one way.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..errors import DataError
from ..radar import DEFAULT_GEOMETRY, CascadeGeometry
from .frontend import FrontEndConfig
from .spectra import range_fft_kept

#: Half-power criterion, dB (see the module docstring for the physical scale on both sides).
DEFAULT_THRESHOLD_DB = 3.0
#: Strongest range bins per frame that set a receiver's level.
DEFAULT_BINS = 16
#: Fraction of receivers assumed unattenuated (the scene offset is this quantile of the raw deficits).
SCENE_QUANTILE = 0.25
#: Power floor before the logarithm, counts^2: keeps a dead receiver at a finite (very low) level.
POWER_FLOOR = 1e-12


def receiver_levels(frame: np.ndarray, n_bins: int = DEFAULT_BINS, geometry: CascadeGeometry = DEFAULT_GEOMETRY,
                    config: FrontEndConfig | None = None, where: str = "") -> np.ndarray:
    """Per-physical-receiver level of one frame, dB re 1 ADC count^2: (n_rx,) float64.

    frame: complex (L, S, C) with C = geometry.n_channels; the kept range bins are the front
    end's (``FrontEndConfig.range_bin_lo/hi``). Raises DataError (naming ``where``) for a wrong
    shape or non-finite samples.
    """
    cfg = config or FrontEndConfig()
    lo, hi = cfg.range_bin_lo, cfg.range_bin_hi
    frame = np.asarray(frame)
    if frame.ndim != 3 or frame.shape[2] != geometry.n_channels or frame.shape[1] < hi:
        raise DataError(where or "frame", f"expected a complex (loops, samples >= {hi}, {geometry.n_channels}) "
                                          f"frame; got shape {frame.shape}")
    if not np.isfinite(frame).all():
        raise DataError(where or "frame", "frame holds NaN or infinite samples")
    spec = range_fft_kept(frame.astype(np.complex64, copy=False), lo, hi)          # (L, R, C)
    power = (spec.real ** 2 + spec.imag ** 2).mean(axis=0)                         # (R, C)
    per_rx = power.reshape(power.shape[0], geometry.n_tx, geometry.n_rx).mean(axis=1)   # (R, n_rx)
    k = min(int(n_bins), per_rx.shape[0])
    top = np.argsort(per_rx.sum(axis=1))[-k:]
    return 10.0 * np.log10(per_rx[top].mean(axis=0).astype(np.float64) + POWER_FLOOR)


def scene_offset(raw: np.ndarray) -> np.ndarray:
    """The common (scene) part of raw deficits (..., n_rx): their lower quartile over receivers, dB."""
    return np.quantile(raw, SCENE_QUANTILE, axis=-1, keepdims=True)


@dataclass(frozen=True)
class ReceiverReference:
    """Healthy per-receiver levels, fitted on healthy frames only.

    level_db     (n_rx,) mean healthy level of each receiver, dB re 1 count^2
    spread_db    (n_rx,) standard deviation of the healthy frames' deficits about it, dB
    n_frames     healthy frames behind the fit
    threshold_db deficit above which a window reports a receiver as attenuated, dB
    n_bins       strongest range bins per frame (as in :func:`receiver_levels`)
    """

    level_db: tuple[float, ...]
    spread_db: tuple[float, ...]
    n_frames: int
    threshold_db: float = DEFAULT_THRESHOLD_DB
    n_bins: int = DEFAULT_BINS

    @classmethod
    def fit(cls, levels: np.ndarray, threshold_db: float = DEFAULT_THRESHOLD_DB,
            n_bins: int = DEFAULT_BINS, where: str = "healthy frames") -> "ReceiverReference":
        """Fit on healthy-frame levels (n_frames, n_rx), dB. Needs at least two frames."""
        levels = np.asarray(levels, np.float64)
        if levels.ndim != 2 or levels.shape[0] < 2 or levels.shape[1] < 4:
            raise DataError(where, f"expected (frames >= 2, receivers >= 4) levels; got shape {levels.shape}")
        if not np.isfinite(levels).all():
            raise DataError(where, "receiver levels hold NaN or infinite values")
        if not threshold_db > 0:
            raise ValueError(f"threshold_db must be positive; got {threshold_db}")
        # the reference is each receiver's level relative to the frame's scene offset, so a
        # louder or quieter healthy frame does not move it
        rel = levels - scene_offset(levels)
        ref = rel.mean(axis=0)
        dev = ref - rel
        spread = (dev - scene_offset(dev)).std(axis=0)
        return cls(tuple(map(float, ref)), tuple(map(float, spread)), int(levels.shape[0]), float(threshold_db),
                   int(n_bins))

    @property
    def n_rx(self) -> int:
        return len(self.level_db)

    def deficits(self, levels: np.ndarray) -> np.ndarray:
        """Scene-corrected deficits (frames, n_rx) dB of levels (frames, n_rx) dB; positive = below healthy."""
        levels = np.atleast_2d(np.asarray(levels, np.float64))
        if levels.shape[-1] != self.n_rx:
            raise DataError("receiver levels", f"expected {self.n_rx} receivers; got shape {levels.shape}")
        raw = np.asarray(self.level_db)[None, :] - levels
        return raw - scene_offset(raw)

    def window_evidence(self, levels: np.ndarray) -> dict:
        """Evidence of one window from its frames' levels (frames, n_rx), dB.

        Returns {"deficit_db": per-receiver mean deficit, "attenuated_rx": 1-based receivers whose
        mean deficit exceeds the threshold, strongest first}.
        """
        d = self.deficits(levels).mean(axis=0)
        flagged = [int(k) for k in np.argsort(-d) if d[k] > self.threshold_db]
        return {"deficit_db": [float(v) for v in d], "attenuated_rx": [k + 1 for k in flagged]}

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict, where: str = "receiver reference") -> "ReceiverReference":
        try:
            ref = cls(tuple(float(v) for v in d["level_db"]), tuple(float(v) for v in d["spread_db"]),
                      int(d["n_frames"]), float(d["threshold_db"]), int(d["n_bins"]))
        except (KeyError, TypeError, ValueError) as e:
            raise DataError(where, f"expected level_db, spread_db, n_frames, threshold_db, n_bins; {e!r}") from None
        if len(ref.spread_db) != ref.n_rx or not np.isfinite(ref.level_db).all():
            raise DataError(where, "level_db and spread_db must be finite and of equal length")
        return ref


def describe(evidence: dict, geometry: CascadeGeometry = DEFAULT_GEOMETRY) -> str:
    """One sentence for an operator: the attenuated receivers with their device and deficit, or none."""
    rx = evidence["attenuated_rx"]
    if not rx:
        return "Receiver evidence: every receiver reads within the healthy reference."
    d = evidence["deficit_db"]
    parts = [f"RX{k} ({geometry.device_names[(k - 1) // geometry.rx_per_device]}, {d[k - 1]:.0f} dB)" for k in rx]
    return (f"Receiver evidence: {len(rx)} of {len(d)} receivers read below the healthy reference: "
            + ", ".join(parts) + ".")
