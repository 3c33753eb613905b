"""scorelm: radar hardware-fault diagnosis (SCORE) with a local language-model interface (SCORE-LM).

Glossary of axes and symbols (code name -> paper):

- ``loop`` (L = 64): slow-time index t of a frame; one loop fires every TX slot once.
- ``sample`` (S = 256): fast-time ADC sample within a chirp.
- ``channel`` (C = 192): virtual channel, ``tx_slot * n_rx + rx``; rx runs device by device.
- ``device`` (D = 4): receiving AWR1243 device d; owns 48 virtual channels.
- ``peak`` (P = 16): detected scatterer k of a frame; ``mask`` is m_{f,k}.
- ``token``: x_{f,k} = [vec(Q_{f,k}); p_{f,k}], 512 + 54 = 566 coordinates;
  ``Q`` (64 x 8) is the self-referenced device trajectory q_{k,t,d} (eq. 1), ``p`` the 54 descriptors.
- ``z_f`` (128): frame embedding, masked mean of fused peak embeddings e_{f,k};
  ``z_w``: window mean of z_f over a window w of 1/10/50/100 frames.
- ``mu_c``, ``d_c``: source centre of class c and healthy-relative unit direction;
  ``r_{w,c}``: cosine score of window w for fault c (eq. 5); ``r_w`` (4,) feeds the language projector.
- ``window``: non-overlapping run of consecutive valid frames of one recording.

All radar constants come from :mod:`scorelm.radar`.
"""
import os as _os

# numba's OpenMP threading layer and torch's OpenMP runtime slow each other's small kernels down by
# orders of magnitude when both run in one process; numba's own work-queue layer avoids the clash.
_os.environ.setdefault("NUMBA_THREADING_LAYER", "workqueue")

__version__ = "0.1.0"
