"""Per-epoch training state, so that an interrupted fit continues where it stopped.

A fit names what its training loop changes: modules (weights and buffers), optimisers,
learning-rate schedules and its own random generators (``numpy.random.Generator`` or
``torch.Generator``). Torch's, numpy's legacy and Python's global random states are always
kept as well, so dropout, augmentation draws or ``torch.randperm`` calls resume exactly.
After every finished epoch :meth:`TrainingState.save` writes all of it, and the loop's history,
to one file (atomically: a crash mid-write leaves the previous state). A later fit with the same
file calls :meth:`TrainingState.restore` and continues from the last finished epoch, so an
interrupted and resumed fit ends with exactly the weights of an uninterrupted one (CPU; the
kernels are deterministic). :meth:`TrainingState.finish` removes the file at the end.

The file also keeps the training seconds of the sittings so far (up to their last saved epoch),
both wall (``time.monotonic``) and CPU (``time.process_time``: this process's threads; unlike the
wall time it leaves out the time a sitting was paused or waited for a core), and the devices their
modules trained on, so a resumed fit can say what it cost in all and where it ran:
:attr:`TrainingState.resumed` (a :class:`Resumed`) holds the restored epochs, those earlier seconds
and devices.

The file carries a fingerprint of the fit it belongs to (JSON-ready: job, configuration, data
identity, input shapes); a file of another fit, or one that cannot be read, is refused with an
error naming it. Without a :class:`ResumeFile` every call is a no-op.

    state = TrainingState(method.resume, modules={"model": model}, optimizers={"opt": opt},
                          generators={"rng": rng}, epochs=epochs, progress=method.epoch_progress)
    start, history = state.restore()
    for epoch in range(start, epochs):
        ...
        history.append(...)
        state.epoch_done(epoch + 1, history)      # saves (but after the last epoch) and reports progress
    state.finish()
"""
from __future__ import annotations

import json
import os
import random
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np
import torch

from ..errors import DataError

FORMAT = 1   # layout version of the saved state


def json_safe(obj: Any) -> Any:
    """Tuples as lists (recursively), so a fingerprint compares equal to itself read back."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


@dataclass(frozen=True)
class Resumed:
    """What a fit restored: finished epochs, the training seconds the earlier sittings spent on them (wall
    and CPU), and the devices their modules' parameters were on ("cpu", "cuda:0"; in order of first use).

    ``seconds`` (or ``cpu_seconds``) is None, and ``devices`` empty, for a state written before the file
    kept them. A fresh fit has ``Resumed()`` (0 epochs, 0 s, no devices).
    """

    epochs: int = 0
    seconds: Optional[float] = 0.0
    devices: tuple[str, ...] = ()
    cpu_seconds: Optional[float] = 0.0


@dataclass(frozen=True)
class ResumeFile:
    """Where one fit keeps its training state, and the fingerprint that state must carry."""

    path: Path
    fingerprint: dict

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", Path(self.path))
        object.__setattr__(self, "fingerprint", json_safe({"format": FORMAT, **self.fingerprint}))


def _global_rng_state() -> dict:
    name, keys, pos, has_gauss, cached = np.random.get_state()
    return {"torch": torch.get_rng_state(), "python": random.getstate(),
            "numpy": {"name": name, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                      "has_gauss": int(has_gauss), "cached": float(cached)}}


def _set_global_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))
    n = state["numpy"]
    np.random.set_state((n["name"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached"]))


def _generator_state(g) -> Any:
    if isinstance(g, torch.Generator):
        return g.get_state()
    if isinstance(g, np.random.Generator):
        return json.dumps(g.bit_generator.state)       # PCG64's 128-bit integers survive as JSON text
    raise TypeError(f"TrainingState: cannot keep the state of a {type(g).__name__}")


def _set_generator_state(g, state) -> None:
    if isinstance(g, torch.Generator):
        g.set_state(state)
    else:
        g.bit_generator.state = json.loads(state)


class TrainingState:
    """The resumable state of one training loop (see the module docstring)."""

    def __init__(self, resume: Optional[ResumeFile], *, modules: dict | None = None, optimizers: dict | None = None,
                 schedulers: dict | None = None, generators: dict | None = None, epochs: Optional[int] = None,
                 progress: Optional[Callable[[int, int], None]] = None, clock: Callable[[], float] = time.monotonic,
                 cpu_clock: Callable[[], float] = time.process_time):
        self.resume = resume
        self.epochs = epochs                               # the loop's length (progress; no save after the last)
        self.progress = progress                           # progress(epochs done, epochs) after every epoch
        self.modules = dict(modules or {})
        self.optimizers = dict(optimizers or {})
        self.schedulers = dict(schedulers or {})
        self.generators = dict(generators or {})
        for g in self.generators.values():
            _generator_state(g)                            # unsupported generator types fail here, not at epoch 1
        self.resumed = Resumed()                           # what the restored file held (a fresh fit: nothing)
        self._clock = clock                                # seconds of this sitting (tests pass a stand-in clock)
        self._cpu_clock = cpu_clock                        # CPU seconds of this process (likewise)
        self._t0, self._c0 = clock(), cpu_clock()

    @property
    def path(self) -> Optional[Path]:
        return None if self.resume is None else self.resume.path

    def _seconds(self) -> Optional[float]:
        """Training seconds of all sittings until now (None when an earlier sitting's are unknown)."""
        if self.resumed.seconds is None:
            return None
        return self.resumed.seconds + (self._clock() - self._t0)

    def _cpu_seconds(self) -> Optional[float]:
        """CPU seconds of all sittings until now (None when an earlier sitting's are unknown)."""
        if self.resumed.cpu_seconds is None:
            return None
        return self.resumed.cpu_seconds + (self._cpu_clock() - self._c0)

    def _devices(self) -> list[str]:
        """The earlier sittings' devices, then those of this sitting's module parameters (each once)."""
        now = [str(p.device) for m in self.modules.values() for p in m.parameters()]
        return list(dict.fromkeys([*self.resumed.devices, *now]))

    def restore(self) -> tuple[int, list]:
        """(epochs already done, history so far); (0, []) when there is nothing to resume."""
        self._t0, self._c0 = self._clock(), self._cpu_clock()
        if self.resume is None or not self.resume.path.is_file():
            return 0, []
        path = self.resume.path
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:      # torch raises several types for damaged files
            raise DataError(path, f"cannot read this training resume state ({exc}); delete it to start the fit over") from None
        expected = self.resume.fingerprint
        if not isinstance(state, dict) or state.get("fingerprint") != expected:
            found = state.get("fingerprint") if isinstance(state, dict) else type(state).__name__
            raise DataError(path, f"training resume state of another fit: expected {expected}, found {found}; "
                                  "delete it to start the fit over")
        missing = [f"{kind} {name!r}" for kind, names in (("module", self.modules), ("optimizer", self.optimizers),
                                                           ("scheduler", self.schedulers),
                                                           ("generator", self.generators))
                   for name in names if name not in state[kind + "s"]]
        if missing:
            raise DataError(path, f"training resume state lacks {', '.join(missing)}; delete it to start the fit over")
        for name, m in self.modules.items():
            m.load_state_dict(state["modules"][name])
        for name, o in self.optimizers.items():
            o.load_state_dict(state["optimizers"][name])
        for name, s in self.schedulers.items():
            s.load_state_dict(state["schedulers"][name])
        for name, g in self.generators.items():
            _set_generator_state(g, state["generators"][name])
        _set_global_rng_state(state["global_rng"])
        seconds, cpu = state.get("seconds"), state.get("cpu_seconds")   # absent in states written before they were kept
        self.resumed = Resumed(int(state["epoch"]), None if seconds is None else float(seconds),
                               tuple(str(d) for d in state.get("devices", ())), None if cpu is None else float(cpu))
        self._t0, self._c0 = self._clock(), self._cpu_clock()
        return self.resumed.epochs, list(state["history"])

    def save(self, epochs_done: int, history: list) -> None:
        """Write the state after ``epochs_done`` finished epochs (atomic)."""
        if self.resume is None:
            return
        from ..atomic import atomic_path

        state = {"fingerprint": self.resume.fingerprint, "epoch": int(epochs_done), "history": list(history),
                 "modules": {k: m.state_dict() for k, m in self.modules.items()},
                 "optimizers": {k: o.state_dict() for k, o in self.optimizers.items()},
                 "schedulers": {k: s.state_dict() for k, s in self.schedulers.items()},
                 "generators": {k: _generator_state(g) for k, g in self.generators.items()},
                 "global_rng": _global_rng_state(), "seconds": self._seconds(), "cpu_seconds": self._cpu_seconds(),
                 "devices": self._devices()}
        with atomic_path(self.resume.path, ".part") as tmp:
            torch.save(state, tmp)

    def epoch_done(self, epochs_done: int, history: list) -> None:
        """After an epoch: save the state (unless it was the last epoch) and report progress."""
        if self.epochs is None or epochs_done < self.epochs:
            self.save(epochs_done, history)
        if self.progress is not None:
            self.progress(int(epochs_done), int(self.epochs if self.epochs is not None else epochs_done))

    def finish(self) -> None:
        """Remove the state file: the fit is complete."""
        if self.resume is not None and self.resume.path.is_file():
            os.remove(self.resume.path)
