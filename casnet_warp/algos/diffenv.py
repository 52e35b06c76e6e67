"""Compatibility path: :class:`DiffEnv` lives in :mod:`casnet_warp.envs.diffenv`."""

from casnet_warp.envs.diffenv import REWARDS, DiffEnv, crawler_diff_reward, dense_goal_reward

__all__ = ["DiffEnv", "REWARDS", "crawler_diff_reward", "dense_goal_reward"]
