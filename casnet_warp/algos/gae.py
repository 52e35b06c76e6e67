"""Generalized advantage estimation (Schulman et al. 2015) with terminated / truncated ends.

Conventions (rollouts of ``T`` steps from ``B`` envs, same-step autoreset):

- ``values[t]`` = V(s_t), the value of the observation the action at step t was taken in;
- ``next_values[t]`` = V(s_{t+1}) of the *true* next observation: the next row of the rollout,
  or, where the episode ended at step t, the value of ``info["final_obs"]`` (the env has already
  reset that row); at t = T - 1 the value of the observation after the rollout;
- ``terminated[t]``: s_{t+1} is terminal, no bootstrap (its value is ignored);
- ``truncated[t]``: the episode was cut by a time limit, bootstrap from ``next_values[t]``;
- either way the advantage recursion does not run across the episode boundary.

    delta_t = r_t + gamma * (1 - terminated_t) * next_values_t - values_t
    A_t     = delta_t + gamma * lambda * (1 - done_t) * A_{t+1},   done = terminated | truncated
    R_t     = A_t + values_t
"""

from __future__ import annotations

import torch


def bootstrap_values(
    values: torch.Tensor,
    last_value: torch.Tensor,
    final_values: torch.Tensor,
    done: torch.Tensor,
) -> torch.Tensor:
    """Assemble ``next_values`` (T, B) for ``gae``.

    Args:
        values: (T, B) V(s_t).
        last_value: (B,) value of the observation after the last step.
        final_values: (T, B) value of ``final_obs`` where ``done`` (anything elsewhere).
        done: (T, B) bool, episode ended at step t.
    """
    nxt = torch.cat([values[1:], last_value[None]], dim=0)
    return torch.where(done, final_values, nxt)


def gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    next_values: torch.Tensor,
    terminated: torch.Tensor,
    truncated: torch.Tensor,
    gamma: float = 0.99,
    lam: float = 0.95,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and returns, each (T, B), from (T, B) inputs (see module docstring)."""
    if not (
        rewards.shape == values.shape == next_values.shape == terminated.shape == truncated.shape
    ):
        raise ValueError(
            "gae inputs must share one (T, B) shape, got "
            f"{[tuple(x.shape) for x in (rewards, values, next_values, terminated, truncated)]}"
        )
    term = terminated.to(rewards.dtype)
    cont = 1.0 - (terminated | truncated).to(rewards.dtype)
    delta = rewards + gamma * (1.0 - term) * next_values - values
    adv = torch.zeros_like(rewards)
    last = torch.zeros_like(rewards[0])
    for t in range(rewards.shape[0] - 1, -1, -1):
        last = delta[t] + gamma * lam * cont[t] * last
        adv[t] = last
    return adv, adv + values
