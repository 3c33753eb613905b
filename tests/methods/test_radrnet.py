import math

import numpy as np
import pytest
import torch

from methods_synth import make_fitdata, make_frameset
from scorelm.methods import registry
from scorelm.methods.radrnet import (RadrNet, RadrNetConfig, capture_invariant_encoding, capture_invariant_encoding_ref,
                                     rd_image, rd_image_ref, selective_scan, selective_scan_plain)
from scorelm.radar import CascadeGeometry, ChirpProfile

# A small chirp profile and a single-chip geometry: frames of 8 loops x 32 samples x 12 channels.
PROFILE = ChirpProfile(n_samples=32, n_loops=8)
GEOMETRY = CascadeGeometry.single_chip(3)
SHAPE = GEOMETRY.frame_shape(PROFILE)


def synthetic_iq(recording: str, index: int, fault: int) -> np.ndarray:
    """One scatterer per class at a class-specific range bin and Doppler step, plus noise."""
    l, s, c = SHAPE
    rng = np.random.default_rng([sum(map(ord, recording)), index])
    rbin, dstep = 2 + 5 * fault, 0.4 * fault
    t = np.arange(s)[None, :, None]
    loop = np.arange(l)[:, None, None]
    amp = 3.0 * (1.0 + 0.2 * rng.normal())
    sig = amp * np.exp(1j * (2 * np.pi * rbin * t / s + dstep * loop + 0.3 * np.arange(c)[None, None, :]))
    noise = rng.normal(size=SHAPE) + 1j * rng.normal(size=SHAPE)
    return (sig + 0.5 * noise).astype(np.complex64)


def iq_frameset(n_frames=8, bad_quality_every=0):
    fs = make_frameset(n_frames=n_frames, map_shape=(1, 4, 4), bad_quality_every=bad_quality_every)
    fault_of = {str(r): int(f) for r, f in zip(fs.recording, fs.labels)}
    calls = []

    def reader(recording, index):
        calls.append((recording, index))
        return synthetic_iq(recording, index, fault_of[recording])
    fs.iq_reader = reader
    return fs, calls


def fit_tiny(seed=0, **overrides):
    fs, calls = iq_frameset()
    data = make_fitdata(fs)
    return registry.create("radrnet", profile="ci", **overrides).fit(data, seed=seed), fs, data


def test_radrnet_fits_and_scores_five_finite_columns():
    m, fs, data = fit_tiny()
    s = m.scores(fs, data.windows)
    assert s.shape == (len(data.windows), 5) and np.isfinite(s).all()
    assert tuple(m.classes) == (0, 1, 2, 3, 4)


def test_radrnet_learns_separable_synthetic_problem():
    m, fs, data = fit_tiny(epochs=4, frames_per_epoch=48, batch_size=16, lr=3e-3)
    acc = float(np.mean(m.predict(fs, data.windows) == data.window_labels))
    assert acc >= 0.6, f"window training accuracy {acc:.2f} (chance 0.2)"


def test_radrnet_same_seed_gives_same_scores():
    a, fs, data = fit_tiny(seed=2)
    b, _, _ = fit_tiny(seed=2)
    np.testing.assert_array_equal(a.scores(fs, data.windows), b.scores(fs, data.windows))


def test_radrnet_fault_graph_params_within_ten_percent_of_paper():
    m = registry.create("radrnet", profile="paper")
    n = m.n_inference_params()
    assert abs(n - 4_731_850) <= 0.10 * 4_731_850
    assert n == 4_726_216


def test_radrnet_fault_count_excludes_only_the_severity_head():
    net = RadrNet(*SHAPE, RadrNetConfig.for_profile("ci"))
    total = sum(p.numel() for p in net.parameters())
    assert net.n_fault_params() == total - (16 * 3 + 3)          # Linear(d_model=16, 3)


def test_radrnet_paper_recipe_has_no_config_deviations_and_quick_lists_them():
    assert RadrNetConfig.for_profile("paper").deviations() == []
    dev = registry.create("radrnet", profile="quick").deviations()
    text = " ".join(dev)
    for name in ("d_model", "patch", "kept_samples", "blocks_per_stage", "epochs"):
        assert name in text
    assert all(isinstance(d, str) for d in dev)


def test_radrnet_encoding_recovers_chirp_to_chirp_phase_and_standardises_magnitude():
    l, s, c = SHAPE
    step = 0.7
    phase = step * np.arange(l)[:, None, None] + np.zeros((1, s, c))
    amp = 1.0 + np.arange(s)[None, :, None] / s
    iq = torch.from_numpy((amp * np.exp(1j * phase)).astype(np.complex64))[None]
    x = capture_invariant_encoding(iq).view(1, 3, c, l, s)
    mag, sin, cos = x[0, 0], x[0, 1], x[0, 2]
    assert abs(float(mag.mean())) < 1e-5 and abs(float(mag.std()) - 1.0) < 1e-4
    np.testing.assert_allclose(sin[:, 1:].numpy(), math.sin(step), atol=1e-5)
    np.testing.assert_allclose(cos[:, 1:].numpy(), math.cos(step), atol=1e-5)
    np.testing.assert_allclose(sin[:, 0].numpy(), 0.0, atol=1e-7)
    # the encoding is invariant to a global gain and a constant phase of the capture
    iq2 = iq * (5.0 * np.exp(1j * 1.1))
    torch.testing.assert_close(capture_invariant_encoding(iq2.to(torch.complex64)), x.view(1, 3 * c, l * s),
                               atol=2e-4, rtol=1e-4)


def test_radrnet_frame_by_frame_encodings_equal_their_batched_twins():
    g = torch.Generator().manual_seed(3)
    l, s, c = SHAPE
    iq = torch.complex(torch.randn(3, l, s, c, generator=g), torch.randn(3, l, s, c, generator=g))
    for kept in (None, s // 2):
        torch.testing.assert_close(capture_invariant_encoding(iq, kept), capture_invariant_encoding_ref(iq, kept), atol=1e-6, rtol=1e-6)
    torch.testing.assert_close(rd_image(iq, 20), rd_image_ref(iq, 20), atol=1e-6, rtol=1e-6)
    # dead loops: a zero product has no phase, so sin 0 and cos 1 (angle() gave 0 or pi by the sign of zero)
    iq[1, 2:4] = 0
    x = capture_invariant_encoding(iq).view(3, 3, c, l, s)
    assert torch.equal(x[1, 1, :, 2:5], torch.zeros(c, 3, s)) and torch.equal(x[1, 2, :, 2:5], torch.ones(c, 3, s))


def test_radrnet_rd_image_peaks_at_the_scatterer_range():
    iq = torch.from_numpy(synthetic_iq("healthy", 0, 3))[None]
    img = rd_image(iq, SHAPE[1])[0, 0]
    assert float(img.min()) >= 0.0 and float(img.max()) <= 1.0 + 1e-6
    assert int(img.amax(dim=0).argmax()) == 2 + 5 * 3


def test_radrnet_selective_scan_agrees_with_plain_recurrence():
    g = torch.Generator().manual_seed(0)
    b, L, di, n = 2, 7, 5, 3
    u = torch.randn(b, L, di, generator=g)
    delta = torch.rand(b, L, di, generator=g) * 0.5
    A = -torch.rand(di, n, generator=g) - 0.1
    B, C = torch.randn(b, L, n, generator=g), torch.randn(b, L, n, generator=g)
    D = torch.randn(di, generator=g)
    torch.testing.assert_close(selective_scan(u, delta, A, B, C, D), selective_scan_plain(u, delta, A, B, C, D),
                               atol=1e-5, rtol=1e-5)


def test_radrnet_never_reads_quality_excluded_frames_in_training():
    fs, calls = iq_frameset(bad_quality_every=3)
    registry.create("radrnet", profile="ci").fit(make_fitdata(fs), seed=0)
    bad = {(str(fs.recording[i]), int(fs.index[i])) for i in np.flatnonzero(~fs.quality)}
    assert calls and not (set(calls) & bad)


def test_radrnet_config_validation():
    with pytest.raises(ValueError):
        RadrNetConfig(d_model=32)                       # RD branch width must match d_model
    with pytest.raises(ValueError):
        RadrNetConfig(dropout=1.0)
    with pytest.raises(ValueError):
        RadrNetConfig.for_profile("fast")


def test_radrnet_on_the_cpu_device_lists_the_cpu_scan_as_a_deviation_even_at_the_paper_recipe(monkeypatch):
    monkeypatch.setenv("SCORELM_DEVICE", "cpu")
    assert any("runs on CPU" in d for d in registry.create("radrnet", profile="paper").deviations())


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_radrnet_trains_on_cuda_when_named_and_scores_close_to_its_cpu_twin(monkeypatch):
    monkeypatch.setattr(torch.backends.cudnn, "allow_tf32", False)      # full float32 on both devices
    monkeypatch.setattr(torch.backends.cuda.matmul, "allow_tf32", False)
    monkeypatch.setenv("SCORELM_DEVICE", "cuda")
    m, fs, data = fit_tiny(seed=1)
    assert next(m.model.parameters()).is_cuda
    assert registry.create("radrnet", profile="paper").deviations() == []
    s = m.scores(fs, data.windows)
    assert s.shape == (len(data.windows), 5) and np.isfinite(s).all()
    monkeypatch.setenv("SCORELM_DEVICE", "cpu")
    c, _, _ = fit_tiny(seed=1)
    np.testing.assert_allclose(s, c.scores(fs, data.windows), rtol=0.05, atol=0.05)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_radrnet_input_encodings_run_on_cuda_and_match_their_cpu_values():
    iq = torch.from_numpy(np.stack([synthetic_iq("vibration1", i, 1) for i in range(3)]))
    for fn in (capture_invariant_encoding, capture_invariant_encoding_ref):
        torch.testing.assert_close(fn(iq.cuda()).cpu(), fn(iq), rtol=1e-4, atol=1e-4)
    for fn in (rd_image, rd_image_ref):
        torch.testing.assert_close(fn(iq.cuda(), 16).cpu(), fn(iq, 16), rtol=1e-4, atol=1e-4)
