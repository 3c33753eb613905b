"""Named run profiles shared by every module's config.

- ``ci``: seconds; tiny campaigns and few epochs, for tests and CI.
- ``quick``: minutes; the default for ``make demo``.
- ``paper``: the paper's full settings.

Each module's config dataclass has a ``for_profile(name)`` classmethod that maps
these names to its own justified numbers.
"""
from __future__ import annotations

PROFILES: tuple[str, ...] = ("ci", "quick", "paper")
DEFAULT_PROFILE_NAME = "quick"


def check_profile(name: str) -> str:
    if name not in PROFILES:
        raise ValueError(f"unknown profile {name!r}; choose one of {', '.join(PROFILES)}")
    return name
