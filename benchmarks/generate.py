"""Language-interface throughput: seconds per answer with soft tokens, and training seconds per update.

    python benchmarks/generate.py [--backbone smollm2] [--threads 1] [--updates 3] [--answers 4]

Loads the backbone (SmolLM2-135M-Instruct GGUF by default), trains the raw-score MLP projector
and rank-8 LoRA for a few paper-recipe updates on synthetic scored windows, then times greedy
answers of the guidance-template length (the adapted model reproduces a template; the length is
forced so untrained weights do not change the work). In the same run, the reference is
``model.generate`` on the same prompt as plain token ids (no soft tokens, no adapters), so the
ratio isolates the soft-token path and our decoding loop. Also reports whether
``peft_model.generate(inputs_embeds=...)`` reproduces our loop's tokens, and its time.

Target: <= 3 s per answer on this CPU. Prints peak resident memory (resource.getrusage).
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from scorelm.language.backbone import load_backbone  # noqa: E402
from scorelm.language.evaluate import synthetic_fold_windows  # noqa: E402
from scorelm.language.generate import _prompt_embeds, generate_answer  # noqa: E402
from scorelm.language.projector import ProjectorConfig  # noqa: E402
from scorelm.language.prompts import encode_answer, encode_prompt  # noqa: E402
from scorelm.language.qa_data import EVAL_QUESTIONS, GUIDANCE, build_training_pairs, select_training_windows  # noqa: E402
from scorelm.language.train import LMTrainConfig, lm_info, peak_memory_mb, train_interface  # noqa: E402

TARGET_SECONDS_PER_ANSWER = 3.0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--backbone", default="smollm2")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--updates", type=int, default=3)
    ap.add_argument("--answers", type=int, default=4)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    t0 = time.perf_counter()
    bb = load_backbone(args.backbone)
    print(f"backbone {bb.spec.key}: d_model {bb.d_model}, load {time.perf_counter() - t0:.1f} s, device {bb.device}")

    train, _ = synthetic_fold_windows(seed=0)(0)
    pairs = build_training_pairs(select_training_windows(train, seed=0))
    cfg = LMTrainConfig(max_updates=args.updates)
    iface = train_interface(bb, pairs, ProjectorConfig(bb.d_model), cfg, "bench")
    info = lm_info(iface)
    print(f"trainable: projector {info['projector_parameters']:,} + LoRA {info['lora_parameters']:,} = "
          f"{info['trainable_parameters']:,} (frozen base {info['frozen_base_parameters']:,})")
    print(f"training: {iface.checks['seconds_per_update']:.2f} s per update "
          f"(batch 1 x accumulation {cfg.grad_accum}), peak RSS {iface.checks['peak_rss_mib']:.0f} MiB")

    tok = bb.tokenizer
    lengths = [len(encode_answer(tok, EVAL_QUESTIONS[0], g, bb.spec.template_kwargs())) for g in GUIDANCE.values()]
    n_new = int(round(np.mean(lengths)))
    print(f"guidance templates: {min(lengths)}..{max(lengths)} answer tokens; timing {n_new} new tokens per answer")

    rng = np.random.default_rng(0)
    stop = bb.stop_token_ids
    type(bb).stop_token_ids = lambda self: []  # force the template length regardless of weights
    try:
        generate_answer(iface, rng.uniform(-1, 1, 4), EVAL_QUESTIONS[0], max_new_tokens=4)  # warm-up
        times = []
        for i in range(args.answers):
            a = generate_answer(iface, rng.uniform(-1, 1, 4).astype(np.float32), EVAL_QUESTIONS[i % 4], n_new)
            times.append(a.seconds)
    finally:
        type(bb).stop_token_ids = stop
    sec = float(np.median(times))
    print(f"soft-token answers: median {sec:.2f} s per answer, {n_new / sec:.1f} tokens/s "
          f"(target <= {TARGET_SECONDS_PER_ANSWER:.1f} s: {'met' if sec <= TARGET_SECONDS_PER_ANSWER else 'NOT met'})")

    # reference in the same run: plain-token generate() on the base model, same prompt length class
    p = encode_prompt(tok, EVAL_QUESTIONS[0], bb.spec.template_kwargs())
    ids = torch.tensor([list(p.prefix) + list(p.suffix)], device=bb.device)
    ref_times = []
    with bb.peft.disable_adapter(), torch.no_grad():
        for _ in range(max(2, args.answers // 2)):
            t = time.perf_counter()
            bb.peft.generate(input_ids=ids, attention_mask=torch.ones_like(ids), max_new_tokens=n_new,
                             min_new_tokens=n_new, do_sample=False)
            ref_times.append(time.perf_counter() - t)
    ref = float(np.median(ref_times))
    print(f"reference generate() on token ids: median {ref:.2f} s per answer; ratio ours/reference {sec / ref:.2f}")

    # does peft's generate(inputs_embeds=...) match our loop?
    try:
        scores = np.array([0.7, -0.1, 0.2, 0.0], np.float32)
        type(bb).stop_token_ids = lambda self: []
        mine = generate_answer(iface, scores, EVAL_QUESTIONS[0], n_new)
        type(bb).stop_token_ids = stop
        emb = _prompt_embeds(iface, scores, EVAL_QUESTIONS[0])
        t = time.perf_counter()
        with torch.no_grad():
            out = bb.peft.generate(inputs_embeds=emb, attention_mask=torch.ones(emb.shape[:2], dtype=torch.long),
                                   max_new_tokens=n_new, min_new_tokens=n_new, do_sample=False)
        gt = time.perf_counter() - t
        same = out[0, -n_new:].tolist() == mine.token_ids
        print(f"peft generate(inputs_embeds=...): {gt:.2f} s per answer; tokens identical to our loop: {same}")
    except Exception as exc:  # report, do not fail the benchmark
        type(bb).stop_token_ids = stop
        print(f"peft generate(inputs_embeds=...) failed: {type(exc).__name__}: {exc}")
    print(f"peak memory: {peak_memory_mb()}")

if __name__ == "__main__":
    main()
