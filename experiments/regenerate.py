"""A study's tables from its directory, without training; baselines added to finished studies.

- :func:`regenerate`: rebuild results.csv, table.md, the plots and meta.json from
  ``<out>/jobs/*.json`` and ``<out>/meta.json`` (seeds, budget scale, smoke) with the current
  report code. Nothing runs; a job record the study's job list names but the directory lacks is
  an error. ``casnet-warp experiment NAME --report-only``.
- :func:`add_baseline`: run a baseline policy without training (``"zero"``: every control 0)
  on the evaluation episodes of a finished study's random-policy job and write it as the job
  the study command writes for it (``jobs/zero.json``; ``zero-sweep.json`` beside
  ``random-sweep.json``). The episodes are those of the recorded random job only if this code
  reproduces its returns, so the random policy is run again on the first evaluation entry
  first and must give the recorded returns exactly; ``task`` overrides task fields whose
  default changed since the study ran (recorded in the job's params).
"""

from __future__ import annotations

import shlex
import time
from collections.abc import Callable, Mapping
from pathlib import Path

from casnet_warp.rundir import lock_run_dir
from casnet_warp.safeio import check_outputs
from experiments.core import Context, job_path, read_job, write_json
from experiments.jobfiles import REPORT_OUTPUTS, read_meta
from experiments.report import write_meta
from experiments.studies import STUDIES

__all__ = ["regenerate", "add_baseline", "BaselineMismatch"]


class BaselineMismatch(RuntimeError):
    """The current code does not reproduce a study's recorded random-policy returns."""


def regenerate(name: str, out: str | Path, progress: Callable[[str], None] | None = None,
               argv: list[str] | None = None) -> Path:
    """Rewrite study ``name``'s tables in ``out`` from its job records; returns ``out``.

    Reads ``meta.json`` and the job records as untrusted files (regular files only, validated
    field by field: :mod:`experiments.jobfiles`) and writes nothing until all are read; a
    symbolic link, FIFO, device or hard-linked file at an output's name is refused. The
    study directory's writer lock is held throughout (a running study is not rewritten).

    Raises:
        ValueError: unknown study, ``out`` holds another study, a record or meta.json that does
            not follow the format (:class:`experiments.jobfiles.JobRecordError`, naming the
            file and field), an output name taken by something other than a regular file.
        RuntimeError: job records missing (run the study command to produce them).
    """
    if name not in STUDIES:
        raise ValueError(f"unknown study {name!r}; choose from {', '.join(STUDIES)}")
    out = Path(out)
    meta = read_meta(out)
    if meta.get("study") not in (None, name):
        raise ValueError(f"{out} holds the {meta['study']!r} study, not {name!r}")
    with lock_run_dir(out, "study directory"):
        return _regenerate(name, out, meta, progress, argv)


def _regenerate(name: str, out: Path, meta: dict, progress, argv) -> Path:
    t0 = time.perf_counter()
    study = STUDIES[name]
    ctx = Context(name=name, out=out, seeds=tuple(int(s) for s in meta["seeds"]),
                  smoke=bool(meta.get("smoke")), jobs=int(meta.get("workers") or 1),
                  budget_scale=float(meta.get("budget_scale", 1.0)), progress=progress,
                  argv=list(argv) if argv is not None else shlex.split(meta.get("command", "")),
                  report_only=True)
    job_list = study.jobs(ctx)
    results = {j.key: read_job(out, j.key) for j in job_list}
    missing = sorted(k for k, r in results.items() if r is None)
    if missing:
        raise RuntimeError(f"{out}: no finished record of the jobs {', '.join(missing)}; run "
                           f"the study command to produce them (the report needs them)")
    check_outputs(out, REPORT_OUTPUTS, "study output")
    summary = study.report(ctx, job_list, results)
    write_meta(ctx, job_list, results, t0, {"summary": summary})
    return out


def _random_key(out: Path) -> str:
    for k in ("random", "random-sweep"):
        if (out / "jobs" / f"{k}.json").is_file():
            return k
    raise FileNotFoundError(f"{out}/jobs has no random-policy job (random.json or "
                            "random-sweep.json)")


def add_baseline(out: str | Path, policy: str = "zero", task: Mapping | None = None,
                 note: Callable[[str], None] | None = None) -> Path:
    """Evaluate the ``policy`` baseline on a finished study's recorded evaluation episodes and
    write its job record (module docstring); returns the record's path. An existing record is
    kept (returned as it is)."""
    from experiments import jobs as J

    if policy != "zero":
        raise ValueError(f"unknown baseline {policy!r} (the random one is in every study)")
    out = Path(out)
    rkey = _random_key(out)
    key = rkey.replace("random", policy)
    if read_job(out, key) is not None:
        return out / "jobs" / f"{key}.json"
    rdoc = read_job(out, rkey)
    if rdoc is None:
        raise RuntimeError(f"{out}/jobs/{rkey}.json is not a finished job")
    p = rdoc["params"]
    cfg_d = dict(p["config"])
    if task:
        cfg_d["task"] = {**cfg_d.get("task", {}), **dict(task)}
    say = note or (lambda _m: None)
    J.worker_init(1)
    check = _check_reproduces(out, rkey, rdoc, cfg_d, say)
    job = {"key": key, "kind": "random", "deps": [],
           "params": {"config": cfg_d, "eval": p["eval"], "policy": policy}}
    doc = J.execute(job, str(out), None)
    doc["reproduces_random"] = check
    return write_json(job_path(out, key), doc)


def _check_reproduces(out: Path, rkey: str, rdoc: Mapping, cfg_d: dict,
                      say: Callable[[str], None]) -> dict:
    """Run the random policy again on the first evaluation entry (one robot unless the entry
    splits episodes by DOF) and compare with the recorded returns."""
    import numpy as np

    from casnet_warp.config import TrainConfig
    from experiments.jobs import _evaluate

    e = dict(rdoc["params"]["eval"][0])
    if not e.get("per_dof_episodes"):
        e["robots"] = list(e["robots"])[:1]
    tmp = out / "runs" / f"{rkey}-check"
    cfg = TrainConfig.from_dict({**cfg_d, "out": str(tmp)})
    again = _evaluate(tmp, [e], say, random_cfg=cfg, baseline="random")[e["tag"]]
    ref = {r["robot"]: r["returns"] for r in rdoc["evals"][e["tag"]]["robots"]}
    worst = 0.0
    for r in again["robots"]:
        a = np.asarray(r["returns"], dtype=np.float64)
        b = np.asarray(ref.get(r["robot"], []), dtype=np.float64)
        if a.shape != b.shape:
            raise BaselineMismatch(f"{r['robot']}: {a.size} episodes now, {b.size} recorded")
        worst = max(worst, float(np.max(np.abs(a - b))) if a.size else 0.0)
    if worst > 1e-9:
        raise BaselineMismatch(
            f"{out}: the random policy's returns differ from {rkey}.json by up to {worst:.3g} "
            "(the task or the simulation changed since the study ran; pass the task fields "
            "that changed as `task`)")
    say(f"random policy reproduces {rkey}.json on {len(again['robots'])} robots exactly")
    return {"job": rkey, "tag": e["tag"], "robots": [r["robot"] for r in again["robots"]],
            "max_abs_diff": worst}
