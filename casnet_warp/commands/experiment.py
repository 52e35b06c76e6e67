"""``casnet-warp experiment``: reproduce one of the paper's experiments with one command.

    casnet-warp experiment NAME [--out results/NAME] [--seeds 1 2 3] [--jobs 2] [--smoke]
                           [--budget-scale X] [--device cuda] [--executor local|ray
                           [--address ADDRESS]]
    casnet-warp experiment NAME --report-only [--out results/NAME]
    casnet-warp experiment --list

NAME: ``reachers``, ``crawlers``, ``manipulators``, ``new-dof``, ``dov-sweep``,
``dov-sweep-manipulators``. Rerunning the same command continues a study: finished jobs are
skipped, an interrupted training job resumes from its checkpoint. Progress lines go to stderr
and ``<out>/log.txt``; the results (results.csv, table.md, plots, meta.json) to ``--out``.
``--report-only`` rewrites those from the study's ``jobs/*.json`` and ``meta.json`` without
running any job (the committed results are regenerated this way when the report changes).

``--executor ray`` runs every job as a Ray task instead of in the embedded process pool: on a
local Ray started for the study (no ``--address``) or on a running cluster (``--address auto``
or ``ray://HOST:10001``); ``--out`` must then be on storage every node mounts at the same path
(docs/experiments.md, "On a cluster").

This is the one place where the ``casnet_warp`` package reaches up into ``experiments`` (the
layer above it): the CLI is the shared entry point, so the import is made inside the handler.
"""

from __future__ import annotations

import argparse
import signal
import sys


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "experiment",
        help="reproduce one of the paper's experiments (reachers, crawlers, manipulators, "
        "new-dof, dov-sweep, dov-sweep-manipulators)",
        description="Run (or continue) one of the paper's studies: train every method and "
        "seed, evaluate zero-shot, write results.csv, table.md (the paper's format, with its "
        "numbers beside ours), plots and meta.json.",
    )
    p.add_argument("name", nargs="?", help="study name (see --list)")
    p.add_argument("--list", action="store_true", help="list the studies and their budgets")
    p.add_argument("--out", default=None, help="output directory (default results/NAME)")
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3],
                   help="training seeds (default 1 2 3, the paper's)")
    p.add_argument("--jobs", type=int, default=2,
                   help="jobs at a time: worker processes, one core each (default 2), or Ray "
                   "tasks in flight")
    p.add_argument("--smoke", action="store_true",
                   help="a few robots and tiny budgets (seconds; what the tests run)")
    p.add_argument("--budget-scale", type=float, default=1.0,
                   help="multiply every training budget (default 1: the paper's budgets, "
                   "reachers 3 M steps; 0.5 halves them)")
    p.add_argument("--device", default="cpu",
                   help="torch device of the training jobs' observations, networks and updates "
                   "(cpu, cuda, cuda:N; default cpu); physics stays on the study's CPU "
                   "backends, evaluation on the CPU")
    p.add_argument("--executor", choices=["local", "ray"], default="local",
                   help="where jobs run: local (a pool of --jobs processes, default) or ray "
                   "(Ray tasks; pip install -e \".[ray]\")")
    p.add_argument("--address", default=None,
                   help="with --executor ray: the cluster (auto, ray://HOST:10001); default: "
                   "start a local Ray with --jobs CPUs for this study")
    p.add_argument("--report-only", action="store_true",
                   help="no training: rewrite results.csv, table.md, the plots and meta.json "
                   "from the study's jobs/*.json and meta.json in --out (seeds and budget "
                   "scale from meta.json)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    import experiments
    from casnet_warp.warpinit import init_warp

    if args.list:
        rows = experiments.describe()
        width = max(len(r[0]) for r in rows)
        for name, what, budget in rows:
            print(f"{name:<{width}}  {what}  [{budget}]")
        return 0
    if not args.name:
        raise ValueError("give a study name (casnet-warp experiment --list shows them)")
    if not args.report_only:  # ranges by option name, before the output folder is made
        from experiments.jobfiles import check_study_options

        check_study_options(args.seeds, args.budget_scale, args.jobs, prefix="--")
    init_warp()

    def stop(signum, frame):  # `kill PID` stops the study like Ctrl-C (workers included)
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)

    def progress(line: str) -> None:
        if not args.quiet:
            print(line, file=sys.stderr, flush=True)

    if args.report_only:
        from experiments.regenerate import regenerate
        from experiments.studies import default_out

        out = args.out if args.out is not None else default_out(args.name)
        try:
            out = regenerate(args.name, out, progress=progress)
        except (RuntimeError, FileNotFoundError) as exc:
            print(f"casnet-warp experiment: {exc}", file=sys.stderr)
            return 1
        print((out / "table.md").read_text())
        return 0
    try:
        out = experiments.run(args.name, out=args.out, seeds=args.seeds, smoke=args.smoke,
                              jobs=args.jobs, budget_scale=args.budget_scale,
                              progress=progress, argv=sys.argv, executor=args.executor,
                              address=args.address, device=args.device)
    except KeyboardInterrupt:
        print("interrupted; rerun the same command to continue (finished jobs are kept, "
              "training resumes from its last checkpoint)", file=sys.stderr)
        return 130
    except RuntimeError as exc:
        print(f"casnet-warp experiment: {exc}", file=sys.stderr)
        return 1
    print((out / "table.md").read_text())
    return 0
