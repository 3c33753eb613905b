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


def test_recipe_overrides_are_typed_by_the_paper_value_sorted_and_refused_where_a_method_lacks_the_setting():
    import pytest

    from scorelm.methods.registry import create, get, recipe_overrides

    assert get("score").recipe_fields()["ssl_weight"] == 0.1 and get("score").recipe_fields()["epochs"] == 60
    assert recipe_overrides(["score"], {"ssl_weight": "0", "descriptor_mask_frac": "0.1"}) == (
        ("descriptor_mask_frac", 0.1), ("ssl_weight", 0.0))
    assert create("score", profile="ci", **dict(recipe_overrides(["score"], {"ssl_weight": "0"}))
                  ).config.pretrain.ssl_weight == 0.0
    with pytest.raises(ValueError, match="'rdcnn' has no such recipe setting"):
        recipe_overrides(["score", "rdcnn"], {"ssl_weight": "0"})
    with pytest.raises(ValueError, match="needs a value of type int"):
        recipe_overrides(["score"], {"epochs": "2.5"})
    with pytest.raises(ValueError, match="no such recipe setting"):
        recipe_overrides(["score"], {"sssl_weight": "0"})
    with pytest.raises(ValueError, match="--variants"):
        recipe_overrides(["score"], {"variant": "gru"})
