"""The file each finished job of a study leaves, ``<out>/jobs/<key>.json``: written by the
runner (:mod:`experiments.core`), read by the runner (to skip finished jobs), by the job kinds
(:mod:`experiments.jobs`: a job's dependencies) and by the studies' report steps.

A study directory may come from someone else (``--report-only`` regenerates its tables), so a
record is read like any user-supplied file (:func:`casnet_warp.safeio.read_json`: a regular
file, at most 64 MB, strict JSON) and validated field by field (:func:`check_job_record`:
types, ranges, names), each problem a :class:`JobRecordError` naming the file and the field.
A record cut short or corrupt is an error, not "not finished". ``meta.json`` is read the same
way (:func:`read_meta`), and the study's options are range-checked before anything is written
(:func:`check_study_options`).
"""

from __future__ import annotations

import json
import math
import numbers
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from casnet_warp.config import MAX_SEED
from casnet_warp.safeio import atomic_write, check_plain_name, read_json

__all__ = ["JobRecordError", "MAX_BUDGET_SCALE", "REPORT_OUTPUTS", "check_job_record",
           "check_study_options", "job_path", "read_job", "read_meta", "write_json"]

#: Largest ``--budget-scale``: 1000 x the paper's budgets is years of CPU time already.
MAX_BUDGET_SCALE = 1000.0
#: What a study's report step and the runner write in its folder (checked before writing:
#: :func:`casnet_warp.safeio.check_outputs`).
REPORT_OUTPUTS = ("results.csv", "table.md", "meta.json", "log.txt", "*.png")
#: Largest ``--jobs``.
MAX_JOBS = 1024
#: Per-episode lists of an evaluation entry besides ``returns``.
_EPISODE_LISTS = ("final_distances", "forward_distances", "mean_speeds")


class JobRecordError(ValueError):
    """A job record or meta.json that does not follow the format; names the file and field."""


def write_json(path: Path, doc: Any) -> Path:
    """Write JSON atomically (a job killed mid-write leaves no half file behind)."""
    return atomic_write(path, (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode())


def job_path(out: Path, key: str) -> Path:
    return out / "jobs" / f"{key}.json"


def read_job(out: Path, key: str) -> dict | None:
    """The result of a finished job, or None if it has not finished (no record, or a record
    whose status is not ``"done"``).

    Raises:
        JobRecordError: the record is a symbolic link, FIFO or device, too large, not JSON
            (cut short, corrupt) or has a field of the wrong type or range.
    """
    p = job_path(Path(out), key)
    if not os.path.lexists(p):
        return None
    doc = read_json(p, "job record", error=JobRecordError)
    if not isinstance(doc, dict):
        raise JobRecordError(f"job record {p}: top level must be a JSON object, got "
                             f"{type(doc).__name__}")
    if doc.get("status") != "done":
        return None
    check_job_record(doc, p)
    return doc


# ----------------------------------------------------------------------------------------------
# Field checks


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_integral(v: Any) -> bool:
    """An integer of any kind (numpy's too), not a boolean."""
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)


def _fail(p: Path, field: str, problem: str) -> None:
    raise JobRecordError(f"job record {p}: {field} {problem}")


def _opt_str(d: Mapping, k: str, p: Path, where: str) -> None:
    if d.get(k) is not None and not isinstance(d[k], str):
        _fail(p, f"{where}.{k}", f"must be a string, got {d[k]!r}")


def _count(d: Mapping, k: str, p: Path, where: str, lo: int = 0, required: bool = False) -> None:
    if d.get(k) is None:
        if required:
            _fail(p, f"{where}.{k}", "is missing")
        return
    if not _is_int(d[k]) or d[k] < lo:
        _fail(p, f"{where}.{k}", f"must be an integer >= {lo}, got {d[k]!r}")


def _numbers(v: Any, p: Path, field: str, n: int | None, lo: float | None = None,
             hi: float | None = None, bools: bool = False) -> int:
    if not isinstance(v, list) or not v:
        _fail(p, field, f"must be a non-empty list of numbers, got {_short(v)}")
    for i, x in enumerate(v):
        if isinstance(x, bool) and bools:
            continue
        if not _is_num(x):
            _fail(p, f"{field}[{i}]", f"must be a finite number, got {_short(x)}")
        if (lo is not None and x < lo) or (hi is not None and x > hi):
            _fail(p, f"{field}[{i}]", f"must lie in [{lo}, {hi}], got {x!r}")
    if n is not None and len(v) != n:
        _fail(p, field, f"has {len(v)} entries for {n} returns")
    return len(v)


def _short(v: Any) -> str:
    text = json.dumps(v) if not isinstance(v, str) else repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _check_robot(r: Any, p: Path, where: str, seen: set) -> None:
    if not isinstance(r, dict):
        _fail(p, where, f"must be an object, got {_short(r)}")
    name = r.get("robot")
    if not isinstance(name, str) or not name:
        _fail(p, f"{where}.robot", f"must be a non-empty string, got {_short(name)}")
    if name in seen:
        _fail(p, f"{where}.robot", f"{name!r} appears twice")
    seen.add(name)
    where = f"{where} ({name})"
    n = _numbers(r.get("returns"), p, f"{where}.returns", None)
    if r.get("successes") is not None:
        _numbers(r["successes"], p, f"{where}.successes", n, 0.0, 1.0, bools=True)
    for k in _EPISODE_LISTS:
        if r.get(k) is not None:
            _numbers(r[k], p, f"{where}.{k}", n)
    _count(r, "dof", p, where)
    _count(r, "sim_errors", p, where)
    if (r.get("sim_errors") or 0) > n:
        _fail(p, f"{where}.sim_errors", f"is {r['sim_errors']}, more than the {n} episodes")
    d = r.get("dov_distance")
    if d is not None and (not _is_num(d) or d < 0):
        _fail(p, f"{where}.dov_distance", f"must be a finite number >= 0, got {_short(d)}")
    for k in ("split", "group", "nearest_train"):
        _opt_str(r, k, p, where)


def _check_eval(tag: str, ev: Any, p: Path) -> None:
    where = f"evals.{tag}"
    if not isinstance(ev, dict):
        _fail(p, where, f"must be an object, got {_short(ev)}")
    _opt_str(ev, "method", p, where)
    _count(ev, "episodes", p, where, lo=1)
    _count(ev, "seed", p, where)
    robots = ev.get("robots")
    if not isinstance(robots, list) or not robots:
        _fail(p, f"{where}.robots", f"must be a non-empty list of robot results, got "
              f"{_short(robots)}")
    seen: set = set()
    for i, r in enumerate(robots):
        _check_robot(r, p, f"{where}.robots[{i}]", seen)
    per = ev.get("episodes_per_robot")
    if per is not None:
        if not isinstance(per, dict):
            _fail(p, f"{where}.episodes_per_robot", f"must be an object, got {_short(per)}")
        for k, v in per.items():
            if not _is_int(v) or v < 1:
                _fail(p, f"{where}.episodes_per_robot.{k}", f"must be an integer >= 1, got "
                      f"{_short(v)}")


def check_job_record(doc: Mapping, p: Path) -> None:
    """Validate a finished job record (raises :class:`JobRecordError` naming ``p`` and the
    field). Checked: ``key``/``kind``/``commit``/``finished`` are strings, ``params`` and
    ``versions`` objects, timings finite and >= 0, ``steps`` a count, ``run_dir`` a run
    directory under a ``runs/`` folder, and every evaluation (``evals``): its robots a
    non-empty list of objects with a name, finite returns (numbers, not booleans), successes
    in [0, 1], per-episode lists as long as the returns, counts (``dof``, ``sim_errors``,
    ``episodes``) non-negative integers, DOV distances finite and >= 0."""
    for k in ("key", "kind", "commit", "finished", "linked_from", "base_run"):
        _opt_str(doc, k, p, "")
    for k in ("params", "versions", "breakdown"):
        if doc.get(k) is not None and not isinstance(doc[k], dict):
            _fail(p, k, f"must be an object, got {_short(doc[k])}")
    for k in ("wall_s", "train_s", "eval_s", "train_wall_total_s"):
        v = doc.get(k)
        if v is not None and (not _is_num(v) or v < 0):
            _fail(p, k, f"must be a finite number >= 0, got {_short(v)}")
    for k in ("steps", "steps_asked", "resumed_from"):
        _count(doc, k, p, "")
    run_dir = doc.get("run_dir")
    if run_dir is not None:
        rd = Path(run_dir) if isinstance(run_dir, str) else None
        if rd is None or rd.parent.name != "runs" or not rd.name or rd.name in (".", ".."):
            _fail(p, "run_dir", f"must be a run directory <study>/runs/<job>, got "
                  f"{_short(run_dir)}")
    evals = doc.get("evals")
    if evals is not None:
        if not isinstance(evals, dict):
            _fail(p, "evals", f"must be an object (tag -> evaluation), got {_short(evals)}")
        for tag, ev in evals.items():
            _check_eval(tag, ev, p)


# ----------------------------------------------------------------------------------------------
# meta.json and the study's options


def check_study_options(seeds: Sequence[Any], budget_scale: Any, jobs: Any = 1,
                        *, prefix: str = "") -> None:
    """Refuse seeds, budget scale or worker count out of range (ValueError naming the option,
    ``prefix`` before it: ``"--"`` for the command line), before anything is written."""
    seeds = list(seeds)
    if not seeds or any(not _is_integral(s) or not 0 <= s <= MAX_SEED for s in seeds):
        raise ValueError(f"{prefix}seeds must be integers in [0, {MAX_SEED}], got "
                         f"{_short(seeds)}")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"{prefix}seeds must be distinct, got {seeds}")
    if not _is_num(budget_scale) or not 0 < budget_scale <= MAX_BUDGET_SCALE:
        raise ValueError(f"{prefix}budget-scale must be a number in (0, {MAX_BUDGET_SCALE:g}], "
                         f"got {budget_scale!r}" if prefix else
                         f"budget_scale must be a number in (0, {MAX_BUDGET_SCALE:g}], got "
                         f"{budget_scale!r}")
    if not _is_integral(jobs) or not 1 <= jobs <= MAX_JOBS:
        raise ValueError(f"{prefix}jobs must be an integer in [1, {MAX_JOBS}], got {jobs!r}")


def read_meta(out: Path) -> dict:
    """``<out>/meta.json``, validated: an object whose ``seeds`` (distinct integers in range),
    ``budget_scale`` (in (0, MAX_BUDGET_SCALE]), ``smoke`` (boolean), ``workers`` (count),
    ``study`` and ``command`` (strings) are what a regeneration reads.

    Raises:
        FileNotFoundError: no meta.json (not a study directory).
        JobRecordError: not a regular file, not JSON, or a field of the wrong type or range.
    """
    p = Path(out) / "meta.json"
    if not os.path.lexists(p):
        raise FileNotFoundError(f"{p} not found: not a study directory written by "
                                "`casnet-warp experiment`")
    doc = read_json(p, "study metadata", error=JobRecordError)
    if not isinstance(doc, dict):
        raise JobRecordError(f"study metadata {p}: top level must be a JSON object, got "
                             f"{type(doc).__name__}")

    def bad(field: str, problem: str) -> None:
        raise JobRecordError(f"study metadata {p}: {field} {problem}")

    seeds = doc.get("seeds")
    if not isinstance(seeds, list):
        bad("seeds", f"must be a list of integers, got {_short(seeds)}")
    try:
        check_study_options(seeds, doc.get("budget_scale", 1.0), doc.get("workers") or 1)
    except ValueError as exc:
        raise JobRecordError(f"study metadata {p}: "
                             + str(exc).replace("jobs must", "workers must")) from None
    if not isinstance(doc.get("smoke", False), bool):
        bad("smoke", f"must be true or false, got {_short(doc.get('smoke'))}")
    for k in ("study", "command", "git_commit", "executor"):
        if doc.get(k) is not None and not isinstance(doc[k], str):
            bad(k, f"must be a string, got {_short(doc[k])}")
    if doc.get("study") is not None:
        check_plain_name(doc["study"], f"study metadata {p}: study", error=JobRecordError)
    return doc
