"""Fault-present gate on SCORE window embeddings (an extension beyond the paper).

SCORE's directional readout has no Healthy output: its decision assumes a fault is
present. The gate answers that question first, from the same source-fitted geometry.

From the source ten-frame window embeddings z_w (window means of frame embeddings z_f,
as the readout uses) of the healthy class only:

    mu_H    = mean of the n healthy z_w                          (= the readout's mu_0)
    l_i     = || z_i - mu_H^(-i) ||                              leave-one-out distance of healthy window i
    sigma_H = sqrt(mean_i l_i^2)                                 RMS leave-one-out distance
    t(z)    = || z - mu_H || / sigma_H                           the statistic, unitless
    tau     = t_(k), k = min(n, ceil((n + 1) q))                 k-th smallest LOO statistic l_i / sigma_H
    fault present  <=>  t(z) > tau

Why Euclidean: the readout itself measures healthy-relative displacements in the
Euclidean geometry of z_w, and a source fold holds about ten healthy windows (quick:
one 100-frame recording) against a 128-d embedding, so a covariance (Mahalanobis) is
singular; dividing by sigma_H only puts the statistic in units of the healthy spread
so folds can be compared (it cancels in the decision).

Why leave-one-out: the in-sample distance || z_i - mu_H || is shrunk by (n-1)/n, because
z_i pulled mu_H towards itself; the LOO distance of a healthy window is distributed like
the distance of a fresh healthy window from mu_H (slightly conservatively: mu_H^(-i) has
one window fewer), so a threshold on LOO statistics is not fitted in-sample. For the
mean, l_i = n/(n-1) || z_i - mu_H ||, so the LOO threshold is exactly n/(n-1) times the
in-sample one at the same rank.

Why that rank: with n exchangeable calibration statistics, the ceil((n+1)q)-th smallest
bounds a fresh healthy window's exceedance probability by 1 - q (the split-conformal
rank). q = 0.95 is the conventional 5 % per-window false-alarm budget. With fewer than
q / (1 - q) = 19 healthy windows no rank reaches that bound; the largest LOO statistic is
used and the guaranteed rate is 1 / (n + 1) (``nominal_false_alarm``), about 9 % for ten
windows. Windows of one recording are consecutive, not independent, so these rates are
what the exchangeable model gives; the independent-session experiment measures the rest.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...errors import DataError
from ...recordings import Fault

MIN_HEALTHY_WINDOWS = 2   # the fewest that give a leave-one-out distance (the ci campaign has two)


@dataclass(frozen=True)
class GateConfig:
    """How the gate's threshold is chosen."""

    quantile: float = 0.95   # per-window false-alarm budget 1 - q = 5 % on healthy windows (see module docstring)

    def __post_init__(self) -> None:
        if not 0.0 < self.quantile < 1.0:
            raise ValueError(f"GateConfig.quantile must lie in (0, 1); got {self.quantile}")


def conformal_rank(n: int, quantile: float) -> int:
    """k = min(n, ceil((n + 1) q)): the 1-based rank of the threshold among n sorted statistics."""
    # the small tolerance keeps (n + 1) q that is an integer in exact arithmetic from rounding up
    return int(min(n, max(1, math.ceil((n + 1) * quantile - 1e-9))))


def _check_z(window_z, name: str, width: int | None = None) -> np.ndarray:
    z = np.asarray(window_z, np.float64)
    if z.ndim != 2 or z.shape[0] == 0 or (width is not None and z.shape[1] != width):
        want = f"(n, {width})" if width is not None else "(n, d) with n >= 1"
        raise DataError(name, f"window embeddings must have shape {want}; got {z.shape}")
    if not np.all(np.isfinite(z)):
        raise DataError(name, f"window embeddings hold {int((~np.isfinite(z)).sum())} NaN/Inf values; expected finite")
    return z


@dataclass
class HealthyGate:
    """mu (d,) healthy centre; scale sigma_H (embedding units); threshold tau (units of sigma_H);
    loo_statistics (n,) leave-one-out statistics of the source healthy windows (units of sigma_H)."""

    mu: np.ndarray
    scale: float
    threshold: float
    quantile: float
    loo_statistics: np.ndarray

    def __post_init__(self) -> None:
        self.mu = np.asarray(self.mu, np.float64)
        self.loo_statistics = np.asarray(self.loo_statistics, np.float64)
        if self.mu.ndim != 1 or self.loo_statistics.ndim != 1:
            raise ValueError(f"HealthyGate: need mu (d,) and loo_statistics (n,); got {self.mu.shape}, "
                             f"{self.loo_statistics.shape}")
        if not (np.isfinite(self.scale) and self.scale > 0 and np.isfinite(self.threshold)):
            raise ValueError(f"HealthyGate: scale must be positive and threshold finite; got {self.scale}, "
                             f"{self.threshold}")
        GateConfig(self.quantile)

    @classmethod
    def fit(cls, window_z: np.ndarray, window_labels: np.ndarray, config: GateConfig | None = None,
            healthy: int = int(Fault.HEALTHY)) -> "HealthyGate":
        """window_z (n, d) source window means z_w, window_labels (n,) class ids; only healthy rows are used."""
        config = config or GateConfig()
        z = _check_z(window_z, "window_z")
        labels = np.asarray(window_labels)
        if labels.shape != (z.shape[0],):
            raise DataError("window_labels", f"need one label per window, shape ({z.shape[0]},); got {labels.shape}")
        h = z[labels == healthy]
        n = h.shape[0]
        if n < MIN_HEALTHY_WINDOWS:
            raise DataError("window_labels", f"the gate needs at least {MIN_HEALTHY_WINDOWS} healthy source windows; "
                                             f"got {n}")
        mu = h.mean(axis=0)
        loo_centres = (n * mu - h) / (n - 1)                       # mean of the other n - 1 windows, per row
        loo = np.linalg.norm(h - loo_centres, axis=1)
        scale = float(np.sqrt(np.mean(loo ** 2)))
        if not scale > 0:
            raise DataError("window_z", "the healthy source windows are all identical; the gate needs their spread")
        stats = loo / scale
        k = conformal_rank(n, config.quantile)
        return cls(mu, scale, float(np.sort(stats)[k - 1]), config.quantile, stats)

    # --- inference ---------------------------------------------------------------------
    @property
    def n_healthy(self) -> int:
        return int(self.loo_statistics.size)

    @property
    def rank(self) -> int:
        """1-based rank of the threshold among the sorted LOO statistics."""
        return conformal_rank(self.n_healthy, self.quantile)

    @property
    def nominal_false_alarm(self) -> float:
        """(n + 1 - k) / (n + 1): exceedance probability of a fresh exchangeable healthy window."""
        n = self.n_healthy
        return (n + 1 - self.rank) / (n + 1)

    def statistic(self, window_z: np.ndarray) -> np.ndarray:
        """t(z_w): window means (n, d) -> (n,) distance from mu_H in units of sigma_H."""
        z = _check_z(np.atleast_2d(np.asarray(window_z, np.float64)), "window_z", self.mu.shape[0])
        return np.linalg.norm(z - self.mu, axis=1) / self.scale

    def fault_present(self, window_z: np.ndarray) -> np.ndarray:
        """(n,) bool: True where the window lies beyond the healthy threshold."""
        return self.statistic(window_z) > self.threshold

    def recentred(self, reference_z: np.ndarray) -> "HealthyGate":
        """The gate moved to a new session's healthy centre: the mean of K commissioning windows (K, d).

        The spread sigma_H and the source calibration are kept (the session is assumed to move the
        healthy centre, not its spread). The centre is now a K-window mean, not the (n-1)-window
        leave-one-out mean the threshold was calibrated with; for windows with covariance S a fresh
        window's expected squared distance to an m-window mean is tr(S) (1 + 1/m), so the threshold
        is scaled by sqrt((1 + 1/K) / (1 + 1/(n - 1))).
        """
        ref = _check_z(reference_z, "reference_z", self.mu.shape[0])
        k, n = ref.shape[0], self.n_healthy
        factor = math.sqrt((1.0 + 1.0 / k) / (1.0 + 1.0 / (n - 1)))
        return HealthyGate(ref.mean(axis=0), self.scale, self.threshold * factor, self.quantile,
                           self.loo_statistics * factor)

    # --- persistence -------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {"mu": self.mu.tolist(), "scale": float(self.scale), "threshold": float(self.threshold),
                "quantile": float(self.quantile), "loo_statistics": self.loo_statistics.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "HealthyGate":
        try:
            return cls(np.asarray(d["mu"]), float(d["scale"]), float(d["threshold"]), float(d["quantile"]),
                       np.asarray(d["loo_statistics"]))
        except KeyError as exc:
            raise DataError("gate", f"a gate record needs mu, scale, threshold, quantile and loo_statistics; "
                                    f"missing {exc}") from None
