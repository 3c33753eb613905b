"""The one method registry: the nine compared methods (and the centroid and raw-readout controls) by name."""
import pytest

from scorelm.methods import registry
from scorelm.methods.base import Method

COMPARED = {"score", "rdcnn", "coral", "mixstyle", "darm", "dddg", "bdc", "dwcn", "radrnet"}


def test_every_compared_method_is_registered_under_its_name():
    names = set(registry.available())
    assert COMPARED <= names
    for n in names:
        cls = registry.get(n)
        assert issubclass(cls, Method) and cls.name == n


def test_unknown_method_error_lists_the_registered_ones():
    with pytest.raises(KeyError, match="unknown method 'nope'; registered: bdc, centroid"):
        registry.get("nope")


def test_a_second_class_cannot_take_a_registered_name():
    with pytest.raises(ValueError, match="already registered"):
        registry.register("rdcnn")(type("Other", (registry.get("rdcnn"),), {}))
    assert registry.get("rdcnn").__name__ != "Other"


def test_create_passes_the_profile_to_the_method():
    m = registry.create("coral", profile="ci")
    assert m.profile == "ci"


def test_only_score_and_the_raw_readout_keep_their_source_window_scores():
    ours = [n for n in registry.available() if registry.get(n).__module__.startswith("scorelm.")]
    assert {n for n in ours if registry.get(n).scores_source_windows} == {"score", "raw_readout"}
