"""Per-antenna evidence: which receivers and transmitters read below a healthy reference, and by how much.

SCORE's language interface sees four fault scores, so an answer cannot say *which* receiver
is at fault (paper, "What the language results support"). This module is the separate,
deterministic evidence channel for such statements, computed from raw IQ only.

Per frame (complex64 (L, S, C), C = n_tx x n_rx virtual channels, channel = slot x n_rx + rx):

1. range FFT of every chirp, ADC mean removed and a periodic (DFT-even) Hann window
   w[n] = 0.5 - 0.5 cos(2 pi n / S) over the S samples, over the front end's kept bins
   ``lo..hi-1``: X[l, r, c]. The window is applied in the frequency domain, where it is exact:
   with F the unwindowed range FFT and F[0] := 0 (the mean removal),
   X[r] = 0.5 F[r] - 0.25 (F[r - 1] + F[r + 1])  (bins modulo S),
   so the front end's own range FFT serves (:func:`levels_from_spectrum`), and
   :func:`antenna_levels_ref` is the time-domain twin. The window is there for the radome: a
   blockage layer reflects at a few cm (range bin 0-1) at about -22 dB of the transmit power
   on a covered pair, some 20-40 dB above the scene's returns in the kept bins. Without a
   window its sidelobes (-13 dB, falling as 1/k) leak into every kept bin and fill in the very
   loss the layer causes on the antennas it covers: measured on a session whose layer covers 7
   TX and 8 RX, the covered receivers read 1 dB below healthy instead of their 6-9 dB one-way
   loss. Hann sidelobes fall as 1/k^3 (below -100 dB eight bins away), which keeps the
   reflection out;
2. power per (range bin, TX slot, physical RX), averaged over loops:
   P[r, s, k] = mean_l |X[l, r, s x n_rx + k]|^2   (ADC counts^2);
3. the ``n_bins`` strongest range bins of sum_{s,k} P (the scatterer returns, so levels are
   signal-dominated rather than thermal noise), and over them
   rx[k] = 10 log10(mean_{r, s} P[r, s, k] + floor),  tx[t] = 10 log10(mean_{r, k} P[r, s(t), k] + floor)
   (dB re 1 count^2; s(t) is the slot that fires physical TX t, ``CascadeGeometry.tx_order``).
   A channel's gain is the product of its TX and RX gains, so a TX-side loss is common to
   every receiver and cancels in the RX scene offset below, and an RX-side loss cancels in
   the TX one;
4. deficit against a healthy reference ``ref`` (each antenna's mean healthy level):
   raw = ref - level; the scene's common power change (a nearer or stronger scatterer raises
   every antenna alike) is removed per frame as the median raw deficit of that side's clear
   antennas, deficit = raw - median{raw[k] : raw[k] <= min(raw) + threshold}. The clear
   antennas are those that the flagging criterion below cannot call attenuated relative to the
   least attenuated one. This assumes only that one antenna of each side is clear. A blockage
   may cover most of the aperture: on the simultaneous-fault session a layer covers 13 of 16
   receivers, and a lower-quartile offset (which assumed a quarter of each side clear) landed
   on covered receivers and missed 7 of the 13. The minimum alone would need one clear antenna
   too, but it is biased by the healthy scatter (the expected minimum of 16 values scattered by
   sigma is about -1.8 sigma): measured on the simulated campaign, the largest clear-antenna
   window deficit is 2.5 dB with the minimum, 1.8 dB with the quartile and 1.5 dB with the
   clear-set median, against the 3 dB threshold. Two limits remain. Covered antennas whose loss
   is below the threshold join the clear set and, if they are most of it, raise the offset by
   up to their loss. An antenna that reads louder than its healthy reference by more than the
   threshold becomes the reference point and raises every other deficit; nothing in the fault
   model makes an antenna louder by more than its drift (0.2-0.3 dB). A loss common to a whole
   side is indistinguishable from a weaker scene and is left to the fault scores.

A window's evidence is the mean deficit over its frames; an antenna is reported as attenuated
when that mean exceeds ``threshold_db``. The default 3 dB is the half-power criterion. It
sits far above the healthy scatter of an antenna's level between recordings (gain drift
0.2-0.3 dB, noise figure 0.3 dB in the simulator's calibration model) and below the losses
the channel exists to see: conductive foil over a receiver costs 20-30 dB, a radome layer
6-10 dB one way.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..errors import DataError
from ..radar import DEFAULT_GEOMETRY, CascadeGeometry
from .frontend import FrontEndConfig
from .spectra import range_fft

try:
    import numba as _nb
except ImportError:  # pragma: no cover - numba is a dependency; the twin keeps the module usable without it
    _nb = None

#: Half-power criterion, dB (see the module docstring for the physical scale on both sides).
DEFAULT_THRESHOLD_DB = 3.0
#: Strongest range bins per frame that set an antenna's level.
DEFAULT_BINS = 16
#: Power floor before the logarithm, counts^2: keeps a dead antenna at a finite (very low) level.
POWER_FLOOR = 1e-12
#: Range window of the levels (see step 1 of the module docstring); references record it.
RANGE_WINDOW = "hann-periodic"
#: Version of the level definition (steps 1-3): 2 = symmetric Hann window, 3 = periodic Hann. Level caches and
#: token stores record it, so levels of another definition are never compared with these.
LEVELS_VERSION = 3
SIDES = ("rx", "tx")


def levels_definition(n_bins: int = DEFAULT_BINS, n_rx: int = DEFAULT_GEOMETRY.n_rx) -> dict:
    """What a stored (frames, n_rx + n_tx) level array means: {"n_bins", "n_rx", "range_window",
    "levels_version"}; readers compare the last two with this module's."""
    return {"n_bins": int(n_bins), "n_rx": int(n_rx), "range_window": RANGE_WINDOW, "levels_version": LEVELS_VERSION}


def antenna_levels(frame: np.ndarray, n_bins: int = DEFAULT_BINS, geometry: CascadeGeometry = DEFAULT_GEOMETRY,
                   config: FrontEndConfig | None = None, where: str = "") -> np.ndarray:
    """Levels of one frame, dB re 1 ADC count^2: (n_rx + n_tx,) float64, the physical receivers
    1..n_rx first, then the physical transmitters 1..n_tx.

    frame: complex (L, S, C) with C = geometry.n_channels; the kept range bins are the front
    end's (``FrontEndConfig.range_bin_lo/hi``). Raises DataError (naming ``where``) for a wrong
    shape or non-finite samples.
    """
    cfg = config or FrontEndConfig()
    hi = cfg.range_bin_hi
    frame = np.asarray(frame)
    if frame.ndim != 3 or frame.shape[2] != geometry.n_channels or frame.shape[1] < hi:
        raise DataError(where or "frame", f"expected a complex (loops, samples >= {hi}, {geometry.n_channels}) "
                                          f"frame; got shape {frame.shape}")
    x = frame.astype(np.complex64, copy=False)
    return levels_from_spectrum(range_fft(x), n_bins, geometry, cfg, where, frame=x)


def levels_from_spectrum(range_full: np.ndarray, n_bins: int = DEFAULT_BINS, geometry: CascadeGeometry = DEFAULT_GEOMETRY,
                         config: FrontEndConfig | None = None, where: str = "", frame: np.ndarray | None = None) -> np.ndarray:
    """:func:`antenna_levels` from a frame's unwindowed range FFT (L, S, C) complex64 (``spectra.range_fft``;
    the front end's ``Spectra.range_full``), the window applied as its three-bin frequency-domain form.

    ``frame`` (optional) is only read to name the problem when the levels are not finite.
    """
    cfg = config or FrontEndConfig()
    power = hann_power(range_full, cfg.range_bin_lo, cfg.range_bin_hi)                 # (R, C)
    levels = _levels_of_power(power, n_bins, geometry)
    if not np.isfinite(levels).all():     # a NaN or infinite sample reaches every level of its chirp's channel
        bad = frame is None or not np.isfinite(frame).all()
        raise DataError(where or "frame", "frame holds NaN or infinite samples" if bad
                        else "frame overflows float32 in its range spectrum; expected ADC-scale samples")
    return levels


def _levels_of_power(power: np.ndarray, n_bins: int, geometry: CascadeGeometry) -> np.ndarray:
    """Steps 2-3: (R, C) loop-mean power -> (n_rx + n_tx,) levels, dB."""
    power = power.reshape(power.shape[0], geometry.n_tx, geometry.n_rx)            # (R, slot, rx)
    k = min(int(n_bins), power.shape[0])
    top = power[np.argsort(power.sum(axis=(1, 2)))[-k:]].mean(axis=0).astype(np.float64)   # (slot, rx)
    tx = np.empty(geometry.n_tx)
    tx[np.asarray(geometry.tx_order) - 1] = top.mean(axis=1)                       # slot -> physical TX
    return 10.0 * np.log10(np.concatenate([top.mean(axis=0), tx]) + POWER_FLOOR)


def antenna_levels_ref(frame: np.ndarray, n_bins: int = DEFAULT_BINS, geometry: CascadeGeometry = DEFAULT_GEOMETRY,
                       config: FrontEndConfig | None = None) -> np.ndarray:
    """Plain twin of :func:`antenna_levels` by the definition: ADC mean removed and the periodic Hann
    window applied in time, range FFT, kept bins, loop-mean power, then steps 2-3."""
    cfg = config or FrontEndConfig()
    x = np.asarray(frame).astype(np.complex64)
    x = ((x - x.mean(axis=1, keepdims=True)) * _hann(x.shape[1])[None, :, None]).astype(np.complex64)
    spec = range_fft(x)[:, cfg.range_bin_lo:cfg.range_bin_hi, :]
    return _levels_of_power((np.abs(spec) ** 2).mean(axis=0), n_bins, geometry)


def hann_power_ref(range_full: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """NumPy twin of :func:`hann_power`: (L, S, C) unwindowed range FFT -> (hi - lo, C) float32 loop-mean
    power of the mean-removed, Hann-windowed spectrum at bins lo..hi-1."""
    n_s = range_full.shape[1]
    f = range_full.copy()
    f[:, 0, :] = 0
    k = np.arange(lo, hi)
    x = 0.5 * f[:, k, :] - 0.25 * (f[:, (k - 1) % n_s, :] + f[:, (k + 1) % n_s, :])
    return (x.real ** 2 + x.imag ** 2).mean(axis=0).astype(np.float32)


if _nb is not None:
    @_nb.njit(cache=True, fastmath={"nsz", "arcp", "contract", "afn", "reassoc"}, nogil=True)
    def _hann_power_kernel(f, lo, hi, out):  # pragma: no cover - compiled
        n_l, n_s, n_c = f.shape
        out[:, :] = 0
        for l in range(n_l):
            for r in range(lo, hi):
                rm, rp = (r - 1) % n_s, (r + 1) % n_s
                gm = np.float32(0.0) if rm == 0 else np.float32(0.25)       # F[0] := 0, the mean removal
                gp = np.float32(0.0) if rp == 0 else np.float32(0.25)
                g0 = np.float32(0.0) if r == 0 else np.float32(0.5)
                o = out[r - lo]
                for c in range(n_c):                  # channels contiguous: vectorised
                    x = g0 * f[l, r, c] - gm * f[l, rm, c] - gp * f[l, rp, c]
                    o[c] += x.real * x.real + x.imag * x.imag
        inv = np.float32(1.0 / n_l)
        for r in range(hi - lo):
            for c in range(n_c):
                out[r, c] *= inv
        return out


def hann_power(range_full: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Loop-mean power (hi - lo, C) float32, counts^2, of the ADC-mean-removed, periodic-Hann-windowed
    range spectrum at bins lo..hi-1, from the unwindowed range FFT (L, S, C) complex64 (step 1-2 of the
    module docstring). One fused numba pass; the NumPy twin is :func:`hann_power_ref`."""
    if _nb is None or range_full.dtype != np.complex64:
        return hann_power_ref(range_full, lo, hi)
    return _hann_power_kernel(range_full, int(lo), int(hi), np.empty((hi - lo, range_full.shape[2]), np.float32))


@lru_cache(maxsize=8)
def _hann(n_samples: int) -> np.ndarray:
    """(n_samples,) float32 periodic Hann window, 0.5 - 0.5 cos(2 pi n / n_samples) (read-only)."""
    w = (0.5 - 0.5 * np.cos(2 * np.pi * np.arange(n_samples) / n_samples)).astype(np.float32)
    w.flags.writeable = False
    return w


def scene_offset(raw: np.ndarray, width_db: float = DEFAULT_THRESHOLD_DB) -> np.ndarray:
    """The common (scene) part of raw deficits (..., n) dB -> (..., 1) dB: the median over the clear
    antennas, those within ``width_db`` of the least attenuated one (module docstring, step 4)."""
    clear = np.where(raw <= raw.min(axis=-1, keepdims=True) + width_db, raw, np.nan)
    return np.nanmedian(clear, axis=-1, keepdims=True)


@dataclass(frozen=True)
class AntennaReference:
    """Healthy per-antenna levels, fitted on healthy frames only.

    level_db     (n_rx + n_tx,) each antenna's mean healthy level relative to its side's scene offset, dB
    spread_db    (n_rx + n_tx,) standard deviation of the healthy frames' deficits, dB
    n_rx         receivers (the first n_rx entries; the rest are transmitters)
    n_frames     healthy frames behind the fit
    threshold_db deficit above which a window reports an antenna as attenuated, dB
    n_bins       strongest range bins per frame (as in :func:`antenna_levels`)
    range_window the range window its levels were measured with (:data:`RANGE_WINDOW`)
    """

    level_db: tuple[float, ...]
    spread_db: tuple[float, ...]
    n_rx: int
    n_frames: int
    threshold_db: float = DEFAULT_THRESHOLD_DB
    n_bins: int = DEFAULT_BINS
    range_window: str = RANGE_WINDOW

    @property
    def n_tx(self) -> int:
        return len(self.level_db) - self.n_rx

    def _sides(self, a: np.ndarray) -> dict[str, np.ndarray]:
        return {"rx": a[..., :self.n_rx], "tx": a[..., self.n_rx:]}

    @classmethod
    def fit(cls, levels: np.ndarray, n_rx: int = DEFAULT_GEOMETRY.n_rx, threshold_db: float = DEFAULT_THRESHOLD_DB,
            n_bins: int = DEFAULT_BINS, where: str = "healthy frames") -> "AntennaReference":
        """Fit on healthy-frame levels (n_frames, n_rx + n_tx), dB. Needs at least two frames."""
        levels = np.asarray(levels, np.float64)
        if levels.ndim != 2 or levels.shape[0] < 2 or min(n_rx, levels.shape[1] - n_rx) < 2:
            raise DataError(where, f"expected (frames >= 2, {n_rx} >= 2 receivers + >= 2 transmitters) levels; "
                                   f"got shape {levels.shape}")
        if not np.isfinite(levels).all():
            raise DataError(where, "antenna levels hold NaN or infinite values")
        if not threshold_db > 0:
            raise ValueError(f"threshold_db must be positive; got {threshold_db}")
        ref, spread = [], []
        for side in (levels[:, :n_rx], levels[:, n_rx:]):
            rel = side - scene_offset(side, threshold_db)    # a louder or quieter healthy frame does not move it
            ref.append(rel.mean(axis=0))
            dev = ref[-1] - rel
            spread.append((dev - scene_offset(dev, threshold_db)).std(axis=0))
        return cls(tuple(map(float, np.concatenate(ref))), tuple(map(float, np.concatenate(spread))), int(n_rx),
                   int(levels.shape[0]), float(threshold_db), int(n_bins))

    def deficits(self, levels: np.ndarray) -> np.ndarray:
        """Scene-corrected deficits (frames, n_rx + n_tx) dB of levels (frames, n_rx + n_tx) dB; positive = below healthy."""
        levels = np.atleast_2d(np.asarray(levels, np.float64))
        if levels.shape[-1] != len(self.level_db):
            raise DataError("antenna levels", f"expected {self.n_rx} receivers + {self.n_tx} transmitters; "
                                              f"got shape {levels.shape}")
        raw = np.asarray(self.level_db)[None, :] - levels
        return np.concatenate([s - scene_offset(s, self.threshold_db) for s in self._sides(raw).values()], axis=-1)

    def window_evidence(self, levels: np.ndarray) -> dict:
        """Evidence of one window from its frames' levels (frames, n_rx + n_tx), dB.

        Returns, per side ("rx", "tx"): ``deficit_<side>_db`` the per-antenna mean deficit (antenna
        k at index k - 1) and ``attenuated_<side>`` the 1-based antennas whose mean deficit exceeds
        the threshold, strongest first.
        """
        out = {}
        for side, d in self._sides(self.deficits(levels).mean(axis=0)).items():
            out[f"attenuated_{side}"] = [int(k) + 1 for k in np.argsort(-d, kind="stable") if d[k] > self.threshold_db]
            out[f"deficit_{side}_db"] = [float(v) for v in d]
        return out

    def to_dict(self) -> dict:
        return {"level_db": list(self.level_db), "spread_db": list(self.spread_db), "n_rx": self.n_rx,
                "n_frames": self.n_frames, "threshold_db": self.threshold_db, "n_bins": self.n_bins,
                "range_window": self.range_window}

    @classmethod
    def from_dict(cls, d: dict, where: str = "antenna reference") -> "AntennaReference":
        try:
            ref = cls(tuple(float(v) for v in d["level_db"]), tuple(float(v) for v in d["spread_db"]), int(d["n_rx"]),
                      int(d["n_frames"]), float(d["threshold_db"]), int(d["n_bins"]))
        except (KeyError, TypeError, ValueError) as e:
            raise DataError(where, f"expected level_db, spread_db, n_rx, n_frames, threshold_db, n_bins; {e!r}") from None
        window = d.get("range_window", "rectangular")      # references written before the window have none
        if window != RANGE_WINDOW:
            raise DataError(where, f"a reference measured with a {window} range window; this evidence channel "
                                   f"measures with a {RANGE_WINDOW} window: fit the reference again "
                                   "(`scorelm train` on the healthy recording)")
        if len(ref.spread_db) != len(ref.level_db) or not 0 < ref.n_rx < len(ref.level_db) \
                or not np.isfinite(ref.level_db).all():
            raise DataError(where, "level_db and spread_db must be finite, of equal length, with 0 < n_rx < length")
        return ref


def _runs(ids: list[int], prefix: str) -> str:
    """'RX2-RX4, RX7' for sorted 1-based ids."""
    out, start = [], None
    for i, k in enumerate(ids):
        if start is None:
            start = k
        if i + 1 == len(ids) or ids[i + 1] != k + 1:
            out.append(f"{prefix}{start}" if start == k else f"{prefix}{start}-{prefix}{k}")
            start = None
    return ", ".join(out)


def _span(values: list[float]) -> str:
    lo, hi = min(values), max(values)
    return f"{lo:.0f} dB" if round(lo) == round(hi) else f"{lo:.0f}-{hi:.0f} dB"


def describe(evidence: dict, geometry: CascadeGeometry = DEFAULT_GEOMETRY) -> str:
    """One sentence for an operator: the attenuated receivers grouped by device and the attenuated
    transmitters, in antenna order with their deficit range, or that none is attenuated."""
    rx, tx = sorted(evidence["attenuated_rx"]), sorted(evidence["attenuated_tx"])
    if not rx and not tx:
        return "Antenna evidence: every receiver and transmitter reads within the healthy reference."
    parts = []
    if rx:
        d = evidence["deficit_rx_db"]
        groups = []
        for dev, name in enumerate(geometry.device_names):
            ids = [k for k in rx if (k - 1) // geometry.rx_per_device == dev]
            if ids:
                groups.append(f"{name} {_runs(ids, 'RX')} ({_span([d[k - 1] for k in ids])})")
        parts.append(f"{len(rx)} of {len(d)} receivers ({'; '.join(groups)})")
    if tx:
        d = evidence["deficit_tx_db"]
        parts.append(f"{len(tx)} of {len(d)} transmitters ({_runs(tx, 'TX')}, {_span([d[k - 1] for k in tx])})")
    return "Antenna evidence: " + " and ".join(parts) + " read below the healthy reference."
