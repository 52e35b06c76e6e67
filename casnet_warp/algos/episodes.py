"""Episode statistics of training rollouts: running per-env returns and lengths, summarised per
robot for the logger (``rollout/ep_return_mean``, ``rollout/ep_return/<robot>``)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

__all__ = ["EpisodeTracker"]


class EpisodeTracker:
    """Running per-env episode returns and lengths; summaries per robot."""

    def __init__(self, num_envs: int, env_robot: torch.Tensor, robot_names: Sequence[str]):
        self.device = env_robot.device
        self.ret = torch.zeros(num_envs, dtype=torch.float64, device=self.device)
        self.len = torch.zeros(num_envs, dtype=torch.long, device=self.device)
        self.env_robot = env_robot
        self.robot_names = list(robot_names)
        self.done_returns: list[tuple[int, float, int]] = []

    def step(self, reward: torch.Tensor, done: torch.Tensor) -> None:
        self.ret += reward.detach().to(self.device, torch.float64)
        self.len += 1
        done = done.to(self.device)
        for b in done.nonzero().flatten().tolist():
            self.done_returns.append((int(self.env_robot[b]), float(self.ret[b]), int(self.len[b])))
        self.ret = torch.where(done, torch.zeros_like(self.ret), self.ret)
        self.len = torch.where(done, torch.zeros_like(self.len), self.len)

    def pop_stats(self, prefix: str = "rollout/") -> dict[str, float]:
        if not self.done_returns:
            return {}
        rets = [r for _, r, _ in self.done_returns]
        out = {
            f"{prefix}ep_return_mean": float(np.mean(rets)),
            f"{prefix}ep_len_mean": float(np.mean([n for _, _, n in self.done_returns])),
            f"{prefix}episodes": float(len(rets)),
        }
        for i, name in enumerate(self.robot_names):
            r = [x for rid, x, _ in self.done_returns if rid == i]
            if r:
                out[f"{prefix}ep_return/{name}"] = float(np.mean(r))
        self.done_returns = []
        return out

    def state(self, prefix: str = "episodes/") -> dict[str, torch.Tensor]:
        return {f"{prefix}ret": self.ret, f"{prefix}len": self.len}

    def load(self, t: dict[str, torch.Tensor], prefix: str = "episodes/") -> None:
        self.ret = t[f"{prefix}ret"].to(self.device, copy=True)
        self.len = t[f"{prefix}len"].to(self.device, copy=True)
