"""Frames per second of the simulator for the ci and paper campaign configs.

Reads frames spread over all nine recordings (one core: set OMP_NUM_THREADS=1) and prints
frames/s, seconds per frame, the projected time for the whole campaign, and the ratio of one
frame's simulation to one full range+Doppler FFT of the same frame measured in the same run
(timings on shared CPUs are noisy; the ratio is the comparable number). Also splits the time
into scene/effects, the factorised synthesis and noise + quantisation.

    OMP_NUM_THREADS=1 python benchmarks/simulate.py [--frames 18] [--profiles ci,paper] [--with-frontend]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from scipy import fft as sfft

from scorelm.simulate import CampaignConfig, SimulatedCampaign, add_noise_and_quantize
from scorelm.simulate.faults import frame_effects
from scorelm.simulate.scene import observe


def _fft_reference(frame: np.ndarray, repeats: int = 3) -> float:
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        sfft.fft(sfft.fft(frame, axis=1), axis=0)
        best = min(best, time.perf_counter() - t)
    return best


def _split(c: SimulatedCampaign, rec: str, i: int) -> tuple[float, float, float]:
    st = c.state(rec)
    cfg = c.config
    t0 = time.perf_counter()
    sc = observe(st.world, float(st.track.position_m[i]), float(st.track.speed_m_s[i]), float(st.track.time_s[i]),
                 st.mount, cfg.profile, cfg.link, cfg.scene, np.random.default_rng(0), cfg.max_scatterers)
    fx = frame_effects(st.fault, i, cfg.profile, cfg.geometry, cfg.link, cfg.faults, c.synth.grids.t_chirp,
                       np.random.default_rng(1))
    t1 = time.perf_counter()
    frame = c.synth.clean_frame(sc, fx.channel_gain, fx.displacement_m, fx.near_field)
    t2 = time.perf_counter()
    add_noise_and_quantize(frame, cfg.link.noise_std_counts, np.random.default_rng(2))
    t3 = time.perf_counter()
    return t1 - t0, t2 - t1, t3 - t2


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=18, help="frames to time (spread over the nine recordings)")
    ap.add_argument("--profiles", default="ci,paper")
    ap.add_argument("--with-frontend", action="store_true", help="also time scorelm.dsp.frontend.FrontEnd.process")
    args = ap.parse_args()
    for name in args.profiles.split(","):
        cfg = CampaignConfig.for_profile(name)
        c = SimulatedCampaign(cfg, seed=0)
        recs = c.recordings()
        for r in recs:                       # per-recording state is drawn once; not part of the per-frame cost
            c.state(r)
        jobs = [(recs[k % len(recs)], (k * 7) % cfg.frames_per_recording) for k in range(args.frames)]
        c.read(*jobs[0])                     # warm-up
        t = time.perf_counter()
        n_scat = 0
        for rec, i in jobs:
            frame = c.read(rec, i)
            n_scat += len(c.scatterers(rec, i))
        dt = (time.perf_counter() - t) / len(jobs)
        ref = _fft_reference(frame)
        split = np.mean([_split(c, rec, i) for rec, i in jobs[:6]], axis=0)
        total = len(recs) * cfg.frames_per_recording
        if args.with_frontend:
            from scorelm.dsp.frontend import FrontEnd
            fe = FrontEnd(cfg.profile, cfg.geometry)
            fe.process(frame)
            t = time.perf_counter()
            for rec, i in jobs[:6]:
                fe.process(c.read(rec, i))
            both = (time.perf_counter() - t) / 6
            print(f"[{name}] simulate + front end: {both * 1e3:.0f} ms/frame; whole campaign ~{total * both:.0f} s "
                  f"on one core, ~{total * both / 2:.0f} s on two")
        print(f"[{name}] frame {cfg.geometry.frame_shape(cfg.profile)}, {n_scat / len(jobs):.0f} scatterers/frame: "
              f"{1 / dt:.1f} frames/s ({dt * 1e3:.0f} ms/frame; scene+effects {split[0] * 1e3:.0f} ms, "
              f"synthesis {split[1] * 1e3:.0f} ms, noise+ADC {split[2] * 1e3:.0f} ms); "
              f"ratio to one range+Doppler FFT {dt / ref:.1f}x ({ref * 1e3:.0f} ms); "
              f"whole campaign ({total} frames) ~{total * dt:.0f} s on one core")


if __name__ == "__main__":
    main()
