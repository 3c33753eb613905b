"""SCORE through the real protocol on the ci campaign: determinism and target exclusion."""

from scorelm.protocol.sweep import Job, SweepContext, run_job


def test_same_seed_gives_the_same_predictions_on_the_ci_profile(ci_tokens, tmp_path):
    a = run_job(Job("score", "vibration1", 0, "ci"), SweepContext(ci_tokens, tmp_path / "a", horizons=(1, 10)))
    b = run_job(Job("score", "vibration1", 0, "ci"), SweepContext(ci_tokens, tmp_path / "b", horizons=(1, 10)))
    assert a["horizons"]["10"]["scores"] == b["horizons"]["10"]["scores"]
    assert a["horizons"]["1"]["pred"] == b["horizons"]["1"]["pred"]
    assert a["n_params"] == 39_520
    assert a["config_hash"] == b["config_hash"]


def test_score_fold_never_reads_the_target_and_outputs_no_healthy(ci_tokens, tmp_path):
    rec = run_job(Job("score", "blockage2", 1, "ci"), SweepContext(ci_tokens, tmp_path, horizons=(10,)))
    h = rec["horizons"]["10"]
    assert set(h["recording"]) == {"blockage2"}
    assert 0 not in h["pred"]
    assert rec["source_windows"]["recording"] and "blockage2" not in set(rec["source_windows"]["recording"])


def test_report_draws_the_tsne_before_and_after_encoding(ci_tokens, tmp_path):
    from scorelm.protocol.report import write_report

    rec = run_job(Job("score", "blockage1", 0, "ci", keep_embeddings=True, gaps=True),
                  SweepContext(ci_tokens, tmp_path, horizons=(1, 10)))
    e = rec["embeddings"]
    assert len(e["source"]["before"][0]) == 566 and len(e["source"]["after"][0]) == 128
    assert len(e["target"]["after"]) == len(e["target_labels"]) > 0
    assert set(rec["gaps"]) == {"0.00", "0.05", "0.10", "0.25"}
    md = write_report(tmp_path)
    assert (md.parent / "tsne.png").exists()
    assert "selective" in md.read_text().lower()


def test_label_budget_jobs_reuse_the_folds_label_free_pretraining(ci_tokens, tmp_path):
    ctx = SweepContext(ci_tokens, tmp_path, horizons=(10,))
    primary = run_job(Job("score", "vibration2", 0, "ci"), ctx)
    assert len(list((tmp_path / "encoder_cache").glob("*.safetensors"))) == 1
    again = run_job(Job("score", "vibration2", 0, "ci", budget=None, experiment="labels"), ctx)
    assert again["horizons"]["10"]["scores"] == primary["horizons"]["10"]["scores"]
    one = run_job(Job("score", "vibration2", 0, "ci", budget=1, experiment="labels"), ctx)
    assert one["n_train_windows"] == 5
    assert len(list((tmp_path / "encoder_cache").glob("*.safetensors"))) == 1
