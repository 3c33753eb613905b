import numpy as np
import pytest
import torch

from scorelm.language.backbone import BACKBONES, BackboneUnavailable, load_backbone, tiny_llama


def test_registry_lists_the_papers_backbones_and_the_offline_default():
    assert {"qwen3.5-4b", "phi-4-mini-instruct", "ministral-3-3b-instruct-2512", "granite-4.2-3b",
            "smollm2"} <= set(BACKBONES)
    assert BACKBONES["qwen3.5-4b"].template_kwargs() == {"enable_thinking": False}


def test_missing_weights_fail_with_a_clear_message(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    with pytest.raises(BackboneUnavailable, match="not available on this machine"):
        load_backbone(str(tmp_path / "no-such-owner") + "/no-such-model")


def test_tiny_llama_is_frozen():
    m = tiny_llama(50, d_model=16, n_layers=1)
    assert not any(p.requires_grad for p in m.parameters()) and not m.training


@pytest.mark.slow
def test_real_smollm2_backbone_templates_and_generates_with_soft_tokens():
    from scorelm.language.generate import generate_answer
    from scorelm.language.projector import ProjectorConfig, ScoreProjector
    from scorelm.language.prompts import encode_prompt
    from scorelm.language.qa_data import EVAL_QUESTIONS
    from scorelm.language.train import LanguageInterface, LMTrainConfig

    try:
        bb = load_backbone("smollm2")
    except BackboneUnavailable as exc:
        pytest.skip(str(exc))
    assert bb.d_model == 576
    p = encode_prompt(bb.tokenizer, EVAL_QUESTIONS[0], bb.spec.template_kwargs())
    assert bb.tokenizer.decode(list(p.prefix)).startswith("<|im_start|>")
    assert bb.tokenizer.decode(list(p.suffix)).rstrip().endswith("<|im_start|>assistant")
    assert "<|im_end|>" in bb.tokenizer.convert_ids_to_tokens(list(p.suffix))
    torch.manual_seed(0)
    iface = LanguageInterface(bb, ScoreProjector(ProjectorConfig(bb.d_model)).eval(), "none", LMTrainConfig())
    a = generate_answer(iface, np.array([0.8, 0.1, -0.2, 0.0], np.float32), EVAL_QUESTIONS[0], max_new_tokens=4)
    assert a.n_new_tokens <= 4 and isinstance(a.text, str)
