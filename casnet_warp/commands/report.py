"""``casnet-warp report``: one self-contained HTML report (plus markdown) of trained runs.

    casnet-warp report RUN [--against RUN ...] [-o report.html] [--title T] [--no-baselines]
                       [--no-rollouts]

Reads the run directories (``casnet_warp.rundir``) and writes ``report.html`` (one file: CSS
inline, figures embedded, nothing fetched) and ``report.md`` beside it, through
``analysis.report``. Baseline runs kept inside RUN (``RUN/baselines/*``, e.g. the quickstart's
random policy) join the comparison unless ``--no-baselines``. Default output:
``RUN/report.html``. The "Rollouts" section shows key frames of one deterministic episode per
family, rendered by MuJoCo offscreen (``casnet_warp.render``; EGL on a headless machine);
``--no-rollouts`` leaves it out.
"""

from __future__ import annotations

import argparse
from datetime import datetime, timezone
from pathlib import Path

from casnet_warp.rundir import BASELINE_DIR, CONFIG


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "report",
        help="write a self-contained HTML (and markdown) report of runs",
        description="Build a self-contained HTML report (tables, training curves, t-SNE of "
        "representations, transfer vs DOV distance) of one run, compared with others.",
    )
    p.add_argument("run", metavar="RUN", help="run directory")
    p.add_argument("--against", nargs="+", metavar="RUN", default=[],
                   help="other runs to compare with (e.g. baselines, other seeds)")
    p.add_argument("-o", "--output", help="HTML file to write (default RUN/report.html); "
                   "the markdown goes beside it")
    p.add_argument("--title", help="report title (default: the run name)")
    p.add_argument("--no-baselines", action="store_true",
                   help="leave out the baseline runs kept in RUN/baselines/")
    p.add_argument("--seed", type=int, default=0, help="seed of t-SNE and bootstraps")
    p.add_argument("--no-rollouts", action="store_true",
                   help="no key frames of an episode per family (they run the policy and "
                   "render with MuJoCo, a few seconds)")
    p.set_defaults(func=run)
    return p


def baseline_runs(run: Path) -> list[Path]:
    """Run directories under ``run/baselines/`` (sorted)."""
    root = run / BASELINE_DIR
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if (p / CONFIG).is_file())


def write(runs: list[Path], output: Path, title: str | None = None, seed: int = 0,
          rollouts: bool = True):
    """Build the report of ``runs`` and write ``output`` (.html) and its .md beside it."""
    from analysis.report import build_report_from_runs, write_report

    if output.suffix.lower() not in (".html", ".htm"):
        raise ValueError(f"-o {output}: the report is HTML; give a file name ending in .html")
    for r in runs:
        if not r.is_dir():
            raise FileNotFoundError(f"run directory {r} does not exist")
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    report = build_report_from_runs(runs, title=title, seed=seed,
                                    generated=f"casnet-warp report, {stamp}",
                                    rollouts=rollouts)
    return write_report(report, output.parent, stem=output.stem)


def run(args: argparse.Namespace) -> int:
    run_dir = Path(args.run)
    runs = [run_dir] + [Path(a) for a in args.against]
    if not args.no_baselines:
        runs += [b for b in baseline_runs(run_dir) if b not in runs]
    output = Path(args.output) if args.output else run_dir / "report.html"
    paths = write(runs, output, args.title, args.seed, rollouts=not args.no_rollouts)
    print(f"report: {paths.html}")
    print(f"markdown: {paths.markdown}")
    return 0
