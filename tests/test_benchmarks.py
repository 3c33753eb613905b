"""The benchmark scripts still run: each one, end to end at a tiny size, as a user would start it.

The scripts time the hot paths against their references in the same run (``benchmarks/``); nothing
here reads or bounds a time. A script that no longer imports, or whose call into the package no
longer fits the package, fails here instead of on the next person who measures.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: script -> (tiny arguments, a line fragment its output must hold)
TINY = {
    "batch_norm": (["--repeats", "1"], "ms"),
    "blas_products": (["--rows", "256", "--repeats", "1"], "input Linear, weight gradient"),
    "bn_relu_pool": (["--repeats", "1"], "ms"),
    "competitor_fit_times": (["--epochs", "1", "--frames", "12", "--methods", "rdcnn"], "rdcnn"),
    "competitor_timing": (["--profile", "ci", "--methods", "rdcnn", "--repeats", "2", "--warmups", "1"], "rdcnn"),
    "composed": (["--repeats", "2", "--warmups", "1"], "median"),
    "dropout": (["--repeats", "1", "--batch", "4"], "ms"),
    "dsp": (["--warmup", "1", "--repeats", "2", "--ref-repeats", "1"], "median"),
    "pair_filter": (["--repeats", "1", "--batch", "4"], "ms"),
    "pooling": (["--repeats", "1"], "ms"),
    "radrnet_inputs": (["--batch", "2", "--repeats", "1"], "ms"),
    "recurrent_softmax": (["--repeats", "1", "--batch", "4"], "ms"),
    "scan": (["--batch", "8", "--ref-batch", "2", "--length", "16", "--repeats", "1"], "ms"),
    "score_inference": (["--frames", "64", "--skip-fit", "--warmups", "1", "--repeats", "2"], "39520 coefficients"),
    "simulate": (["--frames", "2"], "ms"),
}


def test_every_timing_script_of_the_benchmarks_folder_is_listed_here():
    scripts = {p.stem for p in (ROOT / "benchmarks").glob("*.py")}
    helpers = {"bench_common", "latency"}                       # imported by the scripts, not run
    longer = {"end_to_end", "generate", "label_jobs", "sequence_competitor_fit_times"}   # need a backbone or run stores
    assert scripts - helpers - longer == set(TINY)


@pytest.mark.parametrize("script", sorted(TINY))
def test_the_benchmark_script_runs_at_a_tiny_size(script):
    args, expected = TINY[script]
    env = {**os.environ, "SCORELM_THREADS": "1", "HF_HUB_OFFLINE": "1"}
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / f"{script}.py"), *args], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-4000:]
    assert expected in res.stdout, res.stdout[-2000:]
