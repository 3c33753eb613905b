"""Fixtures for the method tests: tiny synthetic FrameSets (see methods_synth.py).

The helper modules of this folder (methods_synth, methods_checks) are made importable
here, since the suite runs with ``--import-mode=importlib``.
"""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from methods_synth import make_fitdata, make_frameset, windows_of  # noqa: E402


@pytest.fixture
def tiny_frames():
    return make_frameset


@pytest.fixture
def tiny_fitdata():
    return make_fitdata


@pytest.fixture
def tiny_windows():
    return windows_of
