"""Point-scatterer frames with analytic ground truth, built from the radar constants.

A scatterer is an exact complex exponential in fast time (its range bin), slow time
(its signed Doppler bin, in cycles per frame) and across the virtual array (its
azimuth), so with integer bins it lands on a single range-Doppler cell of the
window-free spectra.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import numpy as np
import pytest

from scorelm.dsp import FrontEnd, FrontEndConfig
from scorelm.radar import CascadeGeometry, ChirpProfile


@dataclass(frozen=True)
class Scatterer:
    range_bin: float          # full range-FFT bin, 0..n_samples-1
    doppler_bin: float = 0.0  # signed Doppler bin, cycles per frame
    amplitude: float = 1.0    # ADC units
    sin_az: float = 0.0       # sine of azimuth; array phase pi * sin_az per half-wavelength
    phase: float = 0.0        # rad


def make_frame(profile: ChirpProfile, geometry: CascadeGeometry, scatterers: Sequence[Scatterer],
               noise_std: float = 0.0, seed: int = 0,
               phase_mod: Optional[Callable[[np.ndarray], np.ndarray]] = None) -> np.ndarray:
    """(L, S, C) complex64 frame. phase_mod(loops) -> (L,) extra phase in rad applied to every scatterer."""
    n_l, n_s, n_c = geometry.frame_shape(profile)
    loops = np.arange(n_l)[:, None, None]
    samples = np.arange(n_s)[None, :, None]
    az = geometry.virtual_positions[:, 0][None, None, :]
    extra = np.zeros(n_l) if phase_mod is None else np.asarray(phase_mod(np.arange(n_l)), float)
    frame = np.zeros((n_l, n_s, n_c), np.complex128)
    for sc in scatterers:
        ph = (2 * np.pi * (sc.range_bin * samples / n_s + sc.doppler_bin * loops / n_l)
              + np.pi * az * sc.sin_az + sc.phase + extra[:, None, None])
        frame += sc.amplitude * np.exp(1j * ph)
    if noise_std > 0:
        rng = np.random.default_rng(seed)
        frame += noise_std / np.sqrt(2) * (rng.standard_normal(frame.shape) + 1j * rng.standard_normal(frame.shape))
    return frame.astype(np.complex64)


@pytest.fixture(scope="session")
def small_profile() -> ChirpProfile:
    """16 loops, 64 samples: kept range bins 2..31 under FrontEndConfig.for_radar."""
    return ChirpProfile(n_samples=64, n_loops=16)


@pytest.fixture(scope="session")
def mmwcas() -> CascadeGeometry:
    return CascadeGeometry.mmwcas()


@pytest.fixture(scope="session")
def small_frontend(small_profile, mmwcas) -> FrontEnd:
    return FrontEnd(small_profile, mmwcas, FrontEndConfig.for_radar(small_profile))
