import pytest
import torch

from scorelm.errors import DataError
from scorelm.language.projector import ProjectorConfig, ScoreProjector
from scorelm.language.prompts import (IGNORE_INDEX, PLACEHOLDER, check_prompt_clean, encode_answer,
                                      encode_prompt, splice)
from scorelm.language.qa_data import (DIAGNOSIS_QUESTIONS, EVAL_QUESTIONS, GUIDANCE, TRAIN_QUESTIONS)
from scorelm.recordings import FAULT_NAMES


def test_soft_tokens_sit_at_the_placeholder_and_equal_the_projector_output(tiny):
    tok = tiny.tokenizer
    p = encode_prompt(tok, EVAL_QUESTIONS[0])
    proj = ScoreProjector(ProjectorConfig(tiny.d_model))
    soft = proj(torch.tensor([[0.7, -0.1, 0.2, 0.0]]))[0]
    sp = splice(tiny.embed, p, soft)
    a, b = sp.soft_span
    assert (a, b) == (len(p.prefix), len(p.prefix) + 5)
    assert torch.equal(sp.embeds[0, a:b], soft)
    assert torch.equal(sp.embeds[0, :a], tiny.embed(torch.tensor([p.prefix]))[0])
    assert torch.equal(sp.embeds[0, b:], tiny.embed(torch.tensor([p.suffix]))[0])
    # the placeholder splits the user turn: the text before it ends the user header, after it holds the question
    before, after = p.text.split(PLACEHOLDER)
    squash = lambda t: "".join(t.split())
    assert squash(tok.decode(list(p.prefix))).endswith(squash(before)[-20:])
    assert squash(after).startswith(squash(tok.decode(list(p.suffix), skip_special_tokens=True))[:20])
    assert "assistant" in tok.decode(list(p.suffix))


def test_labels_mask_everything_but_the_answer_tokens(tiny):
    tok = tiny.tokenizer
    q = TRAIN_QUESTIONS[1]
    p = encode_prompt(tok, q)
    ans = encode_answer(tok, q, GUIDANCE[3])
    sp = splice(tiny.embed, p, torch.zeros(5, tiny.d_model), ans)
    lab = sp.labels[0]
    n_prompt = len(p.prefix) + 5 + len(p.suffix)
    assert bool((lab[:n_prompt] == IGNORE_INDEX).all())
    assert lab[n_prompt:].tolist() == list(ans)
    assert ans[-1] == tok.eos_token_id and "blockage" in tok.decode(list(ans))


def test_no_prompt_carries_a_fault_label_answer_or_number(tiny):
    for q in TRAIN_QUESTIONS + EVAL_QUESTIONS + DIAGNOSIS_QUESTIONS:
        text = encode_prompt(tiny.tokenizer, q).text.lower()
        assert not any(name in text for name in FAULT_NAMES)
        assert not any(ch.isdigit() for ch in text)
        assert not any(g.lower()[:40] in text for g in GUIDANCE.values())


@pytest.mark.parametrize("bad", ["Is it blockage?", "The radar is misaligned, right?", "Score 0.8 for slot one"])
def test_questions_leaking_a_label_or_measurement_are_refused(bad):
    with pytest.raises(DataError):
        check_prompt_clean(bad)
