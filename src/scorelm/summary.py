"""Per-recording summaries of token stores: a table of signature statistics and RD-map figures."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .atomic import atomic_path
from .frameset import FrameSet


def recording_summary(frames: FrameSet) -> list[dict]:
    """One row per recording.

    Columns: frames; valid frames (quality mask); mean detected peaks; noise floor (dB,
    5th percentile of the device-mean RD map); Doppler spread (power-weighted RMS Doppler
    bin offset from each range bin's strongest Doppler bin, in bins, over the 16 strongest
    range bins); device level spread (dB, max minus min of per-device median level);
    peak level (dB, strongest map cell minus the noise floor).
    """
    rows = []
    for rec in frames.recordings():
        p = frames.of_recording(rec)
        valid = p[frames.quality[p]]
        use = valid if len(valid) else p
        maps = frames.rd_maps[use]                                   # (F, D, L, R) dB
        mean_map = 10 * np.log10(np.mean(10 ** (maps / 10), axis=1))  # device-mean power, dB
        floor = np.percentile(mean_map, 5, axis=(1, 2))
        peak = mean_map.max(axis=(1, 2)) - floor
        rows.append({
            "recording": rec,
            "frames": int(len(p)),
            "valid_frames": int(len(valid)),
            "mean_peaks": float(frames.mask[p].sum(axis=1).mean()),
            "noise_floor_db": float(floor.mean()),
            "doppler_spread_bins": float(np.mean([_doppler_spread(m) for m in mean_map])),
            "device_spread_db": float(np.mean(np.ptp(np.median(maps, axis=(2, 3)), axis=1))),
            "peak_level_db": float(peak.mean()),
        })
    return rows


def _doppler_spread(m: np.ndarray, n_bins: int = 16) -> float:
    """Power-weighted RMS Doppler offset (bins, circular) around each strong range bin's peak."""
    power = 10 ** (m / 10)                                           # (L, R)
    L = power.shape[0]
    cols = np.argsort(power.max(axis=0))[-n_bins:]
    spreads = []
    for c in cols:
        col = power[:, c]
        k = int(np.argmax(col))
        off = (np.arange(L) - k + L // 2) % L - L // 2
        spreads.append(np.sqrt(np.sum(col * off ** 2) / np.sum(col)))
    return float(np.mean(spreads))


def rd_figure(frames: FrameSet, recording: str, path: Path, position: int | None = None) -> Path:
    """PNG of one frame's device-mean range-Doppler map with its detected peaks."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = frames.of_recording(recording)
    valid = p[frames.quality[p]]
    cand = valid if len(valid) else p
    pick = int(position if position is not None else cand[len(cand) // 2])
    m = 10 * np.log10(np.mean(10 ** (frames.rd_maps[pick] / 10), axis=0))   # (L, R)
    fig, ax = plt.subplots(figsize=(6, 3.2))
    im = ax.imshow(m, aspect="auto", origin="lower", cmap="viridis")
    pk = frames.peaks[pick][frames.mask[pick]]
    ax.scatter(pk[:, 1], pk[:, 0], s=40, facecolors="none", edgecolors="red", linewidths=1.2, label="detected peaks")
    ax.set_xlabel("range bin (kept bins, offset 8)")
    ax.set_ylabel("Doppler bin (zero centred)")
    ax.set_title(f"{recording}, frame {int(frames.index[pick])}")
    fig.colorbar(im, ax=ax, label="dB")
    ax.legend(loc="upper right", fontsize=7)
    with atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=100, bbox_inches="tight", format="png")
    plt.close(fig)
    return path
