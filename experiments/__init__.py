"""Reproductions of the CASNET paper's experiments, one command each.

    >>> import experiments
    >>> experiments.run("reachers", out="results/reachers", seeds=(1, 2, 3))   # -> Path
    >>> experiments.run("dov-sweep", smoke=True, out="/tmp/sweep")              # seconds

Studies (:mod:`experiments.studies`): ``reachers``, ``crawlers``, ``manipulators``,
``new-dof``, ``dov-sweep``, ``dov-sweep-manipulators``. Each is a list of jobs run in a pool
of worker processes (:mod:`experiments.core`) or as Ray tasks on a local Ray or a cluster
(:mod:`experiments.executors`, ``executor="ray"``); finished jobs are skipped on a rerun and
an interrupted training job resumes from its checkpoint, so rerunning the same command
continues a study. The results (results.csv, table.md, plots, meta.json, log.txt) are written
by the command itself; :mod:`experiments.regenerate` rewrites them from a study's job records
without training (``casnet-warp experiment NAME --report-only``).

Layering: ``robots -> kinematics -> casnet_warp -> analysis -> experiments``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path

from experiments.core import Context, fmt_s, run_jobs, simulate_schedule
from experiments.executors import EXECUTORS
from experiments.report import write_meta
from experiments.studies import STUDIES, default_out, describe

__all__ = ["run", "STUDIES", "describe", "names", "projected_s"]


def names() -> list[str]:
    return list(STUDIES)


def projected_s(name: str, seeds: Sequence[int] = (1, 2, 3), jobs: int = 2,
                budget_scale: float = 1.0, out: str | Path | None = None) -> float:
    """Projected wall time (s) of a full study from the measured throughput
    (:mod:`experiments.budgets`) and the scheduler, assuming nothing is finished yet (and, for
    new-dof and the DOV sweeps, no reachers or manipulators study beside ``out`` to reuse)."""
    ctx = Context(name=name, out=Path(out) if out is not None else Path("/nonexistent") / name,
                  seeds=tuple(seeds), jobs=jobs, budget_scale=budget_scale)
    return simulate_schedule(STUDIES[name].jobs(ctx), jobs)


def run(
    name: str,
    out: str | Path | None = None,
    seeds: Sequence[int] = (1, 2, 3),
    smoke: bool = False,
    jobs: int = 2,
    budget_scale: float = 1.0,
    progress: Callable[[str], None] | None = None,
    argv: Sequence[str] | None = None,
    executor: str = "local",
    address: str | None = None,
    device: str = "cpu",
) -> Path:
    """Run (or continue) study ``name``; returns its output directory.

    Args:
        name: one of :func:`names`.
        out: output directory (default ``results/<name>``).
        seeds: training seeds (the paper: 1, 2, 3).
        smoke: a few robots and tiny budgets (seconds; the test suite runs this).
        jobs: worker processes (2 on the 2-core development machine).
        budget_scale: multiply every training budget (1.0: the reacher study's 3 M steps are
            the paper's; 0.5 halves every budget).
        progress: called with each progress line (the log lines of ``<out>/log.txt``).
        argv: the command line to record in meta.json (default ``sys.argv``).
        executor: ``"local"`` (a pool of ``jobs`` worker processes, the default) or ``"ray"``
            (every job a Ray task; :mod:`experiments.executors`). Same jobs, same seeds, same
            results either way.
        address: with ``executor="ray"``, the cluster to use (``"auto"``, ``"ray://host:10001"``);
            None starts a local Ray with ``jobs`` CPUs for the study and stops it afterwards.
            The output directory must be visible to every node (shared storage).
        device: torch device of the training jobs' observations, networks and updates (``"cuda"``,
            ``"cuda:N"``; checked here before any job runs). The physics backends and the
            evaluation stay where the study puts them. A job trained on another device is a
            job with other parameters: finished CPU records are not reused for it.

    Raises:
        ValueError: unknown study or bad arguments.
        RuntimeError: some jobs failed (the others are kept; rerun to retry).
    """
    if name not in STUDIES:
        raise ValueError(f"unknown study {name!r}; choose from {', '.join(STUDIES)}")
    from experiments.jobfiles import check_study_options

    check_study_options(tuple(seeds), budget_scale, jobs)  # before anything is written
    seeds, jobs = tuple(int(s) for s in seeds), int(jobs)
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor {executor!r}; choose from {', '.join(EXECUTORS)}")
    if address is not None and executor != "ray":
        raise ValueError("address is for the ray executor (executor='ray')")
    from casnet_warp.config import ConfigError, check_device

    try:
        device = check_device(device)
    except ConfigError as exc:
        raise ValueError(str(exc)) from None
    study = STUDIES[name]
    ctx = Context(name=name, out=Path(out) if out is not None else default_out(name),
                  seeds=seeds, smoke=bool(smoke), jobs=int(jobs),
                  budget_scale=float(budget_scale), progress=progress,
                  argv=list(argv) if argv is not None else [], executor=executor,
                  address=address, device=device)
    from casnet_warp.rundir import lock_run_dir
    from casnet_warp.safeio import check_outputs
    from experiments.jobfiles import REPORT_OUTPUTS

    # A link, FIFO or device at an output's name is refused before the first job runs; one
    # study process per output directory (a second is refused with the first one's pid).
    check_outputs(ctx.out, REPORT_OUTPUTS, "study output")
    with lock_run_dir(ctx.out, "study directory"):
        t0 = time.perf_counter()
        ctx.log(f"study {name}: seeds {list(seeds)}, {'smoke, ' if smoke else ''}"
                f"{jobs} workers ({executor}), budget scale {budget_scale:g}, "
                f"{'' if device == 'cpu' else f'training on {device}, '}output {ctx.out}")
        job_list = study.jobs(ctx)
        results = run_jobs(ctx, job_list)
        check_outputs(ctx.out, REPORT_OUTPUTS, "study output")
        summary = study.report(ctx, job_list, results)
        write_meta(ctx, job_list, results, t0, {"summary": summary})
        ctx.log(f"study {name} finished in {fmt_s(time.perf_counter() - t0)}: "
                f"{ctx.out}/table.md")
    return ctx.out
