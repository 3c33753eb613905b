"""The process-pool and Ray executors give the same records as the local one."""

import numpy as np
import pytest

from scorelm.io.stores import TokenStoreWriter
from scorelm.protocol.sweep import Job, SweepContext, run_sweep
from scorelm.radar import TokenLayout
from scorelm.recordings import FrameInfo


@pytest.fixture
def token_dir(tmp_path, make_frameset):
    frames = make_frameset(n_frames=20, bad=None)
    layout = TokenLayout(n_loops=1, n_devices=2, rx_per_device=1, max_peaks=3, n_range_samples=1,
                         n_doppler_samples=1, n_legacy=0)
    out = tmp_path / "tokens"
    for rec in frames.recordings():
        p = frames.of_recording(rec)
        W = layout.token_width
        with TokenStoreWriter(out / f"{rec}.h5", rec, len(p), layout, 2, 4, 5, {"config_hash": "t"}) as w:
            for i, q in enumerate(p):
                tok = np.zeros((3, W), np.float32)
                tok[:, :6] = frames.tokens[q]          # the layout is wider than the 6 synthetic coordinates
                w.write(i, tok, frames.mask[q], frames.peaks[q], frames.rd_maps[q],
                        FrameInfo(rec, int(frames.index[q]), float(frames.time_s[q]), 0.0,
                                  int(frames.labels[q]), int(frames.severity[q]), True))
    return out


def _records(tmp_path, token_dir, executor, workers):
    ctx = SweepContext(token_dir=token_dir, out_dir=tmp_path / executor, horizons=(1, 10))
    jobs = [Job("centroid", t, 0, "ci") for t in ("vibration1", "degradation2")]
    recs = run_sweep(jobs, ctx, executor=executor, workers=workers)
    return [r["horizons"]["10"]["scores"] for r in recs]


def test_process_pool_matches_local(tmp_path, token_dir):
    assert _records(tmp_path, token_dir, "process", 2) == _records(tmp_path, token_dir, "local", 1)


def test_ray_executor_matches_local(tmp_path, token_dir):
    ray = pytest.importorskip("ray")
    try:
        assert _records(tmp_path, token_dir, "ray", 1) == _records(tmp_path, token_dir, "local", 1)
    finally:
        ray.shutdown()
