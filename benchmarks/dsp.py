"""Front-end throughput: milliseconds per MMWCAS frame on one thread, fast path vs plain reference.

    python benchmarks/dsp.py [--warmup 20] [--repeats 200] [--ref-repeats 20]

Both paths process the same simulated-like frame (a few point scatterers + noise,
built inline) in the same run, batch size one, one thread (BLAS/OpenMP threads are
pinned before NumPy is imported; the fast path calls ``scipy.fft`` with workers=1).
Prints median and p99 per path and the speed-up ratio. Targets: fast median
<= 15 ms and >= 4x the reference.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from scorelm.dsp import FrontEnd, reference_process  # noqa: E402
from scorelm.dsp.reference import token_discrepancy  # noqa: E402
from scorelm.radar import CascadeGeometry, ChirpProfile  # noqa: E402

TARGET_MEDIAN_MS = 15.0
TARGET_SPEEDUP = 4.0


def simulated_frame(profile: ChirpProfile, geometry: CascadeGeometry, seed: int = 0) -> np.ndarray:
    """(L, S, C) complex64: eight point scatterers (range, Doppler, azimuth) plus complex noise."""
    rng = np.random.default_rng(seed)
    n_l, n_s, n_c = geometry.frame_shape(profile)
    loops = np.arange(n_l, dtype=np.float64)[:, None, None]
    samples = np.arange(n_s, dtype=np.float64)[None, :, None]
    az = geometry.virtual_positions[:, 0][None, None, :]
    frame = np.zeros((n_l, n_s, n_c), np.complex128)
    for _ in range(8):
        rb, kd = rng.uniform(10, 0.45 * n_s), rng.uniform(-0.2 * n_l, 0.2 * n_l)
        amp, sin_az = 10 ** rng.uniform(1, 2.5), rng.uniform(-0.7, 0.7)
        frame += amp * np.exp(2j * np.pi * (rb * samples / n_s + kd * loops / n_l) + 1j * np.pi * az * sin_az)
    frame += 3.0 * (rng.standard_normal(frame.shape) + 1j * rng.standard_normal(frame.shape))
    return frame.astype(np.complex64)


def time_ms(fn, warmup: int, repeats: int) -> tuple[np.ndarray, np.ndarray]:
    """(wall ms, thread-CPU ms) per call; CPU time is robust to a shared, loaded machine."""
    for _ in range(warmup):
        fn()
    wall, cpu = np.empty(repeats), np.empty(repeats)
    for i in range(repeats):
        t0, c0 = time.perf_counter(), time.thread_time()
        fn()
        wall[i], cpu[i] = (time.perf_counter() - t0) * 1e3, (time.thread_time() - c0) * 1e3
    return wall, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--ref-repeats", type=int, default=20, help="reference repeats (it is slow)")
    args = ap.parse_args()

    profile, geometry = ChirpProfile(), CascadeGeometry.mmwcas()
    frame = simulated_frame(profile, geometry)
    fe = FrontEnd(profile, geometry)
    speed = 0.5
    with threadpool_limits(limits=1):
        fast_out = fe.process(frame, speed)                    # compiles the numba kernel
        ref_out = reference_process(frame, speed, profile, geometry, fe.config)
        t_err, d_err = token_discrepancy(fast_out.tokens, ref_out.tokens, fe.layout.temporal_width)
        agree = np.array_equal(fast_out.peaks, ref_out.peaks) and t_err < 1e-3 and d_err < 2e-3
        fast = time_ms(lambda: fe.process(frame, speed), args.warmup, args.repeats)
        ref = time_ms(lambda: reference_process(frame, speed, profile, geometry, fe.config),
                      max(1, args.warmup // 10), args.ref_repeats)

    rows = [("fast (FrontEnd.process)", fast), ("reference (plain NumPy)", ref)]
    print(f"frame {frame.shape} {frame.dtype}, {int(fast_out.mask.sum())} peaks, one thread, batch 1")
    print(f"{'path':<26}{'repeats':>8}{'median ms':>12}{'p99 ms':>10}{'CPU median ms':>15}")
    for name, (wall, cpu) in rows:
        print(f"{name:<26}{wall.size:>8}{np.median(wall):>12.2f}{np.percentile(wall, 99):>10.2f}"
              f"{np.median(cpu):>15.2f}")
    ratio = np.median(ref[0]) / np.median(fast[0])
    cpu_ratio = np.median(ref[1]) / np.median(fast[1])
    print(f"speed-up (reference / fast, medians): {ratio:.1f}x wall, {cpu_ratio:.1f}x CPU")
    fast = fast[0]
    print(f"fast agrees with reference: {agree} (trajectory rel. err {t_err:.1e}, descriptor err {d_err:.1e})")
    ok_median, ok_ratio = np.median(fast) <= TARGET_MEDIAN_MS, ratio >= TARGET_SPEEDUP
    print(f"targets: median <= {TARGET_MEDIAN_MS:g} ms: {'met' if ok_median else 'missed'}; "
          f">= {TARGET_SPEEDUP:g}x: {'met' if ok_ratio else 'missed'}")
    evidence_levels(frame, fe, args)


def evidence_levels(frame, fe, args) -> None:
    """The per-antenna evidence levels (dsp.antennas) in the same run: standalone (its own range FFT, the
    window in the frequency domain) against the time-domain twin, and inside the front end's pass (its
    range FFT reused) against the front end followed by the standalone levels."""
    from scorelm.dsp.antennas import antenna_levels, antenna_levels_ref

    geometry, config = fe.geometry, fe.config
    with threadpool_limits(limits=1):
        fast_lv = antenna_levels(frame, geometry=geometry, config=config)
        same = np.allclose(fast_lv, antenna_levels_ref(frame, geometry=geometry, config=config), atol=1e-3)
        fast = time_ms(lambda: antenna_levels(frame, geometry=geometry, config=config), args.warmup, args.repeats)
        ref = time_ms(lambda: antenna_levels_ref(frame, geometry=geometry, config=config),
                      max(1, args.warmup // 10), args.ref_repeats)
        shared = time_ms(lambda: fe.process(frame, 0.5, antenna_bins=16), args.warmup, args.repeats)
        apart = time_ms(lambda: (fe.process(frame, 0.5), antenna_levels(frame, geometry=geometry, config=config)),
                        args.warmup, args.repeats)
    print(f"evidence levels: standalone {np.median(fast[0]):.2f} ms (CPU {np.median(fast[1]):.2f}), time-domain twin "
          f"{np.median(ref[0]):.2f} ms (CPU {np.median(ref[1]):.2f}): {np.median(ref[1]) / np.median(fast[1]):.1f}x CPU; "
          f"agree to 1e-3 dB: {same}")
    print(f"front end + levels: one pass {np.median(shared[0]):.2f} ms (CPU {np.median(shared[1]):.2f}), two passes "
          f"{np.median(apart[0]):.2f} ms (CPU {np.median(apart[1]):.2f}): {np.median(apart[1]) / np.median(shared[1]):.2f}x CPU")


if __name__ == "__main__":
    main()
