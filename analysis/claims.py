"""Claims with uncertainty: is an order between two methods resolved over the training seeds?

A study's "agrees?" cell compares the paper's ranking of the methods with ours. Our means come
from a few training seeds, so a difference of means is only a claim where the seeds resolve it.
Here every comparison is a **paired t interval over seeds**: for methods A and B evaluated on
the same robots with the same evaluation episodes, the per-seed differences
``d_s = v_A(s) - v_B(s)`` (``v``: that seed's mean over the row's robots), their mean and the
95 % interval ``mean(d) +- t(0.975, n - 1) sd(d) / sqrt(n)`` (``sd`` with ddof=1). The order
A > B is *resolved* when the interval excludes 0, in the direction of its sign.

A ranking claim (the paper's "CASNET > HCP-I > Expert") holds pairwise: ``yes`` when every pair
the paper orders is resolved in the paper's direction, ``no`` when at least one is resolved
against it, ``unresolved`` otherwise. The paper's ± are its stds over seeds; the paper's order
is the order of its means (equal means order nothing).

A baseline without a training seed (random, zero action: one deterministic run) pairs with
every seed of the other method: ``d_s = v_A(s) - v_baseline``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats as _st

__all__ = ["PairedDiff", "RankingClaim", "WinCount", "paired_t", "ranking_claim", "t_975",
           "win_count", "interval_verdict", "mean_interval",
           "paired_values"]

#: The comparisons' confidence level (two-sided).
CONFIDENCE = 0.95


def t_975(df: int) -> float:
    """The 0.975 quantile of Student's t with ``df`` >= 1 degrees of freedom (4.303 for 2)."""
    if df < 1:
        raise ValueError(f"t quantile needs df >= 1, got {df}")
    return float(_st.t.ppf(0.975, df))


@dataclass(frozen=True)
class PairedDiff:
    """Mean of the paired differences ``a - b`` over ``n`` seeds and its 95 % t interval.

    ``low``/``high`` are -inf/+inf with fewer than two seeds (nothing is resolved)."""

    a: str
    b: str
    mean: float
    low: float
    high: float
    n: int

    @property
    def sign(self) -> int:
        """+1: a > b resolved; -1: a < b resolved; 0: the interval contains 0."""
        if self.low > 0:
            return 1
        if self.high < 0:
            return -1
        return 0

    def text(self, decimals: int = 1) -> str:
        """``CASNET−HCP-I +11.9 [+3.1, +20.7]``."""
        def f(x: float) -> str:
            return f"{x:+.{decimals}f}" if math.isfinite(x) else ("-inf" if x < 0 else "+inf")

        return f"{self.a}−{self.b} {f(self.mean)} [{f(self.low)}, {f(self.high)}]"


def paired_t(a: Sequence[float] | float, b: Sequence[float] | float, name_a: str = "A",
             name_b: str = "B") -> PairedDiff:
    """Paired t interval (95 %) of ``a - b``: (n,) per-seed values of two methods in the same
    seed order; a scalar on either side is a baseline without seeds, paired with every seed."""
    av = np.atleast_1d(np.asarray(a, dtype=np.float64))
    bv = np.atleast_1d(np.asarray(b, dtype=np.float64))
    if av.size == 1 and bv.size > 1:
        av = np.full_like(bv, av[0])
    if bv.size == 1 and av.size > 1:
        bv = np.full_like(av, bv[0])
    if av.shape != bv.shape or av.ndim != 1 or av.size == 0:
        raise ValueError(f"paired_t needs two equal-length 1-D arrays, got {av.shape} and "
                         f"{bv.shape}")
    d = av - bv
    n = int(d.size)
    m = float(d.mean())
    if n < 2:
        return PairedDiff(name_a, name_b, m, -math.inf, math.inf, n)
    half = t_975(n - 1) * float(d.std(ddof=1)) / math.sqrt(n)
    return PairedDiff(name_a, name_b, m, m - half, m + half, n)


@dataclass(frozen=True)
class RankingClaim:
    """The verdict on the paper's ranking ``paper_order`` (best first) from our per-seed values:
    ``pairs`` holds every pair the paper orders, each as ``paper's better - paper's worse``."""

    verdict: str
    paper_order: tuple[str, ...]
    pairs: tuple[PairedDiff, ...]

    def text(self, decimals: int = 1) -> str:
        """The table cell: verdict, the paper's order, each pair's interval."""
        if not self.pairs:
            return self.verdict
        return (f"{self.verdict} (paper {' > '.join(self.paper_order)}; "
                + "; ".join(p.text(decimals) for p in self.pairs) + ")")


def _paper_order(paper_means: Mapping[str, float]) -> list[str]:
    return sorted(paper_means, key=lambda k: -paper_means[k])


def ranking_claim(per_seed: Mapping[str, Mapping[int, float] | float],
                  paper_means: Mapping[str, float]) -> RankingClaim:
    """The paper's ranking of ``paper_means`` (method -> the paper's mean) judged by ours.

    Args:
        per_seed: method -> {seed: our value of that seed} (a float: a baseline without
            seeds). Pairs are formed over the seeds both methods have.
        paper_means: method -> the paper's mean; methods missing from ``per_seed`` make the
            claim ``"incomplete"``.
    """
    order = _paper_order(paper_means)
    if any(m not in per_seed for m in order):
        return RankingClaim("incomplete", tuple(order), ())
    pairs = []
    for i, hi in enumerate(order):
        for lo in order[i + 1:]:
            if paper_means[hi] == paper_means[lo]:
                continue  # the paper orders nothing between equal means
            a, b = paired_values(per_seed[hi], per_seed[lo])
            pairs.append(paired_t(a, b, hi, lo))
    signs = [p.sign for p in pairs]
    verdict = ("no" if -1 in signs else "yes" if signs and all(s == 1 for s in signs)
               else "unresolved")
    return RankingClaim(verdict, tuple(order), tuple(pairs))


Seeded = Mapping[int, float] | float


def paired_values(a: Seeded, b: Seeded) -> tuple[list[float] | float, list[float] | float]:
    """Per-seed values of two methods for :func:`paired_t`: ``{seed: value}`` mappings paired
    over the seeds both have (in seed order); a float (a baseline without seeds) as it is."""
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        seeds = sorted(set(a) & set(b))
        return [float(a[s]) for s in seeds], [float(b[s]) for s in seeds]
    fa = [float(a[s]) for s in sorted(a)] if isinstance(a, Mapping) else float(a)
    fb = [float(b[s]) for s in sorted(b)] if isinstance(b, Mapping) else float(b)
    return fa, fb


@dataclass(frozen=True)
class WinCount:
    """How many rows ``a`` wins against ``b`` by its mean, and how many of those wins (and of
    the losses) the seeds resolve."""

    a: str
    b: str
    rows: int
    wins: int
    resolved_wins: int
    resolved_losses: int

    def text(self, what: str = "rows") -> str:
        return (f"{self.a} > {self.b} in {self.wins} of {self.rows} {what} ({self.resolved_wins}"
                f" resolved; {self.resolved_losses} resolved the other way)")


def win_count(diffs: Sequence[PairedDiff]) -> WinCount:
    """Win count over rows from each row's ``a - b`` paired difference."""
    if not diffs:
        raise ValueError("win_count needs at least one row")
    a, b = diffs[0].a, diffs[0].b
    return WinCount(a, b, len(diffs), sum(d.mean > 0 for d in diffs),
                    sum(d.sign == 1 for d in diffs), sum(d.sign == -1 for d in diffs))


def interval_verdict(low: float, high: float, value: float) -> str:
    """A claimed value against our 95 % interval: ``no (ours larger|smaller)`` when the interval
    excludes it, else ``unresolved`` (consistent with it, which a few seeds cannot confirm)."""
    if low > value:
        return "no (ours larger)"
    if high < value:
        return "no (ours smaller)"
    return "unresolved (consistent with it)"


def mean_interval(values: Sequence[float]) -> PairedDiff:
    """Mean of (n,) per-seed values with its 95 % t interval (a one-sample ``paired_t``)."""
    return paired_t(values, 0.0, "value", "0")
