"""Checks every RD-map competitor must pass (shared by test_rdcnn.py ... test_dddg.py)."""
from __future__ import annotations

import numpy as np

from methods_synth import make_fitdata, make_frameset, windows_of
from scorelm.methods import registry


def fit_tiny(name: str, seed: int = 0, **overrides):
    frames = make_frameset()
    data = make_fitdata(frames)
    method = registry.create(name, profile="ci", **overrides).fit(data, seed=seed)
    return method, frames, data


def check_scores_shape_and_finite(name: str) -> None:
    method, frames, data = fit_tiny(name)
    s = method.scores(frames, data.windows)
    assert s.shape == (len(data.windows), 5)
    assert np.isfinite(s).all()
    assert tuple(method.classes) == (0, 1, 2, 3, 4)


def check_learns_separable_problem(name: str, **overrides) -> None:
    frames = make_frameset(n_frames=16, blob_db=12.0)
    data = make_fitdata(frames)
    method = registry.create(name, profile="ci", **overrides).fit(data, seed=0)
    pred = method.predict(frames, data.windows)
    acc = float(np.mean(pred == data.window_labels))
    assert acc >= 0.6, f"{name}: window training accuracy {acc:.2f} (chance 0.2)"


def check_same_seed_same_scores(name: str) -> None:
    a, frames, data = fit_tiny(name, seed=3)
    b, _, _ = fit_tiny(name, seed=3)
    np.testing.assert_array_equal(a.scores(frames, data.windows), b.scores(frames, data.windows))


def check_scaler_uses_fit_frames_only(name: str) -> None:
    frames = make_frameset()
    # target frames: a different recording, appended to the FrameSet but in no training window
    target = make_frameset(recordings=(("target", 2, 1),), seed=9)
    target.rd_maps += 30.0
    joined = type(frames).concat([frames, target])
    m1 = registry.create(name, profile="ci").fit(make_fitdata(frames), seed=1)
    data2 = make_fitdata(frames)
    data2 = type(data2)(frames=joined, windows=data2.windows, window_labels=data2.window_labels)
    m2 = registry.create(name, profile="ci").fit(data2, seed=1)
    joined2 = type(frames).concat([frames, make_frameset(recordings=(("target", 2, 1),), seed=5)])
    data3 = type(data2)(frames=joined2, windows=data2.windows, window_labels=data2.window_labels)
    m3 = registry.create(name, profile="ci").fit(data3, seed=1)
    train_mean = frames.rd_maps.mean(axis=(0, 2, 3))
    np.testing.assert_allclose(m1.scaler.mean, train_mean, rtol=1e-5)
    for m in (m2, m3):
        np.testing.assert_array_equal(m.scaler.mean, m1.scaler.mean)
        np.testing.assert_array_equal(m.scaler.std, m1.scaler.std)
    tw, _ = windows_of(joined, 4)
    np.testing.assert_array_equal(m1.scores(joined, tw), m2.scores(joined, tw))


def check_param_count(name: str, paper: int) -> int:
    n = registry.create(name, profile="paper").n_inference_params()
    assert abs(n - paper) <= 0.10 * paper, f"{name}: {n} inference parameters vs paper {paper}"
    return n


def check_skips_bad_quality_frames(name: str) -> None:
    frames = make_frameset(bad_quality_every=3)
    data = make_fitdata(frames)
    m = registry.create(name, profile="ci").fit(data, seed=0)
    assert frames.quality[m.examples.positions].all()
    assert len(m.examples) == int(frames.quality[np.concatenate(data.windows)].sum())
