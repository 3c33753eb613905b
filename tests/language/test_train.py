import pytest
import torch

from scorelm.language.projector import ProjectorConfig
from scorelm.language.train import (LMTrainConfig, answer_loss, base_fingerprint, lm_info, load_interface,
                                    probe_logits, train_interface)


def _cfg(**kw):
    return LMTrainConfig(**{**dict(epochs=1, lr=1e-2, max_updates=8, grad_accum=2), **kw})


def test_paper_profile_gives_120_updates_for_240_pairs():
    cfg = LMTrainConfig.for_profile("paper")
    assert cfg.n_updates(240) == 120
    assert (cfg.lr, cfg.weight_decay, cfg.grad_accum, cfg.lora_rank, cfg.lora_alpha, cfg.lora_dropout) == \
        (5e-5, 0.01, 4, 8, 32, 0.1)


def test_few_updates_reduce_the_answer_loss_and_keep_the_base_frozen(tiny, pairs):
    before = base_fingerprint(tiny)
    iface = train_interface(tiny, pairs, ProjectorConfig(tiny.d_model, hidden=(16, 32)), _cfg(), "t")
    with torch.no_grad():
        iface.backbone.peft.eval()
        after_loss = sum(float(answer_loss(tiny, iface.projector, p)) for p in pairs) / len(pairs)
    # untrained (lr 1e-12), the eval-mode loss sits 0.005 below the first update's dropout-mode loss; eight
    # updates at 1e-2 bring it 0.18 down on the tiny random model (vocabulary of the corpus, ~117 tokens)
    assert after_loss < iface.history[0]["loss"] - 0.1
    assert base_fingerprint(tiny) == before
    assert iface.checks["base_unchanged"] and iface.checks["finite_losses_gradients_updates"]
    trainable = [n for n, p in tiny.peft.named_parameters() if p.requires_grad]
    assert trainable and all("lora_" in n for n in trainable)
    info = lm_info(iface)
    assert info["lora_parameters"] > 0 and info["trainable_parameters"] == info["lora_parameters"] + \
        info["projector_parameters"]


def test_checkpoint_reload_gives_identical_logits(tiny, pairs, tmp_path):
    iface = train_interface(tiny, pairs, ProjectorConfig(tiny.d_model, hidden=(16, 32)), _cfg(max_updates=2), "t",
                            checkpoint_dir=tmp_path / "ck")
    assert iface.checks["reload_max_abs_logit_diff"] == 0.0
    assert {p.name for p in (tmp_path / "ck").iterdir()} >= {"projector.safetensors", "adapter", "interface.json"}
    ref = probe_logits(iface, pairs[0])
    other = load_interface(tmp_path / "ck", tiny, adapter_name="again")
    assert torch.equal(probe_logits(other, pairs[0]), ref)
    other.release()
    iface.release()
    assert tiny.peft is None


def test_a_partial_or_unreadable_checkpoint_is_named_with_what_it_lacks(tiny, pairs, tmp_path):
    import json
    import shutil

    from scorelm.errors import DataError
    from scorelm.language.train import read_interface_meta

    iface = train_interface(tiny, pairs, ProjectorConfig(tiny.d_model, hidden=(16, 32)), _cfg(max_updates=1), "t",
                            checkpoint_dir=tmp_path / "ck")
    iface.release()
    assert read_interface_meta(tmp_path / "ck")["adapter"] == "t"
    shutil.copytree(tmp_path / "ck", tmp_path / "partial")
    shutil.rmtree(tmp_path / "partial" / "adapter")
    with pytest.raises(DataError, match="partial.*adapter not found"):
        load_interface(tmp_path / "partial", tiny)
    meta = json.loads((tmp_path / "ck" / "interface.json").read_text())
    (tmp_path / "ck" / "interface.json").write_text(json.dumps({k: v for k, v in meta.items() if k != "identity"}))
    with pytest.raises(DataError, match=r"interface.json.*missing keys \['identity'\]"):
        read_interface_meta(tmp_path / "ck")
    (tmp_path / "ck" / "interface.json").write_text("{not json")
    with pytest.raises(DataError, match="interface.json.*not readable JSON"):
        read_interface_meta(tmp_path / "ck")


def test_projector_only_training_leaves_the_adapter_an_exact_no_op(tiny, pairs):
    from scorelm.language.generate import generate_answer
    from scorelm.language.train import adapter_parameters

    iface = train_interface(tiny, pairs, ProjectorConfig(tiny.d_model, hidden=(16, 32)),
                            _cfg(train_adapters=False), "alone")
    lora = adapter_parameters(tiny, "alone")
    assert lora and not any(p.requires_grad for p in lora.values())
    assert all(not p.any() for n, p in lora.items() if "lora_B" in n)
    assert iface.checks["adapter_is_identity"] and iface.history[-1]["loss"] < iface.history[0]["loss"]
    assert lm_info(iface)["lora_parameters"] == 0
    s = pairs[0].window.scores
    on = generate_answer(iface, s, pairs[0].question, 8, adapters=True)
    off = generate_answer(iface, s, pairs[0].question, 8, adapters=False)
    assert on.token_ids == off.token_ids
    iface.release()


def test_an_interface_used_in_a_with_block_releases_its_adapter_even_when_the_block_fails(tiny, pairs):
    iface = train_interface(tiny, pairs, ProjectorConfig(tiny.d_model, hidden=(16, 32)), _cfg(max_updates=1), "ctx")
    assert tiny.peft is not None and "ctx" in tiny.peft.peft_config
    with pytest.raises(RuntimeError, match="inside"):
        with iface:
            raise RuntimeError("inside")
    assert tiny.peft is None or "ctx" not in tiny.peft.peft_config
