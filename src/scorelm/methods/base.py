"""The contract every diagnosis method shares.

The protocol knows nothing about any one method: it builds a :class:`FitData`
from source recordings only, calls ``fit``, then ``scores`` on windows of
target frames, and maps score columns to class ids through ``classes``.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, fields
from typing import Any, Callable, Optional, get_args, get_type_hints

import numpy as np

from ..frameset import FrameSet
from ..recordings import Fault
from .resume import ResumeFile, Resumed

# Environment variable naming a folder where methods may keep label-free fits (SCORE's pretrained
# encoder) keyed by source data, seed and configuration; the sweep points it at each run's folder.
ENCODER_CACHE_ENV = "SCORELM_ENCODER_CACHE"


@dataclass
class FitData:
    """Source-only training data for one fold.

    frames:        every source frame (quality-excluded frames included; methods that
                   must not train on them use ``frames.quality``)
    windows:       list of int arrays, positions into ``frames`` of the labelled source
                   windows (ten frames each in the primary protocol; a subset under a
                   label budget)
    window_labels: (n_windows,) Fault ids of those windows
    """

    frames: FrameSet
    windows: list[np.ndarray]
    window_labels: np.ndarray

    def __post_init__(self) -> None:
        if len(self.windows) != len(self.window_labels):
            raise ValueError(f"FitData: {len(self.windows)} windows but {len(self.window_labels)} labels")


def optional_number_type(config_cls: type, name: str) -> Optional[type]:
    """int or float for a field of ``config_cls`` declared ``Optional[int]`` / ``Optional[float]`` (None
    meaning "all", as BDC's ``max_frames_per_window``); None for any other field."""
    args = set(get_args(get_type_hints(config_cls).get(name)))
    numbers = args - {type(None)}
    if type(None) in args and len(numbers) == 1 and next(iter(numbers)) in (int, float):
        return next(iter(numbers))
    return None


def recipe_of(config: Any) -> dict[str, object]:
    """{setting: value} of a recipe dataclass's training settings: its bool, int and float fields, and its
    optional numbers (``Optional[int]``, e.g. frames sampled per window, whose paper value None means all),
    less the names its class lists in ``NOT_RECIPE`` (architecture, which would change the parameter
    count, and memory-only batch sizes). Tuple-valued settings (per-stage widths) are left out."""
    skip = set(getattr(type(config), "NOT_RECIPE", ()))
    out = {}
    for f in fields(config):
        value = getattr(config, f.name)
        if f.name not in skip and (type(value) in (bool, int, float)
                                   or (value is None and optional_number_type(type(config), f.name))):
            out[f.name] = value
    return out


def check_non_negative(config: Any, *names: str) -> None:
    """Raise ValueError naming the first of ``config``'s settings ``names`` (loss weights, weight decay) below 0."""
    for name in names:
        value = getattr(config, name)
        if not value >= 0:
            raise ValueError(f"{type(config).__name__}.{name} must be >= 0; got {value}")


class Method(ABC):
    """A diagnosis method: fit on source data, score windows of frames.

    Subclasses set ``name`` and ``classes`` (the Fault ids of the score columns:
    four faults for SCORE's directional readout, all five for native classifiers).
    ``scores_source_windows`` asks the sweep to also record the scores of the labelled
    fault source windows (SCORE: the selective-prediction threshold and the language
    interface's training windows); other methods skip that pass, which for RadrNet-DS-CI
    would be about 1,300 more forward passes per fold. ``trains_on_fit_device``: the fit trains on
    ``fit_device()`` (``SCORELM_DEVICE``; SCORE's pretraining and RadrNet-DS-CI), its ``fit`` sets
    ``fitted_on`` to the device that trained the weights it ends with (for SCORE's cached encoder, the
    device that pretrained it; None where that was not stored), and the sweep records that device;
    the other methods always train on the CPU. ``reads_raw_iq``: fit and scores read raw IQ frames
    (``FrameSet.iq``; RadrNet-DS-CI), so a sweep needs a raw-IQ source besides the token stores.
    ``variants``: the ``variant`` overrides ``evaluate --experiments ablations`` runs for the method.
    ``note``: what a report row of the method is, for a method beyond the paper's nine (None for those);
    :meth:`variant_note` says the same of a row run with one of its variants.
    """

    name: str = "method"
    classes: tuple[int, ...] = tuple(int(f) for f in Fault)
    scores_source_windows: bool = False
    variants: tuple[str, ...] = ()         # the ``variant`` overrides the ablations experiment may run
    trains_on_fit_device: bool = False
    reads_raw_iq: bool = False
    note: str | None = None
    # the frozen dataclass of the method's recipe, built by ``config_cls.for_profile(profile, ...)``; None
    # for a method without one
    config_cls: Optional[type] = None

    @classmethod
    def variant_note(cls, variant: str) -> str | None:
        """What a report row of the method run with ``variant`` is (one clause, no final stop); None for
        a variant the method does not describe."""
        return None

    def shared_fit_cached(self, data: "FitData", seed: int) -> bool | None:
        """For a method whose label-budget jobs of one (fold, seed) share one label-free fit kept in a cache
        (SCORE: the pretrained encoder in ``ENCODER_CACHE_ENV``): whether the fit for ``data``'s source
        frames at ``seed`` is in the cache now, so that those jobs only fit their readout; None for a method
        without such a fit (every job fits in full). Reads the cache only; fits nothing."""
        return None

    @classmethod
    def recipe_fields(cls) -> dict[str, object]:
        """The recipe settings ``evaluate --recipe KEY=VALUE`` may change for this method, each with its
        paper value (whose type a given value must have); empty for a method that takes none.

        By default the training recipe of ``config_cls`` at the paper profile (:func:`recipe_of`)."""
        if cls.config_cls is None:
            return {}
        return recipe_of(cls.config_cls.for_profile("paper"))

    @classmethod
    def recipe_type(cls, key: str) -> type:
        """The type a ``--recipe`` value of ``key`` (a key of :meth:`recipe_fields`) must have: its paper
        value's, or for a setting whose paper value is None (all frames, every frame once) the number
        type it is declared with; such a setting also takes ``null``, the paper value."""
        paper = cls.recipe_fields()[key]
        if paper is None and cls.config_cls is not None:
            return optional_number_type(cls.config_cls, key) or type(None)
        return type(paper)

    def __init__(self, profile: str = "quick", **overrides: Any):
        self.profile = profile
        self.overrides = overrides
        # Per-epoch resume (``resume.py``): the sweep sets ``resume`` before ``fit``; a fit whose loop
        # keeps a TrainingState there continues an interrupted fit and sets ``resumed`` (the state's
        # ``TrainingState.resumed``: restored epochs and the earlier sittings' seconds). Without
        # ``resume``, SCORE keeps its pretraining state beside its encoder cache (shared by studies).
        self.resume: Optional[ResumeFile] = None
        self.resumed = Resumed()
        # progress(epochs done, epochs) after each training epoch, when the caller wants it (the sweep's
        # local executor shows it); fits without epochs never call it.
        self.epoch_progress: Optional[Callable[[int, int], None]] = None
        # trains_on_fit_device methods: the device that trained the fitted weights ("cpu", "cuda:0"), or None
        self.fitted_on: Optional[str] = None

    @abstractmethod
    def fit(self, data: FitData, seed: int) -> "Method":
        """Fit on source data only; returns self."""

    @abstractmethod
    def scores(self, frames: FrameSet, windows: list[np.ndarray]) -> np.ndarray:
        """(n_windows, len(classes)) window scores; larger is more likely."""

    def predict(self, frames: FrameSet, windows: list[np.ndarray]) -> np.ndarray:
        """(n_windows,) predicted Fault ids (argmax over ``classes``)."""
        s = self.scores(frames, windows)
        return np.asarray(self.classes)[np.argmax(s, axis=1)]

    def n_inference_params(self) -> int:
        """Active inference weights plus fitted readout coefficients (paper's size count)."""
        raise NotImplementedError

    def config_dict(self) -> dict:
        """JSON-able description of the effective configuration (for the job's config hash)."""
        return {"name": self.name, "profile": self.profile, **self.overrides}
