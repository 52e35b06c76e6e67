"""Stable-Baselines3 on one robot: thin adapters over :class:`~casnet_warp.envs.single.CasnetEnv`.

The single env is already what SB3 wants (float32 Box actions in [-1, 1], a flat float32 Box
observation, or the HER Dict for manipulators), so the adapter only

* builds the env (and a ``Monitor`` for episode statistics),
* optionally flattens a goal Dict into one Box (``observation`` + ``desired_goal``) for
  algorithms without HER (PPO, SAC),
* and makes an SB3 ``VecEnv`` of several seeded copies.

Stable-Baselines3 is a test extra, imported only when these functions run.

    >>> from stable_baselines3 import PPO
    >>> from casnet_warp.envs.sb3 import make_sb3_env
    >>> model = PPO("MlpPolicy", make_sb3_env("Reacher-v21"), n_steps=256).learn(2048)
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from casnet_warp.envs.single import CasnetEnv
from robots.model import Robot

__all__ = ["FlattenGoal", "make_sb3_env", "make_sb3_vec_env"]


class FlattenGoal(gym.ObservationWrapper):
    """Goal Dict -> one Box ``[observation, desired_goal]`` (float32), for non-HER learners."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, spaces.Dict) or set(space.spaces) != {
            "observation", "achieved_goal", "desired_goal"
        }:
            raise ValueError(f"FlattenGoal needs a goal Dict observation space, got {space}")
        n = space["observation"].shape[0] + space["desired_goal"].shape[0]
        self.observation_space = spaces.Box(-np.inf, np.inf, (n,), np.float32)

    def observation(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        return np.concatenate(
            [observation["observation"], observation["desired_goal"]]
        ).astype(np.float32)


def make_sb3_env(
    robot: str | Robot,
    *,
    flatten_goal: bool = False,
    monitor: bool = True,
    **env_kwargs: Any,
) -> gym.Env:
    """A single-robot env ready for SB3.

    Args:
        robot: registry name or Robot.
        flatten_goal: for goal tasks, a flat Box instead of the HER Dict.
        monitor: wrap in ``stable_baselines3.common.monitor.Monitor``.
        env_kwargs: passed to :class:`CasnetEnv` (backend, features, task, ...).
    """
    env: gym.Env = CasnetEnv(robot, **env_kwargs)
    if flatten_goal and isinstance(env.observation_space, spaces.Dict):
        env = FlattenGoal(env)
    if monitor:
        from stable_baselines3.common.monitor import Monitor

        env = Monitor(env)
    return env


def make_sb3_vec_env(
    robot: str | Robot, n_envs: int = 1, seed: int = 0, **kwargs: Any
):
    """An SB3 ``DummyVecEnv`` of ``n_envs`` copies seeded ``seed, seed + 1, ...``."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    if n_envs < 1:
        raise ValueError(f"n_envs must be >= 1, got {n_envs}")
    vec = DummyVecEnv([lambda: make_sb3_env(robot, **kwargs) for _ in range(n_envs)])
    vec.seed(seed)
    return vec
