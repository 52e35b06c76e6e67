"""The env protocol the learners train on (:mod:`casnet_warp.algos`): what a vector env over a
mixed robot family must provide, and checks that name what an env lacks.

:class:`VecEnvLike` is the protocol; :class:`casnet_warp.envs.vector.FamilyVecEnv` (the Warp /
MuJoCo family env) and :class:`casnet_warp.envs.toy.ChainReacher` (a pure-torch test env) are two
envs that satisfy it.

A *family vector env* steps ``num_envs`` worlds, each holding one robot of a mixed family::

    reset(seed: int | None = None) -> CascadeObs                      # all worlds
    step(actions: (num_envs, max_actuators)) ->
        (obs: CascadeObs, reward: (B,), terminated: (B,) bool, truncated: (B,) bool, info: dict)
    num_envs: int
    max_actuators: int                 # action width (max_nu); row b uses its first
                                       # obs.n_actuators()[b] entries, the rest are ignored
    robot_names: Sequence[str]         # robot name of each world (len num_envs)

Optional, for exact checkpoint resume: ``get_state() -> dict[str, Tensor]`` and
``set_state(state)``; an env without them is reset (with a seed derived from the run's) when a run
is resumed, so the run continues correctly but not bit-for-bit.

Goal envs (DDPG+HER) also provide, vectorised over rows::

    achieved_goal(obs) -> (B, G)       # e.g. fingertip position
    desired_goal(obs) -> (B, G)
    with_goal(obs, goal (B, G)) -> CascadeObs   # the same observation with another goal
    compute_reward(achieved (B, G), desired (B, G), info: dict) -> (B,)

Autoreset: **same-step** (gymnasium 1.x ``AutoresetMode.SAME_STEP``). When world ``b`` ends
(terminated or truncated) at a step, that same ``step`` call already resets it: the returned
``obs`` row ``b`` is the first observation of its new episode, ``reward[b]``,
``terminated[b]``, ``truncated[b]`` belong to the step that ended the episode, and
``info["final_obs"]`` is a CascadeObs whose row ``b`` is the last observation of the ended
episode (rows of worlds that did not end may hold anything). The algorithms bootstrap a
truncated episode from the value of ``final_obs`` and never bootstrap a terminated one. (We
chose same-step over next-step because every step then carries a real transition: no step with
an ignored action needs masking in a batched env.) An env may declare
``autoreset_mode = "same-step"``; one declaring anything else is refused.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import torch

from kinematics.cascade import CascadeObs

__all__ = ["AUTORESET_MODE", "GoalVecEnvLike", "VecEnvLike", "check_env", "check_step",
           "robot_ids"]

AUTORESET_MODE = "same-step"


@runtime_checkable
class VecEnvLike(Protocol):
    """Vector env over a mixed robot family (see the module docstring)."""

    num_envs: int
    max_actuators: int
    robot_names: Sequence[str]

    def reset(self, seed: int | None = None) -> CascadeObs: ...

    def step(
        self, actions: torch.Tensor
    ) -> tuple[CascadeObs, torch.Tensor, torch.Tensor, torch.Tensor, dict]: ...


@runtime_checkable
class GoalVecEnvLike(VecEnvLike, Protocol):
    """A VecEnvLike with goals, as HER needs."""

    def achieved_goal(self, obs: CascadeObs) -> torch.Tensor: ...

    def desired_goal(self, obs: CascadeObs) -> torch.Tensor: ...

    def with_goal(self, obs: CascadeObs, goal: torch.Tensor) -> CascadeObs: ...

    def compute_reward(
        self, achieved: torch.Tensor, desired: torch.Tensor, info: dict
    ) -> torch.Tensor: ...


def check_env(env: Any, goal: bool = False) -> None:
    """Raise TypeError/ValueError naming what ``env`` lacks for the protocol."""
    need = ["num_envs", "max_actuators", "robot_names", "reset", "step"]
    if goal:
        need += ["achieved_goal", "desired_goal", "with_goal", "compute_reward"]
    missing = [n for n in need if not hasattr(env, n)]
    if missing:
        raise TypeError(f"{type(env).__name__} is not a family vector env: it lacks {missing}")
    mode = getattr(env, "autoreset_mode", AUTORESET_MODE)
    if str(mode).lower().replace("_", "-") != AUTORESET_MODE:
        raise ValueError(
            f"env autoreset_mode is {mode!r}; the algorithms here need 'same-step' autoreset "
            "(final observation in info['final_obs'])"
        )
    if len(env.robot_names) != env.num_envs:
        raise ValueError(
            f"env.robot_names has {len(env.robot_names)} entries for {env.num_envs} envs"
        )


def check_step(env: Any, out: tuple, num_envs: int) -> tuple:
    """Validate what ``env.step`` returned; returns it unchanged."""
    if not isinstance(out, tuple) or len(out) != 5:
        raise ValueError("env.step must return (obs, reward, terminated, truncated, info)")
    obs, rew, term, trunc, info = out
    if not isinstance(obs, CascadeObs):
        raise ValueError(f"env.step returned {type(obs).__name__}, not a CascadeObs")
    for name, t in (("reward", rew), ("terminated", term), ("truncated", trunc)):
        if t.shape != (num_envs,):
            raise ValueError(f"env.step {name} must be ({num_envs},), got {tuple(t.shape)}")
    if bool((term | trunc).any()) and "final_obs" not in info:
        raise ValueError(
            "an episode ended but env.step's info has no 'final_obs' (same-step autoreset)"
        )
    return out


def robot_ids(env_robot_names: Sequence[str]) -> tuple[tuple[str, ...], torch.Tensor]:
    """Unique robot names (first-appearance order) and the (num_envs,) id of each env."""
    names: list[str] = []
    for n in env_robot_names:
        if n not in names:
            names.append(n)
    ids = torch.tensor([names.index(n) for n in env_robot_names], dtype=torch.long)
    return tuple(names), ids

