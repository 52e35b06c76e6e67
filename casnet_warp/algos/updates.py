"""Numerics shared by the learners' update steps: the paper's objective normalisation
(:func:`per_robot_mean`, the ``reduce`` every loss takes), target-network averaging
(:func:`polyak_update`), the value fit's explained variance, and the update-to-data schedule
(:func:`updates_owed`, counted in one of :data:`UPDATE_UNITS`)."""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
import torch.nn as nn

__all__ = ["UPDATE_UNITS", "Reduce", "clock_ticks", "explained_variance", "implied_count",
           "per_robot_mean", "polyak_update", "updates_owed"]

#: What one tick of an off-policy learner's update clock is (``update_unit`` of SAC and
#: DDPG+HER): ``"all_robots"``: one step (SAC) or one episode (DDPG+HER) of *every* training
#: robot, i.e. ``n_robots`` transitions or world-episodes; with one world per robot that is one
#: vector step or vector episode (the authors' trainers: one SAC update after each step of
#: their 19 crawlers; 40 DDPG updates after each 50-step episode of their 240 arms).
#: ``"world"``: one step or episode of one world (SAC's paper and SB3 on a single env; the HER
#: baselines' per-worker count). Both are the same for one robot in one world.
UPDATE_UNITS = ("all_robots", "world")

#: A loss reduction (N,) -> scalar: ``torch.mean`` or :func:`per_robot_mean` bound to the
#: batch's robot ids.
Reduce = Callable[[torch.Tensor], torch.Tensor]


def per_robot_mean(
    x: torch.Tensor, robot: torch.Tensor | None = None, n_robots: int | None = None
) -> torch.Tensor:
    """Mean of ``x`` (N,) per robot, then mean over the robots present.

    This is the paper's objective normalisation ("normalized to be independent of the number
    of subsystems", L_casnet ~ sum_e L^e): every training robot weighs the same in the loss,
    however many samples (or links) it contributes. ``robot=None`` gives the plain mean."""
    if robot is None:
        return x.mean()
    n = int(n_robots) if n_robots is not None else int(robot.max()) + 1
    if n == 1:
        return x.mean()
    sums = x.new_zeros(n).index_add(0, robot, x)
    counts = torch.bincount(robot, minlength=n).to(x.dtype)
    present = counts > 0
    return (sums[present] / counts[present]).mean()


def explained_variance(pred: torch.Tensor, target: torch.Tensor) -> float:
    var = float(target.var())
    return float("nan") if var == 0 or math.isnan(var) else 1.0 - float((target - pred).var()) / var


@torch.no_grad()
def polyak_update(online: nn.Module, target: nn.Module, tau: float) -> None:
    """``target <- (1 - tau) * target + tau * online`` for every parameter and buffer.

    ``tau`` is the weight of the online network (SAC's convention; the paper's crawler table
    gives "Polyak 0.05" and the authors' code applies it as tau = 0.05). HER/DDPG's "polyak 0.95"
    is the weight of the *target*, i.e. tau = 1 - 0.95."""
    for p_t, p in zip(target.state_dict().values(), online.state_dict().values(), strict=True):
        if p_t.dtype.is_floating_point:
            p_t.mul_(1.0 - tau).add_(p, alpha=tau)
        else:
            p_t.copy_(p)


def updates_owed(ratio: float, collected: float, done: int, name: str) -> int:
    """Gradient steps owed by an update-to-data schedule: ``floor(ratio * collected) - done``
    (never negative), ``collected`` counting what the ratio is per (transitions, episodes).
    Exact in integers for ratios like 1, 0.25 or 2; ValueError naming the setting ``name`` for
    a negative or non-finite ratio."""
    r = float(ratio)
    if r < 0 or not math.isfinite(r):
        raise ValueError(f"{name} must be a finite number >= 0, got {r}")
    # the small epsilon keeps e.g. 0.29 * 100 (28.999999999999996) from flooring to 28
    return max(0, int(math.floor(r * collected + 1e-9)) - done)


def clock_ticks(unit: str, count: int, n_robots: int) -> float:
    """``count`` (transitions or world-episodes collected) in ticks of the update clock
    ``unit`` (:data:`UPDATE_UNITS`): ``count`` for ``"world"``, ``count / n_robots`` for
    ``"all_robots"`` (a whole number whenever every robot has the same number of worlds)."""
    if unit == "world":
        return float(count)
    if unit == "all_robots":
        return count / max(int(n_robots), 1)
    raise ValueError(f"update_unit must be one of {', '.join(UPDATE_UNITS)}, got {unit!r}")


def implied_count(n_updates: int, ratio: float) -> int:
    """What a schedule of ``ratio`` updates per unit had collected after ``n_updates`` updates
    (``ceil(n_updates / ratio)``, 0 for a zero ratio): the count of a checkpoint written
    before the count itself was saved."""
    r = float(ratio)
    return math.ceil(n_updates / r) if r > 0 else 0
