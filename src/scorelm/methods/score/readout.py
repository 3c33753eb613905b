"""Directional diagnostic readout (paper "Directional diagnostic readout", eq. 6-7).

From source ten-frame window embeddings z_w (window means of frame embeddings z_f):

    mu_c = mean of z_w over source windows of class c            (c = 0 healthy, 1..4 faults)
    d_c  = (mu_c - mu_0) / (||mu_c - mu_0|| + eps)                 eps = 1e-9
    v_w  = (z_w - mu_0) / (||z_w - mu_0|| + eps)
    r_wc = d_c . v_w                                               (four cosines, no Healthy output)

The decision is argmax_c r_wc at every window length. The readout's fitted coefficients
are mu_0 (128) and the four unit directions d_c (4 x 128): 5 x 128 = 640, the paper's
"640 center/direction coefficients".

Certification: with fixed d_c (||d_c|| <= 1) and ||v' - v|| <= delta, Cauchy-Schwarz gives
|d_c . (v' - v)| <= delta for every c, so a top-two margin above 2 delta keeps the argmax;
:func:`certified_radius` returns margin / 2.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import DataError
from ...recordings import Fault

FAULT_CLASSES: tuple[int, ...] = tuple(int(f) for f in Fault if f != Fault.HEALTHY)   # (1, 2, 3, 4)
EPS = 1e-9   # the paper's numerical epsilon


def window_means(z: np.ndarray, windows: list[np.ndarray]) -> np.ndarray:
    """z_w: frame embeddings z (F, d) and windows (list of int position arrays) -> (n_windows, d)."""
    out = np.empty((len(windows), z.shape[1]), np.float64)
    for j, w in enumerate(windows):
        w = np.asarray(w, np.int64)
        if w.size == 0:
            raise DataError(f"windows[{j}]", "a window needs at least one frame; got an empty window")
        out[j] = z[w].mean(axis=0)
    return out


@dataclass
class DirectionalReadout:
    """mu0 (d,) healthy centre; directions (4, d) unit healthy-relative fault directions."""

    mu0: np.ndarray
    directions: np.ndarray
    classes: tuple[int, ...] = FAULT_CLASSES

    def __post_init__(self) -> None:
        self.mu0 = np.asarray(self.mu0, np.float64)
        self.directions = np.asarray(self.directions, np.float64)
        if self.mu0.ndim != 1 or self.directions.shape != (len(self.classes), self.mu0.shape[0]):
            raise ValueError(f"DirectionalReadout: need mu0 (d,) and directions ({len(self.classes)}, d); "
                             f"got {self.mu0.shape} and {self.directions.shape}")

    @classmethod
    def fit(cls, window_z: np.ndarray, window_labels: np.ndarray,
            classes: tuple[int, ...] = FAULT_CLASSES, healthy: int = int(Fault.HEALTHY)) -> "DirectionalReadout":
        """window_z (n_windows, d) source window means, window_labels (n_windows,) class ids."""
        window_z = np.asarray(window_z, np.float64)
        labels = np.asarray(window_labels)
        if window_z.ndim != 2 or labels.shape != (window_z.shape[0],):
            raise DataError("window_labels", f"need window_z (n, d) and labels (n,); got {window_z.shape}, {labels.shape}")
        missing = [c for c in (healthy, *classes) if not np.any(labels == c)]
        if missing:
            raise DataError("window_labels", f"every class needs at least one source window; none for classes {missing}")
        mu0 = window_z[labels == healthy].mean(axis=0)
        dirs = np.stack([window_z[labels == c].mean(axis=0) - mu0 for c in classes])   # displacements averaged first
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True) + EPS
        return cls(mu0, dirs, tuple(classes))

    def recentred(self, mu0: np.ndarray) -> "DirectionalReadout":
        """The same fault directions measured from another healthy centre mu0 (d,), e.g. a new session's."""
        return DirectionalReadout(np.asarray(mu0, np.float64).copy(), self.directions.copy(), self.classes)

    @property
    def n_coefficients(self) -> int:
        """mu0 plus the four directions: 5 x 128 = 640 at the paper's width."""
        return int(self.mu0.size + self.directions.size)

    def query_directions(self, window_z: np.ndarray) -> np.ndarray:
        """v_w: (n, d) unit healthy-relative query vectors."""
        v = np.asarray(window_z, np.float64) - self.mu0
        return v / (np.linalg.norm(v, axis=1, keepdims=True) + EPS)

    def scores(self, window_z: np.ndarray) -> np.ndarray:
        """r_{w,c}: window means (n, d) -> (n, 4) cosine similarities in ``classes`` order."""
        window_z = np.atleast_2d(window_z)
        if window_z.shape[1] != self.mu0.shape[0]:
            raise DataError("window_z", f"need width {self.mu0.shape[0]}; got {window_z.shape[1]}")
        return self.query_directions(window_z) @ self.directions.T

    def predict(self, window_z: np.ndarray) -> np.ndarray:
        """(n,) Fault ids of the most similar direction."""
        return np.asarray(self.classes)[np.argmax(self.scores(window_z), axis=1)]


def margins(scores: np.ndarray) -> np.ndarray:
    """Top-two score margin per row: (n, c) -> (n,)."""
    s = np.sort(np.asarray(scores), axis=1)
    return s[:, -1] - s[:, -2]


def certified_radius(scores: np.ndarray) -> np.ndarray:
    """Largest query perturbation ||v' - v|| that cannot change the decision: margin / 2."""
    return 0.5 * margins(scores)
