"""Where the GPU-scale fits train: ``SCORELM_DEVICE``.

SCORE's source-only pretraining and RadrNet-DS-CI's training read the device from the
environment, so every executor (sequential, process pool, Ray) and every command passes it on
without a flag of its own:

* ``cpu`` (the default): the numba kernels of ``score.scan`` / ``score.gated_scan`` and of the
  other CPU kernels; results are the ones every archive in ``results/`` holds;
* ``cuda`` or ``cuda:N``: that GPU; the selective scan goes through mamba-ssm's CUDA kernel where
  ``mamba_ssm`` imports (``score.scan.has_mamba_cuda``), else through the PyTorch twin; with
  ``--executor process --workers N`` the folds of one seed train side by side on one GPU;
* ``auto``: ``cuda`` where torch sees a GPU, else ``cpu``.

Only the fit moves: batches are cut and corrupted on the CPU (the random generators stay CPU
generators, so a CUDA fit draws the same masks and orders), and a SCORE encoder comes back on the
CPU. A CUDA fit does not give a CPU fit's bits (other kernels, other summation order); records
name the device they were fitted on (``fit_device``).
"""
from __future__ import annotations

import os

import torch

from ..errors import ConfigError

__all__ = ["ENV", "fit_device"]

ENV = "SCORELM_DEVICE"


def fit_device() -> torch.device:
    """The device named by ``SCORELM_DEVICE`` (default ``cpu``).

    ConfigError (a ValueError) naming the variable for a value other than cpu, cuda, cuda:N or
    auto, and for a CUDA device that torch cannot see (a CPU build, no GPU, or N beyond the count).
    """
    raw = os.environ.get(ENV, "cpu")
    name = raw.strip().lower()
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cpu":
        return torch.device("cpu")
    if name == "cuda" or (name.startswith("cuda:") and name[5:].isdigit()):
        if not torch.cuda.is_available():
            raise ConfigError(f"{ENV}={raw}: torch {torch.__version__} sees no CUDA device here; "
                              f"use {ENV}=cpu (or auto)")
        index = int(name[5:]) if ":" in name else 0
        if index >= torch.cuda.device_count():
            raise ConfigError(f"{ENV}={raw}: only {torch.cuda.device_count()} CUDA device(s) here")
        return torch.device("cuda", index)
    raise ConfigError(f"{ENV} must be cpu, cuda, cuda:N or auto; got {raw!r}")
