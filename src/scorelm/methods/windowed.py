"""Window-level supervision for the sequence competitors (BDC, DWCN).

Paper, "Label budgets and component controls": one label supervises a ten-frame
window; BDC and DWCN use batches of 16 windows and their classification losses act
on *window-mean logits*, while their per-frame terms (BDC's covariance and
whitening, DWCN's perturbation loss) stay per frame. This module turns
``FitData.windows`` into such training units:

    training_windows(data) -> TrainingWindows(frames, labels)
    TrainingWindows.batch(window_ids, rng, max_frames) -> WindowBatch(positions, owner, labels)
    window_mean(frame_values, owner, n_windows) -> (n_windows, ...) means
    AdversarialWindowTraining(...).run(...) -> per-epoch loss history (the alternating
        main / perturbation updates both methods share; ``RDSequenceMethod._train_adversarially``
        runs it and keeps its history, nets and fit time)

Frames whose ``quality`` is False are skipped (a window left with no frame is
dropped); the domain bookkeeping of ``common.training_examples`` is not needed here.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
import torch

from ..errors import DataError
from ..frameset import FrameSet
from .base import FitData, Method
from .common import N_CLASSES, RDStandardizer, balanced_order
from .resume import ResumeFile, TrainingState


@dataclass(frozen=True)
class WindowBatch:
    """Frames of a batch of windows.

    positions: (M,) int64  frame positions into ``FitData.frames``
    owner:     (M,) int64  index 0..B-1 of the window each frame belongs to
    labels:    (B,) int64  Fault id of each window
    """

    positions: np.ndarray
    owner: np.ndarray
    labels: np.ndarray


@dataclass(frozen=True)
class TrainingWindows:
    """Labelled source windows reduced to their usable frames.

    frames: list of (n_i,) int64 frame positions (quality frames only, n_i >= 1)
    labels: (n_windows,) int64 Fault ids
    """

    frames: tuple[np.ndarray, ...]
    labels: np.ndarray

    def __len__(self) -> int:
        return len(self.frames)

    def all_positions(self) -> np.ndarray:
        """(N,) unique frame positions used by any window (for source-only standardisation)."""
        return np.unique(np.concatenate(self.frames))

    def batch(self, window_ids: np.ndarray, rng: np.random.Generator,
              max_frames: Optional[int] = None) -> WindowBatch:
        """Frames of windows ``window_ids``; at most ``max_frames`` frames per window,
        drawn without replacement by ``rng`` (all frames, in order, when None)."""
        pos, own = [], []
        for b, w in enumerate(np.asarray(window_ids, dtype=np.int64)):
            f = self.frames[int(w)]
            if max_frames is not None and len(f) > max_frames:
                f = np.sort(rng.choice(f, size=max_frames, replace=False))
            pos.append(f)
            own.append(np.full(len(f), b, dtype=np.int64))
        return WindowBatch(np.concatenate(pos), np.concatenate(own),
                           self.labels[np.asarray(window_ids, dtype=np.int64)])


def training_windows(data: FitData, skip_bad_quality: bool = True) -> TrainingWindows:
    """Windows of ``data`` with their labels; quality-excluded frames removed.

    Raises DataError when a position is out of range, a label is not a Fault id, or no
    window keeps a usable frame.
    """
    n = len(data.frames)
    frames, labels = [], []
    for w, lab in zip(data.windows, np.asarray(data.window_labels)):
        w = np.asarray(w, dtype=np.int64).ravel()
        if len(w) and (w.min() < 0 or w.max() >= n):
            raise DataError("FitData.windows", f"frame positions must lie in 0..{n - 1}; found {w.min()}..{w.max()}")
        if not 0 <= int(lab) < N_CLASSES:
            raise DataError("FitData.window_labels", f"labels must be Fault ids 0..{N_CLASSES - 1}; found {int(lab)}")
        if skip_bad_quality:
            w = w[np.asarray(data.frames.quality)[w].astype(bool)]
        if len(w):
            frames.append(w)
            labels.append(int(lab))
    if not frames:
        raise DataError("FitData", "no usable training window: every window is empty or quality-excluded")
    return TrainingWindows(tuple(frames), np.asarray(labels, dtype=np.int64))


def window_mean(values: torch.Tensor, owner: torch.Tensor, n_windows: int) -> torch.Tensor:
    """Mean of per-frame ``values`` (M, ...) over each window: returns (n_windows, ...).

    owner: (M,) int64 window index of every frame; each window must own >= 1 frame.
    """
    owner = torch.as_tensor(owner, dtype=torch.long)
    out = values.new_zeros((n_windows, *values.shape[1:])).index_add(0, owner, values)
    counts = torch.bincount(owner, minlength=n_windows).to(values.dtype)
    if bool((counts == 0).any()):
        raise ValueError("window_mean: a window owns no frame")
    return out / counts.view(-1, *([1] * (values.dim() - 1)))


MainLoss = Callable[[torch.Tensor, torch.Tensor, torch.Tensor, int], tuple[torch.Tensor, torch.Tensor]]
PerturbationGap = Callable[[torch.Tensor], torch.Tensor]


@dataclass
class AdversarialWindowTraining:
    """The alternating two-optimiser loop of BDC and DWCN over batches of labelled windows.

    Per epoch the windows are ordered (class-balanced, or a permutation) and cut into batches of
    ``batch_windows`` (a final batch of one window is skipped: the contrastive terms need pairs).
    Per batch:

    1. main step: ``main_loss(x, y, owner, n_windows) -> (loss, ce)`` on the frames of the batch
       (x (M, D, N) float32 sequences, y (B,) labels, owner (M,) window index of each frame),
       minimised by ``opt_main`` over every parameter outside ``perturbation``;
    2. perturbation step: ``perturbation_gap(x)`` (a scalar discrepancy the perturbation should
       enlarge) times ``gap_weight`` is maximised by ``opt_pert`` over the perturbation only.

    Both optimisers are Adam(lr, weight_decay). ``run`` reads the schedule from ``cfg`` (the
    method's config: ``epochs``, ``batch_windows``, ``balanced``, ``max_frames_per_window``) and
    returns one dict per epoch with the mean loss, ce and gap (under ``gap_name``).
    """

    nets: torch.nn.Module
    perturbation: torch.nn.Module
    lr: float
    weight_decay: float
    method: str

    def __post_init__(self) -> None:
        pert_params = list(self.perturbation.parameters())
        pert_ids = {id(p) for p in pert_params}
        main_params = [p for p in self.nets.parameters() if id(p) not in pert_ids]
        self.opt_main = torch.optim.Adam(main_params, lr=self.lr, weight_decay=self.weight_decay)
        self.opt_pert = torch.optim.Adam(pert_params, lr=self.lr, weight_decay=self.weight_decay)

    def run(self, tw: TrainingWindows, get: Callable[[np.ndarray], np.ndarray], rng: np.random.Generator,
            cfg, *, main_loss: MainLoss, perturbation_gap: PerturbationGap, gap_weight: float,
            gap_name: str, resume: Optional[ResumeFile] = None, generators: Optional[dict] = None,
            progress: Optional[Callable[[int, int], None]] = None) -> list[dict]:
        """``resume``: keep the loop's state after every epoch there and continue from it (``resume.py``);
        ``generators``: further random generators the losses draw from (``rng`` is always kept);
        ``progress(epochs done, epochs)`` after every epoch."""
        self.state = TrainingState(resume, modules={"nets": self.nets},
                                   optimizers={"main": self.opt_main, "perturbation": self.opt_pert},
                                   generators={"windows": rng, **(generators or {})}, epochs=cfg.epochs,
                                   progress=progress)
        start, history = self.state.restore()
        for epoch in range(start, cfg.epochs):
            self.nets.train()
            order = balanced_order(tw.labels, rng) if cfg.balanced else rng.permutation(len(tw))
            sums, steps = np.zeros(3), 0
            for s in range(0, len(order), cfg.batch_windows):
                ids = order[s:s + cfg.batch_windows]
                if len(ids) < 2:
                    continue
                wb = tw.batch(ids, rng, cfg.max_frames_per_window)
                x = torch.from_numpy(get(wb.positions))
                loss, ce = main_loss(x, torch.from_numpy(wb.labels), torch.from_numpy(wb.owner), len(ids))
                if not torch.isfinite(loss):
                    raise FloatingPointError(f"{self.method}: non-finite main loss at epoch {epoch}")
                self.opt_main.zero_grad(set_to_none=True)
                loss.backward()
                self.opt_main.step()
                gap = perturbation_gap(x)
                self.opt_pert.zero_grad(set_to_none=True)
                (-gap_weight * gap).backward()
                self.opt_pert.step()
                sums += [float(loss.detach()), float(ce.detach()), float(gap.detach())]
                steps += 1
            history.append(dict(zip(("loss", "ce", gap_name), (sums / max(steps, 1)).tolist())))
            self.state.epoch_done(epoch + 1, history)
        self.state.finish()
        return history


def rd_sequences(maps: np.ndarray) -> np.ndarray:
    """(F, D, L, R) standardised maps -> (F, D, L*R) sequences (row-major over loops, range bins)."""
    return maps.reshape(maps.shape[0], maps.shape[1], -1)


class RDSequenceMethod(Method):
    """Shared shell of the methods that read the four standardised RD maps as length-L*R sequences.

    Subclasses set ``config_cls`` (a frozen dataclass with ``for_profile``) and implement fit/scores;
    ``self.scaler`` is the source-only RD standardiser fitted in ``fit``.
    """

    def __init__(self, profile: str = "quick", **overrides):
        from dataclasses import replace

        super().__init__(profile, **overrides)
        self.config = replace(self.config_cls.for_profile(profile), **overrides)
        self.nets = None
        self.scaler: Optional[RDStandardizer] = None
        self.history: list[dict] = []
        self.fit_seconds: float = 0.0

    def config_dict(self) -> dict:
        from dataclasses import asdict

        return {"name": self.name, "profile": self.profile, **asdict(self.config)}

    def _train_adversarially(self, nets: torch.nn.Module, tw: TrainingWindows, get, rng: np.random.Generator,
                             started: float, **run_kw) -> "RDSequenceMethod":
        """Run :class:`AdversarialWindowTraining` over ``nets`` (with its ``perturbation``) and keep the result.

        ``run_kw``: ``main_loss``, ``perturbation_gap``, ``gap_weight``, ``gap_name`` and, optionally,
        ``generators`` (see ``AdversarialWindowTraining.run``); the sweep's resume file and epoch
        progress are passed on. ``started``: ``time.perf_counter()`` at the start of ``fit``.
        Sets ``history``, ``resumed``, ``nets`` (in eval mode) and ``fit_seconds``.
        """
        cfg = self.config
        training = AdversarialWindowTraining(nets, nets.perturbation, cfg.lr, cfg.weight_decay, type(self).__name__)
        self.history = training.run(tw, get, rng, cfg, resume=self.resume, progress=self.epoch_progress, **run_kw)
        self.resumed = training.state.resumed
        nets.eval()
        self.nets = nets
        self.fit_seconds = time.perf_counter() - started
        return self

    def _logit_fn(self):
        """The deployed network's frame-logit function (inputs (n, D, L*R) -> (n, 5))."""
        raise NotImplementedError

    def scores(self, frames: FrameSet, windows: list[np.ndarray]) -> np.ndarray:
        """(n_windows, 5) window-mean logits of the deployed network (perturbation paths unused)."""
        from .common import window_mean_logits

        if self.nets is None:
            raise RuntimeError(f"{type(self).__name__}.scores called before fit")
        self.nets.eval()
        return window_mean_logits(self._logit_fn(), self._inputs(frames), windows, self.config.score_batch)

    def _inputs(self, frames: FrameSet):
        """positions -> (n, D, L*R) standardised sequences of those frames."""
        def get(positions: np.ndarray) -> np.ndarray:
            return rd_sequences(self.scaler.transform(frames.rd_maps[np.asarray(positions, dtype=np.int64)]))
        return get
