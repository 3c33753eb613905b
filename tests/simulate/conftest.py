"""Fixtures for the simulator tests (helpers in simulate_helpers.py; the suite runs with importlib mode)."""
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from scorelm.radar import CascadeGeometry
from scorelm.simulate import CampaignConfig, SimulatedCampaign

from simulate_helpers import SMALL_PROFILE  # noqa: E402


@pytest.fixture(scope="session")
def small_campaign():
    """MMWCAS geometry with a 64-sample, 64-loop profile; 40 frames per recording (only some are read)."""
    cfg = CampaignConfig(frames_per_recording=40, profile=SMALL_PROFILE, max_scatterers=96)
    return SimulatedCampaign(cfg, seed=7)


@pytest.fixture(scope="session")
def chip():
    return CascadeGeometry.single_chip(2)
