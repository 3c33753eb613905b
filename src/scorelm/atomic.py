"""Atomic file output: write beside the target, then rename, so no half-written file is ever left."""
from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Iterator


@contextlib.contextmanager
def atomic_path(target: str | Path, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path in ``target``'s folder; on success rename it onto ``target``.

    On any exception the temporary file is removed and ``target`` is left untouched.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix or ".part", dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def write_json(target: str | Path, obj) -> None:
    """Atomically write ``obj`` as indented JSON."""
    with atomic_path(target, ".json.part") as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=_default))


def read_json(path: str | Path, what: str, hint: str = "") -> dict:
    """The JSON object at ``path`` (a file this project wrote with :func:`write_json`); DataError naming
    ``path`` and ``what`` was expected (then ``hint``) when it is not readable as one."""
    from .errors import DataError

    path = Path(path)
    try:
        obj = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(path, f"not readable JSON ({type(exc).__name__}); expected {what}{hint}") from None
    if not isinstance(obj, dict):
        raise DataError(path, f"expected {what} (a JSON object); got {type(obj).__name__}{hint}")
    return obj


def _default(o):
    import numpy as np

    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
