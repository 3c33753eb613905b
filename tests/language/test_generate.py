import numpy as np
import pytest
import torch

from scorelm.language.generate import generate_answer, greedy_reference, prompt_logits
from scorelm.language.projector import ProjectorConfig
from scorelm.language.qa_data import EVAL_QUESTIONS
from scorelm.language.train import LMTrainConfig, train_interface

R = np.array([0.8, -0.1, 0.05, 0.2], dtype=np.float32)


@pytest.fixture()
def iface(tiny, pairs):
    cfg = LMTrainConfig(epochs=1, lr=3e-3, max_updates=3, grad_accum=2)
    return train_interface(tiny, pairs, ProjectorConfig(tiny.d_model, hidden=(16, 32)), cfg, "g")


def test_greedy_generation_is_deterministic_and_matches_the_uncached_twin(iface):
    a = generate_answer(iface, R, EVAL_QUESTIONS[0], max_new_tokens=10)
    b = generate_answer(iface, R, EVAL_QUESTIONS[0], max_new_tokens=10)
    ref = greedy_reference(iface, R, EVAL_QUESTIONS[0], max_new_tokens=10)
    assert a.token_ids == b.token_ids == ref.token_ids and a.text == b.text


def test_answers_reaching_the_cap_are_kept_and_flagged(iface):
    a = generate_answer(iface, R, EVAL_QUESTIONS[1], max_new_tokens=3)
    if a.token_ids[-1] not in iface.backbone.stop_token_ids():
        assert a.capped and a.n_new_tokens == 3


def test_a_stop_token_ends_the_answer_without_the_cap_flag(iface, monkeypatch):
    first = generate_answer(iface, R, EVAL_QUESTIONS[1], max_new_tokens=1).token_ids[0]
    monkeypatch.setattr(type(iface.backbone), "stop_token_ids", lambda self: [first])
    a = generate_answer(iface, R, EVAL_QUESTIONS[1], max_new_tokens=5)
    assert a.n_new_tokens == 1 and not a.capped and a.text == ""


def test_lora_removed_control_uses_the_same_projector_but_not_the_adapters(iface):
    with_lora = prompt_logits(iface, R, EVAL_QUESTIONS[2], adapters=True)
    without = prompt_logits(iface, R, EVAL_QUESTIONS[2], adapters=False)
    assert not torch.allclose(with_lora, without)
    # after the control, adapters are active again
    assert torch.equal(prompt_logits(iface, R, EVAL_QUESTIONS[2], adapters=True), with_lora)
    a = generate_answer(iface, R, EVAL_QUESTIONS[2], max_new_tokens=4, adapters=False)
    assert a.adapters is False


def test_different_scores_change_the_conditioning(iface):
    other = np.array([-0.2, 0.1, 0.9, -0.3], dtype=np.float32)
    assert not torch.allclose(prompt_logits(iface, R, EVAL_QUESTIONS[0]), prompt_logits(iface, other, EVAL_QUESTIONS[0]))
