"""Totals of one episode per world in a vector env, for a policy given as a function: the
quick evaluation that scripts and learning tests use (the full evaluation with
representations and DOV distances is :func:`casnet_warp.api.evaluate`), and the goal tasks'
success rules both use (:class:`SuccessTracker`).

Success of a goal episode (manipulators: fingertip within the task's ``distance_threshold``
of the goal, the env's ``info["is_success"]`` after each step), two rules:

- **any step** (``successes``): the goal was reached after at least one of the episode's
  steps. The authors' evaluation (``3. Manipulators/*/trainer.py``, ``eval_agent``: 10
  deterministic episodes per arm, 50 steps, success summed over the steps and counted once if
  it is > 0) and so the rule behind the paper's success ratios (0.78 / 0.70 / 0.82).
- **last step** (``final_successes``): within the threshold after the episode's last step,
  with the fingertip's distance to the goal then (``final_distances``).

An arm that passes through the goal and moves on counts for the first rule only."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from kinematics.cascade import CascadeObs

__all__ = ["EpisodeTotals", "SuccessTracker", "first_episode_totals"]


class SuccessTracker:
    """Both success rules (module docstring) of each world's first episode, fed one env step
    at a time.

    Attributes (all (B,) float64, valid once :attr:`seen` is True):
        any_step: 1 where ``is_success`` was 1 after any step of the episode (authors' rule).
        last_step: ``is_success`` after the episode's last step.
        final_distance: ``distance`` to the goal after the last step (0 where never given).
        seen: whether any step reported ``is_success`` (a goal task).
    """

    def __init__(self, n_worlds: int):
        z = torch.zeros(int(n_worlds), dtype=torch.float64)
        self.any_step, self.last_step, self.final_distance = z, z.clone(), z.clone()
        self.seen = False

    def update(self, info: dict, live: torch.Tensor, ended: torch.Tensor) -> None:
        """One env step's ``info`` (``is_success`` (B,), optional ``distance`` (B,)), for the
        worlds ``live`` (B,) bool still in their first episode during this step, of which
        ``ended`` (B,) bool ended it with this step."""
        if "is_success" not in info:
            return
        self.seen = True
        s = torch.as_tensor(info["is_success"]).detach().cpu().double()
        live, ended = live.cpu().bool(), ended.cpu().bool()
        self.any_step = torch.where(live, torch.maximum(self.any_step, s), self.any_step)
        self.last_step = torch.where(ended, s, self.last_step)
        if "distance" in info:
            d = torch.as_tensor(info["distance"]).detach().cpu().double()
            self.final_distance = torch.where(ended, d, self.final_distance)


@dataclass(frozen=True)
class EpisodeTotals:
    """Per-world totals of each world's first episode, all (B,).

    Attributes:
        returns: undiscounted return, float64.
        forward: forward travel in m (``forward_speed * dt`` summed), float64; zeros where the
            env reports no ``forward_speed`` (tasks other than the crawlers').
        ended: whether the episode ended (terminated or truncated) within the steps run.
        successes: goal tasks: success at any step of the episode (module docstring), else
            None.
        final_successes: goal tasks: success at the episode's last step, else None.
        final_distances: goal tasks: distance to the goal after the last step (m), else None.
    """

    returns: torch.Tensor
    forward: torch.Tensor
    ended: torch.Tensor
    successes: torch.Tensor | None = None
    final_successes: torch.Tensor | None = None
    final_distances: torch.Tensor | None = None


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
    succ = SuccessTracker(B)
    with torch.no_grad():
        for t in range(T):
            obs, r, term, trunc, info = env.step(act(obs))
            ret += torch.where(done, 0.0, r.detach().cpu().double())
            if "forward_speed" in info and dt is not None:
                dt64 = torch.as_tensor(dt, dtype=torch.float64).cpu()
                fwd += torch.where(done, 0.0, info["forward_speed"].detach().cpu().double() * dt64)
            # the last step run counts as the episode's end for worlds still in it
            ended = ((term | trunc).cpu() | (t == T - 1)) & ~done
            succ.update(info, ~done, ended)
            done |= (term | trunc).cpu()
    if not succ.seen:
        return EpisodeTotals(ret, fwd, done)
    return EpisodeTotals(ret, fwd, done, succ.any_step, succ.last_step, succ.final_distance)
