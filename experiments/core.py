"""The study runner: a study is a list of jobs; jobs run in a pool of worker processes (or as
Ray tasks: :mod:`experiments.executors`), each finished job leaves ``<out>/jobs/<key>.json``
and is skipped on a rerun.

Layout of a study's output directory::

    <out>/runs/<key>/       run directories of the training jobs (api.train's contract;
                            interrupted jobs resume from their checkpoint)
    <out>/jobs/<key>.json   one per finished job: its evaluation results and timings
    <out>/log.txt           progress lines (also sent to the progress callback)
    <out>/results.csv, table.md, *.png, meta.json   written by the study's report step

Jobs are plain data (:class:`Job`: a kind, JSON-able parameters, dependencies), so the worker
processes (``spawn``: Warp and torch do not survive ``fork`` reliably) get them by value, and
a job's parameters are what ``meta.json`` records. A job may depend on others (a retraining on
its base run); the scheduler starts a job when its dependencies are done, longest first.

Progress from the workers (training steps, returns) travels through a queue to the parent,
which writes it to ``log.txt`` and hands it to ``progress`` (the CLI prints it; the library
does not).
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import json
import queue
import re
import shlex
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from experiments.executors import make_executor, short_message
from experiments.jobfiles import job_path, read_job, write_json
from experiments.provenance import git_commit, versions

__all__ = ["Job", "Context", "run_jobs", "read_job", "job_path", "versions", "git_commit",
           "write_json", "fmt_s", "simulate_schedule"]

ProgressFn = Callable[[str], None]
#: Terminal colour codes (Ray colours the task name in its tracebacks); kept out of log.txt.
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


@dataclass
class Job:
    """One unit of work of a study.

    Attributes:
        key: unique name inside the study, e.g. ``"casnet-s1"``; the run directory is
            ``<out>/runs/<key>`` and the result ``<out>/jobs/<key>.json``.
        kind: ``"train_eval"``, ``"random"``, ``"retrain"`` or ``"eval"`` (see
            :mod:`experiments.jobs`).
        params: JSON-able parameters of that kind.
        deps: keys of jobs that must finish first.
        cost_s: estimated seconds on one core of the development machine (scheduling order
            and the ETA; from the measured throughput in :mod:`experiments.budgets`).
        label: short description for the log.
    """

    key: str
    kind: str
    params: dict
    deps: tuple[str, ...] = ()
    cost_s: float = 60.0
    label: str = ""

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class Context:
    """Where and how a study runs (the arguments of :func:`experiments.run`)."""

    name: str
    out: Path
    seeds: tuple[int, ...]
    smoke: bool = False
    jobs: int = 2
    budget_scale: float = 1.0
    progress: ProgressFn | None = None
    argv: list[str] = field(default_factory=list)
    #: where the jobs run: ``"local"`` (the embedded process pool) or ``"ray"``
    #: (:mod:`experiments.executors`); ``address``: a Ray cluster (None: a local Ray).
    executor: str = "local"
    address: str | None = None
    #: a regeneration of the tables from the job records (no job runs; :mod:`experiments`
    #: ``.regenerate``): meta.json keeps the study's own command, commit and versions.
    report_only: bool = False
    #: torch device of the training jobs (``"cuda"``, ``"cuda:N"``): their observations,
    #: networks and updates; the physics backends stay as the study sets them. Evaluation
    #: runs on the CPU. ``"cpu"`` leaves the job parameters as they always were (finished
    #: CPU records match).
    device: str = "cpu"

    def log(self, msg: str) -> None:
        from casnet_warp.safeio import append_regular

        line = f"{time.strftime('%Y-%m-%d %H:%M:%S')} {msg}"
        # never through a link or into a FIFO planted at log.txt
        append_regular(self.out / "log.txt", (line + "\n").encode(), "study log")
        if self.progress is not None:
            self.progress(line)

    def run_dir(self, key: str) -> Path:
        return self.out / "runs" / key


def fmt_s(s: float) -> str:
    """Seconds as ``1h02m``, ``3m05s`` or ``12s``."""
    s = max(0.0, float(s))
    if s >= 3600:
        return f"{int(s // 3600)}h{int(s % 3600 // 60):02d}m"
    if s >= 60:
        return f"{int(s // 60)}m{int(s % 60):02d}s"
    return f"{s:.0f}s"


# ----------------------------------------------------------------------------------------------
# Parent side


def _first_difference(have, want, path: str = "params") -> str:
    """Where two JSON documents first differ, as ``path: recorded X, now Y``."""
    if isinstance(have, dict) and isinstance(want, dict):
        for k in sorted(set(have) | set(want), key=str):
            if k not in have:
                return f"{path}.{k}: not recorded, now {_short(want[k])}"
            if k not in want:
                return f"{path}.{k}: recorded {_short(have[k])}, now absent"
            if have[k] != want[k]:
                return _first_difference(have[k], want[k], f"{path}.{k}")
    if isinstance(have, list) and isinstance(want, list) and len(have) == len(want):
        for i, (a, b) in enumerate(zip(have, want, strict=True)):
            if a != b:
                return _first_difference(a, b, f"{path}[{i}]")
    return f"{path}: recorded {_short(have)}, now {_short(want)}"


def _short(v) -> str:
    t = f"{v:,}" if isinstance(v, int) and not isinstance(v, bool) else repr(v)
    return t if len(t) <= 60 else t[:57] + "..."


def run_jobs(ctx: Context, job_list: Sequence[Job]) -> dict[str, dict]:
    """Run every job not yet finished, ``ctx.jobs`` at a time; returns key -> result.

    A finished record (``<out>/jobs/<key>.json``) is the job's result only if it was run with
    the job's parameters.

    Raises:
        ValueError: finished records with other parameters than their jobs' (nothing runs).
        RuntimeError: naming the failed jobs (after letting the others finish)."""
    keys = [j.key for j in job_list]
    if len(set(keys)) != len(keys):
        raise ValueError(f"duplicate job keys: {sorted({k for k in keys if keys.count(k) > 1})}")
    by_key = {j.key: j for j in job_list}
    for j in job_list:
        missing = [d for d in j.deps if d not in by_key]
        if missing:
            raise ValueError(f"job {j.key} depends on unknown jobs {missing}")
    results: dict[str, dict] = {}
    stale: list[str] = []
    for j in job_list:
        r = read_job(ctx.out, j.key)
        if r is not None:
            want = json.loads(json.dumps(j.params))  # as recorded: tuples are lists
            if r.get("params") != want:
                stale.append(f"{j.key} ({_first_difference(r.get('params'), want)})")
                continue
            results[j.key] = r
    if stale:
        # A finished record made with other parameters (another --budget-scale, seeds' robots,
        # an older study definition) is neither skipped, which would mix settings in one
        # table, nor overwritten, which would lose it.
        raise ValueError(
            f"{ctx.out} holds finished jobs run with other parameters than this study's: "
            f"{'; '.join(stale)}. Write to another --out, or move {ctx.out}/jobs/<key>.json "
            "aside to run those jobs again")
    n = len(job_list)
    todo = [j for j in job_list if j.key not in results]
    if results:
        ctx.log(f"{len(results)}/{n} jobs already finished, skipped: {', '.join(results)}")
    if not todo:
        return {j.key: results[j.key] for j in job_list}
    total_cost = sum(j.cost_s for j in todo)
    ctx.log(f"running {len(todo)} jobs with {ctx.jobs} workers; estimated "
            f"{fmt_s(total_cost / max(1, min(ctx.jobs, len(todo))))}")
    t_start = time.perf_counter()
    failed: dict[str, str] = {}
    pending = sorted(todo, key=lambda j: -j.cost_s)
    running: dict[cf.Future, tuple[Job, float]] = {}
    done_cost = est_done = 0.0
    started = len(results)
    with make_executor(ctx.executor, ctx.jobs, ctx.address) as pool:
        ctx.log(f"executor: {pool.describe()}")
        q = pool.queue
        try:
            while pending or running:
                ready = [j for j in pending if all(d in results for d in j.deps)]
                blocked = [j for j in pending if any(d in failed for d in j.deps)]
                for j in blocked:
                    pending.remove(j)
                    failed[j.key] = "a job it depends on failed"
                for j in ready:
                    if len(running) >= ctx.jobs:
                        break
                    pending.remove(j)
                    fut = pool.submit(j.to_dict(), str(ctx.out))
                    running[fut] = (j, time.perf_counter())
                    started += 1
                    ctx.log(f"[job {started}/{n}] start {j.key}: {j.label or j.kind} "
                            f"(estimated {fmt_s(j.cost_s)})")
                if not running:
                    if pending:  # nothing ready and nothing running: unmet dependencies
                        for j in pending:
                            failed[j.key] = "dependencies never finished"
                        pending = []
                    break
                finished, _ = cf.wait(list(running), timeout=1.0,
                                      return_when=cf.FIRST_COMPLETED)
                _drain(q, ctx)
                for fut in finished:
                    j, t0 = running.pop(fut)
                    dt = time.perf_counter() - t0
                    try:
                        results[j.key] = {**fut.result(), "_ran_now": True}
                    except Exception as exc:  # noqa: BLE001 - report every failure at the end
                        failed[j.key] = short_message(exc)
                        # The whole traceback (the worker's, for both executors) goes to the
                        # log; the other jobs go on.
                        tb = _ANSI.sub("", "".join(traceback.format_exception(exc))).rstrip()
                        ctx.log(f"FAILED {j.key} after {fmt_s(dt)}: {failed[j.key]}\n{tb}")
                        continue
                    done_cost += j.cost_s
                    est_done += dt
                    left = sum(x.cost_s for x in pending) + sum(
                        max(0.0, x.cost_s - (time.perf_counter() - t)) for x, t in
                        running.values())
                    speed = est_done / done_cost if done_cost else 1.0
                    eta = left * speed / max(1, min(ctx.jobs, len(pending) + len(running)))
                    ctx.log(f"[{len(results)}/{n} done] {j.key} in {fmt_s(dt)}; elapsed "
                            f"{fmt_s(time.perf_counter() - t_start)}, ETA {fmt_s(eta)}")
        except BaseException:
            # Ctrl-C, SIGTERM (the CLI turns it into KeyboardInterrupt) or an error here:
            # stop the running jobs now rather than wait for them (the executor's exit
            # would); their checkpoints are crash-safe, so a rerun resumes them.
            ctx.log(f"interrupted: stopping {len(running)} running jobs "
                    f"({', '.join(j.key for j, _ in running.values())}); rerun the same "
                    "command to resume them")
            pool.kill()
            raise
        _drain(q, ctx)
    if failed:
        raise RuntimeError("jobs failed: " + "; ".join(f"{k}: {v}" for k, v in failed.items())
                           + f" (tracebacks in {ctx.out / 'log.txt'}; rerun to retry them)")
    # In the study's job order, not the order the jobs finished in: the report (results.csv)
    # must not depend on timing, the number of workers or the executor.
    return {j.key: results[j.key] for j in job_list if j.key in results}


def _drain(q: Any, ctx: Context) -> None:
    while True:
        try:
            msg = q.get_nowait()
        except (queue.Empty, EOFError, OSError):
            return
        ctx.log(msg)


def simulate_schedule(job_list: Sequence[Job], workers: int) -> float:
    """Wall time of ``job_list`` from the jobs' ``cost_s`` under the scheduler of
    :func:`run_jobs` (longest ready job first, ``workers`` at a time, dependencies respected)."""
    pending = sorted(job_list, key=lambda j: -j.cost_s)
    finish: dict[str, float] = {}
    free = [0.0] * max(1, workers)
    while pending:
        ready = [j for j in pending if all(d in finish for d in j.deps)]
        if not ready:
            raise ValueError("jobs with unmet dependencies: " + ", ".join(j.key for j in pending))
        free.sort()
        t = free[0]
        # the longest job whose dependencies are done by the time a worker is free
        now = [j for j in ready if all(finish[d] <= t for d in j.deps)]
        j = now[0] if now else min(ready, key=lambda j: max(finish[d] for d in j.deps))
        start = max([t] + [finish[d] for d in j.deps])
        finish[j.key] = start + j.cost_s
        free[0] = finish[j.key]
        pending.remove(j)
    return max(finish.values()) if finish else 0.0


def command_line(argv: Sequence[str] | None = None) -> str:
    """The command as typed (``casnet-warp experiment ...``), for meta.json."""
    args = list(sys.argv if argv is None else argv)
    if args and Path(args[0]).name in ("casnet-warp", "cli.py", "__main__.py"):
        args[0] = "casnet-warp"
    return " ".join(shlex.quote(a) for a in args)
