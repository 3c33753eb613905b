"""Errors that name the file or argument and say what was expected."""
from __future__ import annotations

from pathlib import Path


class ScoreLMError(Exception):
    """Base class for the package's user-facing errors."""


class DataError(ScoreLMError, ValueError):
    """Input data does not match what the reader expected.

    The message always names the file (or argument) and gives expected vs found.
    """

    def __init__(self, where: str | Path, problem: str):
        self.where = str(where)
        self.problem = problem
        super().__init__(f"{self.where}: {problem}")

    def __reduce__(self):  # picklable across process pools
        return (type(self), (self.where, self.problem))


class ConfigError(ScoreLMError, ValueError):
    """A setting (an environment variable or option) has a value the package cannot use.

    The message names the setting, the value and what it accepts.
    """


def check_shape(array, expected: tuple[int, ...], name: str, where: str | Path = "") -> None:
    """Raise DataError unless ``array.shape == expected``."""
    if tuple(array.shape) != tuple(expected):
        src = f" from {where}" if where else ""
        raise DataError(where or name, f"`{name}` must have shape {tuple(expected)}; got {tuple(array.shape)}{src}")


def check_finite(array, name: str, where: str | Path = "") -> None:
    """Raise DataError if ``array`` holds NaN or Inf."""
    import numpy as np

    bad = ~np.isfinite(array)
    if bad.any():
        raise DataError(where or name, f"`{name}` holds {int(bad.sum())} NaN/Inf values; expected finite samples")
