"""Every registered method through the real sweep on the ci campaign (DomainBed style)."""
import numpy as np
import pytest

from scorelm.methods import registry
from scorelm.pipeline import load_campaign
from scorelm.protocol.sweep import Job, SweepContext, run_job


class _Campaign:
    """Picklable raw-IQ factory for methods that read IQ (RadrNet-DS-CI)."""

    def __init__(self, path):
        self.path = path

    def __call__(self):
        return load_campaign(self.path)


@pytest.mark.parametrize("name", registry.available())
def test_method_fits_on_source_and_scores_the_target_windows(name, ci_campaign, ci_tokens, tmp_path):
    ctx = SweepContext(ci_tokens, tmp_path, horizons=(1, 10), iq_factory=_Campaign(ci_campaign))
    rec = run_job(Job(name, "vibration1", 0, "ci"), ctx)
    h = rec["horizons"]["10"]
    assert rec["done"] and len(h["scores"]) == len(h["pred"]) > 0
    assert set(h["recording"]) == {"vibration1"}
    assert np.all(np.isfinite(np.asarray(h["scores"])))
    assert set(h["pred"]) <= set(rec["classes"])
    if registry.get(name).scores_source_windows:     # SCORE and the raw readout: selective prediction reads them
        assert rec["source_windows"]["recording"] and "vibration1" not in set(rec["source_windows"]["recording"])
    else:
        assert "source_windows" not in rec
