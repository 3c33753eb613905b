"""The report's figures: which rows each draws and how a point or curve is named."""


def _h(true, pred, rec):
    return {"10": {"true": true, "pred": pred, "recording": [rec] * len(true)}}


def test_the_label_legend_names_the_seeds_and_resamples_each_method_averages():
    from scorelm.protocol.report import label_rows
    from scorelm.protocol.report_figures import label_legend

    def rec(method, budget, resample, seed, pred):
        return {"method_label": method, "job": {"experiment": "labels", "budget": budget, "resample": resample,
                                                "seed": seed, "target": "vibration1", "method": method,
                                                "profile": "paper", "overrides": []},
                "horizons": _h([1, 1], pred, "vibration1")}

    records = [rec("coral", 1, r, s, [1, 2]) for r in range(3) for s in (0, 1)] + [rec("rdcnn", 1, 0, 0, [1, 1]),
                                                                                 rec("rdcnn", None, 0, 0, [1, 1])]
    rows = label_rows(records)
    assert label_legend("coral", rows) == "coral (2 seeds, 3 resamples)"
    assert label_legend("rdcnn", rows) == "rdcnn (1 seed, 1 resample)"


def test_the_size_figures_split_the_papers_nine_from_the_variants_and_controls():
    from scorelm.protocol.report_figures import size_points

    def row(method, n=1000):
        return {"method": method, "n_params": n, "recall_10": (50.0, 1.0)}

    rows = [row("rdcnn"), row("bdc (quick)"), row("score"), row("score[variant=gru]"), row("raw_readout"),
            row("centroid"), {"method": "coral", "n_params": 5}]           # coral: no complete seed, not drawn
    assert [r["method"] for r in size_points(rows)] == ["rdcnn", "bdc (quick)", "score"]
    assert [r["method"] for r in size_points(rows, beyond=True)] == ["score", "score[variant=gru]", "raw_readout",
                                                                      "centroid"]
    assert size_points(rows[:3], beyond=True) == []                          # nothing beyond the paper: no figure


def test_the_label_legend_names_a_reduced_profile_unless_the_row_name_already_does():
    from scorelm.protocol.report_figures import label_legend

    rows = [{"method": "dwcn", "profile": "quick", "budget": "1", "resamples": 5, "seeds": [0]},
            {"method": "bdc (quick)", "profile": "quick", "budget": "1", "resamples": 1, "seeds": [0]},
            {"method": "bdc", "profile": "paper", "budget": "1", "resamples": 1, "seeds": [0, 1]}]
    assert label_legend("dwcn", rows) == "dwcn (quick; 1 seed, 5 resamples)"
    assert label_legend("bdc (quick)", rows) == "bdc (quick) (1 seed, 1 resample)"
    assert label_legend("bdc", rows) == "bdc (2 seeds, 1 resample)"


def test_a_figure_names_a_reduced_profile_row_by_its_profile_and_the_paper_recipe_bare():
    from scorelm.protocol.report_figures import recipe_name

    assert recipe_name({"method": "dwcn", "profile": "quick"}) == "dwcn (quick)"
    assert recipe_name({"method": "bdc (quick)", "profile": "quick"}) == "bdc (quick)"
    assert recipe_name({"method": "score", "profile": "paper"}) == "score"


def test_the_label_figure_draws_one_curve_per_named_method_in_the_given_order(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    from scorelm.protocol import report_figures

    rows = [{"method": m, "profile": "paper", "budget": b, "resamples": 1, "seeds": [0], "recall_10": (50.0, 1.0)}
            for m in ("score", "rdcnn") for b in ("1", "all")]
    drawn = []
    monkeypatch.setattr(report_figures, "_save", lambda fig, path: drawn.append(
        [t.get_text() for t in fig.axes[0].get_legend().get_texts()]))
    report_figures.label_figure(rows, tmp_path / "labels.png", ["rdcnn", "score"])
    assert drawn == [["rdcnn (1 seed, 1 resample)", "score (1 seed, 1 resample)"]]
