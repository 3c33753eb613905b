"""The detector-settings study: runs on tokens of other detector settings against the paper's."""
import json

import pytest
from typer.testing import CliRunner

from scorelm.cli import app
from scorelm.errors import DataError
from scorelm.pipeline import extract_tokens, load_campaign
from scorelm.dsp.frontend import FrontEndConfig
from scorelm.protocol.detector_study import STUDY_TITLE, run_detector_study

runner = CliRunner()
LABEL = "score[variant=physical_only]"


@pytest.fixture(scope="module")
def study(ci_campaign, ci_tokens, tmp_path_factory):
    root = tmp_path_factory.mktemp("detector")
    strict = root / "strict_tokens"
    extract_tokens(load_campaign(ci_campaign), strict, workers=1, fe_config=FrontEndConfig(threshold_db=30.0))
    for name, tokens in (("paper", ci_tokens), ("strict", strict)):
        res = runner.invoke(app, ["evaluate", "--tokens", str(tokens), "--out", str(root / name), "--profile", "ci",
                                  "--methods", "score", "--seeds", "0", "--experiments", "ablations",
                                  "--variants", "physical_only", "--folds", "vibration1,blockage1"])
        assert res.exit_code == 0, res.output
    return root, ci_tokens, strict


def test_rows_carry_each_runs_detector_settings_and_the_paper_row_comes_first(study):
    root, paper_tokens, strict_tokens = study
    s = run_detector_study([("paper", root / "paper", paper_tokens), ("strict", root / "strict", strict_tokens)],
                           LABEL, [0], root / "out")
    paper, strict = s["rows"]
    assert paper["settings"] == {} and strict["settings"] == {"threshold_db": 30.0}
    assert strict["mean_peaks"] < paper["mean_peaks"] and paper["seeds"] == strict["seeds"] == 1
    assert paper["data_identity"] != strict["data_identity"]
    section = (root / "out" / "detector.section.md").read_text()
    assert STUDY_TITLE in section and "threshold_db=30.0" in section and "paper (12 dB" in section
    assert json.loads((root / "out" / "detector.json").read_text())["rows"][1]["name"] == "strict"


def test_a_run_paired_with_the_wrong_tokens_is_refused(study):
    root, paper_tokens, strict_tokens = study
    with pytest.raises(DataError, match="do not belong to the tokens"):
        run_detector_study([("paper", root / "paper", strict_tokens)], LABEL, [0], root / "bad")
    with pytest.raises(DataError, match="no primary records"):
        run_detector_study([("paper", root / "paper", paper_tokens)], LABEL, [7], root / "bad")
    assert not (root / "bad").exists()


def test_the_command_writes_the_section_and_rejects_a_malformed_entry(study):
    root, paper_tokens, strict_tokens = study
    res = runner.invoke(app, ["detector-study", "--entry", f"paper={root / 'paper'},{paper_tokens}",
                              "--entry", f"strict={root / 'strict'},{strict_tokens}", "--seeds", "0",
                              "--out", str(root / "cli")])
    assert res.exit_code == 0, res.output
    assert STUDY_TITLE in res.output and (root / "cli" / "detector.json").is_file()
    bad = runner.invoke(app, ["detector-study", "--entry", f"paper={root / 'paper'}", "--out", str(root / "x")])
    assert bad.exit_code != 0 and "NAME=RUN_DIR,TOKEN_DIR" in bad.output


def test_the_device_order_setting_is_read_from_the_stores_and_a_paper_store_reads_as_paper(ci_tokens):
    from dataclasses import replace

    from scorelm.io.stores import load_frameset
    from scorelm.protocol.detector_study import detector_settings

    frames = load_frameset(ci_tokens)
    assert detector_settings(frames) == {}
    fixed = replace(frames, meta={**frames.meta, "frontend": json.dumps(FrontEndConfig(device_order="fixed").to_dict())})
    assert detector_settings(fixed) == {"device_order": "fixed"}
