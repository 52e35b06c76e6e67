"""A gymnasium env per robot (``"casnet_warp/<robot name>"``), on top of the family vector env.

:class:`CasnetEnv` is the replica-0 world of a one-robot :class:`~casnet_warp.envs.vector.
FamilyVecEnv` without autoreset, so its observations equal the vector env's for that robot
under the same seed, and every number (physics, rewards, goals) comes from the same code.

Spaces: action ``Box(-1, 1, (nu,), float32)`` (the MJCF ``ctrlrange``; values outside are
clamped, NaN/inf and wrong shapes are refused with a ValueError). Observation: a flat
``Box(-inf, inf, (D,), float32)`` (``ObsBuilder.flatten``: external features, then per limb its
limb features and its links' features, base to tip), or for goal-conditioned tasks
(manipulators, default) a ``Dict`` with ``observation`` (the flat vector without the
goal-dependent external columns), ``achieved_goal`` (fingertip, (G,)) and ``desired_goal``
((G,)), the layout Stable-Baselines3's HER expects, with a vectorised :meth:`compute_reward`.
CASNET reads :meth:`cascade_obs` (a one-row CascadeObs).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from casnet_warp.envs.tasks import ManipulatorTask, Task
from casnet_warp.envs.vector import FamilyVecEnv
from kinematics.cascade import CascadeObs
from kinematics.features import FeatureSet
from robots.model import Robot

__all__ = ["CasnetEnv"]


class CasnetEnv(gym.Env):
    """One robot of a paper family (or a user's robot) as a gymnasium env.

    Args:
        robot: a registry name (``"Reacher-v21"``) or a Robot.
        backend: simulator backend (default per family, see ``FamilyVecEnv``).
        features: feature-set name or FeatureSet.
        task: a Task or overrides of the family's default task (e.g. ``{"max_steps": 100}``).
        family: family whose task/features apply (for a user's robot of family ``"custom"``).
        goal_conditioned: Dict observations (default: True for goal tasks with a fingertip
            feature, i.e. manipulators).
        render_mode: only ``None`` (no rendering).
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        robot: str | Robot,
        *,
        backend: str | None = None,
        features: str | FeatureSet = "paper",
        task: Task | dict | None = None,
        family: str | None = None,
        goal_conditioned: bool | None = None,
        render_mode: str | None = None,
    ):
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r} is not supported (only None)")
        self.render_mode = None
        self._vec = FamilyVecEnv([robot], 1, backend=backend, features=features, task=task,
                                 family=family, autoreset=False)
        self.robot = self._vec.robots[0]
        self.task = self._vec.task
        self.builder = self._vec.builder
        self.nu = self.robot.nu
        self.action_space = spaces.Box(-1.0, 1.0, (self.nu,), dtype=np.float32)
        lo = np.array([lk.actuator.ctrlrange[0] for lk in self.robot.links], dtype=np.float32)
        hi = np.array([lk.actuator.ctrlrange[1] for lk in self.robot.links], dtype=np.float32)
        if not (np.all(lo == -1.0) and np.all(hi == 1.0)):
            self.action_space = spaces.Box(lo, hi, dtype=np.float32)
        self.flat_dim = int(self.builder.flat_dim[0])
        sl = self.builder.external_slices()
        has_goal = isinstance(self.task, ManipulatorTask) and "fingertip" in sl and "goal" in sl
        if goal_conditioned is None:
            goal_conditioned = has_goal
        if goal_conditioned and not has_goal:
            raise ValueError(
                "goal_conditioned observations need a goal task whose features hold 'goal' "
                "and 'fingertip'"
            )
        self.goal_conditioned = bool(goal_conditioned)
        if self.goal_conditioned:
            drop = set()
            for n in ("goal", "goal_delta"):
                if n in sl:
                    drop.update(range(sl[n].start, sl[n].stop))
            self._obs_cols = np.array([i for i in range(self.flat_dim) if i not in drop])
            self._tip = sl["fingertip"]
            self._goal = sl["goal"]
            g = self.task.goal_dim
            inf = np.float32(np.inf)
            self.observation_space = spaces.Dict({
                "observation": spaces.Box(-inf, inf, (len(self._obs_cols),), np.float32),
                "achieved_goal": spaces.Box(-inf, inf, (g,), np.float32),
                "desired_goal": spaces.Box(-inf, inf, (g,), np.float32),
            })
        else:
            self.observation_space = spaces.Box(-np.inf, np.inf, (self.flat_dim,), np.float32)
        self._obs: CascadeObs | None = None

    # --- gymnasium API ---------------------------------------------------------------------------
    def _convert(self, obs: CascadeObs):
        flat = self.builder.flatten(obs)[0, : self.flat_dim].detach().cpu().numpy()
        flat = flat.astype(np.float32, copy=True)
        if not self.goal_conditioned:
            return flat
        ext = obs.external[0].detach().cpu().numpy().astype(np.float32)
        return {
            "observation": flat[self._obs_cols].copy(),
            "achieved_goal": ext[self._tip].copy(),
            "desired_goal": ext[self._goal].copy(),
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is None and self._vec.rngs is None:
            # Unseeded first reset: a seed drawn from gymnasium's fresh generator.
            seed = int(self.np_random.integers(2**63 - 1))
        obs = self._vec.reset(seed=seed)
        # The world's own generator is this env's generator (goals, start noise).
        self._np_random = self._vec.rngs[0]
        self._obs = obs
        return self._convert(obs), {}

    def _check_action(self, action) -> np.ndarray:
        a = np.asarray(action)
        if a.shape != (self.nu,):
            raise ValueError(
                f"action must have shape ({self.nu},) for {self.robot.name} (one control per "
                f"actuator), got {a.shape}"
            )
        if not np.issubdtype(a.dtype, np.number):
            raise ValueError(f"action must hold numbers, got dtype {a.dtype}")
        bad = np.flatnonzero(~np.isfinite(a.astype(np.float64)))
        if bad.size:
            raise ValueError(
                f"action holds NaN or inf at actuator indices {bad.tolist()} "
                f"({[self.robot.links[i].name for i in bad]})"
            )
        return a.astype(np.float64)

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        a = self._check_action(action)
        padded = torch.zeros(1, self._vec.max_actuators, dtype=torch.float64)
        padded[0, : self.nu] = torch.from_numpy(a)
        obs, reward, terminated, truncated, info = self._vec.step(padded)
        self._obs = obs
        out_info: dict[str, Any] = {}
        for k, v in info.items():
            if k in ("final_obs", "_final_obs", "episode_return", "episode_length"):
                continue
            v = v[0]
            out_info[k] = v.detach().cpu().numpy().copy() if v.ndim else v.item()
        return (self._convert(obs), float(reward[0]), bool(terminated[0]), bool(truncated[0]),
                out_info)

    def compute_reward(self, achieved_goal, desired_goal, info=None):
        """Vectorised reward of goal pairs (..., G) -> (...,) float32 (HER)."""
        if not isinstance(self.task, ManipulatorTask):
            raise ValueError("compute_reward is defined for goal-conditioned tasks only")
        return self.task.compute_reward(np.asarray(achieved_goal), np.asarray(desired_goal), info)

    # --- CASNET access ---------------------------------------------------------------------------
    def cascade_obs(self) -> CascadeObs:
        """The current observation in the cascade layout (batch of one)."""
        if self._obs is None:
            raise RuntimeError("call reset() before cascade_obs()")
        return self._obs

    @property
    def vector_env(self) -> FamilyVecEnv:
        """The one-world vector env underneath."""
        return self._vec

    def close(self) -> None:
        self._vec.close()
