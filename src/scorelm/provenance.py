"""Which code made a result: the package version and, in a git checkout, its commit.

Job records carry this beside :func:`scorelm.numerics.numerics`. The fast kernels are tested
against their twins to rounding, and a rounding change can move a training run's decisions,
so a record should say which code computed it: ``{"version": "0.1.0", "commit": "<40 hex>" |
"unknown", "modified": bool | None}``, where ``modified`` tells whether tracked files of the
package's folder differed from that commit.
"""
from __future__ import annotations

import subprocess
from functools import lru_cache
from pathlib import Path

__all__ = ["code_version"]


def _git(args: list[str], cwd: Path) -> str | None:
    try:
        done = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout if done.returncode == 0 else None


@lru_cache(maxsize=1)
def code_version() -> dict:
    """{"version", "commit", "modified"} of the scorelm package this process imported."""
    from . import __version__

    here = Path(__file__).resolve().parent
    commit = _git(["rev-parse", "HEAD"], here)
    status = _git(["status", "--porcelain", "--untracked-files=no", "--", "."], here) if commit else None
    return {"version": __version__, "commit": commit.strip() if commit else "unknown",
            "modified": None if status is None else bool(status.strip())}
