"""``casnet-warp quickstart``: the main job on the built-in reacher family, in about 10 minutes.

    casnet-warp quickstart [--out runs/quickstart] [--minutes 10] [--steps N] [--worlds W]
                           [--seed 1] [--episodes 10] [--resume]

Trains CASNET with PPO on the 5 training reachers (Reacher-v10, v20, v30, v40, v50), evaluates
it zero-shot on the 10 test reachers and the three 6-DOF reachers (split ``ood``, a DOF count
never seen in training) next to a random policy on the same episodes, prints the table (robot,
split, CASNET return mean +- std, random return, normalised score) and writes
``report.html`` + ``report.md`` into the run directory, with the t-SNE/PCA of CASNET's robot
representations over the evaluation states.

Budget: training stops at ``--steps`` env steps or when ``--minutes`` (minus a reserve for
evaluation and the report) have passed, whichever comes first, so the whole job takes about
``--minutes`` on a slow machine and less on a fast one.

Score: ``100 (R - R_random) / (R_max - R_random)`` with ``R_max = 0``, the reacher reward's
upper bound (zero distance, zero torque): 0 % is the random policy, 100 % unattainable
perfection. (The paper's score uses expert policies as 100 %; the quickstart trains none.)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

#: Quickstart defaults (the tuning: docs/experiments.md, "Tuned settings"); PPO's
#: hyperparameters are ``casnet_warp.config.TUNED_HPARAMS["reacher"]``.
QUICKSTART_STEPS = 2_000_000
QUICKSTART_WORLDS = 8
QUICKSTART_MINUTES = 10.0
#: Wall time kept for building the envs, the final evaluation, the random baseline and the
#: report.
RESERVE_S = 100.0

def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "quickstart",
        help="train CASNET on the 5 training reachers and test it zero-shot (about 10 min)",
        description="Train CASNET with PPO on the training reachers, evaluate it zero-shot on "
        "the test and 6-DOF reachers against a random policy, print the table and write a "
        "self-contained report into the run directory.",
    )
    p.add_argument("--out", default="runs/quickstart", help="run directory (runs/quickstart)")
    p.add_argument("--minutes", type=float, default=QUICKSTART_MINUTES,
                   help=f"wall-time budget of the whole job (default {QUICKSTART_MINUTES:g})")
    p.add_argument("--steps", type=int, default=QUICKSTART_STEPS,
                   help=f"training budget in env steps (default {QUICKSTART_STEPS:,})")
    p.add_argument("--worlds", type=int, default=QUICKSTART_WORLDS,
                   help=f"worlds per training reacher (default {QUICKSTART_WORLDS})")
    p.add_argument("--seed", type=int, default=1, help="seed (default 1)")
    p.add_argument("--episodes", type=int, default=10,
                   help="evaluation episodes per robot (default 10)")
    p.add_argument("--device", default="cpu", help="torch device (default cpu)")
    p.add_argument("--threads", type=int, default=None,
                   help="torch threads of PPO's update (default: 2 where a second core is "
                   "idle at the start (no other runnable thread at this priority); else 1)")
    p.add_argument("--backend", default=None, help="physics backend (default: warp)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted quickstart")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)
    return p


def update_threads_for(cores: int | None, load: float | None) -> int:
    """Torch threads of the quickstart's update: 2 where the machine has a second core that
    nothing else competes for (``load``: the runnable threads of other processes at the
    quickstart's priority or above, :func:`competing_load`, below ``cores - 1``), else 1. Two
    OpenMP threads made PPO-CASNET's update 1.48x and the whole run 1.15x as fast on the idle
    2-core machine, and 1.33x / 1.16x beside niced background work, but 3.6-6x slower wherever
    another job shares the cores at the same priority (docs/throughput.md, "Two torch
    threads"; ``python benchmarks/quickstart_threads.py`` measures both)."""
    if not cores or cores < 2 or load is None:
        return 1
    return 2 if load < cores - 1 else 1


def _stat_fields(path: Path) -> tuple[str, int] | None:
    """(state, nice) of one ``/proc/.../stat`` file; None where it cannot be read."""
    try:
        text = path.read_text()
    except OSError:  # the thread or process ended meanwhile
        return None
    rest = text[text.rfind(")") + 2:].split()  # the command name may hold spaces and ")"
    if len(rest) < 17:
        return None
    try:
        return rest[0], int(rest[16])
    except ValueError:
        return None


def competing_load(proc: Path = Path("/proc"), samples: int = 5, interval_s: float = 0.05
                   ) -> float | None:
    """Mean number of runnable threads of *other* processes whose nice value is at most ours,
    over ``samples`` looks at ``proc`` (Linux's ``/proc/<pid>/task/<tid>/stat``). A niced
    background job gets a small share of a core against a process at nice 0, so it does not
    take the second core from the quickstart; the load average counts it all the same. None
    where ``proc`` has no process table (then :func:`_load_average` decides)."""
    if not (proc / "self").exists() and not any(p.name.isdigit() for p in proc.iterdir()):
        return None
    own = str(os.getpid())
    mine = os.nice(0)
    counts = []
    for k in range(max(1, samples)):
        if k:
            time.sleep(interval_s)
        n = 0
        for pdir in proc.iterdir():
            if not pdir.name.isdigit() or pdir.name == own:
                continue
            tasks = pdir / "task"
            try:
                stats = [t / "stat" for t in tasks.iterdir()] if tasks.is_dir() else [
                    pdir / "stat"]
            except OSError:
                continue
            for st in stats:
                f = _stat_fields(st)
                if f is not None and f[0] == "R" and f[1] <= mine:
                    n += 1
        counts.append(n)
    return sum(counts) / len(counts)


def _load_average() -> float | None:
    try:
        return os.getloadavg()[0]
    except (OSError, AttributeError):  # not on every platform
        return None


def _competition() -> float | None:
    """What :func:`update_threads_for` decides by: :func:`competing_load` where the OS has a
    process table, else the 1-minute load average."""
    try:
        c = competing_load()
    except OSError:
        c = None
    return _load_average() if c is None else c


def quickstart_config(args: argparse.Namespace):
    """The TrainConfig of the quickstart (CASNET + PPO on the training reachers)."""
    from casnet_warp.config import TUNED_HPARAMS, TrainConfig

    if args.minutes <= 0:
        raise ValueError(f"--minutes must be > 0, got {args.minutes}")
    train_s = max(30.0, args.minutes * 60.0 - RESERVE_S)
    threads = getattr(args, "threads", None)
    if threads is None:
        threads = update_threads_for(os.cpu_count(), _competition())
    return TrainConfig(
        family="reacher",
        algo="ppo",
        policy="casnet",
        seed=args.seed,
        total_steps=args.steps,
        time_limit_s=train_s,
        worlds_per_robot=args.worlds,
        device=args.device,
        out=args.out,
        backend=args.backend,
        hparams=dict(TUNED_HPARAMS["reacher"]),
        eval_splits=("train", "test", "ood"),
        eval_episodes=args.episodes,
        threads=threads,
    )


SPLIT_ORDER = {"test": 0, "ood": 1, "train": 2, "custom": 3}


def zero_shot_rows(results, random_results, best):
    """Comparison rows ordered test, ood, train (then by robot name)."""
    from casnet_warp.api import compare_with_random

    rows = compare_with_random(results, random_results, best)
    return sorted(rows, key=lambda c: (SPLIT_ORDER.get(c.split, 9), c.robot))


def format_rows(rows, method: str) -> str:
    from casnet_warp.commands.eval import format_table

    header = ["robot", "split", f"{method} return", "random return", "score %"]
    body = [[c.robot, c.split, f"{c.mean:.1f} +- {c.std:.1f}", f"{c.random_mean:.1f}",
             "" if c.score is None else f"{c.score:.0f}"] for c in rows]
    return format_table(body, header, right={2, 3, 4})


def split_summary(rows) -> list[tuple[str, int, float, float, float | None]]:
    """(split, n robots, mean return, mean random return, mean score) per split."""
    import numpy as np

    out = []
    for split in sorted({c.split for c in rows}, key=lambda s: SPLIT_ORDER.get(s, 9)):
        sel = [c for c in rows if c.split == split]
        scores = [c.score for c in sel if c.score is not None]
        out.append((split, len(sel), float(np.mean([c.mean for c in sel])),
                    float(np.mean([c.random_mean for c in sel])),
                    float(np.mean(scores)) if scores else None))
    return out


def markdown_table(rows, summary, method: str) -> str:
    lines = [f"| robot | split | {method} return | random return | score % |",
             "|---|---|---:|---:|---:|"]
    for c in rows:
        score = "" if c.score is None else f"{c.score:.0f}"
        lines.append(f"| {c.robot} | {c.split} | {c.mean:.1f} ± {c.std:.1f} | "
                     f"{c.random_mean:.1f} | {score} |")
    for split, n, m, rm, s in summary:
        score = "" if s is None else f"{s:.0f}"
        lines.append(f"| **mean of {n} {split}** | {split} | {m:.1f} | {rm:.1f} | {score} |")
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    from casnet_warp.api import (
        BASELINE_DIR,
        evaluate_random,
        read_eval,
        reward_upper_bound,
        train,
        write_baseline_run,
    )
    from casnet_warp.commands import report as report_cmd
    from casnet_warp.commands.train import INTERRUPTED, ProgressBars, interruptible
    from casnet_warp.warpinit import init_warp

    t0 = time.perf_counter()
    cfg = quickstart_config(args)
    init_warp()
    print(f"quickstart: CASNET + PPO on {', '.join(cfg.resolved().robots)} "
          f"({cfg.worlds_per_robot} worlds each), up to {cfg.total_steps:,} steps or "
          f"{cfg.time_limit_s / 60:.1f} min of training, {cfg.threads} torch thread"
          f"{'s' if cfg.threads != 1 else ''} in the update", file=sys.stderr)
    bars = ProgressBars(enabled=not args.no_progress)

    def work():
        run_dir = train(cfg, resume=args.resume, progress_fn=bars)
        t_train = time.perf_counter() - t0
        res = read_eval(run_dir)
        names = [r.robot for r in res.robots]
        rnd = evaluate_random(run_dir, names, episodes=args.episodes,
                              seed=cfg.eval_seed, progress_fn=bars)
        return run_dir, t_train, res, rnd

    done = interruptible(work, bars, cfg.out, "quickstart")
    if done is INTERRUPTED:
        return 130
    run_dir, t_train, res, rnd = done
    resolved = cfg.resolved()
    write_baseline_run(Path(run_dir) / BASELINE_DIR / "random", rnd, resolved)
    best = reward_upper_bound(resolved)
    rows = zero_shot_rows(res, rnd, best)
    summary = split_summary(rows)

    print()
    print(f"Zero-shot returns, {args.episodes} episodes per robot (same goals for both "
          "policies); score = 100 (R - R_random) / (0 - R_random):")
    print(format_rows(rows, res.method))
    print()
    for split, n, m, rm, s in summary:
        score = "" if s is None else f", mean score {s:.0f} %"
        print(f"  {split:<5} {n:>2} robots: {res.method} {m:8.1f}  random {rm:8.1f}{score}")
    (Path(run_dir) / "zero_shot.md").write_text(markdown_table(rows, summary, res.method))

    paths = report_cmd.write([Path(run_dir), *report_cmd.baseline_runs(Path(run_dir))],
                             Path(run_dir) / "report.html",
                             title="casnet-warp quickstart: CASNET on the reacher family")
    wall = time.perf_counter() - t0
    print()
    print(f"training + evaluation {t_train / 60:.1f} min, total {wall / 60:.1f} min")
    print(f"report: {paths.html}  (markdown: {paths.markdown})")
    return 0
