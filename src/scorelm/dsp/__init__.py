"""SCORE's fixed signal front end (paper, "Scatterer-conditioned tokens").

One canonical frame ``(L loops, S samples, C channels)`` complex64 plus the frame's ego
speed becomes up to P peak tokens ``x_k = [vec(Q_k) ; p_k]``:

- :mod:`.spectra`  range FFT (bins 8..127), Doppler FFT, detection map and device RD maps
- :mod:`.detect`   3x3 local maxima > 12 dB over the map's 5th percentile, at most 16
- :mod:`.tokens`   self-referenced device trajectories Q (eq. (1)) and the 54 descriptors p
- :mod:`.quality`  all-zero receiving device flag; non-finite input is a DataError
- :mod:`.frontend` ``FrontEndConfig``, ``FrontEnd.process`` (the fast, single-thread path)
- :mod:`.reference` the plain NumPy twin that the tests compare against
"""
from .detect import Detection, local_maxima, select_peaks
from .frontend import FRONTEND_VERSION, BatchTokens, FrameTokens, FrontEnd, FrontEndConfig
from .quality import frame_quality_ok, zero_devices
from .reference import reference_process
from .spectra import Spectra, compute_spectra, signed_doppler, unshifted_index

__all__ = [
    "BatchTokens", "Detection", "FRONTEND_VERSION", "FrameTokens", "FrontEnd", "FrontEndConfig", "Spectra",
    "compute_spectra", "frame_quality_ok", "local_maxima", "reference_process", "select_peaks",
    "signed_doppler", "unshifted_index", "zero_devices",
]
