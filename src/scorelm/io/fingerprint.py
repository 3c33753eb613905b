"""Content identity of input files: what the frames are, wherever the files lie.

A reader's ``identity()`` feeds the token store's source identity, the antenna study's level cache and
the sweep's data identity, so two different captures must never share one and a moved capture must
keep its own. A full hash of a multi-GB capture costs a full read; the fingerprint instead hashes each
file's size, first and last :data:`SAMPLE_BYTES` (in file-name order; the names themselves are left out,
so a renamed cache file keeps its identity). Raw ADC data carries receiver noise in every
sample, so two recordings agree on those bytes only when they are the same recording; an edit that
keeps the size and touches neither end is not seen (re-extract with a fresh output folder after one).
"""
from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Iterable

SAMPLE_BYTES = 1 << 20          # bytes hashed at each end of a file


def files_fingerprint(paths: Iterable[str | Path], *extra: object) -> str:
    """16 hex digits over each file's (size, head, tail) in file-name order, plus ``extra`` settings."""
    h = hashlib.sha256()
    for p in sorted((Path(q) for q in paths), key=lambda q: q.name):
        size = p.stat().st_size
        h.update(f"{size}|".encode())
        with open(p, "rb") as f:
            h.update(f.read(SAMPLE_BYTES))
            if size > 2 * SAMPLE_BYTES:
                f.seek(size - SAMPLE_BYTES)
            h.update(f.read())
    h.update(repr(extra).encode())
    return h.hexdigest()[:16]
