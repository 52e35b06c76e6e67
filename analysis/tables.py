"""Per-robot results tables in the paper's format: mean +- std per robot and method, best in bold,
a cumulative row at the bottom; rendered as markdown and as HTML.

The cumulative row. The paper does not say how it is computed, but its tables pin it down: for
Table "Performance comparison: Reacher domain" (Expert column) the mean of the ten per-robot means
is -92.2 and sqrt(mean(std_i^2) + var(mean_i)) = 27.2, both as printed (CASNET -69.0 +- 18.6,
HCP-I -83.6 +- 23.5 and the manipulator table's 0.82 +- 0.18 check out the same way; the plain std
of the means would give 27.0, 18.3 and 0.06). That is the mean and population std of all episodes
pooled, every robot weighted equally (law of total variance). :func:`cumulative` computes exactly
this, so robots with more evaluation episodes do not dominate. Per-robot stds are population
stds (ddof=0) to match.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from casnet_warp.rundir import RobotResult

__all__ = [
    "ResultsTable",
    "Stat",
    "cumulative",
    "mean_std",
    "results_table",
]

Metric = Literal["return", "success"]


@dataclass(frozen=True)
class Stat:
    """Mean, population std and count of a set of values."""

    mean: float
    std: float
    n: int


def mean_std(values: Sequence[float] | np.ndarray) -> Stat:
    """Mean and population standard deviation (ddof=0) of (n,) values, n >= 1."""
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 1 or v.size == 0:
        raise ValueError(f"mean_std needs a non-empty 1-D array, got shape {v.shape}")
    return Stat(mean=float(v.mean()), std=float(v.std()), n=int(v.size))


def cumulative(stats: Sequence[Stat]) -> Stat:
    """The paper's cumulative row: pool all robots with equal weight.

    mean = mean_i(mean_i); std = sqrt(mean_i(std_i^2) + var_i(mean_i)) (population variance),
    which is the std of all episodes pooled when every robot has the same number of episodes.
    ``n`` is the number of robots.
    """
    if not stats:
        raise ValueError("cumulative needs at least one robot")
    means = np.array([s.mean for s in stats])
    stds = np.array([s.std for s in stats])
    return Stat(
        mean=float(means.mean()),
        std=float(math.sqrt(float(np.mean(stds**2) + means.var()))),
        n=len(stats),
    )


def _fmt(x: float, decimals: int) -> str:
    s = f"{x:.{decimals}f}"
    # "-0.0" reads as a sign error in a table.
    if s.lstrip("-").strip("0.") == "":
        s = s.lstrip("-")
    return s


@dataclass(frozen=True)
class ResultsTable:
    """Rows = robots, columns = methods, cells = Stat (or None where not evaluated).

    Attributes:
        metric: "return" (average episode return) or "success" (success ratio).
        methods: column order.
        robots: row order.
        cells: (robot, method) -> Stat or None.
        totals: method -> cumulative Stat over that method's evaluated robots, or None.
        split: robot -> "train" / "test" / None; training robots are marked with * as in the
            paper.
        decimals: digits after the point.
        title: caption.
    """

    metric: str
    methods: tuple[str, ...]
    robots: tuple[str, ...]
    cells: dict[tuple[str, str], Stat | None]
    totals: dict[str, Stat | None]
    split: dict[str, str | None] = field(default_factory=dict)
    decimals: int = 1
    title: str = ""

    @property
    def header(self) -> str:
        return "Avg. return ± std" if self.metric == "return" else "Success ratio ± std"

    def best(self, robot: str | None) -> set[str]:
        """Methods with the highest mean in a row (robot None = cumulative row), as rounded."""
        row = self.totals if robot is None else {m: self.cells[(robot, m)] for m in self.methods}
        vals = {m: round(s.mean, self.decimals) for m, s in row.items() if s is not None}
        if len(vals) < 2:
            return set()
        top = max(vals.values())
        return {m for m, v in vals.items() if v == top}

    def incomplete(self, method: str) -> bool:
        """True if the method lacks some robots (its cumulative covers fewer rows)."""
        return any(self.cells[(r, method)] is None for r in self.robots)

    def _cell(self, s: Stat | None) -> str:
        if s is None:
            return "—"
        return f"{_fmt(s.mean, self.decimals)} ± {_fmt(s.std, self.decimals)}"

    def _name(self, robot: str) -> str:
        return robot + ("*" if self.split.get(robot) == "train" else "")

    def _notes(self) -> list[str]:
        notes = []
        if any(v == "train" for v in self.split.values()):
            notes.append("* training robot; all others are evaluated zero-shot.")
        short = [m for m in self.methods if self.incomplete(m)]
        if short:
            notes.append(
                "Cumulative over evaluated robots only for: " + ", ".join(short) + " (— = not run)."
            )
        notes.append(
            "Cumulative: all episodes pooled, every robot weighted equally. "
            "Best mean per row in bold."
        )
        return notes

    def to_markdown(self) -> str:
        """GitHub-flavoured markdown table, caption and notes below it."""
        lines = []
        if self.title:
            lines.append(f"**{self.title}** ({self.header})")
            lines.append("")
        lines.append("| Robot | " + " | ".join(self.methods) + " |")
        lines.append("|---|" + "---:|" * len(self.methods))

        def row(name: str, robot: str | None, stats: Mapping[str, Stat | None]) -> str:
            best = self.best(robot)
            cells = []
            for m in self.methods:
                txt = self._cell(stats[m])
                cells.append(f"**{txt}**" if m in best else txt)
            return f"| {name} | " + " | ".join(cells) + " |"

        for r in self.robots:
            lines.append(row(self._name(r), r, {m: self.cells[(r, m)] for m in self.methods}))
        lines.append(row("**Cumulative**", None, self.totals))
        lines.append("")
        # Two trailing spaces keep the notes on separate lines; a bare * would start emphasis.
        lines.extend("_" + n.replace("*", "\\*") + "_  " for n in self._notes())
        return "\n".join(lines) + "\n"

    def to_html(self) -> str:
        """An HTML <table> (class "results") with <caption>; styling is left to the page."""
        e = html.escape
        out = ['<table class="results">']
        if self.title:
            out.append(f"<caption>{e(self.title)}</caption>")
        out.append("<thead><tr><th scope='col'>Robot</th>")
        out.extend(f"<th scope='col'>{e(m)}</th>" for m in self.methods)
        out.append("</tr>")
        out.append(
            f"<tr class='sub'><th></th><th colspan='{len(self.methods)}'>{e(self.header)}</th></tr>"
        )
        out.append("</thead><tbody>")

        def row(name: str, robot: str | None, stats: Mapping[str, Stat | None], cls: str) -> str:
            best = self.best(robot)
            tds = []
            for m in self.methods:
                s = stats[m]
                if s is None:
                    tds.append("<td class='na'>—</td>")
                    continue
                c = " class='best'" if m in best else ""
                mean, std = _fmt(s.mean, self.decimals), _fmt(s.std, self.decimals)
                tds.append(
                    f"<td{c}><span class='m'>{mean}</span><span class='pm'> ± </span>"
                    f"<span class='s'>{std}</span></td>"
                )
            return f"<tr{cls}><th scope='row'>{e(name)}</th>{''.join(tds)}</tr>"

        for r in self.robots:
            cls = " class='train'" if self.split.get(r) == "train" else ""
            out.append(row(self._name(r), r, {m: self.cells[(r, m)] for m in self.methods}, cls))
        out.append("</tbody><tfoot>")
        out.append(row("Cumulative", None, self.totals, " class='cumulative'"))
        out.append("</tfoot></table>")
        out.append("<p class='table-notes'>" + "<br>".join(e(n) for n in self._notes()) + "</p>")
        return "\n".join(out)


def results_table(
    results: Mapping[str, Sequence[RobotResult]],
    *,
    metric: Metric = "return",
    robots: Sequence[str] | None = None,
    splits: Sequence[str | None] | None = None,
    decimals: int | None = None,
    title: str = "",
) -> ResultsTable:
    """Build the per-robot table for several methods.

    Args:
        results: method name -> its RobotResults (one per robot; column order = mapping order).
        metric: "return" for mean episode return, "success" for success ratio (robots without
            successes get an empty cell).
        robots: row order; default = order of first appearance across methods.
        splits: keep only robots whose split is in this list (e.g. ("test",) for the paper's
            zero-shot tables); None keeps all. The cumulative row covers the kept rows.
        decimals: default 1 for returns, 2 for success ratios.
        title: caption.
    """
    if metric not in ("return", "success"):
        raise ValueError(f"metric must be 'return' or 'success', got {metric!r}")
    if not results:
        raise ValueError("results_table needs at least one method")
    by_method: dict[str, dict[str, RobotResult]] = {}
    split: dict[str, str | None] = {}
    order: list[str] = []
    for method, rows in results.items():
        seen: dict[str, RobotResult] = {}
        for rr in rows:
            if rr.robot in seen:
                raise ValueError(f"method {method!r} lists robot {rr.robot!r} twice")
            seen[rr.robot] = rr
            prev = split.get(rr.robot)
            if prev is not None and rr.split is not None and prev != rr.split:
                raise ValueError(
                    f"robot {rr.robot!r} is {prev!r} for one method and {rr.split!r} for another"
                )
            if rr.robot not in split or prev is None:
                split[rr.robot] = rr.split
            if rr.robot not in order:
                order.append(rr.robot)
        by_method[method] = seen
    if robots is not None:
        unknown = [r for r in robots if r not in split]
        if unknown:
            raise ValueError(f"robots not in any method's results: {unknown}")
        order = list(robots)
    if splits is not None:
        order = [r for r in order if split.get(r) in splits]
    if not order:
        raise ValueError("no robots left to tabulate (check robots= and splits=)")

    cells: dict[tuple[str, str], Stat | None] = {}
    totals: dict[str, Stat | None] = {}
    for method, seen in by_method.items():
        col = []
        for r in order:
            rr = seen.get(r)
            if rr is None:
                s = None
            elif metric == "return":
                s = mean_std(rr.returns)
            else:
                s = None if rr.successes is None else mean_std(rr.successes)
            cells[(r, method)] = s
            if s is not None:
                col.append(s)
        totals[method] = cumulative(col) if col else None
    return ResultsTable(
        metric=metric,
        methods=tuple(by_method),
        robots=tuple(order),
        cells=cells,
        totals=totals,
        split={r: split.get(r) for r in order},
        decimals=(1 if metric == "return" else 2) if decimals is None else decimals,
        title=title,
    )
