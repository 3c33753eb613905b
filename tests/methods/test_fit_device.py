"""SCORELM_DEVICE: where SCORE's pretraining and RadrNet-DS-CI train."""
import numpy as np
import pytest
import torch

from scorelm.errors import ConfigError
from scorelm.methods.fit_device import fit_device
from scorelm.methods.score.encoder import EncoderConfig
from scorelm.methods.score.pretrain import PretrainConfig, pretrain

needs_cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")


def test_the_default_device_is_the_cpu_and_auto_picks_cuda_only_where_torch_sees_it(monkeypatch):
    monkeypatch.delenv("SCORELM_DEVICE", raising=False)
    assert fit_device() == torch.device("cpu")
    monkeypatch.setenv("SCORELM_DEVICE", " CPU ")
    assert fit_device() == torch.device("cpu")
    monkeypatch.setenv("SCORELM_DEVICE", "auto")
    assert fit_device().type == ("cuda" if torch.cuda.is_available() else "cpu")


@pytest.mark.parametrize("value", ["gpu", "cuda:x", "cuda:-1", ""])
def test_an_unknown_device_is_refused_naming_the_variable_and_the_accepted_values(monkeypatch, value):
    monkeypatch.setenv("SCORELM_DEVICE", value)
    with pytest.raises(ConfigError, match="SCORELM_DEVICE must be cpu, cuda, cuda:N or auto"):
        fit_device()


@pytest.mark.skipif(torch.cuda.is_available(), reason="a CUDA device is present")
def test_cuda_is_refused_where_torch_sees_no_gpu(monkeypatch):
    monkeypatch.setenv("SCORELM_DEVICE", "cuda")
    with pytest.raises(ConfigError, match="sees no CUDA device"):
        fit_device()


def test_cuda_beyond_the_device_count_is_refused(monkeypatch):
    monkeypatch.setenv("SCORELM_DEVICE", f"cuda:{torch.cuda.device_count()}")
    with pytest.raises(ConfigError, match="SCORELM_DEVICE"):
        fit_device()


def _tiny_tokens(cfg: EncoderConfig, n_frames: int = 6, seed: int = 0):
    rng = np.random.default_rng(seed)
    tokens = rng.standard_normal((n_frames, 3, cfg.token_width)).astype(np.float32)
    mask = np.ones((n_frames, 3), bool)
    mask[0, 2] = False
    return tokens, mask


def _fit(monkeypatch, device: str | None):
    if device is None:
        monkeypatch.delenv("SCORELM_DEVICE", raising=False)
    else:
        monkeypatch.setenv("SCORELM_DEVICE", device)
    cfg = EncoderConfig()
    tokens, mask = _tiny_tokens(cfg)
    enc, info = pretrain(tokens, mask, cfg, PretrainConfig(epochs=2, batch_frames=3), seed=0)
    return enc, info


def test_a_cpu_named_fit_is_the_default_fit_bit_for_bit_and_returns_a_cpu_encoder(monkeypatch):
    a, ha = _fit(monkeypatch, None)
    b, hb = _fit(monkeypatch, "cpu")
    assert all(p.device.type == "cpu" for p in b.parameters())
    assert all(torch.equal(p, q) for p, q in zip(a.state_dict().values(), b.state_dict().values()))
    assert ha["history"] == hb["history"]


@needs_cuda
def test_a_cuda_fit_trains_on_the_gpu_and_returns_a_cpu_encoder_close_to_the_cpu_fit(monkeypatch):
    monkeypatch.setattr(torch.backends.cudnn, "allow_tf32", False)      # full float32 on both devices
    monkeypatch.setattr(torch.backends.cuda.matmul, "allow_tf32", False)
    cpu, hc = _fit(monkeypatch, "cpu")
    gpu, hg = _fit(monkeypatch, "cuda")
    assert all(p.device.type == "cpu" for p in gpu.parameters())
    # same initial weights, masks and orders; other kernels: close after two epochs, not equal
    assert abs(hc["history"][0]["loss"] - hg["history"][0]["loss"]) < 1e-3 * abs(hc["history"][0]["loss"])
    for p, q in zip(cpu.parameters(), gpu.parameters()):
        assert torch.allclose(p, q, rtol=1e-2, atol=1e-3)
