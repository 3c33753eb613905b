"""Frame quality: the paper's capture exclusion and input sanity.

* **All-zero receiving device** (paper, "Cache and capture exclusions": frames "with an
  all-zero receiving device are excluded from evaluation"): a frame is of bad quality
  when, for some receiving device, every sample of its ``channels_per_device`` virtual
  channels is exactly 0. Such frames still get tokens; the flag lets the protocol drop them.
* **Non-finite samples** (NaN/Inf) are not a quality state but broken input: the front
  end raises :class:`scorelm.errors.DataError`.

The fast front end screens both conditions on its spectra (an all-zero device has an
exactly zero RD map; a non-finite sample makes its chirp's spectrum non-finite) and
confirms on the raw frame only when the screen fires, so the decision equals the
plain definitions below.
"""
from __future__ import annotations

import numpy as np

from ..errors import DataError, check_finite
from ..radar import CascadeGeometry


def zero_devices(frame: np.ndarray, geometry: CascadeGeometry) -> np.ndarray:
    """(D,) bool: receiving devices whose every sample is exactly 0. frame: (L, S, C) complex."""
    return np.array([not np.any(frame[:, :, geometry.device_channels(d)]) for d in range(geometry.n_devices)])


def frame_quality_ok(frame: np.ndarray, geometry: CascadeGeometry) -> bool:
    """False when any receiving device of ``frame`` (L, S, C) is all zero."""
    return not bool(zero_devices(frame, geometry).any())


def screened_quality_ok(frame: np.ndarray, geometry: CascadeGeometry, device_mag: np.ndarray) -> bool:
    """Same decision as :func:`frame_quality_ok`, screened by the devices' RD maps.

    device_mag: (D, L, R) non-negative per-device magnitudes of ``frame``. A raw all-zero
    device has an all-zero map, so a device with any non-zero map value cannot be all zero;
    only devices whose map is all zero are checked on the raw samples.
    """
    suspects = np.flatnonzero(device_mag.reshape(device_mag.shape[0], -1).max(axis=1) == 0)
    for d in suspects:
        if not np.any(frame[:, :, geometry.device_channels(int(d))]):
            return False
    return True


def require_finite(frame: np.ndarray, name: str = "frame", where: str = "") -> None:
    """Raise DataError (naming ``name``/``where``) if ``frame`` holds NaN or Inf."""
    try:
        check_finite(frame, name, where)
    except DataError as err:
        raise DataError(err.where, err.problem + "; the front end needs finite ADC samples") from None
