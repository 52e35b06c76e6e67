"""``casnet-warp train``: train one policy for a robot family into a run directory.

    casnet-warp train --family reacher --algo ppo --policy casnet --seed 1 --out runs/NAME
                      [--steps N] [--device cpu|cuda] [--resume] [--robots R ...]
                      [--worlds W] [--backend B] [--features F] [--set KEY=VALUE ...]
                      [--config FILE] [--minutes M] [--episodes N] [--eval-splits S ...]

Unset flags keep the paper's defaults (``casnet_warp.config.TrainConfig``). ``--resume``
continues the run in ``--out`` from its last checkpoint with its saved configuration; flags
given with it override that configuration (a larger ``--steps`` extends the budget; anything
that changes learning is refused). ``--set`` overrides one algorithm hyperparameter (value
parsed as JSON, else kept as text), e.g. ``--set n_steps=128 --set lr=1e-4``.

Also home of :class:`ProgressBars`, the tqdm bars every command uses for long work.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

LABELS = {"train": "train", "eval": "evaluate", "baseline": "random policy"}


class ProgressBars:
    """A ``progress_fn`` for the API that draws one tqdm bar per phase on stderr."""

    def __init__(self, enabled: bool = True, file=None):
        self.enabled = enabled
        self.file = file if file is not None else sys.stderr
        self.bars: dict[str, object] = {}
        self._sim_errors: dict[str, dict] = {}

    def _warn_sim_errors(self, p) -> None:
        """One line naming the robots whose simulation blew up, whenever that count grows
        (shown even without bars: a blown-up world must never pass unnoticed)."""
        errs = dict(getattr(p, "sim_errors", None) or {})
        if not errs or errs == self._sim_errors.get(p.phase):
            return
        self._sim_errors[p.phase] = errs
        who = ", ".join(f"{n} ({c} episode{'s' if c != 1 else ''})"
                        for n, c in sorted(errs.items()))
        msg = (f"warning: {LABELS.get(p.phase, p.phase)}: the simulation blew up for {who}; "
               "such episodes end with the task's failure value")
        if self.enabled:
            from tqdm import tqdm

            tqdm.write(msg, file=self.file)
        else:
            print(msg, file=self.file)

    def __call__(self, p) -> None:
        self._warn_sim_errors(p)
        if not self.enabled:
            return
        from tqdm import tqdm

        bar = self.bars.get(p.phase)
        if bar is None or bar.total != p.total or p.done < bar.n:
            # One bar at a time: a phase that ends early (a time limit) leaves its bar open.
            self.close()
            unit = "step" if p.phase == "train" else "env step"
            bar = tqdm(total=p.total, desc=LABELS.get(p.phase, p.phase), unit=unit,
                       unit_scale=p.phase == "train", file=self.file, dynamic_ncols=True,
                       leave=p.phase == "train", mininterval=0.5)
            self.bars[p.phase] = bar
        bar.update(max(0, min(p.done, p.total) - bar.n))
        ret = p.metrics.get("rollout/ep_return_mean") if p.metrics else None
        if ret is not None:
            bar.set_postfix_str(f"return {ret:.1f}", refresh=False)
        if p.done >= p.total:
            bar.close()
            del self.bars[p.phase]

    def close(self) -> None:
        for bar in self.bars.values():
            bar.close()
        self.bars = {}


def parse_assignments(items: list[str] | None, what: str = "--set") -> dict:
    """``["k=v", ...]`` -> {k: v}, each value parsed as JSON when it is JSON, else text."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise ValueError(f"{what} {item!r}: expected KEY=VALUE")
        k, v = item.split("=", 1)
        k = k.strip()
        if not k:
            raise ValueError(f"{what} {item!r}: empty key")
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            out[k] = v
    return out


def add_training_flags(p: argparse.ArgumentParser) -> None:
    """Flags shared by ``train`` and ``quickstart`` (all default to None = not given)."""
    p.add_argument("--seed", type=int, help="random seed (default 1)")
    p.add_argument("--steps", type=int, dest="total_steps",
                   help="training budget in env steps summed over worlds (default: the paper's)")
    p.add_argument("--device", help="torch device: cpu (default), cuda or cuda:N")
    p.add_argument("--worlds", type=int, dest="worlds_per_robot",
                   help="parallel worlds per training robot")
    p.add_argument("--minutes", type=float,
                   help="stop learning after this many minutes of wall time")
    p.add_argument("--episodes", type=int, dest="eval_episodes",
                   help="evaluation episodes per robot at the end (default 10)")
    p.add_argument("--threads", type=int,
                   help="torch CPU threads of the update phase (default: $CASNET_WARP_THREADS "
                   "or 1; 2 pays only on a machine the run has to itself; rollouts and "
                   "evaluation always run on 1)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its last checkpoint")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "train",
        help="train a policy for a robot family (CASNET, Expert, HCP-E, HCP-I)",
        description="Train one policy for a robot family and write a run directory "
        "(config.json, progress.csv, TensorBoard events, checkpoint/, eval.json).",
    )
    p.add_argument("--family", help="reacher (default), crawler or manipulator")
    p.add_argument("--robots", nargs="+", metavar="ROBOT",
                   help="training robots (default: the family's training split)")
    p.add_argument("--algo", help="ppo, sac, ddpg_her, or the model-based shac and apg "
                   "(through the differentiable warp backend); default: the paper's for the "
                   "family")
    p.add_argument("--policy", help="casnet (default), expert, hcp_e or hcp_i")
    p.add_argument("--out", help="run directory, e.g. runs/NAME (default runs/casnet)")
    p.add_argument("--name", help="run name in reports (default: the directory name)")
    p.add_argument("--backend", help="physics backend: warp, mjwarp or mujoco")
    p.add_argument("--features", help="observation feature set: paper (default) or rich")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", dest="hparams",
                   help="override an algorithm hyperparameter (repeatable)")
    p.add_argument("--task", action="append", metavar="KEY=VALUE",
                   help="override a task field, e.g. max_steps=100 (repeatable)")
    p.add_argument("--eval-splits", nargs="*", metavar="SPLIT",
                   help="splits evaluated at the end: train, test, ood (default: train test; "
                   "'none' or no split: skip the evaluation)")
    p.add_argument("--checkpoint-every", type=int, help="iterations between checkpoints")
    p.add_argument("--config", help="start from this JSON config file")
    add_training_flags(p)
    p.set_defaults(func=run)
    return p


def config_from_args(args: argparse.Namespace, base=None):
    """The TrainConfig the flags describe: ``base`` (or ``--config``, or the run's saved config
    with ``--resume``, or the defaults) with every given flag applied."""
    from casnet_warp.config import TrainConfig

    out = getattr(args, "out", None)
    if base is None:
        if getattr(args, "config", None):
            base = TrainConfig.load(args.config)
        elif args.resume and out and (Path(out) / "config.json").is_file():
            base = TrainConfig.load(Path(out))
        else:
            base = TrainConfig()
    changes: dict = {}
    for flag in ("family", "algo", "policy", "out", "name", "backend", "features", "seed",
                 "total_steps", "device", "worlds_per_robot", "eval_episodes", "threads",
                 "checkpoint_every"):
        v = getattr(args, flag, None)
        if v is not None:
            changes[flag] = v
    if getattr(args, "robots", None):
        changes["robots"] = tuple(args.robots)
    elif "family" in changes and changes["family"] != base.family:
        changes["robots"] = None  # the new family's training split
        changes["hparams"] = {}
    if getattr(args, "hparams", None):
        changes["hparams"] = {**(changes.get("hparams", base.hparams)),
                              **parse_assignments(args.hparams)}
    if getattr(args, "task", None):
        changes["task"] = {**base.task, **parse_assignments(args.task, "--task")}
    if getattr(args, "eval_splits", None) is not None:
        splits = tuple(args.eval_splits)
        if "none" in splits:  # `--eval-splits none` (or a bare `--eval-splits`): no evaluation
            if len(splits) > 1:
                raise ValueError(f"--eval-splits: 'none' cannot be combined with other splits, "
                                 f"got {' '.join(splits)}")
            splits = ()
        changes["eval_splits"] = splits
    if getattr(args, "minutes", None) is not None:
        if args.minutes <= 0:
            raise ValueError(f"--minutes must be > 0, got {args.minutes}")
        changes["time_limit_s"] = float(args.minutes) * 60.0
    return base.replace(**changes)


def interrupted_message(out: str, command: str) -> str:
    """What to tell a user who pressed Ctrl-C: the last checkpoint survives."""
    return (f"casnet-warp {command}: interrupted; {out} keeps its last checkpoint, continue "
            f"with: casnet-warp {command} --out {out} --resume")


INTERRUPTED = object()
"""What :func:`interruptible` returns when Ctrl-C stopped the work."""


def interruptible(work, bars, out: str, command: str):
    """``work()``, closing the progress ``bars`` after it; :data:`INTERRUPTED` (after telling
    the user how to resume ``command`` on run directory ``out``) when Ctrl-C stopped it."""
    try:
        return work()
    except KeyboardInterrupt:
        bars.close()
        print(interrupted_message(out, command), file=sys.stderr)
        return INTERRUPTED
    finally:
        bars.close()


def print_eval_summary(results, file=None) -> None:
    """Mean return per split, e.g. ``test  10 robots  -69.0 +- 18.6``."""
    import numpy as np

    file = file or sys.stdout
    for split in ("train", "test", "ood", "custom"):
        rows = results.split(split)
        if not rows:
            continue
        means = np.array([r.mean for r in rows])
        print(f"  {split:<6} {len(rows):>2} robots  mean return {means.mean():8.2f}"
              f"  (per-robot std {means.std():.2f})", file=file)


def run(args: argparse.Namespace) -> int:
    from casnet_warp.api import read_eval, train
    from casnet_warp.rundir import lock_run_dir
    from casnet_warp.warpinit import init_warp

    cfg = config_from_args(args)
    cfg.validate()  # every range (seeds, counts) before a file is written
    init_warp()
    bars = ProgressBars(enabled=not args.no_progress)
    t0 = time.perf_counter()

    def work():
        # One writer per run directory, from before config.json is written to the end of the
        # evaluation: a second `train --out` on it is refused with this process's pid.
        with lock_run_dir(cfg.out):
            return train(cfg, resume=args.resume, progress_fn=bars)

    run_dir = interruptible(work, bars, cfg.out, "train")
    if run_dir is INTERRUPTED:
        return 130
    wall = time.perf_counter() - t0
    print(f"run directory: {run_dir}  ({wall / 60:.1f} min)")
    if (run_dir / "eval.json").is_file():
        res = read_eval(run_dir)
        print(f"evaluation ({res.method}, {res.episodes} episodes per robot):")
        print_eval_summary(res)
    return 0
