"""Zero-shot transfer against morphology distance, out-of-distribution sweeps, retraining.

The paper's claim is that a CASNET policy degrades gracefully as test robots move away from the
training family ("Out of distribution generalization and retraining"). Here that becomes numbers:

- x: each test robot's DOV distance to its nearest training robot (the distance that
  ``robots.registry.nearest_train_distance(robot)`` returns; this module only sees the numbers),
- y: its zero-shot performance (mean episode return or success ratio),
- :func:`linear_trend`: least-squares line y = slope x + intercept and its R^2,
- :func:`spearman_bootstrap`: Spearman's rank correlation (monotone, scale-free, robust to the
  few outlying robots a family always has) with a seeded percentile-bootstrap confidence interval
  over robots,
- :func:`compare_transfer`: the above per method; :func:`gap_trend`: does the gap between two
  methods grow with distance (the paper: "performance difference increasing with increasing
  limits"), with a paired bootstrap interval on the slope of the gap.

The paper's normalisation for the OOD and retraining figures is :func:`normalized_score`
(100 % = expert, 0 % = random actions); :func:`retraining_loss` and :func:`sweep_summary` use it.

All functions are pure and every random draw comes from ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

__all__ = [
    "GapTrend",
    "LinearTrend",
    "RankCorrelation",
    "SweepSummary",
    "TransferAnalysis",
    "analyze_transfer",
    "compare_transfer",
    "gap_trend",
    "linear_trend",
    "normalized_score",
    "retraining_loss",
    "spearman_bootstrap",
    "sweep_summary",
]


@dataclass(frozen=True)
class LinearTrend:
    """Least-squares line y = slope * x + intercept.

    Attributes:
        slope: change in performance per unit of DOV distance.
        intercept: predicted performance at distance 0 (a training robot).
        r2: coefficient of determination in [0, 1] (1 when y has no spread).
        n: number of points.
    """

    slope: float
    intercept: float
    r2: float
    n: int

    def __call__(self, x: np.ndarray | float) -> np.ndarray:
        """Evaluate the line at x (any shape)."""
        return self.slope * np.asarray(x, dtype=np.float64) + self.intercept


@dataclass(frozen=True)
class RankCorrelation:
    """Spearman's rho with a percentile-bootstrap confidence interval.

    Attributes:
        rho: Spearman rank correlation of the full sample, in [-1, 1].
        ci_low, ci_high: bounds of the ``confidence`` interval from resampling points with
            replacement.
        confidence: e.g. 0.95.
        p_value: two-sided p-value of rho = 0 (scipy's t approximation), for reference.
        n: number of points.
        n_boot: resamples drawn; n_boot_valid of them had spread in both x and y (a resample of
            identical points has no defined rank correlation and is left out).
        seed: the seed that drew the resamples.
    """

    rho: float
    ci_low: float
    ci_high: float
    confidence: float
    p_value: float
    n: int
    n_boot: int
    n_boot_valid: int
    seed: int

    @property
    def excludes_zero(self) -> bool:
        """True when the interval lies entirely on one side of 0."""
        return bool(self.ci_low > 0.0 or self.ci_high < 0.0)


@dataclass(frozen=True)
class TransferAnalysis:
    """Transfer analysis of one method.

    Attributes:
        method: name shown in tables and legends (e.g. "CASNET", "HCP-I").
        distances: (N,) DOV distance of each test robot to the nearest training robot.
        performance: (N,) zero-shot performance of each test robot.
        robots: (N,) robot names, or None.
        trend: least-squares line of performance on distance.
        spearman: rank correlation with its bootstrap interval.
    """

    method: str
    distances: np.ndarray
    performance: np.ndarray
    robots: tuple[str, ...] | None
    trend: LinearTrend
    spearman: RankCorrelation


@dataclass(frozen=True)
class GapTrend:
    """Slope of the per-robot gap (a - b) against distance, with a paired bootstrap interval.

    A positive slope with ci_low > 0 says method a's lead over b grows with distance.
    """

    method_a: str
    method_b: str
    slope: float
    ci_low: float
    ci_high: float
    confidence: float
    mean_gap: float
    n: int
    seed: int


@dataclass(frozen=True)
class SweepSummary:
    """Per-level mean and bootstrap interval of the mean, e.g. over DOV-limit levels.

    Attributes:
        levels: (L,) sorted sweep levels (e.g. DOV limit as a fraction: 0.25, 0.5, ...).
        mean: (L,) mean performance per level.
        ci_low, ci_high: (L,) percentile-bootstrap interval of each mean.
        n: (L,) samples per level.
    """

    levels: np.ndarray
    mean: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray
    n: np.ndarray
    confidence: float


def _vector(x: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf at index {int(np.argmax(~np.isfinite(arr)))}")
    return arr


def _pair(x, y, xname: str, yname: str, min_n: int) -> tuple[np.ndarray, np.ndarray]:
    xa = _vector(x, xname)
    ya = _vector(y, yname)
    if xa.shape != ya.shape:
        raise ValueError(f"{xname} has {xa.shape[0]} entries but {yname} has {ya.shape[0]}")
    if xa.shape[0] < min_n:
        raise ValueError(f"need at least {min_n} points, got {xa.shape[0]}")
    return xa, ya


def _check_confidence(confidence: float) -> None:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")


def linear_trend(distances: Sequence[float] | np.ndarray, performance) -> LinearTrend:
    """Ordinary least-squares fit of performance on distance.

    Args:
        distances: (N,) x values, not all equal.
        performance: (N,) y values.
    """
    x, y = _pair(distances, performance, "distances", "performance", 2)
    if np.ptp(x) == 0.0:
        raise ValueError("distances are all equal: a trend against distance is undefined")
    design = np.stack([x, np.ones_like(x)], axis=1)
    (slope, intercept), *_ = np.linalg.lstsq(design, y, rcond=None)
    resid = y - (slope * x + intercept)
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 if ss_tot == 0.0 else 1.0 - float(np.sum(resid**2)) / ss_tot
    return LinearTrend(slope=float(slope), intercept=float(intercept), r2=r2, n=int(x.shape[0]))


def _rowwise_pearson(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pearson correlation of each row pair of a and b, (B, N) -> (B,); NaN without spread."""
    a = a - a.mean(axis=1, keepdims=True)
    b = b - b.mean(axis=1, keepdims=True)
    num = np.sum(a * b, axis=1)
    den = np.sqrt(np.sum(a * a, axis=1) * np.sum(b * b, axis=1))
    # Rank vectors are small integers or halves, so "no spread" is an exact zero.
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(den > 0.0, num / np.where(den > 0.0, den, 1.0), np.nan)
    return np.clip(r, -1.0, 1.0)


def spearman_bootstrap(
    distances: Sequence[float] | np.ndarray,
    performance,
    *,
    n_boot: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> RankCorrelation:
    """Spearman's rank correlation and a percentile-bootstrap confidence interval.

    Rho is the Pearson correlation of the (tie-averaged) ranks. The interval resamples the N
    (distance, performance) pairs with replacement ``n_boot`` times, recomputes rho on each and
    takes the (1 - confidence)/2 and (1 + confidence)/2 quantiles.

    Args:
        distances: (N,) N >= 3.
        performance: (N,).
        n_boot: bootstrap resamples.
        confidence: interval coverage, e.g. 0.95.
        seed: seed for the resampling.
    """
    x, y = _pair(distances, performance, "distances", "performance", 3)
    _check_confidence(confidence)
    if n_boot < 1:
        raise ValueError(f"n_boot must be >= 1, got {n_boot}")
    n = x.shape[0]
    rx, ry = stats.rankdata(x), stats.rankdata(y)
    rho = float(_rowwise_pearson(rx[None], ry[None])[0])
    p_value = float(stats.spearmanr(x, y).pvalue) if np.isfinite(rho) else float("nan")

    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, size=(n_boot, n))
    boot = _rowwise_pearson(stats.rankdata(x[idx], axis=1), stats.rankdata(y[idx], axis=1))
    valid = boot[np.isfinite(boot)]
    alpha = (1.0 - confidence) / 2.0
    if valid.size:
        lo, hi = np.quantile(valid, [alpha, 1.0 - alpha])
    else:
        lo = hi = float("nan")
    return RankCorrelation(
        rho=rho,
        ci_low=float(lo),
        ci_high=float(hi),
        confidence=confidence,
        p_value=p_value,
        n=int(n),
        n_boot=int(n_boot),
        n_boot_valid=int(valid.size),
        seed=int(seed),
    )


def analyze_transfer(
    distances: Sequence[float] | np.ndarray,
    performance,
    *,
    method: str = "",
    robots: Sequence[str] | None = None,
    n_boot: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> TransferAnalysis:
    """Trend and rank correlation of zero-shot performance against DOV distance.

    Args:
        distances: (N,) distance of each test robot to its nearest training robot.
        performance: (N,) zero-shot performance of each test robot (higher is better).
        method: label for tables and plots.
        robots: (N,) robot names, optional.
        n_boot, confidence, seed: see :func:`spearman_bootstrap`.
    """
    x, y = _pair(distances, performance, "distances", "performance", 3)
    if robots is not None and len(robots) != x.shape[0]:
        raise ValueError(f"robots has {len(robots)} names but there are {x.shape[0]} points")
    return TransferAnalysis(
        method=method,
        distances=x,
        performance=y,
        robots=None if robots is None else tuple(str(r) for r in robots),
        trend=linear_trend(x, y),
        spearman=spearman_bootstrap(x, y, n_boot=n_boot, confidence=confidence, seed=seed),
    )


def compare_transfer(
    methods: Mapping[str, tuple[np.ndarray, np.ndarray]],
    *,
    robots: Mapping[str, Sequence[str]] | None = None,
    n_boot: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> list[TransferAnalysis]:
    """:func:`analyze_transfer` for each method, in the mapping's order.

    Every method's bootstrap uses the same seed, so methods evaluated on the same robots are
    resampled identically (common random numbers) and their intervals compare like for like.

    Args:
        methods: name -> (distances (N_m,), performance (N_m,)).
        robots: name -> robot names, optional per method.
    """
    if not methods:
        raise ValueError("compare_transfer needs at least one method")
    out = []
    for name, pair in methods.items():
        if len(pair) != 2:
            raise ValueError(f"method {name!r}: expected (distances, performance)")
        names = None if robots is None else robots.get(name)
        out.append(
            analyze_transfer(
                pair[0],
                pair[1],
                method=name,
                robots=names,
                n_boot=n_boot,
                confidence=confidence,
                seed=seed,
            )
        )
    return out


def _slopes(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least-squares slope of each row, (B, N) -> (B,); NaN where x has no spread."""
    xc = x - x.mean(axis=1, keepdims=True)
    yc = y - y.mean(axis=1, keepdims=True)
    sxx = np.sum(xc * xc, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(sxx > 0.0, np.sum(xc * yc, axis=1) / np.where(sxx > 0, sxx, 1.0), np.nan)


def gap_trend(
    distances: Sequence[float] | np.ndarray,
    performance_a,
    performance_b,
    *,
    method_a: str = "a",
    method_b: str = "b",
    n_boot: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> GapTrend:
    """Does method a's lead over method b change with distance? Paired over the same robots.

    Fits gap_i = a_i - b_i against distance_i by least squares; the interval resamples robots
    (keeping each robot's a and b together) with replacement.

    Args:
        distances: (N,) shared by both methods (same test robots, same order).
        performance_a, performance_b: (N,).
    """
    x, ya = _pair(distances, performance_a, "distances", "performance_a", 3)
    _, yb = _pair(distances, performance_b, "distances", "performance_b", 3)
    _check_confidence(confidence)
    gap = ya - yb
    slope = linear_trend(x, gap).slope
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.shape[0], size=(n_boot, x.shape[0]))
    boot = _slopes(x[idx], gap[idx])
    boot = boot[np.isfinite(boot)]
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(boot, [alpha, 1.0 - alpha]) if boot.size else (np.nan, np.nan)
    return GapTrend(
        method_a=method_a,
        method_b=method_b,
        slope=float(slope),
        ci_low=float(lo),
        ci_high=float(hi),
        confidence=confidence,
        mean_gap=float(gap.mean()),
        n=int(x.shape[0]),
        seed=int(seed),
    )


def normalized_score(
    returns: Sequence[float] | np.ndarray | float,
    random_return: Sequence[float] | np.ndarray | float,
    expert_return: Sequence[float] | np.ndarray | float,
) -> np.ndarray:
    """The paper's percentage scale: 100 % = expert policy, 0 % = random actions.

    score = 100 (r - random) / (expert - random), elementwise with broadcasting (pass per-robot
    random and expert returns as arrays of the same shape as ``returns``).
    """
    r = np.asarray(returns, dtype=np.float64)
    lo = np.asarray(random_return, dtype=np.float64)
    hi = np.asarray(expert_return, dtype=np.float64)
    span = np.broadcast_to(hi - lo, np.broadcast_shapes(r.shape, lo.shape, hi.shape))
    if np.any(span == 0.0):
        raise ValueError("expert_return equals random_return: the normalised scale is undefined")
    return 100.0 * (r - lo) / (hi - lo)


def retraining_loss(
    before: Sequence[float] | np.ndarray,
    after: Sequence[float] | np.ndarray,
    random_return: Sequence[float] | np.ndarray | float,
    expert_return: Sequence[float] | np.ndarray | float,
) -> tuple[float, np.ndarray]:
    """Forgetting on the previous robots after retraining on new ones.

    The paper reports "average retraining loss 1.27 % across previous environments" without a
    formula; we define it as the drop in :func:`normalized_score`, in percentage points, averaged
    over the previous robots (positive = performance lost).

    Args:
        before: (R,) mean return of each previous robot before retraining.
        after: (R,) the same robots after retraining.
        random_return, expert_return: scalars or (R,).

    Returns:
        (mean loss, per-robot loss (R,)).
    """
    b = _vector(before, "before")
    a = _vector(after, "after")
    if a.shape != b.shape:
        raise ValueError(f"before has {b.shape[0]} robots but after has {a.shape[0]}")
    if b.size == 0:
        raise ValueError("retraining_loss needs at least one robot")
    loss = normalized_score(b, random_return, expert_return) - normalized_score(
        a, random_return, expert_return
    )
    return float(loss.mean()), loss


def sweep_summary(
    values_by_level: Mapping[float, Sequence[float] | np.ndarray],
    *,
    n_boot: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> SweepSummary:
    """Mean and percentile-bootstrap interval of the mean at each sweep level.

    For the paper's OOD experiment: levels are DOV-limit enlargements, values the (normalised)
    performance of the robots drawn at that level.

    Args:
        values_by_level: level -> (n_level,) values, n_level >= 1.
    """
    _check_confidence(confidence)
    if not values_by_level:
        raise ValueError("sweep_summary needs at least one level")
    levels = sorted(float(k) for k in values_by_level)
    by_float = {float(k): v for k, v in values_by_level.items()}
    rng = np.random.default_rng(seed)
    alpha = (1.0 - confidence) / 2.0
    mean, lo, hi, n = [], [], [], []
    for level in levels:
        v = _vector(by_float[level], f"values at level {level}")
        if v.size == 0:
            raise ValueError(f"no values at level {level}")
        idx = rng.integers(0, v.size, size=(n_boot, v.size))
        boot = v[idx].mean(axis=1)
        q = np.quantile(boot, [alpha, 1.0 - alpha])
        mean.append(v.mean())
        lo.append(q[0])
        hi.append(q[1])
        n.append(v.size)
    return SweepSummary(
        levels=np.asarray(levels),
        mean=np.asarray(mean),
        ci_low=np.asarray(lo),
        ci_high=np.asarray(hi),
        n=np.asarray(n),
        confidence=confidence,
    )
