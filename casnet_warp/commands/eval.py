"""``casnet-warp eval``: evaluate a trained run zero-shot on robots it never saw.

    casnet-warp eval RUN --split test|train|ood|ROBOT|FILE ... [--episodes N] [--seed S]
                         [--random] [--no-save] [--stochastic]
    casnet-warp eval RUN Reacher-v21 my_arm.xml          # robots may also follow RUN
    casnet-warp eval RUN --robots ur5.urdf panda.urdf --fix-joint panda_finger_joint1 ...
    casnet-warp eval RUN --episodes 1 Reacher-v21        # ... before or after the options
    casnet-warp eval RUN --robots go2.xml --ground --heading 90  # a vendor quadruped on a floor

Robots: a split of the run's family (``train``, ``test``, ``ood``), registered names, or paths
to a user's MJCF/URDF robot file (read with ``robots.io.load_robot``); default: ``test``. The
results are merged into ``RUN/eval.json`` (so ``casnet-warp report`` shows them) unless
``--no-save``. ``--random`` also runs the random-policy baseline on the same episodes and adds
its return and the normalised score to the table.

Robot files are read here with the reader options (``--inertia-from-geometry``,
``--fix-joint``, ``--floating``, as for ``robots show``). A robot that cannot be placed in the
run's family's DOV space (e.g. a legged robot for a manipulator run) gets no DOV distance and a
line that says why.

Episodes whose simulation blew up are scored with the task's failure value, counted in the
table's "blown up" column and in eval.json (``sim_errors``), and named in a warning; the exit
status is then 1.
"""

from __future__ import annotations

import argparse
import math
import sys


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "eval",
        help="evaluate a trained run on robots (names, splits, MJCF/URDF files)",
        description="Evaluate a trained run zero-shot on registered robots, a split of its "
        "family, or a user's MJCF/URDF robot file.",
    )
    p.add_argument("run", metavar="RUN", help="run directory written by `casnet-warp train`")
    p.add_argument("robots", nargs="*", metavar="ROBOT",
                   help="robots to evaluate (names, splits or files); also via --split")
    p.add_argument("--split", nargs="+", metavar="SPLIT|ROBOT", default=None,
                   help="train, test, ood, robot names or robot files (default: test)")
    p.add_argument("--robots", nargs="+", metavar="ROBOT", default=None, dest="robot_list",
                   help="robots to evaluate: names or MJCF/URDF files (same as positional)")
    from casnet_warp.commands.robots import add_reader_options

    add_reader_options(p)
    p.add_argument("--ground", action="store_true",
                   help="put a robot file's floating robot on a floor: the ground plane on, the "
                   "torso's start height so that its lowest point (hinges at 0) is on z = 0 "
                   "(default: as the file is; a vendor's robot alone has no floor)")
    p.add_argument("--heading", type=float, default=0.0, metavar="DEG",
                   help="turn a robot file's robot by DEG about the torso's +z (90: a file's "
                   "+x forward becomes the crawler task's +y; default 0)")
    p.add_argument("--episodes", type=int, default=10, help="episodes per robot (default 10)")
    p.add_argument("--seed", type=int, default=None,
                   help="episode seed (default: the run's eval_seed)")
    p.add_argument("--random", action="store_true",
                   help="also evaluate the random policy on the same episodes")
    p.add_argument("--stochastic", action="store_true",
                   help="sample actions instead of taking the mean")
    p.add_argument("--no-save", action="store_true", help="do not merge into RUN/eval.json")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run, trailing_positionals="robots")  # robots after options too
    return p


def format_table(rows: list[list[str]], header: list[str], right: set[int]) -> str:
    """A plain-text table with aligned columns (``right``: right-aligned column indices)."""
    widths = [max(len(header[i]), *(len(r[i]) for r in rows)) if rows else len(header[i])
              for i in range(len(header))]

    def line(cells):
        return "  ".join(c.rjust(w) if i in right else c.ljust(w)
                         for i, (c, w) in enumerate(zip(cells, widths, strict=True))).rstrip()

    sep = "  ".join("-" * w for w in widths)
    return "\n".join([line(header), sep, *(line(r) for r in rows)])


def _fmt(x: float | None, spec: str = ".1f") -> str:
    return "" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def results_table(results, random_results=None, best=None) -> str:
    """Per-robot table: robot, split, DOF, return mean +- std, [random, score], [goal tasks:
    success ratio at any step and at the last step, final distance to the goal], DOV
    distance."""
    from casnet_warp.api import compare_with_random

    header = ["robot", "split", "DOF", f"{results.method} return"]
    cmp = None
    if random_results is not None:
        header += ["random return", "score %"]
        cmp = {c.robot: c for c in compare_with_random(results, random_results, best)}
    goal = any(r.successes is not None for r in results.robots)
    if goal:
        # any step: the authors' rule (the paper's success ratios); last step, and the
        # distance left there
        header += ["success (any step)", "success (last step)", "final dist. (m)"]
    blown = any(r.sim_errors for r in results.robots)
    if blown:
        header.append("blown up")
    header.append("DOV dist.")
    rows = []
    for r in results.robots:
        row = [r.robot, r.split, str(r.dof or ""), f"{r.mean:.1f} +- {r.std:.1f}"]
        if cmp is not None:
            c = cmp[r.robot]
            row += [_fmt(c.random_mean), _fmt(c.score, ".0f")]
        if goal:
            succ = None if r.successes is None else float(r.successes.mean())
            last = None if r.final_successes is None else float(r.final_successes.mean())
            dist = None if r.final_distances is None else float(r.final_distances.mean())
            row += [_fmt(succ, ".2f"), _fmt(last, ".2f"), _fmt(dist, ".3f")]
        if blown:
            row.append(f"{r.sim_errors}/{len(r.returns)}" if r.sim_errors else "")
        row.append(_fmt(r.dov_distance, ".3f"))
        rows.append(row)
    right = set(range(2, len(header)))
    return format_table(rows, header, right)


def dov_notes(results, robots, family: str) -> list[str]:
    """Why a robot file has no DOV distance to the run's family (one line each)."""
    from robots.dov import dov_vector

    by_name = {r.name: r for r in robots}
    out = []
    for r in results.robots:
        if r.dov_distance is not None or r.robot not in by_name:
            continue
        try:
            dov_vector(by_name[r.robot], family=family)
            why = "no training robot to compare with"
        except (ValueError, KeyError, TypeError) as exc:
            why = str(exc)
        out.append(f"DOV distance of {r.robot} to the {family} family: not defined ({why})")
    return out


def run(args: argparse.Namespace) -> int:
    from casnet_warp.api import (
        evaluate,
        evaluate_random,
        load_run_config,
        reward_upper_bound,
    )
    from casnet_warp.commands.robots import reader_options
    from casnet_warp.commands.train import ProgressBars
    from casnet_warp.config import MAX_EVAL_EPISODES, MAX_SEED
    from casnet_warp.evaluation import looks_like_path
    from casnet_warp.rundir import check_config_family
    from casnet_warp.warpinit import init_warp
    from robots.io import load_robot

    # Ranges first: nothing is read, run or written for a count out of range.
    if not 1 <= args.episodes <= MAX_EVAL_EPISODES:
        raise ValueError(f"--episodes must be in [1, {MAX_EVAL_EPISODES}], got {args.episodes}")
    if args.seed is not None and not 0 <= args.seed <= MAX_SEED:
        raise ValueError(f"--seed must be in [0, {MAX_SEED}], got {args.seed}")
    targets = list(args.robots) + list(args.robot_list or []) + list(args.split or [])
    if not targets:
        targets = ["test"]
    opts = reader_options(args)
    files = [t for t in targets if looks_like_path(t)]
    if opts and not files:
        raise ValueError("--inertia-from-geometry / --fix-joint / --lock / --floating / --root "
                         "apply to robot files, and no robot file was given")
    if (args.ground or args.heading) and not files:
        raise ValueError("--ground / --heading apply to robot files, and no robot file was given")
    if not math.isfinite(args.heading):
        raise ValueError(f"--heading must be a finite angle in degrees, got {args.heading}")
    targets = [load_robot(t, **opts) if looks_like_path(t) else t for t in targets]
    cfg = load_run_config(args.run)
    check_config_family(cfg.family, cfg.robots, args.run)
    for t, name in zip(targets, [*args.robots, *(args.robot_list or []), *(args.split or [])],
                       strict=False):
        # the rule `export` and `render` apply: a file of the run's family or of none
        if not isinstance(t, str) and t.family not in (cfg.family, "custom"):
            raise ValueError(f"robot file {name}: its robot {t.name!r} is labelled a "
                             f"{t.family!r}; this run was trained on the {cfg.family} family")
    seed = cfg.eval_seed if args.seed is None else args.seed
    init_warp()
    bars = ProgressBars(enabled=not args.no_progress)
    try:
        res = evaluate(args.run, targets, episodes=args.episodes, seed=seed,
                       deterministic=not args.stochastic, save=not args.no_save,
                       progress_fn=bars, ground=args.ground, heading=args.heading)
        rnd = None
        if args.random:
            rnd = evaluate_random(args.run, targets, episodes=args.episodes, seed=seed,
                                  progress_fn=bars, ground=args.ground, heading=args.heading)
    finally:
        bars.close()
    print(f"{res.method} ({cfg.algo}, seed {cfg.seed}) on {len(res.robots)} robots, "
          f"{res.episodes} episodes each, episode seed {seed}")
    print(results_table(res, rnd, reward_upper_bound(cfg)))
    for line in dov_notes(res, [t for t in targets if not isinstance(t, str)], cfg.family):
        print(line)
    if rnd is not None and reward_upper_bound(cfg) is not None:
        print(f"score = 100 (R - R_random) / (R_max - R_random), R_max = "
              f"{reward_upper_bound(cfg):g} (the reward's upper bound)")
    blown = [r for r in res.robots if r.sim_errors]
    if blown:
        print("warning: the simulation blew up in " + ", ".join(
            f"{r.sim_errors} of {len(r.returns)} episodes of {r.robot}" for r in blown)
            + "; those episodes are scored with the task's failure value (every step left at "
            "the reward's lower bound), not the policy's; check the robot's armature, damping "
            "and timestep", file=sys.stderr)
    if not args.no_save:
        print(f"results merged into {args.run}/eval.json", file=sys.stderr)
    return 1 if blown else 0
