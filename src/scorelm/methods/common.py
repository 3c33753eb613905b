"""Shared pieces of the learned competitors (paper, "Classifier competitors").

Every neural competitor follows the same outer recipe, kept here so that the
methods differ only in their learning mechanism:

* **Training examples** (:func:`training_examples`): the frames of the labelled
  source windows ``FitData.windows`` (all eligible ten-frame source windows in the
  primary protocol; under a label budget only the selected windows), each frame
  labelled with its window's label, frames with ``quality`` False skipped, each
  frame counted once even if windows overlap. The domain of a frame is its source
  recording (source capture identity).
* **Source-only standardisation** (:class:`RDStandardizer`): per-channel (device)
  mean and standard deviation of the dB RD maps, fitted on the training frames
  only, never on target frames.
* **Class balance** (:func:`balanced_order`): each epoch draws as many examples as
  there are training frames, every class with equal probability (sampling with
  replacement inside a class).
* **Window decisions** (:func:`window_mean_logits`): logits of every frame of a
  window are averaged; the mean logit vector is the window score.
* **Parameter counts** (:func:`count_params`): trainable parameters of the modules
  used at inference; buffers (BatchNorm running statistics) and training-only
  heads are excluded.

API summary::

    training_examples(data) -> TrainingExamples(positions, labels, domains)
    RDStandardizer.fit(rd_maps) / .transform(rd_maps) / .to_dict() / .from_dict(d)
    check_rd_maps(rd_maps, where) -> np.ndarray
    balanced_order(labels, rng, n=None) -> np.ndarray
    minibatches(order, batch_size, drop_last_single=True) -> iterator of index arrays
    seed_everything(seed) -> torch.Generator
    train_epochs(model, optimizer, epochs, order_fn, batch_size, step_fn, before_step=None, state=None) -> list[float]
    frame_logits(logit_fn, x, batch_size) -> torch.Tensor (F, C)
    window_mean_logits(logit_fn, inputs, windows, batch_size) -> np.ndarray (n_windows, C)
    standardised_rd(frames, scaler) -> positions -> standardised maps (an ``inputs`` for the above)
    count_params(*modules) -> int
"""
from __future__ import annotations

import random
from dataclasses import dataclass
from typing import Callable, Iterator, Optional, Sequence

import numpy as np
import torch
from torch import nn

from ..errors import DataError, check_finite
from ..frameset import FrameSet
from ..recordings import Fault
from .base import FitData
from .resume import TrainingState

N_CLASSES: int = len(Fault)          # native five-class outputs (healthy + four faults)


# --------------------------------------------------------------------------- training examples
@dataclass(frozen=True)
class TrainingExamples:
    """Frame-level training examples drawn from the labelled source windows.

    positions: (N,) int64  positions into ``FitData.frames``
    labels:    (N,) int64  Fault id of the window the frame came from
    domains:   (N,) int64  source recording id (0..n_domains-1, order of first appearance)
    domain_names: recording name of each domain id
    """

    positions: np.ndarray
    labels: np.ndarray
    domains: np.ndarray
    domain_names: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.positions)


def training_examples(data: FitData, skip_bad_quality: bool = True) -> TrainingExamples:
    """The frames of ``data.windows`` with their window labels and recording domains.

    A frame that appears in several windows is used once (with the label of the first
    window holding it; windows never mix recordings, so labels agree). Frames whose
    ``quality`` is False are dropped when ``skip_bad_quality``.
    Raises DataError if no usable frame remains.
    """
    frames = data.frames
    pos_list: list[int] = []
    lab_list: list[int] = []
    seen: set[int] = set()
    for w, lab in zip(data.windows, np.asarray(data.window_labels)):
        for p in np.asarray(w, dtype=np.int64).ravel():
            p = int(p)
            if p < 0 or p >= len(frames):
                raise DataError("FitData.windows", f"frame position {p} outside 0..{len(frames) - 1}")
            if p in seen:
                continue
            seen.add(p)
            if skip_bad_quality and not bool(frames.quality[p]):
                continue
            pos_list.append(p)
            lab_list.append(int(lab))
    if not pos_list:
        raise DataError("FitData", "no usable training frames: every window frame is quality-excluded or windows are empty")
    positions = np.asarray(pos_list, dtype=np.int64)
    labels = np.asarray(lab_list, dtype=np.int64)
    if labels.min() < 0 or labels.max() >= N_CLASSES:
        raise DataError("FitData.window_labels", f"labels must be Fault ids 0..{N_CLASSES - 1}; found {sorted(set(lab_list))}")
    names: dict[str, int] = {}
    domains = np.empty(len(positions), dtype=np.int64)
    for i, p in enumerate(positions):
        domains[i] = names.setdefault(str(frames.recording[p]), len(names))
    return TrainingExamples(positions, labels, domains, tuple(names))


# --------------------------------------------------------------------------- standardisation
def check_rd_maps(rd_maps: np.ndarray, where: str = "FrameSet.rd_maps") -> np.ndarray:
    """Validate (F, D, L, R) float dB maps; returns them as float32."""
    a = np.asarray(rd_maps)
    if a.ndim != 4:
        raise DataError(where, f"expected rd_maps of shape (frames, devices, loops, range bins); got shape {a.shape}")
    a = a.astype(np.float32, copy=False)
    check_finite(a, "rd_maps", where)
    return a


@dataclass
class RDStandardizer:
    """Per-channel (device) standardisation of dB RD maps, fitted on source frames only.

    mean, std: (D,) float32, dB. ``transform`` returns ``(x - mean) / std`` per channel.
    """

    mean: Optional[np.ndarray] = None
    std: Optional[np.ndarray] = None
    eps: float = 1e-6

    def fit(self, rd_maps: np.ndarray) -> "RDStandardizer":
        """rd_maps: (N, D, L, R) float32 dB, the training (source) frames only."""
        a = check_rd_maps(rd_maps, "RDStandardizer.fit(rd_maps)").astype(np.float64)
        self.mean = a.mean(axis=(0, 2, 3)).astype(np.float32)
        self.std = np.maximum(a.std(axis=(0, 2, 3)), self.eps).astype(np.float32)
        return self

    def transform(self, rd_maps: np.ndarray) -> np.ndarray:
        """(F, D, L, R) dB -> (F, D, L, R) float32, standardised."""
        if self.mean is None or self.std is None:
            raise RuntimeError("RDStandardizer.transform called before fit")
        a = check_rd_maps(rd_maps)
        if a.shape[1] != len(self.mean):
            raise DataError("rd_maps", f"expected {len(self.mean)} device channels (as fitted); got {a.shape[1]}")
        return ((a - self.mean[None, :, None, None]) / self.std[None, :, None, None]).astype(np.float32)

    def to_dict(self) -> dict:
        return {"mean": [float(v) for v in self.mean], "std": [float(v) for v in self.std]}

    @classmethod
    def from_dict(cls, d: dict) -> "RDStandardizer":
        return cls(np.asarray(d["mean"], np.float32), np.asarray(d["std"], np.float32))


# --------------------------------------------------------------------------- sampling
def balanced_order(labels: np.ndarray, rng: np.random.Generator, n: Optional[int] = None) -> np.ndarray:
    """One epoch of class-balanced example indices.

    labels: (N,) int class ids. Returns (n,) indices into ``labels`` (default n = N):
    each draw picks a class uniformly among the classes present, then an example of that
    class uniformly (with replacement), so every class contributes equally in expectation.
    """
    labels = np.asarray(labels)
    n = len(labels) if n is None else int(n)
    classes = np.unique(labels)
    members = [np.flatnonzero(labels == c) for c in classes]
    which = rng.integers(0, len(classes), size=n)
    out = np.empty(n, dtype=np.int64)
    for k, m in enumerate(members):
        sel = which == k
        out[sel] = m[rng.integers(0, len(m), size=int(sel.sum()))]
    return out


def minibatches(order: np.ndarray, batch_size: int, drop_last_single: bool = True) -> Iterator[np.ndarray]:
    """Consecutive slices of ``order`` of ``batch_size``; a trailing batch of one example is
    dropped when ``drop_last_single`` (BatchNorm cannot train on a single example)."""
    for s in range(0, len(order), batch_size):
        b = order[s:s + batch_size]
        if drop_last_single and len(b) < 2 and len(order) > 1:
            continue
        yield b


def seed_everything(seed: int) -> torch.Generator:
    """Seed torch/numpy/random for deterministic CPU training; returns a torch.Generator seeded alike."""
    torch.manual_seed(seed)
    np.random.seed(seed % (2 ** 32))
    random.seed(seed)
    g = torch.Generator()
    g.manual_seed(seed)
    return g


def train_epochs(model: nn.Module, optimizer: torch.optim.Optimizer, epochs: int,
                 order_fn: Callable[[int], np.ndarray], batch_size: int,
                 step_fn: Callable[[np.ndarray], torch.Tensor],
                 before_step: Optional[Callable[[], None]] = None,
                 state: Optional[TrainingState] = None) -> list[float]:
    """Plain fixed-length training loop, final checkpoint only.

    order_fn(epoch) -> (n,) example indices for that epoch (e.g. :func:`balanced_order`).
    step_fn(batch_indices) -> scalar loss tensor (the model is in train mode).
    before_step: optional hook run after backward, before ``optimizer.step()`` (e.g. clipping).
    state: the fit's resumable state (``resume.py``; it must hold ``model``, ``optimizer`` and the
    generators ``order_fn`` draws from, and ``epochs``): restored first, saved after every epoch,
    removed at the end.
    Returns the mean loss of every epoch.
    """
    state = state if state is not None else TrainingState(None, epochs=epochs)
    start, history = state.restore()
    for epoch in range(start, epochs):
        model.train()
        total, count = 0.0, 0
        for batch in minibatches(order_fn(epoch), batch_size):
            optimizer.zero_grad(set_to_none=True)
            loss = step_fn(batch)
            if not torch.isfinite(loss):
                raise FloatingPointError(f"non-finite training loss at epoch {epoch}")
            loss.backward()
            if before_step is not None:
                before_step()
            optimizer.step()
            total += float(loss.detach()) * len(batch)
            count += len(batch)
        history.append(total / max(count, 1))
        state.epoch_done(epoch + 1, history)
    model.eval()
    state.finish()
    return history


# --------------------------------------------------------------------------- scoring
@torch.no_grad()
def frame_logits(logit_fn: Callable[[torch.Tensor], torch.Tensor], x: np.ndarray | torch.Tensor,
                 batch_size: int = 256) -> torch.Tensor:
    """Logits of every frame: x (F, ...) float32 -> (F, C) float32, in batches (eval mode is the caller's job)."""
    xt = torch.as_tensor(x, dtype=torch.float32)
    outs = [logit_fn(xt[s:s + batch_size]) for s in range(0, len(xt), batch_size)]
    if not outs:
        raise DataError("frames", "no frames to score")
    return torch.cat(outs).float()


def window_mean_logits(logit_fn: Callable[[torch.Tensor], torch.Tensor],
                       inputs: np.ndarray | Callable[[np.ndarray], np.ndarray],
                       windows: Sequence[np.ndarray], batch_size: int = 256) -> np.ndarray:
    """Window scores as the mean of the frames' logits.

    logit_fn: (B, ...) float32 -> (B, C) logits (model already in eval mode).
    inputs: either an (F, ...) float32 array of every frame's input, or a function
        positions (M,) -> (M, ...) float32 inputs of those frames (so that only the
        frames used by some window are prepared, e.g. standardised).
    windows: list of int position arrays (frame positions of a FrameSet).
    Returns (n_windows, C) float64: the mean logit vector of each window's frames.
    """
    if len(windows) == 0:
        return np.zeros((0, N_CLASSES))
    flat = [np.asarray(w, dtype=np.int64).ravel() for w in windows]
    for w in flat:
        if len(w) == 0:
            raise DataError("windows", "a window holds no frames")
        if w.min() < 0:
            raise DataError("windows", f"frame positions must be non-negative; found {w.min()}")
    used = np.unique(np.concatenate(flat))
    if callable(inputs):
        x = inputs(used)
    else:
        if used.max() >= len(inputs):
            raise DataError("windows", f"frame positions must lie in 0..{len(inputs) - 1}; found {used.max()}")
        x = np.asarray(inputs)[used]
    lg = frame_logits(logit_fn, x, batch_size).double().numpy()
    where = {int(p): i for i, p in enumerate(used)}
    return np.stack([lg[[where[int(p)] for p in w]].mean(axis=0) for w in flat])


def standardised_rd(frames: FrameSet, scaler: RDStandardizer) -> Callable[[np.ndarray], np.ndarray]:
    """positions (M,) -> (M, D, L, R) float32 standardised RD maps of ``frames`` (for window_mean_logits)."""
    def get(positions: np.ndarray) -> np.ndarray:
        positions = np.asarray(positions, dtype=np.int64)
        if len(positions) and positions.max() >= len(frames):
            raise DataError("windows", f"frame positions must lie in 0..{len(frames) - 1}; found {positions.max()}")
        return scaler.transform(frames.rd_maps[positions])
    return get


def count_params(*modules: nn.Module) -> int:
    """Trainable parameters of ``modules`` (each counted once); buffers are not parameters."""
    seen: set[int] = set()
    n = 0
    for m in modules:
        for p in m.parameters():
            if id(p) not in seen:
                seen.add(id(p))
                n += p.numel()
    return n


def standardised_training_frames(data) -> tuple[TrainingExamples, RDStandardizer, "torch.Tensor", "torch.Tensor"]:
    """Training frames of the labelled windows, with a source-only RD standardiser fitted on them.

    Returns (examples, scaler, x (n, D, L, R) float32 standardised maps, y (n,) int64 labels).
    """
    import torch

    ex = training_examples(data)
    maps = data.frames.rd_maps[ex.positions]
    scaler = RDStandardizer().fit(maps)
    return ex, scaler, torch.from_numpy(scaler.transform(maps)), torch.from_numpy(ex.labels)
