"""End-to-end cost of one operator answer: raw IQ window -> decision -> guidance text, per stage.

The paper's timing covers the radar path only ("Paired radar timing does not include
generation"; its Scope section leaves end-to-end latency and memory unestablished). This
benchmark follows ``scorelm ask`` for one ten-frame window on one CPU thread:

1. front end: ten raw frames (paper radar profile) -> RD maps, peaks, tokens and the per-antenna
   levels from the same range FFT (``FrontEnd.process(antenna_bins=...)``, as ``ask`` runs it);
2. evidence: the window's per-antenna evidence from those levels (``dsp.antennas``);
3. SCORE: standardisation, encoder over the ten frames, peak and window means, directional
   readout, decision and margin;
4. deterministic guidance: the renderer's answer and the evidence step (no language model);
5. language: the projector's soft tokens and a greedy, KV-cached answer of the guidance
   template length from the offline backbone with rank-8 LoRA, then the guard.

Stages 1-4 are the decision path that stays available without generation; stage 5 is what the
language interface adds. Weights are architecture-equivalent (random SCORE weights with
source-fitted standardisation and centres; a language interface trained for a few updates):
the work per answer does not depend on the weights because the answer length is forced to the
template length. Peak resident memory (getrusage) is read after the decision path and again
after the language model is loaded and has answered. Energy is not measured: this machine
exposes no power counters (no RAPL under /sys/class/powercap); the script says so when absent.

    python benchmarks/end_to_end.py [--repeats 20] [--answers 3] [--backbone smollm2]
"""
from __future__ import annotations

from latency import timed  # noqa: E402  (first: pins the libraries to one thread)

import argparse
import os
import resource
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

WINDOW = 10


def rss_mib() -> float:
    """Peak resident memory of this process so far, MiB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def energy_counter() -> Path | None:
    """The package energy counter (microjoules) when the kernel exposes one, else None."""
    p = Path("/sys/class/powercap/intel-rapl:0/energy_uj")
    return p if p.exists() and os.access(p, os.R_OK) else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=20, help="timed windows per radar stage")
    ap.add_argument("--warmups", type=int, default=3)
    ap.add_argument("--answers", type=int, default=3, help="timed generated answers")
    ap.add_argument("--backbone", default="smollm2")
    ap.add_argument("--updates", type=int, default=2, help="language-interface training updates (weights only)")
    args = ap.parse_args()
    torch.set_num_threads(1)

    from scorelm.dsp.antennas import DEFAULT_BINS, AntennaReference, antenna_levels
    from scorelm.dsp.frontend import FrontEnd, FrontEndConfig
    from scorelm.language.guard import guard_answer
    from scorelm.language.renderer import evidence_step, render_answer
    from scorelm.methods.score.encoder import EncoderConfig, ScoreEncoder, embed_frames
    from scorelm.methods.score.pretrain import Standardiser
    from scorelm.methods.score.readout import DirectionalReadout
    from scorelm.radar import TokenLayout
    from scorelm.recordings import FAULT_NAMES
    from scorelm.simulate.campaign import CampaignConfig, SimulatedCampaign

    camp = SimulatedCampaign(CampaignConfig.for_profile("ci"), seed=0)
    prof, geom = camp.profile, camp.geometry
    cfg = FrontEndConfig()
    fe = FrontEnd(prof, geom, cfg)
    calib = [camp.read("healthy", i) for i in range(8)]
    window = [camp.read("blockage1", i) for i in range(WINDOW)]
    feats = [fe.process(f, np.nan) for f in calib]
    tokens, mask = np.stack([c.tokens for c in feats]), np.stack([c.mask for c in feats])
    st = Standardiser.fit(tokens, mask)
    torch.manual_seed(0)
    enc = ScoreEncoder(EncoderConfig.from_layout(TokenLayout.for_radar(prof, geom))).eval()
    with torch.no_grad():
        z = embed_frames(enc, torch.from_numpy(st.transform(tokens)), torch.from_numpy(mask)).numpy()
    readout = DirectionalReadout.fit(z.astype(np.float64), np.array([0, 0, 1, 1, 2, 2, 3, 4]), classes=(1, 2, 3, 4))
    ref = AntennaReference.fit(np.array([antenna_levels(f, geometry=geom, config=cfg) for f in calib]), geom.n_rx)
    print(f"one {WINDOW}-frame window of blockage1, frames {window[0].shape} (loops, samples, channels); "
          f"one CPU thread; {args.warmups} warm-ups, {args.repeats} repeats per radar stage")

    def front():
        return [fe.process(f, np.nan, antenna_bins=DEFAULT_BINS) for f in window]

    ft = front()
    levels = np.array([f.antenna_levels for f in ft])

    def evidence():
        return ref.window_evidence(levels)

    wt, wm = np.stack([f.tokens for f in ft]), np.stack([f.mask for f in ft])

    def score():
        with torch.no_grad():
            zf = embed_frames(enc, torch.from_numpy(st.transform(wt)), torch.from_numpy(wm)).numpy()
        s = readout.scores(zf.astype(np.float64).mean(axis=0, keepdims=True))[0]
        order = np.argsort(-s)
        return s, int(order[0]) + 1, float(s[order[0]] - s[order[1]])

    ev = evidence()
    scores, decision, _ = score()

    def rendered():
        return render_answer(decision, "What should I inspect?"), evidence_step(decision, ev)

    rows = [("1 front end + antenna levels (10 frames)", timed(front, args.warmups, args.repeats)),
            ("2 evidence channel (window)", timed(evidence, args.warmups, args.repeats)),
            ("3 SCORE encoder + readout (window)", timed(score, args.warmups, args.repeats)),
            ("4 deterministic guidance", timed(rendered, args.warmups, args.repeats))]
    decision_ms = sum(float(np.median(t)) for _, t in rows)
    rss_decision = rss_mib()

    from scorelm.language.backbone import load_backbone
    from scorelm.language.evaluate import synthetic_fold_windows
    from scorelm.language.generate import generate_answer
    from scorelm.language.projector import ProjectorConfig
    from scorelm.language.prompts import encode_answer
    from scorelm.language.qa_data import EVAL_QUESTIONS, GUIDANCE, build_training_pairs, select_training_windows
    from scorelm.language.train import LMTrainConfig, train_interface

    t0 = time.perf_counter()
    bb = load_backbone(args.backbone)
    load_s = time.perf_counter() - t0
    train, _ = synthetic_fold_windows(seed=0)(0)
    iface = train_interface(bb, build_training_pairs(select_training_windows(train, seed=0)), ProjectorConfig(bb.d_model),
                            LMTrainConfig(max_updates=args.updates), "bench")
    lengths = [len(encode_answer(bb.tokenizer, EVAL_QUESTIONS[0], g, bb.spec.template_kwargs())) for g in GUIDANCE.values()]
    n_new = int(round(np.mean(lengths)))
    stop = type(bb).stop_token_ids
    type(bb).stop_token_ids = lambda self: []          # the template length, whatever the weights say
    counter = energy_counter()
    e0 = int(counter.read_text()) if counter else None
    try:
        generate_answer(iface, scores.astype(np.float32), EVAL_QUESTIONS[0], max_new_tokens=4)   # warm-up
        lm_ms = []
        for i in range(args.answers):
            t = time.perf_counter()
            a = generate_answer(iface, scores.astype(np.float32), EVAL_QUESTIONS[i % len(EVAL_QUESTIONS)], n_new)
            guard_answer(a.text, decision, EVAL_QUESTIONS[i % len(EVAL_QUESTIONS)])
            lm_ms.append((time.perf_counter() - t) * 1e3)
    finally:
        type(bb).stop_token_ids = stop
    e1 = int(counter.read_text()) if counter else None
    rows.append((f"5 language answer ({n_new} tokens) + guard", np.asarray(lm_ms)))

    print(f"{'stage':44s} {'median ms':>10s} {'p99 ms':>9s} {'repeats':>8s}")
    for name, t in rows:
        print(f"{name:44s} {np.median(t):10.1f} {np.percentile(t, 99):9.1f} {len(t):8d}")
    lm_med = float(np.median(lm_ms))
    print(f"decision path (stages 1-4): {decision_ms:.1f} ms per window; with the language answer "
          f"(1-3 + 5): {decision_ms - float(np.median(rows[3][1])) + lm_med:.0f} ms "
          f"(the answer is {lm_med / decision_ms:.0f}x the decision path)")
    print(f"peak resident memory: decision path {rss_decision:.0f} MiB; with the language model "
          f"{rss_mib():.0f} MiB (backbone {bb.spec.key} loaded in {load_s:.1f} s)")
    if counter:
        print(f"package energy over {args.answers} answers: {(e1 - e0) / 1e6 / args.answers:.2f} J per answer")
    else:
        print("energy: not measured (no readable RAPL counter under /sys/class/powercap on this machine)")
    print("decision:", FAULT_NAMES[decision - 1], "| evidence RX", ev["attenuated_rx"], "TX", ev["attenuated_tx"])


if __name__ == "__main__":
    main()
