"""The window-level training pieces shared by BDC and DWCN (``methods/windowed.py``)."""
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from torch import nn

from methods_synth import make_fitdata, make_frameset
from scorelm.methods.windowed import AdversarialWindowTraining, training_windows, window_mean


class _Tiny(nn.Module):
    """A classifier body and a separate perturbation (scale) on a flattened input."""

    def __init__(self, n_in: int):
        super().__init__()
        self.body = nn.Linear(n_in, 5)
        self.perturbation = nn.Linear(n_in, n_in)


def _setup(seed=0):
    frames = make_frameset(map_shape=(4, 4, 6))
    data = make_fitdata(frames)
    tw = training_windows(data)
    torch.manual_seed(seed)
    nets = _Tiny(4 * 4 * 6)
    get = lambda pos: frames.rd_maps[pos].reshape(len(pos), -1).astype(np.float32)  # noqa: E731
    return tw, nets, get


def _run(nets, tw, get, epochs=3, **kw):
    training = AdversarialWindowTraining(nets, nets.perturbation, 1e-2, 0.0, "Tiny")

    def main_loss(x, y, owner, n):
        ce = torch.nn.functional.cross_entropy(window_mean(nets.body(x), owner, n), y)
        return ce, ce

    def gap(x):
        return (nets.perturbation(x) - x).pow(2).mean()

    cfg = SimpleNamespace(epochs=epochs, batch_windows=4, balanced=True, max_frames_per_window=None)
    hist = training.run(tw, get, np.random.default_rng(0), cfg, main_loss=main_loss, perturbation_gap=gap,
                        gap_weight=1.0, gap_name="gap", **kw)
    return training, hist


def test_main_step_leaves_the_perturbation_to_its_own_optimiser():
    tw, nets, _ = _setup()
    training = AdversarialWindowTraining(nets, nets.perturbation, 1e-3, 0.0, "Tiny")
    main_ids = {id(p) for g in training.opt_main.param_groups for p in g["params"]}
    pert_ids = {id(p) for g in training.opt_pert.param_groups for p in g["params"]}
    assert main_ids == {id(p) for p in nets.body.parameters()}
    assert pert_ids == {id(p) for p in nets.perturbation.parameters()}


def test_history_has_one_entry_per_epoch_and_the_gap_grows():
    tw, nets, get = _setup()
    _, hist = _run(nets, tw, get, epochs=4)
    assert len(hist) == 4 and set(hist[0]) == {"loss", "ce", "gap"}
    assert hist[-1]["gap"] > hist[0]["gap"], "gradient ascent should enlarge the perturbation gap"
    assert hist[-1]["ce"] < hist[0]["ce"], "the main step should lower the classification loss"


def test_same_rng_and_init_give_identical_history():
    tw, a, get = _setup(seed=1)
    _, ha = _run(a, tw, get)
    _, b, _ = _setup(seed=1)
    _, hb = _run(b, tw, get)
    assert ha == hb


def test_non_finite_main_loss_names_the_method():
    tw, nets, get = _setup()
    training = AdversarialWindowTraining(nets, nets.perturbation, 1e-3, 0.0, "Tiny")
    with pytest.raises(FloatingPointError, match="Tiny: non-finite main loss at epoch 0"):
        cfg = SimpleNamespace(epochs=1, batch_windows=4, balanced=False, max_frames_per_window=None)
        training.run(tw, get, np.random.default_rng(0), cfg, main_loss=lambda *a: (torch.tensor(float("nan")),) * 2,
                     perturbation_gap=lambda x: x.sum(), gap_weight=1.0, gap_name="gap")
