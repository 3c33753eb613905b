"""Shared small radars and FFT helpers for the simulator tests."""
import numpy as np

from scorelm.radar import ChirpProfile

# 64 samples keep the range axis short; 64 loops keep the full Doppler resolution (34.6 ms frame with 12 TX).
SMALL_PROFILE = ChirpProfile(n_samples=64, n_loops=64)
TINY_PROFILE = ChirpProfile(n_samples=64, n_loops=16)


def rd_map(frame, range_bins=slice(None)):
    """Complex range-Doppler cube (L, R, C): ADC mean removed, range FFT over samples, Doppler FFT over loops (shifted)."""
    f = frame - frame.mean(axis=1, keepdims=True)
    r = np.fft.fft(f, axis=1)[:, range_bins]
    return np.fft.fftshift(np.fft.fft(r, axis=0), axes=0)
