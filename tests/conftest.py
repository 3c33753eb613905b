"""Shared fixtures: a small simulated ci campaign run once per test session through the real front end."""
from __future__ import annotations

import pytest

from scorelm.pipeline import extract_tokens, load_campaign, write_campaign

SUBSET = ["healthy", "vibration1", "vibration2", "misalignment1", "blockage1", "blockage2", "degradation1"]


@pytest.fixture(scope="session")
def ci_campaign(tmp_path_factory):
    root = tmp_path_factory.mktemp("ci_campaign")
    write_campaign(root / "campaign", "ci", seed=0, recordings=SUBSET)
    return root / "campaign"


@pytest.fixture(scope="session")
def ci_tokens(ci_campaign, tmp_path_factory):
    out = tmp_path_factory.mktemp("ci_tokens")
    extract_tokens(load_campaign(ci_campaign), out, workers=2)
    return out


@pytest.fixture(scope="session")
def ci_subset():
    return list(SUBSET)
