"""Writing a study's results: results.csv, table.md, plots, meta.json.

Statistics in the paper's format. A table row (one robot, or one DOV group of robots) gets the
values ``v`` = the mean return (or success ratio) of each (robot, seed) in the row; the cell
is mean +- population std of ``v``, so for a one-robot row the +- is the spread over seeds
(the paper's reacher stds, 0.6-8.7 on returns near -100, are of that size; the per-episode
spread is in results.csv). The cumulative row is :func:`analysis.tables.cumulative` over the
rows (the paper's formula, checked against its printed numbers).
"""

from __future__ import annotations

import csv
import io
import math
import os
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from analysis.tables import Stat, cumulative, mean_std
from casnet_warp.safeio import atomic_write
from experiments.core import command_line, git_commit, versions, write_json

__all__ = ["CSV_COLUMNS", "eval_rows", "write_csv", "row_stats", "fmt_stat", "bar_png",
           "write_meta", "ranking", "same_ranking"]

CSV_COLUMNS = ("study", "method", "seed", "tag", "robot", "split", "group", "dof", "episodes",
               "mean_return", "std_return", "success_ratio", "final_success_ratio",
               "final_distance", "forward_distance", "mean_speed", "dov_distance", "failed")


def eval_rows(study: str, method: str, seed: int | None, tag: str, ev: Mapping,
              split: str | None = None) -> list[dict]:
    """CSV rows of one evaluation (an ``EvalResults.to_dict()``)."""
    out = []
    for r in ev["robots"]:
        ret = np.asarray(r["returns"], dtype=np.float64)
        succ = r.get("successes")  # goal tasks: at any step (the authors' rule)
        last = r.get("final_successes")
        dist = r.get("final_distances")
        fwd, speed = r.get("forward_distances"), r.get("mean_speeds")
        out.append({
            "study": study, "method": method, "seed": "" if seed is None else int(seed),
            "tag": tag, "robot": r["robot"], "split": split or r.get("split") or "",
            "group": r.get("group") or "", "dof": int(r.get("dof") or 0),
            "episodes": int(ret.size), "mean_return": float(ret.mean()),
            "std_return": float(ret.std()),
            "success_ratio": "" if succ is None else float(np.mean(succ)),
            "final_success_ratio": "" if last is None else float(np.mean(last)),
            "final_distance": "" if dist is None else float(np.mean(dist)),
            "forward_distance": "" if fwd is None else float(np.mean(fwd)),
            "mean_speed": "" if speed is None else float(np.mean(speed)),
            "dov_distance": "" if r.get("dov_distance") is None else float(r["dov_distance"]),
        })
    return out


def write_csv(path: Path, rows: Sequence[Mapping], columns: Sequence[str] = CSV_COLUMNS) -> Path:
    """Write the rows atomically (:func:`casnet_warp.safeio.atomic_write`)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: (_num(v) if isinstance(v, float) else v) for k, v in r.items()})
    return atomic_write(path, buf.getvalue().encode(), "results table")


def _num(x: float) -> str:
    if not math.isfinite(x):
        raise ValueError(f"a result is not finite ({x}); refusing to write it")
    return f"{x:.6g}"


def row_stats(rows: Iterable[Mapping], key: str, value: str = "mean_return",
              order: Sequence[str] | None = None) -> tuple[dict[str, Stat], Stat | None]:
    """Row name (``rows[i][key]``: robot or group) -> Stat over its (robot, seed) values, and
    the cumulative Stat over those rows (module docstring)."""
    by: dict[str, list[float]] = {}
    for r in rows:
        v = r[value]
        if v == "" or v is None:
            continue
        by.setdefault(str(r[key]), []).append(float(v))
    names = [n for n in (order or sorted(by)) if n in by]
    stats = {n: mean_std(by[n]) for n in names}
    return stats, (cumulative(list(stats.values())) if stats else None)


def fmt_stat(s: Stat | tuple[float, float] | None, decimals: int = 1) -> str:
    if s is None:
        return "—"
    m, sd = (s.mean, s.std) if isinstance(s, Stat) else s
    return f"{m:.{decimals}f} ± {sd:.{decimals}f}"


def ranking(means: Mapping[str, float | None]) -> list[str]:
    """Methods from best (highest mean) to worst, those without a value left out."""
    have = {k: v for k, v in means.items() if v is not None}
    return sorted(have, key=lambda k: -have[k])


def same_ranking(ours: Mapping[str, float | None], paper: Mapping[str, float],
                 decimals: int = 1) -> str:
    """The "agrees?" cell: both rankings and whether they are the same (means compared as the
    table rounds them; equal means are a tie, which agrees with no strict ranking)."""
    have = {k: round(float(v), decimals) for k, v in ours.items() if k in paper and v is not None}
    b = ranking(paper)
    if len(have) < len(b):
        return f"paper {' > '.join(b)}; ours incomplete"
    a = ranking(have)
    text = a[0]
    for prev, cur in zip(a, a[1:], strict=False):
        text += (" = " if have[prev] == have[cur] else " > ") + cur
    if len(set(have.values())) < len(have):
        verdict = "no (tie)"
    elif a == b:
        verdict = "yes"
    elif a[0] == b[0] == "CASNET":
        verdict = "CASNET first in both"
    else:
        verdict = "no"
    return f"{verdict} (ours {text}; paper {' > '.join(b)})"


def bar_png(rows: Sequence[str], methods: Sequence[str],
            stats: Mapping[str, Mapping[str, Stat]], ylabel: str, title: str) -> bytes:
    """Grouped bars, one group per row, one bar per method, error bars = the stat's std."""
    from matplotlib.figure import Figure

    from analysis.plots import figure_to_png, method_colors

    fig = Figure(figsize=(max(6.0, 0.7 * len(rows) * max(1, len(methods)) / 2 + 2), 4.2))
    ax = fig.add_subplot()
    colors = method_colors(list(methods))
    width = 0.8 / max(1, len(methods))
    x = np.arange(len(rows))
    for i, m in enumerate(methods):
        mean = [stats[m][r].mean if r in stats[m] else np.nan for r in rows]
        std = [stats[m][r].std if r in stats[m] else 0.0 for r in rows]
        ax.bar(x + (i - (len(methods) - 1) / 2) * width, mean, width, yerr=std, capsize=2,
               label=m, color=colors[m])
    ax.set_xticks(x)
    ax.set_xticklabels(rows, rotation=45, ha="right", fontsize=8)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=11, loc="left")
    ax.legend(frameon=False, fontsize=8)
    fig.tight_layout()
    return figure_to_png(fig)


def write_meta(ctx, job_list, results: Mapping[str, dict], t_start: float, extra: dict) -> Path:
    """meta.json: command, seeds, versions, git commit, wall time per job and of this
    invocation, the history of invocations (so a resumed study shows what each one ran).

    Per job: its own ``commit`` and ``versions`` (recorded by the job itself; None for jobs
    that predate per-job records) and the ``params`` it ran with. The top-level ``git_commit``
    and ``versions`` are those of the invocation that wrote the file; a report-only
    regeneration (``ctx.report_only``) keeps the previous ones and adds itself to
    ``invocations``."""
    path = ctx.out / "meta.json"
    history = []
    old: dict = {}
    if os.path.lexists(path):
        from casnet_warp.safeio import read_json

        try:  # a regular file only (a link to another file is not read)
            old = dict(read_json(path, "study metadata"))
            history = list(old.get("invocations", []))
        except (AttributeError, TypeError, ValueError):
            old, history = {}, []
    report_only = bool(getattr(ctx, "report_only", False))
    wall = time.perf_counter() - t_start
    ran = [k for k, r in results.items() if r.get("_ran_now")]
    history.append({
        "started": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(time.time() - wall)),
        "wall_s": wall,
        "command": (f"casnet-warp experiment {ctx.name} --report-only --out {ctx.out}"
                    if report_only else command_line(ctx.argv or None)),
        "commit": git_commit(),
        "report_only": report_only, "ran": ran,
        "skipped": [k for k in results if k not in ran],
    })
    jobs = {}
    for j in job_list:
        r = results.get(j.key, {})
        jobs[j.key] = {
            "kind": j.kind, "label": j.label, "estimated_s": j.cost_s,
            "wall_s": r.get("wall_s"), "train_s": r.get("train_s"), "eval_s": r.get("eval_s"),
            "train_wall_total_s": r.get("train_wall_total_s"),
            "steps": r.get("steps"), "resumed_from": r.get("resumed_from"),
            "linked_from": r.get("linked_from"), "commit": r.get("commit"),
            # what the job ran with (its record), not what the current code would give it
            "versions": r.get("versions"), "params": r.get("params", j.params),
        }
    doc = {
        "study": ctx.name,
        "command": command_line(ctx.argv or None),
        "seeds": list(ctx.seeds),
        "smoke": ctx.smoke,
        "budget_scale": ctx.budget_scale,
        "workers": ctx.jobs,
        "executor": ctx.executor if ctx.address is None else f"{ctx.executor} {ctx.address}",
        "versions": versions(),
        "git_commit": git_commit(),
        "wall_s": wall,
        "job_wall_s_sum": float(sum((r.get("wall_s") or 0.0) for r in results.values())),
        "jobs": jobs,
        "invocations": history,
        **extra,
    }
    if report_only and old:
        # A regeneration from the job records: the study's command, commit, versions and wall
        # time stay those of the invocations that ran it; this one is in ``invocations``.
        for k in ("command", "smoke", "budget_scale", "workers", "executor", "versions",
                  "git_commit", "wall_s"):
            if k in old:
                doc[k] = old[k]
    return write_json(path, doc)
