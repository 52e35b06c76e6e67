"""Hindsight experience replay (Andrychowicz et al. 2017) as a replay buffer, SB3-style: DDPG
(or SAC) sample from it like from any buffer.

Episodes have a fixed length ``T`` (the manipulators' 50 steps). Each stored episode row keeps
the raw observations ``o_0 .. o_T``, achieved goals ``ag_0 .. ag_T``, the desired goal ``g``,
actions ``a_0 .. a_{T-1}``, terminated flags and the robot id.

Sampling with the *future* strategy and ``k = replay_k``: a transition ``t`` is drawn uniformly
over stored episodes and steps; with probability ``1 - 1 / (1 + k)`` (0.8 for k = 4) its goal is
replaced by ``ag_{t'}``, ``t'`` drawn uniformly from ``t + 1 .. T`` (an achieved goal later in the
same episode, the baselines' ``future_offset`` rule); the reward is recomputed,
vectorised, as ``compute_reward(ag_{t+1}, goal, info)`` with ``info = {"robot": ids}``, and
``o_t``, ``o_{t+1}`` are rewritten with the new goal by ``with_goal``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import torch

from kinematics.cascade import CascadeObs

from .buffers import CircularStorage
from .obs import OBS_FIELDS, obs_from_tensors, obs_tensors


class HerTransitions(NamedTuple):
    """A relabelled HER sample of ``N`` transitions: the fields of
    :class:`~casnet_warp.algos.buffers.Transitions` (obs and next_obs carry the sampled goal),
    then ``goal`` (N, G), ``relabelled`` (N,) bool and ``future_t`` (N,) long (the step of the
    achieved goal used where relabelled)."""

    obs: CascadeObs
    next_obs: CascadeObs
    actions: torch.Tensor
    reward: torch.Tensor
    terminated: torch.Tensor
    robot: torch.Tensor
    goal: torch.Tensor
    relabelled: torch.Tensor
    future_t: torch.Tensor


class HerReplayBuffer(CircularStorage):
    """Episode buffer with future-strategy relabelling.

    Args:
        capacity: episodes kept (circular).
        episode_steps: T.
        action_dim: A.
        with_goal: ``(obs, goal (N, G)) -> obs`` (the env's).
        compute_reward: ``(achieved (N, G), desired (N, G), info) -> (N,)`` (the env's).
        replay_k: ratio of relabelled to original goals (k = 4 in the paper's table).
        device: where the storage lives (``with_goal`` / ``compute_reward`` receive and must
            return tensors on it).
    """

    def __init__(
        self,
        capacity: int,
        episode_steps: int,
        action_dim: int,
        with_goal: Callable[[CascadeObs, torch.Tensor], CascadeObs],
        compute_reward: Callable[[torch.Tensor, torch.Tensor, dict], torch.Tensor],
        replay_k: int = 4,
        device: str | torch.device = "cpu",
    ):
        if capacity < 1 or episode_steps < 1:
            raise ValueError("HER buffer needs capacity >= 1 and episode_steps >= 1")
        if replay_k < 0:
            raise ValueError(f"replay_k must be >= 0, got {replay_k}")
        super().__init__(capacity, device)
        self.T, self.action_dim = int(episode_steps), int(action_dim)
        self.with_goal, self.compute_reward = with_goal, compute_reward
        self.replay_k = replay_k
        self.future_p = 1.0 - 1.0 / (1.0 + replay_k)

    def _alloc(self, obs_seq: CascadeObs, goal_dim: int) -> None:
        T = self.T
        self._alloc_obs("obs/", obs_seq, (T + 1,))  # fields (N, T+1, ...)
        self._zeros("ag", (T + 1, goal_dim))
        self._zeros("g", (goal_dim,))
        self._zeros("actions", (T, self.action_dim))
        self._zeros("terminated", (T,), torch.bool)
        self._zeros("robot", dtype=torch.long)
        self.depth = obs_seq.depth

    def add_episodes(
        self,
        obs_seq: CascadeObs,
        achieved: torch.Tensor,
        goal: torch.Tensor,
        actions: torch.Tensor,
        terminated: torch.Tensor,
        robot: torch.Tensor,
    ) -> None:
        """Store N episodes.

        Args:
            obs_seq: CascadeObs whose fields are (N, T+1, ...) (raw observations o_0..o_T).
            achieved: (N, T+1, G) achieved goals.
            goal: (N, G) desired goal of each episode.
            actions: (N, T, A).
            terminated: (N, T) bool.
            robot: (N,) long.
        """
        N = goal.shape[0]
        if achieved.shape[:2] != (N, self.T + 1) or actions.shape != (N, self.T, self.action_dim):
            raise ValueError(
                f"HER episodes must have T={self.T} steps: achieved (N, T+1, G), actions "
                f"(N, T, {self.action_dim}); got {tuple(achieved.shape)}, {tuple(actions.shape)}"
            )
        if not self.data:
            self._alloc(obs_seq, goal.shape[-1])
        dev = self.device
        idx = self._claim(N)
        for f, t in obs_tensors(obs_seq).items():
            self.data["obs/" + f][idx] = t.to(dev, self.data["obs/" + f].dtype)
        self.data["ag"][idx] = achieved.to(dev, torch.float32)
        self.data["g"][idx] = goal.to(dev, torch.float32)
        self.data["actions"][idx] = actions.to(dev, torch.float32)
        self.data["terminated"][idx] = terminated.to(dev, torch.bool)
        self.data["robot"][idx] = robot.to(dev)

    def __len__(self) -> int:
        return self.size * self.T

    def _obs_at(self, ep: torch.Tensor, t: torch.Tensor) -> CascadeObs:
        return obs_from_tensors({f: self.data["obs/" + f][ep, t] for f in OBS_FIELDS}, self.depth)

    def sample(
        self,
        batch_size: int,
        generator: torch.Generator,
        ep: torch.Tensor | None = None,
        t: torch.Tensor | None = None,
        her_mask: torch.Tensor | None = None,
        future_t: torch.Tensor | None = None,
    ) -> HerTransitions:
        """Sample relabelled transitions; ``ep``, ``t``, ``her_mask``, ``future_t`` override
        the random draws (for tests).

        Returns HerTransitions: obs, next_obs (CascadeObs with the sampled goal), actions (N, A),
        reward (N,), terminated (N,), robot (N,), goal (N, G), relabelled (N,) bool,
        future_t (N,) (index of the achieved goal used where relabelled).
        """
        if self.size == 0:
            raise ValueError("cannot sample from an empty HER buffer")
        n, T, dev = batch_size, self.T, self.device
        # draws on the generator's device (the same stream as the algorithm's other sampling)
        gdev = generator.device if generator is not None else dev
        if ep is None:
            ep = torch.randint(0, self.size, (n,), generator=generator, device=gdev)
        if t is None:
            t = torch.randint(0, T, (n,), generator=generator, device=gdev)
        ep, t = ep.to(dev), t.to(dev)
        if her_mask is None:
            her_mask = torch.rand(n, generator=generator, device=gdev) < self.future_p
        her_mask = her_mask.to(dev)
        if future_t is None:
            u = torch.rand(n, generator=generator, device=gdev).to(dev)
            offset = (u * (T - t).float()).long()
            future_t = t + 1 + offset.clamp_max(T - 1 - t)
        future_t = future_t.to(dev)
        g = torch.where(her_mask[:, None], self.data["ag"][ep, future_t], self.data["g"][ep])
        robot = self.data["robot"][ep]
        reward = self.compute_reward(self.data["ag"][ep, t + 1], g, {"robot": robot})
        return HerTransitions(
            obs=self.with_goal(self._obs_at(ep, t), g),
            next_obs=self.with_goal(self._obs_at(ep, t + 1), g),
            actions=self.data["actions"][ep, t],
            reward=reward.float(),
            terminated=self.data["terminated"][ep, t],
            robot=robot,
            goal=g,
            relabelled=her_mask,
            future_t=future_t,
        )
