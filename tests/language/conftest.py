import numpy as np
import pytest

from scorelm.language.backbone import tiny_backbone
from scorelm.language.qa_data import ScoredWindow, build_training_pairs, corpus_texts


@pytest.fixture()
def tiny():
    """A fresh tiny Llama backbone with a word-level tokenizer over the interface's texts."""
    return tiny_backbone(corpus_texts(), d_model=32, n_layers=1)


def make_windows(n_per_fault=2, recording="vibration1", fold=0, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for f in range(1, 5):
        for i in range(n_per_fault):
            s = rng.uniform(-0.3, 0.3, 4)
            s[f - 1] = 0.8
            out.append(ScoredWindow(f"{f}-{i}", recording, fold, f, f, s, (10 * f + i,)))
    return out


@pytest.fixture()
def pairs():
    return build_training_pairs(make_windows(1))
