"""Shared fixtures: a small simulated ci campaign run once per test session through the real front end."""
from __future__ import annotations

import pytest

from scorelm.pipeline import extract_tokens, load_campaign, write_campaign

SUBSET = ["healthy", "vibration1", "vibration2", "misalignment1", "blockage1", "blockage2", "degradation1"]


@pytest.fixture(scope="session")
def ci_campaign(tmp_path_factory):
    root = tmp_path_factory.mktemp("ci_campaign")
    write_campaign(root / "campaign", "ci", seed=0, recordings=SUBSET)
    return root / "campaign"


@pytest.fixture(scope="session")
def ci_tokens(ci_campaign, tmp_path_factory):
    out = tmp_path_factory.mktemp("ci_tokens")
    extract_tokens(load_campaign(ci_campaign), out, workers=2)
    return out


@pytest.fixture(scope="session")
def ci_subset():
    return list(SUBSET)


@pytest.fixture(scope="session")
def tiny_backbone_dir(tmp_path_factory):
    """A tiny Llama backbone saved as a Hugging Face folder (weights, tokenizer, chat template), loadable
    by ``--backbone PATH`` like any local model."""
    from scorelm.language.backbone import tiny_backbone
    from scorelm.language.qa_data import corpus_texts

    tiny = tiny_backbone(corpus_texts(), d_model=32, n_layers=1)
    folder = tmp_path_factory.mktemp("tiny_backbone") / "backbone"
    tiny.model.save_pretrained(folder)
    tiny.tokenizer.save_pretrained(folder)
    return folder
