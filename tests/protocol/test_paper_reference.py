"""The paper's published primary table and the ranking comparison the report prints."""
import math

import pytest

from scorelm.protocol.paper_reference import PAPER_PRIMARY, comparison_markdown, ranking_comparison
from scorelm.protocol.report import PAPER_ORDER


def test_the_table_holds_all_nine_methods_with_the_papers_headline_values():
    assert set(PAPER_PRIMARY) == set(PAPER_ORDER)
    assert PAPER_PRIMARY["score"]["recall_10"] == 88.39 and PAPER_PRIMARY["radrnet"]["recall_10"] == 72.83
    assert max(PAPER_PRIMARY, key=lambda m: PAPER_PRIMARY[m]["recall_10"]) == "score"


def test_the_papers_own_numbers_reproduce_its_order_exactly():
    cmp = ranking_comparison({m: v["recall_10"] for m, v in PAPER_PRIMARY.items()})
    assert cmp["tau"] == pytest.approx(1.0) and cmp["flipped"] == [] and cmp["agree"] == cmp["pairs"] == 36
    assert [r["rank_ours"] for r in cmp["rows"]] == [r["rank_paper"] for r in cmp["rows"]] == list(range(1, 10))


def test_a_reversed_order_flips_every_pair_and_gives_tau_minus_one():
    means = {m: -v["recall_10"] for m, v in PAPER_PRIMARY.items()}
    cmp = ranking_comparison(means)
    assert cmp["tau"] == pytest.approx(-1.0) and cmp["agree"] == 0 and len(cmp["flipped"]) == 36


def test_ranks_are_among_the_run_methods_and_unknown_or_nan_methods_are_left_out():
    cmp = ranking_comparison({"score": 50.0, "coral": 60.0, "centroid": 99.0, "bdc": float("nan")})
    assert [r["method"] for r in cmp["rows"]] == ["coral", "score"]
    assert [(r["rank_ours"], r["rank_paper"]) for r in cmp["rows"]] == [(1, 2), (2, 1)]
    assert cmp["flipped"] == [("coral", "score")] and cmp["rows"][0]["diff"] == pytest.approx(60.0 - 70.18)
    assert math.isnan(cmp["tau"])                      # two methods: no tau


def test_the_section_uses_base_methods_only_and_names_flipped_pairs():
    rows = [{"method": "score", "seeds": 5, "recall_10": (30.0, 1.0)},
            {"method": "rdcnn", "seeds": 5, "recall_10": (40.0, 2.0)},
            {"method": "dddg", "seeds": 3, "recall_10": (35.0, 2.0)},
            {"method": "score[variant=no_legacy]", "seeds": 1, "recall_10": (90.0, 0.0)}]
    md = comparison_markdown(rows)
    assert "no_legacy" not in md and "| rdcnn |  | 5 | 40.00 | 71.94 | -31.94 | 1 | 2 |" in md
    assert "rdcnn > score" in md and "dddg > score" in md and "1 of 3 method pairs" in md
    assert comparison_markdown([{"method": "centroid", "seeds": 1, "recall_10": (1.0, 0.0)}]) == ""


def test_a_method_at_two_profiles_enters_the_comparison_once_at_its_paper_recipe_when_that_is_complete():
    rows = [{"method": "score", "profile": "paper", "seeds": 5, "recall_10": (30.0, 1.0)},
            {"method": "bdc", "profile": "paper", "seeds": 1, "recall_10": (60.0, 0.0)},
            {"method": "bdc (quick)", "profile": "quick", "seeds": 5, "recall_10": (20.0, 1.0)},
            {"method": "dwcn", "profile": "paper", "seeds": 0, "recall_10": (float("nan"), float("nan"))},
            {"method": "dwcn (quick)", "profile": "quick", "seeds": 5, "recall_10": (10.0, 1.0)}]
    md = comparison_markdown(rows)
    assert "| bdc | paper | 1 | 60.00 |" in md and "| dwcn | quick | 5 | 10.00 |" in md
    assert "(quick)" not in md and md.count("| bdc |") == 1
