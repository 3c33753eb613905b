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


COMPETITORS = ("rdcnn", "coral", "mixstyle", "darm", "dddg", "bdc", "dwcn", "radrnet")


def _changed(value):
    """A different value of the same type that every recipe check still accepts."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return value + 1
    return value * 0.5 if value else 0.5


def test_every_competitor_offers_its_training_recipe_at_the_paper_values_and_never_its_architecture():
    from dataclasses import asdict

    for name in COMPETITORS:
        cls = registry.get(name)
        fields = cls.recipe_fields()
        paper = asdict(cls.config_cls.for_profile("paper"))
        assert {"epochs", "lr", "weight_decay"} <= set(fields), name
        assert all(paper[k] == v for k, v in fields.items()), name
        assert not set(fields) & set(cls.config_cls.NOT_RECIPE), name
        assert "score_batch" not in fields, name
    assert "channels" not in registry.get("bdc").recipe_fields() and "hidden" not in registry.get("bdc").recipe_fields()
    assert "d_model" not in registry.get("radrnet").recipe_fields() and "dropout" in registry.get("radrnet").recipe_fields()
    assert registry.get("centroid").recipe_fields() == {} and registry.get("raw_readout").recipe_fields() == {}


def test_each_competitor_recipe_setting_reaches_its_config_and_changes_no_other_setting():
    from dataclasses import asdict

    for name in COMPETITORS:
        base = asdict(registry.create(name, profile="ci").config)
        for key, paper in registry.get(name).recipe_fields().items():
            value = _changed(base[key])
            (got,) = registry.recipe_overrides([name], {key: str(value).lower() if isinstance(value, bool) else str(value)})
            cfg = asdict(registry.create(name, profile="ci", **dict([got])).config)
            assert cfg[key] == value, (name, key)
            assert {k: v for k, v in cfg.items() if k != key} == {k: v for k, v in base.items() if k != key}, (name, key)


def test_a_negative_competitor_loss_weight_or_a_setting_outside_the_recipe_is_refused_by_name():
    for name, key in (("bdc", "cov_weight"), ("dwcn", "gram_weight"), ("dddg", "dc_weight"),
                      ("radrnet", "severity_weight"), ("coral", "coral_weight"), ("darm", "pp_weight")):
        with pytest.raises(ValueError, match=f"{key} must be >= 0"):
            registry.create(name, profile="ci", **{key: -1.0})
    with pytest.raises(ValueError, match="'bdc' has no such recipe setting"):
        registry.recipe_overrides(["bdc"], {"channels": "[8, 16]"})
    with pytest.raises(ValueError, match="'radrnet' has no such recipe setting"):
        registry.recipe_overrides(["radrnet"], {"kept_samples": "64"})     # architecture (None: all samples)
    assert registry.recipe_overrides(["rdcnn", "bdc", "score"], {"epochs": "3"}) == (("epochs", 3),)


def test_an_optional_competitor_setting_whose_paper_value_is_all_takes_an_integer_or_null_and_nothing_else():
    for name, key in (("bdc", "max_frames_per_window"), ("dwcn", "max_frames_per_window"),
                      ("radrnet", "frames_per_epoch")):
        cls = registry.get(name)
        assert cls.recipe_fields()[key] is None and cls.recipe_type(key) is int, (name, key)
        assert registry.recipe_overrides([name], {key: "4"}) == ((key, 4),)
        assert registry.recipe_overrides([name], {key: "null"}) == ((key, None),)
        assert registry.create(name, profile="ci", **{key: None}).config.__getattribute__(key) is None
        with pytest.raises(ValueError, match=f"{key}=2.5: '{name}' needs a value of type int or null"):
            registry.recipe_overrides([name], {key: "2.5"})
    with pytest.raises(ValueError, match="max_frames_per_window must be >= 1 or None; got 0"):
        registry.create("bdc", profile="ci", max_frames_per_window=0)
    assert registry.get("bdc").recipe_type("lr") is float and registry.get("rdcnn").recipe_type("epochs") is int
