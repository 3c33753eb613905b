"""Composed per-frame processing: SCORE front end + encoder + directional readout (paper Table "timing").

One fixed healthy simulated frame, batch one, one CPU thread, 20 warm-ups and 200 repeats; disk
I/O excluded. The encoder has architecture-equivalent random weights with source-fitted
standardisation and centres from a few simulated frames, as the paper's timing does. Prints the
median and p99 of the DSP alone, of encoder + readout alone, and of the composed graph measured
directly, next to the plain NumPy front-end reference measured in the same run.

    python benchmarks/composed.py [--repeats 200] [--warmups 20]
"""
from __future__ import annotations

from latency import timed  # noqa: E402  (first: pins the libraries to one thread)

import argparse

import numpy as np
import torch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--warmups", type=int, default=20)
    args = ap.parse_args()
    torch.set_num_threads(1)

    from scorelm.dsp.frontend import FrontEnd, FrontEndConfig
    from scorelm.dsp.reference import reference_process
    from scorelm.methods.score.encoder import EncoderConfig, ScoreEncoder, embed_frames
    from scorelm.methods.score.pretrain import Standardiser
    from scorelm.methods.score.readout import DirectionalReadout
    from scorelm.radar import TokenLayout
    from scorelm.simulate.campaign import CampaignConfig, SimulatedCampaign

    camp = SimulatedCampaign(CampaignConfig.for_profile("ci"), seed=0)
    prof, geom = camp.profile, camp.geometry
    fe = FrontEnd(prof, geom, FrontEndConfig())
    frame = camp.read("healthy", 0)
    calib = [fe.process(camp.read("healthy", i), np.nan) for i in range(1, 9)]
    tokens = np.stack([c.tokens for c in calib])
    mask = np.stack([c.mask for c in calib])
    st = Standardiser.fit(tokens, mask)
    torch.manual_seed(0)
    enc = ScoreEncoder(EncoderConfig.from_layout(TokenLayout.for_radar(prof, geom))).eval()
    with torch.no_grad():
        z = embed_frames(enc, torch.from_numpy(st.transform(tokens)), torch.from_numpy(mask)).numpy()
    labels = np.array([0, 0, 1, 1, 2, 2, 3, 4])            # arbitrary centres: timing only
    readout = DirectionalReadout.fit(z.astype(np.float64), labels, classes=(1, 2, 3, 4))

    def model(ft):
        with torch.no_grad():
            zf = embed_frames(enc, torch.from_numpy(st.transform(ft.tokens[None])), torch.from_numpy(ft.mask[None]))
        return readout.scores(zf.numpy().astype(np.float64))

    ft0 = fe.process(frame, np.nan)
    rows = [
        ("DSP front end (fast)", timed(lambda: fe.process(frame, np.nan), args.warmups, args.repeats)),
        ("DSP front end (plain NumPy reference)", timed(lambda: reference_process(frame, np.nan, prof, geom, FrontEndConfig()),
                                                         2, max(5, args.repeats // 10))),
        ("encoder + readout", timed(lambda: model(ft0), args.warmups, args.repeats)),
        ("composed: DSP + encoder + readout", timed(lambda: model(fe.process(frame, np.nan)), args.warmups, args.repeats)),
    ]
    print(f"{'graph':40s} {'median ms':>10s} {'p99 ms':>8s} {'repeats':>8s}")
    for name, t in rows:
        print(f"{name:40s} {np.median(t):10.2f} {np.percentile(t, 99):8.2f} {len(t):8d}")
    print(f"front-end speed-up over the reference: {np.median(rows[1][1]) / np.median(rows[0][1]):.1f}x "
          "(targets: DSP <= 15 ms, encoder + readout <= 3 ms, composed <= 20 ms on one thread)")


if __name__ == "__main__":
    main()
