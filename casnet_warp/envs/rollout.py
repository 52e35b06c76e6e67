"""Totals of one episode per world in a vector env, for a policy given as a function: the
quick evaluation that scripts and learning tests use (the full evaluation with successes,
representations and DOV distances is :func:`casnet_warp.api.evaluate`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from kinematics.cascade import CascadeObs

__all__ = ["EpisodeTotals", "first_episode_totals"]


@dataclass(frozen=True)
class EpisodeTotals:
    """Per-world totals of each world's first episode, all (B,).

    Attributes:
        returns: undiscounted return, float64.
        forward: forward travel in m (``forward_speed * dt`` summed), float64; zeros where the
            env reports no ``forward_speed`` (tasks other than the crawlers').
        ended: whether the episode ended (terminated or truncated) within the steps run.
    """

    returns: torch.Tensor
    forward: torch.Tensor
    ended: torch.Tensor


def first_episode_totals(
    env,
    act: Callable[[CascadeObs], torch.Tensor],
    steps: int | None = None,
    seed: int = 0,
) -> EpisodeTotals:
    """Run ``steps`` env steps (default: the task's ``max_steps``) from ``env.reset(seed=seed)``
    acting ``act(obs) -> (B, A)`` without autograd, and total each world's first episode;
    what a world earns after its first episode ended is not counted."""
    obs = env.reset(seed=seed)
    B = env.num_envs
    T = int(env.task.max_steps) if steps is None else int(steps)
    ret = torch.zeros(B, dtype=torch.float64)
    fwd = torch.zeros(B, dtype=torch.float64)
    done = torch.zeros(B, dtype=torch.bool)
    dt = getattr(env, "dt", None)
    with torch.no_grad():
        for _ in range(T):
            obs, r, term, trunc, info = env.step(act(obs))
            ret += torch.where(done, 0.0, r.detach().cpu().double())
            if "forward_speed" in info and dt is not None:
                dt64 = torch.as_tensor(dt, dtype=torch.float64).cpu()
                fwd += torch.where(done, 0.0, info["forward_speed"].detach().cpu().double() * dt64)
            done |= (term | trunc).cpu()
    return EpisodeTotals(ret, fwd, done)
