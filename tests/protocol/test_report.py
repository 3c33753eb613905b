"""Report helpers: the paper's row order and the printed recipe deviations of reduced profiles."""
from scorelm.protocol.report import method_order, recipe_deviations


def _record(method, label, profile, overrides=()):
    return {"method_label": label, "job": {"method": method, "profile": profile, "overrides": [list(o) for o in overrides]}}


def test_rows_follow_the_papers_order_with_variants_and_extra_baselines_last():
    labels = ["score", "centroid", "radrnet", "score[variant=no_legacy]", "rdcnn", "dwcn", "coral"]
    assert sorted(labels, key=method_order) == ["rdcnn", "coral", "dwcn", "radrnet", "score", "centroid",
                                                "score[variant=no_legacy]"]


def test_each_score_variant_row_says_what_it_is_and_other_rows_get_no_note():
    from scorelm.methods.score.encoder import VARIANTS
    from scorelm.protocol.report import variant_notes

    labels = ["score", "coral"] + [f"score[variant={v}]" for v in VARIANTS if v != "full"]
    notes = variant_notes(labels)
    assert len(notes) == len(VARIANTS) - 1
    assert notes[-2].startswith("- `score[variant=non_selective]`: beyond the paper")
    assert notes[-1].startswith("- `score[variant=gru]`: beyond the paper")


def test_every_registered_method_beyond_the_papers_nine_has_a_note_and_the_centroid_is_a_sanity_floor():
    from scorelm.methods.registry import available, get
    from scorelm.protocol.report import PAPER_ORDER, variant_notes

    ours = {n for n in available() if get(n).__module__.startswith("scorelm.")}    # tests register toy methods
    assert {n for n in ours if get(n).note} == ours - set(PAPER_ORDER)
    notes = variant_notes(["centroid", "score", "score[variant=gru]", "centroid (quick)",
                           "raw_readout[variant=physical_only]"])
    assert notes[0].startswith("- `score[variant=gru]`")
    assert notes[1].startswith("- `centroid`: beyond the paper: a sanity floor")
    assert notes[2] == ("- `raw_readout[variant=physical_only]`: beyond the paper: the raw readout on the input "
                        "coordinates of SCORE's `physical_only` ablation, no encoder.") and len(notes) == 3


def test_a_reduced_profile_lists_each_setting_that_differs_from_the_paper_recipe():
    devs = recipe_deviations([_record("rdcnn", "rdcnn", "quick"), _record("rdcnn", "rdcnn", "quick")])
    assert list(devs) == ["rdcnn (quick)"]
    assert any(d.startswith("epochs: 6 (paper 60)") for d in devs["rdcnn (quick)"])


def test_paper_profile_runs_have_no_deviation_entry_and_nested_configs_are_flattened():
    devs = recipe_deviations([_record("rdcnn", "rdcnn", "paper"), _record("score", "score", "quick")])
    assert "rdcnn (paper)" not in devs
    assert any(d.startswith("pretrain.epochs:") for d in devs["score (quick)"])


def test_the_reduced_radrnet_profile_prints_its_architecture_deviations():
    devs = recipe_deviations([_record("radrnet", "radrnet", "quick")])["radrnet (quick)"]
    assert any(d.startswith("d_model:") for d in devs) and any(d.startswith("epochs:") for d in devs)


def _h(true, pred, rec):
    return {"10": {"true": true, "pred": pred, "recording": [rec] * len(true)}}


def test_the_label_curve_takes_its_all_window_endpoint_from_primary_records_when_the_sweep_had_none():
    from scorelm.protocol.report import label_rows

    def rec(exp, budget, target, pred):
        return {"method_label": "coral", "job": {"experiment": exp, "budget": budget, "resample": 0, "seed": 0,
                                                 "target": target, "method": "coral", "profile": "quick",
                                                 "overrides": []},
                "horizons": _h([1, 1], pred, target)}

    records = [rec("labels", 1, "vibration1", [1, 2]), rec("primary", None, "vibration1", [1, 1])]
    rows = {r["budget"]: r for r in label_rows(records)}
    assert set(rows) == {"1", "all (primary)"}
    assert rows["1"]["recall_10"][0] == 50.0 and rows["all (primary)"]["recall_10"][0] == 100.0
    # primary seeds that the label sweep did not run stay out of the endpoint
    other_seed = rec("primary", None, "vibration1", [2, 2])
    other_seed["job"]["seed"] = 1
    rows = {r["budget"]: r for r in label_rows(records + [other_seed])}
    assert rows["all (primary)"]["recall_10"][0] == 100.0
    # a sweep that has its own all-window jobs keeps them and ignores primary
    own = records + [rec("labels", None, "vibration1", [2, 2])]
    rows = {r["budget"]: r for r in label_rows(own)}
    assert set(rows) == {"1", "all"} and rows["all"]["recall_10"][0] == 0.0


def test_the_report_appends_the_language_tables_of_the_run(tmp_path):
    from scorelm.protocol.report import write_report

    (tmp_path / "run" / "language").mkdir(parents=True)
    (tmp_path / "run" / "jobs").mkdir()
    (tmp_path / "run" / "language" / "language_tables.md").write_text(
        "# Language results\n\n## Projector study\n\n| Score transform |\n|---|\n| raw |\n")
    text = write_report(tmp_path / "run").read_text()
    assert "## Language results" in text and "### Projector study" in text and "| raw |" in text


def test_the_report_appends_every_language_folder_with_its_recipe(tmp_path):
    import json

    from scorelm.protocol.report import write_report

    run = tmp_path / "run"
    (run / "jobs").mkdir(parents=True)
    for folder, updates, lr, cap in (("language", 30, 3e-4, 96), ("language_paper", 120, 5e-5, 384)):
        (run / folder).mkdir()
        (run / folder / "language_tables.md").write_text(f"# Language results\n\n## Backbone row\n\n| {folder} |\n")
        (run / folder / "maintenance_summary.json").write_text(json.dumps({
            "backbone": "smollm2", "train_config": {"lr": lr, "max_updates": None, "epochs": 2},
            "eval_config": {"max_new_tokens": cap}, "folds": {"0": {"checks": {"n_updates": updates}}}}))
    text = write_report(run).read_text()
    first, second = text.index("| language |"), text.index("| language_paper |")
    assert first < second
    assert "recipe: 30 updates per fold at lr 0.0003, 96-token answer cap" in text[:first]
    assert "recipe: 120 updates per fold at lr 5e-05, 384-token answer cap" in text[first:second]


def test_study_sections_kept_inside_the_run_are_appended_once_and_old_reports_are_not_studies(tmp_path):
    from scorelm.protocol.report import write_report

    run = tmp_path / "run"
    (run / "jobs").mkdir(parents=True)
    (run / "severity").mkdir()
    (run / "severity" / "severity.section.md").write_text("### Severity ordering\n")
    (run / "old_report").mkdir()
    (run / "old_report" / "report.md").write_text("# Results\n")
    (run / "old_report" / "stale.section.md").write_text("### Stale copy\n")
    text = write_report(run, tmp_path / "out").read_text()
    assert text.count("### Severity ordering") == 1 and "Stale copy" not in text
    (tmp_path / "out" / "severity.section.md").write_text("### Severity ordering (copied)\n")
    text = write_report(run, tmp_path / "out").read_text()
    assert "(copied)" in text and text.count("### Severity ordering") == 1


def test_methods_without_a_config_dataclass_or_unknown_to_the_registry_are_skipped():
    assert recipe_deviations([_record("centroid", "centroid", "quick"), _record("nope", "nope", "quick")]) == {}


def test_primary_means_use_only_seeds_that_cover_every_fold():
    from scorelm.protocol.report import primary_rows

    def rec(seed, target, pred):
        return {"method_label": "coral", "job": {"experiment": "primary", "budget": None, "resample": 0, "seed": seed,
                                                 "target": target, "method": "coral", "profile": "quick",
                                                 "overrides": []},
                "horizons": _h([1, 1], pred, target)}

    records = [rec(0, "vibration1", [1, 1]), rec(0, "yaw1", [2, 2]),     # seed 0: both folds, recall 50 %
               rec(1, "vibration1", [2, 2])]                             # seed 1: one fold only (0 % there)
    (row,) = primary_rows(records)
    assert row["seeds"] == 1 and row["folds"] == 2 and row["incomplete_seeds"] == [1]
    assert row["recall_10"] == (50.0, 0.0)


def test_a_methods_only_seed_is_incomplete_when_it_misses_folds_other_methods_cover(tmp_path):
    from scorelm.protocol.report import primary_rows

    def rec(method, seed, target, pred):
        return {"method_label": method, "job": {"experiment": "primary", "budget": None, "resample": 0, "seed": seed,
                                                "target": target, "method": method, "profile": "quick",
                                                "overrides": []},
                "horizons": _h([1, 1], pred, target)}

    records = [rec("coral", 0, "vibration1", [1, 1]), rec("coral", 0, "yaw1", [2, 2]),
               rec("darm", 0, "vibration1", [1, 1])]                   # darm: still running, one fold of two
    rows = {r["method"]: r for r in primary_rows(records)}
    assert rows["coral"]["seeds"] == 1 and rows["coral"]["recall_10"] == (50.0, 0.0)
    assert rows["darm"]["seeds"] == 0 and rows["darm"]["incomplete_seeds"] == [0] and "recall_10" not in rows["darm"]


def test_the_report_prints_a_row_without_complete_seeds_as_not_available(tmp_path):
    import json

    from scorelm.protocol.report import write_report

    (tmp_path / "jobs").mkdir()
    for i, (method, target) in enumerate([("coral", "vibration1"), ("coral", "blockage1"), ("darm", "vibration1")]):
        h = {"true": [1, 1], "pred": [1, 2], "recording": [target] * 2, "scores": [[0.1] * 5] * 2,
             "start_index": [0, 10]}
        rec = {"method_label": method, "key": f"k{i}", "done": True, "n_params": 10, "fit_seconds": 1.0,
               "job": {"experiment": "primary", "budget": None, "resample": 0, "seed": 0, "target": target,
                       "method": method, "profile": "quick", "overrides": []},
               "horizons": {"1": h, "10": h}}
        (tmp_path / "jobs" / f"k{i}.json").write_text(json.dumps(rec))
    text = write_report(tmp_path).read_text()
    assert "| darm | quick | 0 | 1 | n/a |" in text and "darm (seeds 0)" in text


def _score_rec(seed, target, pred):
    h = {"true": [1, 1], "pred": pred, "recording": [target] * 2, "scores": [[0.9, 0.1, 0.0, 0.0]] * 2}
    return {"method_label": "score", "job": {"experiment": "primary", "budget": None, "resample": 0, "seed": seed,
                                             "target": target, "method": "score", "profile": "quick", "overrides": []},
            "horizons": {"10": h}, "gaps": {"0.0": h, "0.25": h},
            "source_windows": {"scores": [[0.9, 0.1, 0.0, 0.0]] * 4}}


def test_selective_and_gap_tables_leave_out_a_seed_that_misses_folds_like_the_primary_table():
    from scorelm.protocol.report import gap_rows, selective_rows

    records = [_score_rec(0, "vibration1", [1, 1]), _score_rec(0, "yaw1", [2, 2]),   # seed 0 complete: recall 50 %
               _score_rec(1, "vibration1", [1, 1])]                                 # seed 1 has one fold only
    assert [r["seed"] for r in selective_rows(records)] == [0]
    assert selective_rows(records, method="raw_readout") == []
    rows = gap_rows(records)
    assert [(r["gap"], r["recall_10"], r["decisions_per_seed"]) for r in rows] == [(0.0, (50.0, 0.0), 4.0),
                                                                                  (25.0, (50.0, 0.0), 4.0)]


def test_selective_prediction_runs_for_the_raw_readout_and_skips_a_seed_without_source_window_scores():
    from scorelm.protocol.report import selective_rows

    def raw(seed, target, pred, keep=True):
        r = _score_rec(seed, target, pred)
        r["method_label"] = r["job"]["method"] = "raw_readout"
        if not keep:
            del r["source_windows"]
        return r

    records = [raw(0, "vibration1", [1, 1]), raw(0, "yaw1", [2, 2]), raw(1, "vibration1", [1, 1]),
               raw(1, "yaw1", [2, 2], keep=False), _score_rec(0, "vibration1", [1, 1]), _score_rec(0, "yaw1", [2, 2])]
    (row,) = selective_rows(records, method="raw_readout")
    assert (row["method"], row["seed"], row["coverage"], row["recordings_accepted"]) == ("raw_readout", 0, 100.0, 2)
    assert row["selective_recall"] == 50.0
    assert [r["method"] for r in selective_rows(records)] == ["score"]


def test_label_curve_means_leave_out_a_seed_that_misses_folds():
    from scorelm.protocol.report import label_rows

    def rec(seed, target, pred):
        return {"method_label": "coral", "job": {"experiment": "labels", "budget": 1, "resample": 0, "seed": seed,
                                                 "target": target, "method": "coral", "profile": "quick",
                                                 "overrides": []},
                "horizons": _h([1, 1], pred, target)}

    records = [rec(0, "vibration1", [1, 1]), rec(0, "yaw1", [2, 2]),     # seed 0: both folds, recall 50 %
               rec(1, "vibration1", [2, 2])]                             # seed 1: one fold only
    (row,) = label_rows(records)
    assert row["recall_10"] == (50.0, 0.0) and row["folds"] == 2
    assert row["seeds"] == [0]                                           # the incomplete seed is not counted


def test_a_resample_that_ran_only_some_folds_stays_out_of_the_label_curve_but_a_budget_skip_does_not():
    from scorelm.protocol.report import label_rows

    def rec(resample, target, pred, budget=1, skipped=False):
        r = {"method_label": "coral", "job": {"experiment": "labels", "budget": budget, "resample": resample,
                                              "seed": 0, "target": target, "method": "coral", "profile": "quick",
                                              "overrides": []}}
        if skipped:
            r["skipped"] = "too few windows"
        else:
            r["horizons"] = _h([1, 1], pred, target)
        return r

    records = [rec(0, "vibration1", [1, 1]), rec(0, "yaw1", [2, 2]),      # resample 0: both folds, 50 %
               rec(1, "vibration1", [1, 1]),                              # resample 1: still running (100 % so far)
               rec(0, "vibration1", [1, 1], budget=20), rec(0, "yaw1", None, budget=20, skipped=True)]
    rows = {r["budget"]: r for r in label_rows(records)}
    assert rows["1"]["recall_10"] == (50.0, 0.0) and rows["1"]["resamples"] == 1
    assert rows["20"]["recall_10"] == (100.0, 0.0) and rows["20"]["skipped_folds"] == ["yaw1"]


def _variant_rec(label, seed, target, pred, profile="paper"):
    over = [["variant", label.split("=")[1].rstrip("]")]] if "[" in label else []
    return {"method_label": label, "job": {"experiment": "primary", "budget": None, "resample": 0, "seed": seed,
                                           "target": target, "method": "score", "profile": profile,
                                           "overrides": over},
            "horizons": _h([1, 1, 1, 1], pred, target)}


def test_a_variant_is_paired_with_full_score_only_on_the_folds_and_seeds_both_ran():
    from scorelm.protocol.report import paired_variant_rows

    full = [_variant_rec("score", 0, "vibration1", [1, 1, 1, 1]), _variant_rec("score", 0, "yaw1", [1, 1, 2, 2]),
            _variant_rec("score", 1, "vibration1", [2, 2, 2, 2])]
    gru = [_variant_rec("score[variant=gru]", 0, "vibration1", [1, 1, 2, 2]),      # 50 vs 100: a loss
           _variant_rec("score[variant=gru]", 0, "yaw1", [1, 1, 2, 2]),            # 50 vs 50: a tie
           _variant_rec("score[variant=gru]", 1, "vibration1", [1, 2, 2, 2]),      # 25 vs 0: a win
           _variant_rec("score[variant=gru]", 2, "vibration1", [1, 1, 1, 1]),      # no full seed 2: unpaired
           _variant_rec("score[variant=gru]", 1, "yaw1", [1, 1, 1, 1], "quick")]    # other profile: unpaired
    (row,) = paired_variant_rows(full + gru)
    assert (row["method"], row["pairs"], row["seeds"], row["folds"]) == ("score[variant=gru]", 3, [0, 1], 2)
    assert (row["wins"], row["ties"], row["losses"]) == (1, 1, 1)
    assert row["variant"] == 125 / 3 and row["full"] == 50.0
    assert row["difference"][0] == (-50 + 0 + 25) / 3


def test_a_raw_readout_variant_is_paired_with_the_full_raw_readout_not_with_score():
    from scorelm.protocol.report import paired_variant_rows

    def raw(label, pred):
        r = _variant_rec(label, 0, "vibration1", pred)
        r["job"]["method"] = "raw_readout"
        return r

    records = [_variant_rec("score", 0, "vibration1", [1, 1, 1, 1]), raw("raw_readout", [1, 1, 2, 2]),
               raw("raw_readout[variant=physical_only]", [1, 1, 1, 2])]
    assert paired_variant_rows(records, base="score") == []
    (row,) = paired_variant_rows(records)
    assert (row["method"], row["variant"], row["full"], row["wins"]) == ("raw_readout[variant=physical_only]", 75.0,
                                                                        50.0, 1)


def test_the_encoder_contrast_pairs_each_input_set_with_the_raw_readout_on_the_same_coordinates_by_fault():
    from scorelm.protocol.report import encoder_contrast_rows

    def rec(label, seed, target, true, pred):
        r = _variant_rec(label, seed, target, pred)
        r["job"]["method"] = label.split("[")[0]
        r["horizons"] = _h([true] * len(pred), pred, target)
        return r

    records = [rec("score", 0, "vibration1", 1, [1, 1, 1, 1]), rec("raw_readout", 0, "vibration1", 1, [1, 1, 2, 2]),
               rec("score", 0, "degradation2", 4, [3, 3, 3, 3]), rec("raw_readout", 0, "degradation2", 4, [4, 4, 4, 3]),
               rec("raw_readout", 1, "degradation2", 4, [4, 4, 4, 4]),              # no SCORE seed 1: unpaired
               rec("score[variant=physical_only]", 0, "yaw1", 2, [2, 2, 1, 1]),
               rec("raw_readout[variant=physical_only]", 0, "yaw1", 2, [2, 2, 2, 2]),
               rec("score[variant=gru]", 0, "vibration1", 1, [1, 1, 1, 1]),          # no raw-readout twin
               rec("score[variant=temporal_only]", 0, "vibration1", 1, [1, 1, 1, 1])]   # its twin never ran
    full, phys = encoder_contrast_rows(records)
    assert (full["variant"], full["pairs"], full["seeds"], full["encoder"], full["control"]) == ("full", 2, [0], 50.0,
                                                                                                 62.5)
    assert full["by_fault"] == {"vibration": (100.0, 50.0, 1), "degradation": (0.0, 75.0, 1)}
    assert (full["wins"], full["ties"], full["losses"]) == (1, 0, 1) and full["difference"][0] == -12.5
    assert (phys["variant"], phys["pairs"], phys["by_fault"]) == ("physical_only", 1, {"misalignment": (50.0, 100.0, 1)})


def test_the_encoder_contrast_pairs_within_a_profile_when_a_method_ran_two():
    from scorelm.protocol.report import encoder_contrast_rows

    def rec(label, profile, pred):
        r = _variant_rec(label, 0, "vibration1", pred, profile)
        r["job"]["method"] = label
        return r

    records = [rec("score", "quick", [1, 1, 2, 2]), rec("score", "paper", [1, 1, 1, 1]),
               rec("raw_readout", "quick", [2, 2, 2, 2])]
    (row,) = encoder_contrast_rows(records)           # the quick SCORE row pairs with the quick raw readout
    assert (row["profile"], row["pairs"], row["encoder"], row["control"]) == ("quick", 1, 50.0, 0.0)


def test_the_report_prints_the_encoder_contrast_table_when_score_and_the_raw_readout_share_jobs(tmp_path):
    import json

    from scorelm.protocol.report import write_report

    jobs = tmp_path / "run" / "jobs"
    jobs.mkdir(parents=True)
    for i, (label, pred) in enumerate([("score", [1, 1, 1, 1]), ("raw_readout", [1, 1, 2, 2])]):
        r = _variant_rec(label, 0, "vibration1", pred)
        r["job"]["method"] = label
        r.update({"done": True, "key": f"k{i}", "classes": [1, 2, 3, 4], "fit_seconds": 1.0})
        (jobs / f"k{i}.json").write_text(json.dumps(r))
    text = write_report(tmp_path / "run", tmp_path / "out").read_text()
    assert "the encoder against its own inputs" in text
    line = next(x for x in text.splitlines() if x.startswith("| all coordinates"))
    assert "100.00" in line and "50.00" in line and "100.0 / 50.0 (1)" in line
    assert (tmp_path / "out" / "encoder_contrast.csv").exists()


def test_over_complete_seeds_the_paired_difference_equals_the_difference_of_the_primary_rows():
    from scorelm.protocol.report import paired_variant_rows, primary_rows

    preds = {("score", "vibration1"): [1, 1, 1, 2], ("score", "yaw1"): [2, 2, 2, 1],
             ("score[variant=no_legacy]", "vibration1"): [1, 2, 2, 2],
             ("score[variant=no_legacy]", "yaw1"): [1, 1, 1, 2]}
    flip = {1: 2, 2: 1}                                     # seed 1 gets the other decision on every window
    records = [_variant_rec(label, s, t, p if s == 0 else [flip[x] for x in p]) for (label, t), p in preds.items()
               for s in (0, 1)]
    rows = {r["method"]: r for r in primary_rows(records)}
    (paired,) = paired_variant_rows(records)
    expected = rows["score[variant=no_legacy]"]["recall_10"][0] - rows["score"]["recall_10"][0]
    assert abs(paired["difference"][0] - expected) < 1e-9 and paired["pairs"] == 4


def test_the_report_says_which_code_computed_each_rows_records(tmp_path):
    from scorelm.protocol.report import code_lines

    def rec(method, code):
        r = {"method_label": method, "job": {"experiment": "primary", "budget": None, "method": method}, "horizons": {}}
        if code is not None:
            r["code"] = code
        return r

    a, b = "a" * 40, "b" * 40
    records = [rec("rdcnn", {"commit": a, "modified": False}), rec("rdcnn", {"commit": b, "modified": True}),
               rec("rdcnn", None), rec("score", {"commit": "unknown", "modified": None}), rec("score", {"commit": a})]
    assert code_lines(records) == ["- rdcnn: aaaaaaaa x1, bbbbbbbb (modified) x1, not recorded x1",
                                   "- score: aaaaaaaa x1, unknown x1"]


def test_a_derived_setting_that_differs_is_printed_too_dddg_quick_has_one_warm_up_epoch():
    devs = recipe_deviations([_record("dddg", "dddg", "quick")])["dddg (quick)"]
    assert "warmup_epochs: 1 (paper 41)" in devs
    assert any(d.startswith("epochs: 3 (paper 100)") for d in devs)


def test_a_missing_run_folder_is_refused_by_name_and_one_without_jobs_says_so(tmp_path):
    import pytest

    from scorelm.protocol.report import write_report

    with pytest.raises(FileNotFoundError, match="nowhere: no such folder"):
        write_report(tmp_path / "nowhere", tmp_path / "out")
    assert not (tmp_path / "out").exists()
    (tmp_path / "empty").mkdir()
    assert "0 job records from" in write_report(tmp_path / "empty", tmp_path / "out").read_text()
    assert "(it has no jobs/ folder)" in (tmp_path / "out" / "report.md").read_text()
    (tmp_path / "empty" / "jobs").mkdir()
    assert "no jobs/ folder" not in write_report(tmp_path / "empty", tmp_path / "out").read_text()


def test_the_fold_table_averages_every_seed_that_ran_a_fold_incomplete_ones_included(tmp_path):
    import json

    from scorelm.protocol.report import fold_rows, write_report

    def rec(method, target, seed, pred):
        fault = {"vibration1": 1, "blockage1": 3}[target]
        h = {"true": [fault, fault], "pred": pred, "recording": [target] * 2, "scores": [[0.1] * 5] * 2}
        return {"method_label": method, "key": f"{method}{target}{seed}", "done": True, "n_params": 10,
                "fit_seconds": 1.0, "horizons": {"1": h, "10": h},
                "job": {"experiment": "primary", "budget": None, "resample": 0, "seed": seed, "target": target,
                        "method": method, "profile": "quick", "overrides": []}}

    records = [rec("coral", "vibration1", 0, [1, 1]), rec("coral", "vibration1", 1, [1, 2]),
               rec("coral", "blockage1", 0, [2, 2]), rec("darm", "blockage1", 0, [3, 1])]
    folds, rows = fold_rows(records)
    assert folds == ["vibration1", "blockage1"]                       # the run's folds, in the recordings' order
    by = {r["method"]: r["folds"] for r in rows}
    assert by["coral"] == {"vibration1": (75.0, 2), "blockage1": (0.0, 1)}   # seed 1 ran one fold only: it counts
    assert by["darm"] == {"blockage1": (50.0, 1)}
    (tmp_path / "jobs").mkdir()
    for r in records:
        (tmp_path / "jobs" / f"{r['key']}.json").write_text(json.dumps(r))
    text = write_report(tmp_path).read_text()
    assert "| coral | quick | 75.0 (2) | 0.0 (1) |" in text and "| darm | quick |  | 50.0 (1) |" in text


def _ran(method, label, profile, config):
    return {**_record(method, label, profile), "config": {"name": method, "profile": profile, **config}}


def test_deviations_are_those_of_the_recipe_a_record_stores_not_the_registrys_current_one():
    from dataclasses import asdict

    from scorelm.methods import registry

    quick = asdict(registry.create("dddg", profile="quick").config)
    older = {**quick, "epochs": 2}                     # the earlier quick recipe: two epochs, no warm-up epoch
    devs = recipe_deviations([_ran("dddg", "dddg", "quick", older)])["dddg (quick)"]
    assert "epochs: 2 (paper 100)" in devs and "warmup_epochs: 0 (paper 41)" in devs   # derived from what ran
    same = recipe_deviations([_ran("dddg", "dddg", "quick", quick)])
    assert same == recipe_deviations([_record("dddg", "dddg", "quick")])           # stored = current: no change


def test_records_of_one_label_that_ran_two_recipes_get_an_entry_each_with_their_counts():
    from dataclasses import asdict

    from scorelm.methods import registry

    quick = asdict(registry.create("rdcnn", profile="quick").config)
    recs = [_ran("rdcnn", "rdcnn", "quick", quick)] * 2 + [_ran("rdcnn", "rdcnn", "quick", {**quick, "epochs": 9})]
    devs = recipe_deviations(recs)
    assert sorted(devs) == ["rdcnn (quick, recipe 1 of 2, 2 records)", "rdcnn (quick, recipe 2 of 2, 1 records)"]
    assert any(d.startswith("epochs: 9 (paper 60)") for d in devs["rdcnn (quick, recipe 2 of 2, 1 records)"])


def test_a_stored_score_recipe_with_its_nested_pretraining_config_is_rebuilt_and_compared():
    from scorelm.methods import registry

    stored = registry.create("score", profile="quick").config.to_dict()
    devs = recipe_deviations([_ran("score", "score", "quick", stored)])["score (quick)"]
    assert devs == recipe_deviations([_record("score", "score", "quick")])["score (quick)"]
    assert any(d.startswith("pretrain.epochs:") for d in devs)


def test_records_without_a_stored_recipe_do_not_add_one_where_their_group_stores_its_own():
    from dataclasses import asdict

    from scorelm.methods import registry

    ran = {**asdict(registry.create("dddg", profile="quick").config), "epochs": 2}
    devs = recipe_deviations([_ran("dddg", "dddg", "quick", ran), _record("dddg", "dddg", "quick")])
    assert list(devs) == ["dddg (quick)"] and "epochs: 2 (paper 100)" in devs["dddg (quick)"]


def test_a_stored_recipe_the_config_class_no_longer_takes_is_compared_as_stored():
    from dataclasses import asdict

    from scorelm.methods import registry

    gone = {**asdict(registry.create("rdcnn", profile="quick").config), "a_removed_setting": 4}
    devs = recipe_deviations([_ran("rdcnn", "rdcnn", "quick", gone)])["rdcnn (quick)"]
    assert "a_removed_setting: 4 (paper None)" in devs and any(d.startswith("epochs: 6 (paper 60)") for d in devs)


def test_the_mean_fit_time_column_averages_the_recorded_seconds_of_every_sitting_of_a_resumed_fit():
    from scorelm.protocol.report import primary_rows

    def rec(target, **fit):
        h = {"true": [1, 1], "pred": [1, 1], "recording": [target] * 2, "scores": [[0.1] * 5] * 2}
        return {"method_label": "coral", "key": target, "done": True, "n_params": 10, **fit,
                "job": {"experiment": "primary", "budget": None, "resample": 0, "seed": 0, "target": target,
                        "method": "coral", "profile": "quick", "overrides": []},
                "horizons": {"10": h}}
    rows = primary_rows([rec("vibration1", fit_seconds=100.0),
                         rec("blockage1", fit_seconds=20.0, fit_seconds_earlier=280.0, fit_seconds_total=300.0)])
    assert rows[0]["fit_seconds"] == 200.0            # not (100 + 20) / 2: the resumed fit ran 300 s in all


def test_the_mean_fit_cpu_column_averages_the_records_whose_recorded_cpu_seconds_are_whole_and_counts_them():
    from scorelm.protocol.report import _cpu_cell, primary_rows

    def rec(target, **fit):
        h = {"true": [1, 1], "pred": [1, 1], "recording": [target] * 2, "scores": [[0.1] * 5] * 2}
        return {"method_label": "coral", "key": target, "done": True, "n_params": 10, "fit_seconds": 1.0, **fit,
                "job": {"experiment": "primary", "budget": None, "resample": 0, "seed": 0, "target": target,
                        "method": "coral", "profile": "quick", "overrides": []},
                "horizons": {"10": h}}
    rows = primary_rows([rec("vibration1", fit_cpu_seconds=60.0),
                         rec("blockage1", fit_cpu_seconds=10.0, fit_resumed_from_epoch=3, fit_cpu_seconds_total=100.0),
                         rec("vibration2", fit_cpu_seconds=5.0, fit_resumed_from_epoch=3),    # earlier CPU unknown
                         rec("blockage2")])                                                    # before CPU was kept
    assert rows[0]["fit_cpu_seconds"] == 80.0 and _cpu_cell(rows[0]) == "80.0 (2)"
    assert _cpu_cell(primary_rows([rec("vibration1")])[0]) == "n/a"


def test_every_variant_a_method_runs_has_a_note_and_an_unregistered_or_undescribed_row_gets_none():
    from scorelm.methods.registry import available, get
    from scorelm.protocol.report import row_note

    for name in available():
        for v in get(name).variants:
            assert row_note(f"{name}[variant={v}] (quick)"), (name, v)
    assert row_note("score") is None and row_note("score[variant=nope]") is None
    assert row_note("gone_method[variant=gru]") is None
    assert row_note("score[variant=gru,channels=(16, 32)]") is None          # an override value with a comma
    assert row_note("raw_readout[variant=only_rx_spread]").endswith("`rx_spread`, no encoder")


def test_a_method_label_parses_back_into_its_name_and_overrides():
    import pytest

    from scorelm.protocol.sweep import Job, parse_label

    job = Job("score", "vibration1", 0, overrides=(("variant", "gru"), ("epochs", 3)))
    assert parse_label(job.method_label) == ("score", {"variant": "gru", "epochs": "3"})
    assert parse_label("coral") == ("coral", {})
    for bad in ("score[variant=gru", "score[gru]", "score[=x]"):
        with pytest.raises(ValueError, match="not a method label"):
            parse_label(bad)


def test_a_row_run_with_a_changed_recipe_says_which_setting_and_the_papers_value():
    from scorelm.protocol.report import row_note

    assert row_note("score[ssl_weight=0.0]") == "beyond the paper: the recipe changed to ssl_weight=0.0 (paper 0.1)"
    note = row_note("score[variant=physical_only,ssl_weight=0.0] (paper)")
    assert note.endswith("; beyond the paper: the recipe changed to ssl_weight=0.0 (paper 0.1)")
    assert note.startswith(row_note("score[variant=physical_only]"))
