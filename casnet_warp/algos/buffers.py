"""Replay storage for off-policy learners: :class:`ReplayBuffer` (transitions, SAC) on a circular
:class:`CircularStorage` that :class:`~casnet_warp.algos.her.HerReplayBuffer` (episodes,
DDPG+HER) shares. Buffers keep raw observations; learners normalise them when sampled."""

from __future__ import annotations

from typing import NamedTuple

import torch

from kinematics.cascade import CascadeObs

from .obs import OBS_FIELDS, obs_from_tensors, obs_tensors

__all__ = ["CircularStorage", "ReplayBuffer", "Transitions"]


class Transitions(NamedTuple):
    """A replay sample of ``N`` transitions (raw observations; learners normalise them).

    Attributes:
        obs: CascadeObs (N, ...), the observation acted on.
        next_obs: CascadeObs (N, ...), the true next observation (``final_obs`` where the
            episode ended).
        actions: (N, A) float32, in actuator order.
        reward: (N,) float32.
        terminated: (N,) bool.
        robot: (N,) long robot ids.
    """

    obs: CascadeObs
    next_obs: CascadeObs
    actions: torch.Tensor
    reward: torch.Tensor
    terminated: torch.Tensor
    robot: torch.Tensor


class CircularStorage:
    """Tensors of ``capacity`` rows written in a circle (``data``: name -> (capacity, ...)),
    allocated by the subclass at its first write; ``pos`` is the next row, ``size`` the rows
    held, ``depth`` the cascade depth of the stored observations. ``state`` / ``load`` give
    and take the held rows as checkpoint tensors (``data/<name>``, ``pos``, ``size``,
    ``depth``)."""

    def __init__(self, capacity: int, device: str | torch.device = "cpu"):
        self.capacity = int(capacity)
        self.device = torch.device(device)
        self.pos, self.size, self.depth = 0, 0, 1
        self.data: dict[str, torch.Tensor] = {}

    def _zeros(self, key: str, shape: tuple[int, ...] = (), dtype: torch.dtype | None = None):
        """Allocate ``data[key]``: zeros of shape (capacity, *shape)."""
        self.data[key] = torch.zeros((self.capacity, *shape), dtype=dtype, device=self.device)

    def _alloc_obs(self, prefix: str, obs: CascadeObs, steps: tuple[int, ...] = ()) -> None:
        """Allocate ``data[prefix + field]`` for each observation tensor: (capacity, *steps,
        *per-row shape), where ``obs``'s fields are (N, *steps, ...)."""
        for f, t in obs_tensors(obs).items():
            self._zeros(prefix + f, steps + tuple(t.shape[1 + len(steps):]), t.dtype)

    def _claim(self, n: int) -> torch.Tensor:
        """The (n,) rows the next ``n`` entries go to; advances ``pos`` and ``size``."""
        idx = (self.pos + torch.arange(n, device=self.device)) % self.capacity
        self.pos = int((self.pos + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)
        return idx

    def state(self) -> dict[str, torch.Tensor]:
        out = {f"data/{k}": v[: self.size] for k, v in self.data.items()}
        out["pos"] = torch.tensor(self.pos)
        out["size"] = torch.tensor(self.size)
        out["depth"] = torch.tensor(self.depth)
        return out

    def load(self, t: dict[str, torch.Tensor]) -> None:
        self.pos, self.size, self.depth = int(t["pos"]), int(t["size"]), int(t["depth"])
        self.data = {}
        for k, v in t.items():
            if k.startswith("data/"):
                full = torch.zeros(
                    (self.capacity,) + tuple(v.shape[1:]), dtype=v.dtype, device=self.device
                )
                full[: v.shape[0]] = v.to(self.device)
                self.data[k[5:]] = full


class ReplayBuffer(CircularStorage):
    """Circular transition buffer for off-policy learning (raw observations; normalised when
    sampled). Storage is allocated at the first ``add`` from the observation shapes.

    Stores per transition: obs, actions (A,), reward, next_obs (the true next observation, i.e.
    ``final_obs`` for rows whose episode ended), terminated, robot id.
    """

    def __init__(self, capacity: int, action_dim: int, device: str | torch.device = "cpu"):
        if capacity < 1:
            raise ValueError(f"replay buffer capacity must be >= 1, got {capacity}")
        super().__init__(capacity, device)
        self.action_dim = int(action_dim)

    def _alloc(self, obs: CascadeObs) -> None:
        for pre in ("obs/", "next_obs/"):
            self._alloc_obs(pre, obs)
        self._zeros("actions", (self.action_dim,))
        self._zeros("reward")
        self._zeros("terminated", dtype=torch.bool)
        self._zeros("robot", dtype=torch.long)
        self.depth = obs.depth

    def add(
        self,
        obs: CascadeObs,
        actions: torch.Tensor,
        reward: torch.Tensor,
        next_obs: CascadeObs,
        terminated: torch.Tensor,
        robot: torch.Tensor,
    ) -> None:
        if not self.data:
            self._alloc(obs)
        dev = self.device
        idx = self._claim(obs.batch_size)
        for pre, o in (("obs/", obs), ("next_obs/", next_obs)):
            for f, t in obs_tensors(o).items():
                self.data[pre + f][idx] = t.detach().to(dev, self.data[pre + f].dtype)
        self.data["actions"][idx] = actions.detach().to(dev, torch.float32)
        self.data["reward"][idx] = reward.detach().to(dev, torch.float32)
        self.data["terminated"][idx] = terminated.detach().to(dev, torch.bool)
        self.data["robot"][idx] = robot.to(dev)

    def sample(self, batch_size: int, generator: torch.Generator) -> Transitions:
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = torch.randint(
            0, self.size, (batch_size,), generator=generator, device=generator.device
        ).to(self.device)
        get = {k: v[idx] for k, v in self.data.items()}
        return Transitions(
            obs=obs_from_tensors({f: get["obs/" + f] for f in OBS_FIELDS}, self.depth),
            next_obs=obs_from_tensors({f: get["next_obs/" + f] for f in OBS_FIELDS}, self.depth),
            actions=get["actions"],
            reward=get["reward"],
            terminated=get["terminated"],
            robot=get["robot"],
        )

    def __len__(self) -> int:
        return self.size
