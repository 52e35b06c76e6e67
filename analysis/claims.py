"""Claims with uncertainty: is an order between two methods resolved over the training seeds?

A study's "agrees?" cell compares the paper's ranking of the methods with ours. Our means come
from a few training seeds, so a difference of means is only a claim where the seeds resolve it.

Two methods (CASNET and HCP-I, or either and the Experts) are **unpaired** over seeds: seed k
of one shares nothing with seed k of the other (other networks, other data), so pairing them
would make the verdict depend on an arbitrary matching. Every comparison between methods is a
**Welch t interval** (95 %) of the difference of means, :func:`welch_t`: with per-seed values
``a`` (n_a,) and ``b`` (n_b,) (``v``: that seed's mean over the row's robots),
``se^2 = s_a^2 / n_a + s_b^2 / n_b`` (ddof=1) and the Welch-Satterthwaite degrees of freedom
``df = se^4 / ((s_a^2/n_a)^2 / (n_a - 1) + (s_b^2/n_b)^2 / (n_b - 1))``; the interval is
``mean(a) - mean(b) +- t(0.975, df) se``. Why Welch and not a bootstrap over seeds: with 3 seeds
a bootstrap has 10 distinct resamples per method and its percentile interval is far too narrow
(it ignores that the spread itself is estimated from 3 values); the t interval accounts for
that, and Welch's does not assume equal spreads (the Experts' spread over seeds is several
times CASNET's in the reacher table).

A baseline without a training seed (random, zero action: one deterministic run on the same
episodes) has no spread over seeds: ``a`` against it is a one-sample t interval of
``a - baseline`` (df = n_a - 1), which is Welch's with ``s_b = 0``.

**Paired** intervals (:func:`paired_t`) only where the design pairs the values: the same run
before and after retraining (the new-DOF loss), the same policy on two robot sets.

The order A > B is *resolved* when the interval excludes 0, in the direction of its sign.
A ranking claim (the paper's "CASNET > HCP-I > Expert") holds pairwise: ``yes`` when every pair
the paper orders is resolved in the paper's direction, ``no`` when at least one is resolved
against it, ``unresolved`` otherwise. The paper's ± are its stds over seeds; the paper's order
is the order of its means (equal means order nothing).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats as _st

__all__ = ["Diff", "PairedDiff", "RankingClaim", "WinCount", "paired_t", "ranking_claim",
           "t_975", "t_quantile", "welch_t", "win_count", "interval_verdict", "mean_interval",
           "paired_values", "seed_values", "UNPAIRED", "PAIRED"]

#: How a table's header names the two kinds of interval.
UNPAIRED = "Welch t, unpaired over seeds, 95 %"
PAIRED = "paired t over seeds, 95 %"

#: The comparisons' confidence level (two-sided).
CONFIDENCE = 0.95


def t_975(df: int) -> float:
    """The 0.975 quantile of Student's t with ``df`` >= 1 degrees of freedom (4.303 for 2)."""
    if df < 1:
        raise ValueError(f"t quantile needs df >= 1, got {df}")
    return float(_st.t.ppf(0.975, df))


def t_quantile(df: float) -> float:
    """The 0.975 quantile of Student's t for real ``df`` > 0 (Welch's df is not an integer)."""
    if not df > 0:
        raise ValueError(f"t quantile needs df > 0, got {df}")
    return float(_st.t.ppf(0.975, df))


@dataclass(frozen=True)
class Diff:
    """A difference ``a - b`` of means over seeds and its 95 % t interval.

    ``low``/``high`` are -inf/+inf where a side with seeds has fewer than two (nothing is
    resolved). ``n``: seeds of ``a`` (paired: pairs); ``n_b``: seeds of ``b`` (0: a baseline
    without seeds); ``df``: the t interval's degrees of freedom (nan: none); ``kind``:
    ``"welch"``, ``"one-sample"`` (against a baseline without seeds) or ``"paired"``."""

    a: str
    b: str
    mean: float
    low: float
    high: float
    n: int
    n_b: int = 0
    df: float = float("nan")
    kind: str = "paired"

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


#: The name the paired intervals had first.
PairedDiff = Diff


def paired_t(a: Sequence[float] | float, b: Sequence[float] | float, name_a: str = "A",
             name_b: str = "B") -> Diff:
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
        return Diff(name_a, name_b, m, -math.inf, math.inf, n, n)
    half = t_975(n - 1) * float(d.std(ddof=1)) / math.sqrt(n)
    return Diff(name_a, name_b, m, m - half, m + half, n, n, float(n - 1), "paired")


def welch_t(a: Sequence[float] | float, b: Sequence[float] | float, name_a: str = "A",
            name_b: str = "B") -> Diff:
    """Unpaired 95 % interval of ``mean(a) - mean(b)`` (module docstring): Welch's t for two
    methods' (n_a,) and (n_b,) per-seed values (any lengths, any seed order); a float on one
    side is a baseline without seeds (a one-sample t of the other side minus it). A side with
    seeds but fewer than two resolves nothing (infinite interval)."""
    def arr(x, name):
        if isinstance(x, (int, float, np.floating, np.integer)):
            return None, float(x)
        v = np.asarray(x, dtype=np.float64)
        if v.ndim != 1 or v.size == 0:
            raise ValueError(f"welch_t: {name} must be a float or a non-empty 1-D array, got "
                             f"shape {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"welch_t: {name} holds a value that is not finite: {v.tolist()}")
        return v, float(v.mean())

    av, ma = arr(a, "a")
    bv, mb = arr(b, "b")
    if av is None and bv is None:
        raise ValueError("welch_t needs seeds on at least one side (two floats given)")
    m = ma - mb
    na = 0 if av is None else int(av.size)
    nb = 0 if bv is None else int(bv.size)
    kind = "welch" if na and nb else "one-sample"
    if (na and na < 2) or (nb and nb < 2):
        return Diff(name_a, name_b, m, -math.inf, math.inf, na, nb, float("nan"), kind)
    va = 0.0 if av is None else float(av.var(ddof=1)) / na
    vb = 0.0 if bv is None else float(bv.var(ddof=1)) / nb
    se2 = va + vb
    if se2 == 0.0:  # no spread on either side: the difference is exact
        return Diff(name_a, name_b, m, m, m, na, nb, float("nan"), kind)
    terms = (va**2 / (na - 1) if na else 0.0) + (vb**2 / (nb - 1) if nb else 0.0)
    df = se2**2 / terms
    half = t_quantile(df) * math.sqrt(se2)
    return Diff(name_a, name_b, m, m - half, m + half, na, nb, float(df), kind)


@dataclass(frozen=True)
class RankingClaim:
    """The verdict on the paper's ranking ``paper_order`` (best first) from our per-seed values:
    ``pairs`` holds every pair the paper orders, each as ``paper's better - paper's worse``."""

    verdict: str
    paper_order: tuple[str, ...]
    pairs: tuple[Diff, ...]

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
            seeds). Each pair of methods is compared unpaired (:func:`welch_t`) over all the
            seeds each has.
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
            pairs.append(welch_t(seed_values(per_seed[hi]), seed_values(per_seed[lo]),
                                 hi, lo))
    signs = [p.sign for p in pairs]
    verdict = ("no" if -1 in signs else "yes" if signs and all(s == 1 for s in signs)
               else "unresolved")
    return RankingClaim(verdict, tuple(order), tuple(pairs))


Seeded = Mapping[int, float] | float


def seed_values(a: Seeded) -> list[float] | float:
    """The values of a ``{seed: value}`` mapping in seed order (for :func:`welch_t`); a float
    (a baseline without seeds) as it is."""
    return [float(a[s]) for s in sorted(a)] if isinstance(a, Mapping) else float(a)


def paired_values(a: Seeded, b: Seeded) -> tuple[list[float] | float, list[float] | float]:
    """Per-seed values of two things the design pairs (the same run before and after, the
    same policy on two robot sets) for :func:`paired_t`: ``{seed: value}`` mappings paired over
    the seeds both have (in seed order); a float (a baseline without seeds) as it is."""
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


def win_count(diffs: Sequence[Diff]) -> WinCount:
    """Win count over rows from each row's ``a - b`` difference and its interval."""
    if not diffs:
        raise ValueError("win_count needs at least one row")
    a, b = diffs[0].a, diffs[0].b
    return WinCount(a, b, len(diffs), sum(d.mean > 0 for d in diffs),
                    sum(d.sign == 1 for d in diffs), sum(d.sign == -1 for d in diffs))


def interval_verdict(low: float, high: float, value: float) -> str:
    """A claimed value against our 95 % interval: ``no (ours larger|smaller)`` when the interval
    excludes it, else ``unresolved`` (the interval contains it, which with a few seeds says
    little: a wide interval contains values far from ours too)."""
    if low > value:
        return "no (ours larger)"
    if high < value:
        return "no (ours smaller)"
    return "unresolved (the interval contains it)"


def mean_interval(values: Sequence[float]) -> Diff:
    """Mean of (n,) per-seed values with its 95 % t interval (a one-sample ``paired_t``)."""
    return paired_t(values, 0.0, "value", "0")
