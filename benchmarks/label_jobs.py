"""Label-budget jobs of one fold with and without SCORE's embedding memo, in the same run.

Every label-budget job of a (fold, seed) loads the same cached encoder and embeds the same source
frames and target windows (paper, "Label-efficiency experiments change only the selected source
windows used to fit those centers"). The reference arm clears the memo before each job (each job
then embeds everything, as before the memo); the memo arm keeps it. Both arms write records into
their own run folders, and the script checks that the records agree apart from their timings.

    python benchmarks/label_jobs.py --tokens runs/paper/tokens --cache results/paper/encoder_cache \\
        --profile paper --seed 4 --fold vibration1 [--budgets 1,2,5 --resamples 2]

Every run folder's ``encoder_cache`` points at ``--cache``, where the fold's encoder must be (or
is pretrained into by an untimed warm-up job). Without ``--tokens`` a ci campaign is simulated
and extracted into a temporary folder, with a temporary cache.
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

TIMING_FIELDS = ("fit_seconds", "score_seconds")


def run_folder(out: Path, cache: Path) -> Path:
    """A run folder whose encoder cache (sweeps use RUN/encoder_cache) is the shared ``cache``."""
    out.mkdir(parents=True)
    (out / "encoder_cache").symlink_to(cache.resolve(), target_is_directory=True)
    return out


def run_arm(jobs, token_dir: Path, out: Path, keep_memo: bool) -> float:
    from scorelm.methods.score import method as score_method
    from scorelm.protocol.sweep import SweepContext, run_job

    ctx = SweepContext(token_dir=token_dir, out_dir=out)
    score_method._EMBED_MEMO.clear()
    t0 = time.perf_counter()
    for j in jobs:
        if not keep_memo:
            score_method._EMBED_MEMO.clear()
        run_job(j, ctx)
    return time.perf_counter() - t0


def without_timings(path: Path) -> dict:
    rec = json.loads(path.read_text())
    for f in TIMING_FIELDS:
        rec.pop(f, None)
    return rec


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tokens", type=Path, default=None)
    ap.add_argument("--cache", type=Path, default=None, help="encoder cache holding the fold's encoder")
    ap.add_argument("--profile", default="ci")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fold", default="vibration1")
    ap.add_argument("--budgets", default="1,2,5")
    ap.add_argument("--resamples", type=int, default=2)
    args = ap.parse_args()

    from scorelm.protocol.sweep import Job, SweepContext, run_job

    tmp = Path(tempfile.mkdtemp(prefix="label_jobs_"))
    tokens = args.tokens
    if tokens is None:
        from scorelm.pipeline import extract_tokens, load_campaign, write_campaign

        write_campaign(tmp / "campaign", "ci", seed=0)
        tokens = tmp / "tokens"
        extract_tokens(load_campaign(tmp / "campaign"), tokens, workers=1)
    cache = args.cache or tmp / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    jobs = [Job("score", args.fold, args.seed, args.profile, budget=int(b), resample=r, experiment="labels")
            for b in args.budgets.split(",") for r in range(args.resamples)]
    # warm: the fold's encoder in the cache, the token stores in this process (neither timed)
    run_job(Job("score", args.fold, args.seed, args.profile, experiment="labels"),
            SweepContext(token_dir=tokens, out_dir=run_folder(tmp / "warm", cache)))
    ref = run_arm(jobs, tokens, run_folder(tmp / "reference", cache), keep_memo=False)
    fast = run_arm(jobs, tokens, run_folder(tmp / "memo", cache), keep_memo=True)
    same = all(without_timings(p) == without_timings(tmp / "memo" / "jobs" / p.name)
               for p in sorted((tmp / "reference" / "jobs").glob("*.json")))
    print(f"{len(jobs)} label jobs of fold {args.fold}, seed {args.seed}, profile {args.profile}")
    print(f"  memo cleared before every job (reference): {ref:8.1f} s  ({ref / len(jobs):.2f} s per job)")
    print(f"  memo kept across the fold's jobs:          {fast:8.1f} s  ({fast / len(jobs):.2f} s per job)")
    print(f"  speed-up {ref / fast:.1f}x; records identical apart from timings: {same}")


if __name__ == "__main__":
    main()
