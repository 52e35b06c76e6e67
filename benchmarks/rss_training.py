"""Memory growth over training: resident set size (RSS) of a real training run, start to end.

    python benchmarks/rss_training.py --steps 10000000          # the issue's target (hours)
    python benchmarks/rss_training.py --steps 1000000 --out /tmp/rss.json
    python benchmarks/rss_training.py --steps 10000000 --minutes 10  # as far as 10 min get
    python benchmarks/rss_training.py --steps 20000 --worlds 2   # smoke run

It trains the paper's reacher setting through ``casnet_warp.train`` (PPO, CASNET, the 5 training
reachers, default backend, progress.csv + TensorBoard logging, a checkpoint every 10
iterations: everything a user's run does except the final evaluation) and samples the process's
RSS (``/proc/self/statm``) after every iteration. Growth is measured from the RSS once
``--warmup`` of the steps trained are done (allocator pools, compiled kernels and torch's caches are
filled by then) to the RSS at the end, as a percentage of the former; the least-squares slope
over the second half says whether it still grows.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path


def rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=10_000_000,
                    help="training budget in env steps summed over worlds (default 1e7)")
    ap.add_argument("--worlds", type=int, default=16, help="worlds per training robot")
    ap.add_argument("--backend", default=None, help="physics backend (default: the family's)")
    ap.add_argument("--warmup", type=float, default=0.1,
                    help="fraction of the budget before the reference RSS (default 0.1)")
    ap.add_argument("--minutes", type=float, default=None,
                    help="stop training after this many minutes (the summary says how many "
                    "steps were reached)")
    ap.add_argument("--out", help="also write the samples and the summary as JSON here")
    args = ap.parse_args(argv)

    from casnet_warp import TrainConfig, train
    from casnet_warp.sim import quiet_warp

    quiet_warp()
    samples: list[tuple[int, float, int]] = []  # (env steps, seconds, RSS bytes)
    t0 = time.perf_counter()

    def progress(p) -> None:
        if p.phase == "train":
            samples.append((int(p.done), time.perf_counter() - t0, rss_bytes()))

    start_rss = rss_bytes()
    with tempfile.TemporaryDirectory() as tmp:
        cfg = TrainConfig(out=str(Path(tmp) / "run"), total_steps=args.steps,
                          worlds_per_robot=args.worlds, backend=args.backend, eval_splits=(),
                          seed=1, time_limit_s=None if args.minutes is None
                          else 60.0 * args.minutes)
        train(cfg, progress_fn=progress)
    wall = time.perf_counter() - t0
    if len(samples) < 4:
        print("too few iterations to measure; give more --steps", file=sys.stderr)
        return 2
    end = samples[-1]
    ref = next(s for s in samples if s[0] >= args.warmup * end[0])
    half = [s for s in samples if s[0] >= end[0] / 2] or samples[-2:]
    import numpy as np

    x = np.array([s[0] for s in half], dtype=np.float64)
    y = np.array([s[2] for s in half], dtype=np.float64)
    slope = float(np.polyfit(x, y, 1)[0]) if len(half) >= 2 and np.ptp(x) > 0 else 0.0
    summary = {
        "command": "python benchmarks/rss_training.py " + " ".join(argv or sys.argv[1:]),
        "env_steps": end[0],
        "iterations": len(samples),
        "wall_s": round(wall, 1),
        "env_steps_per_s": round(end[0] / wall, 1),
        "rss_start_mb": round(start_rss / 2**20, 1),
        "rss_at_warmup_mb": round(ref[2] / 2**20, 1),
        "warmup_steps": ref[0],
        "rss_end_mb": round(end[2] / 2**20, 1),
        "rss_max_mb": round(max(s[2] for s in samples) / 2**20, 1),
        "growth_pct": round(100.0 * (end[2] - ref[2]) / ref[2], 3),
        "slope_kb_per_million_steps": round(slope * 1e6 / 1024, 1),
    }
    for k, v in summary.items():
        print(f"{k:>28}: {v}")
    if args.out:
        Path(args.out).write_text(json.dumps({"summary": summary, "samples": samples},
                                             indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
