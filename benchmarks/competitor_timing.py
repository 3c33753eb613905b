"""Per-frame processing of every registered method (paper Table "timing", competitor rows).

The paper's protocol: one fixed healthy frame, batch one, one CPU thread, 20 warm-ups and 200
repeats, disk I/O excluded. For each method this prints the median and p99 of

* ``forward``: the method's window decision on a one-frame window whose inputs are already
  computed (RD maps for the CNN and sequence families, tokens for SCORE, raw IQ for RadrNet, whose
  own RD image and capture-invariant encoding are part of its graph);
* ``composed``: the project's front end (FFTs, RD maps, peaks, tokens) on the raw frame followed by
  that forward, measured directly.

The front end alone is timed once in the same run as the shared DSP row. Weights are
architecture-equivalent: each method is fitted for one epoch on a few simulated ci frames at the
profile given (``--profile paper`` times the paper's graphs; RadrNet's is the 4.7M-parameter one),
since timing does not depend on the values of the weights.

    python benchmarks/competitor_timing.py [--profile paper] [--methods all] [--repeats 200] [--warmups 20]
                                           [--section runs/quick/report/timing.section.md]

With ``--section`` the table is also written as a Markdown section that ``scorelm report``
includes in report.md.
"""
from __future__ import annotations

from latency import timed  # noqa: E402  (first: pins the libraries to one thread)

import argparse
from dataclasses import fields

import numpy as np
import torch


def one_frame_set(ft, frame: np.ndarray):
    """A FrameSet holding the front-end output ``ft`` of one healthy frame, with raw-IQ access."""
    from scorelm.frameset import FrameSet
    from scorelm.recordings import Fault

    return FrameSet(tokens=ft.tokens[None], mask=ft.mask[None], peaks=ft.peaks[None], rd_maps=ft.rd_maps[None],
                    labels=np.array([int(Fault.HEALTHY)]), severity=np.array([0]),
                    recording=np.array(["healthy"], dtype=object), index=np.array([0]),
                    time_s=np.array([0.0]), ego_speed=np.array([np.nan]), quality=np.array([True]),
                    iq_reader=lambda rec, i: frame)


def fit_data(frames):
    """The first ten-frame window of every recording (a few labelled windows per class)."""
    from scorelm.methods.base import FitData

    wins, labs = [], []
    for name in frames.recordings():
        pos = frames.of_recording(name)
        wins.append(pos[:10])
        labs.append(int(frames.labels[pos[0]]))
    return FitData(frames=frames, windows=wins, window_labels=np.asarray(labs, np.int64))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--profile", default="paper", help="method profile whose graphs are timed")
    ap.add_argument("--methods", default="all", help="comma-separated registered methods, or 'all'")
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--warmups", type=int, default=20)
    ap.add_argument("--section", default=None, help="also write the table as a Markdown section file")
    args = ap.parse_args()
    torch.set_num_threads(1)
    np.seterr(all="ignore")

    from scorelm.dsp.frontend import FrontEnd, FrontEndConfig
    from scorelm.methods import registry
    from scorelm.pipeline import frames_from_source
    from scorelm.simulate.campaign import CampaignConfig, SimulatedCampaign

    camp = SimulatedCampaign(CampaignConfig.for_profile("ci"), seed=0)
    fe = FrontEnd(camp.profile, camp.geometry, FrontEndConfig())
    frames = frames_from_source(camp)
    frames.iq_reader = lambda rec, i: camp.read(rec, i)
    data = fit_data(frames)
    frame = camp.read("healthy", 0)
    ft0 = fe.process(frame, np.nan)
    fs0 = one_frame_set(ft0, frame)
    window = [np.array([0])]

    from scorelm.protocol.report import method_order

    names = sorted(registry.available(), key=method_order) if args.methods == "all" else args.methods.split(",")
    dsp = timed(lambda: fe.process(frame, np.nan), args.warmups, args.repeats)
    print(f"{'method':10s} {'params':>10s} {'forward median/p99 ms':>22s} {'composed median/p99 ms':>23s}")
    print(f"{'DSP':10s} {'':>10s} {'':>22s} {np.median(dsp):10.2f} /{np.percentile(dsp, 99):8.2f}  (front end alone)")
    md = [f"## Timing (batch one, one CPU thread, {args.warmups} warm-ups, {args.repeats} repeats; "
          f"{args.profile}-profile graphs)\n",
          "| Graph | Inference coefficients | Forward median / p99 (ms) | DSP median (ms) | DSP + forward median / p99 (ms) |",
          "|---|---:|---:|---:|---:|"]
    for name in names:
        m = registry.create(name, profile=args.profile)
        cfg = getattr(m, "config", None)
        if cfg is not None and "epochs" in {f.name for f in fields(cfg)}:
            m = registry.create(name, profile=args.profile, epochs=1)
        elif hasattr(cfg, "pretrain"):
            from dataclasses import replace

            m.config = replace(cfg, pretrain=replace(cfg.pretrain, epochs=1))
        m.fit(data, seed=0)

        def composed():
            ft = fe.process(frame, np.nan)
            return m.scores(one_frame_set(ft, frame), window)

        fwd = timed(lambda: m.scores(fs0, window), args.warmups, args.repeats)
        comp = timed(composed, args.warmups, args.repeats)
        print(f"{name:10s} {m.n_inference_params():10,d} {np.median(fwd):10.2f} /{np.percentile(fwd, 99):8.2f}"
              f"  {np.median(comp):10.2f} /{np.percentile(comp, 99):8.2f}", flush=True)
        md.append(f"| {name} | {m.n_inference_params():,d} | {np.median(fwd):.2f} / {np.percentile(fwd, 99):.2f} | "
                  f"{np.median(dsp):.2f} | {np.median(comp):.2f} / {np.percentile(comp, 99):.2f} |")
    if args.section:
        from pathlib import Path

        from scorelm.atomic import atomic_path

        md.append("\nOne fixed healthy simulated frame; disk I/O excluded; the DSP column is the project's one "
                  "front end (RD maps, peaks, tokens), shared by every graph; RadrNet's RD image and "
                  "capture-invariant encoding are inside its forward. Weights are architecture-equivalent "
                  "(one epoch on a few ci frames).\n")
        with atomic_path(Path(args.section), ".md.part") as tmp:
            tmp.write_text("\n".join(md) + "\n")


if __name__ == "__main__":
    main()
