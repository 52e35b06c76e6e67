"""Shared pieces of the learning algorithms: the family vector-env protocol, observation
helpers, running normalisation, per-robot objective normalisation, replay buffer, episode
statistics, logger (namespaced keys to CSV and TensorBoard), seeding, and checkpoints
(safetensors + JSON, atomic, verified on load), plus the ``Algorithm`` base class that PPO, SAC
and DDPG+HER build on.

The env protocol
----------------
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

import contextlib
import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import random
import re
import secrets
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch
import torch.nn as nn
from safetensors import SafetensorError
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

from casnet_warp.nn import ObsSpec, build_network, network_config
from casnet_warp.safeio import atomic_write as atomic_write_bytes  # the one atomic write
from kinematics.cascade import CascadeObs

AUTORESET_MODE = "same-step"

# ----------------------------------------------------------------------------------------------
# Env protocol


@runtime_checkable
class FamilyVecEnv(Protocol):
    """Vector env over a mixed robot family (see the module docstring)."""

    num_envs: int
    max_actuators: int
    robot_names: Sequence[str]

    def reset(self, seed: int | None = None) -> CascadeObs: ...

    def step(
        self, actions: torch.Tensor
    ) -> tuple[CascadeObs, torch.Tensor, torch.Tensor, torch.Tensor, dict]: ...


@runtime_checkable
class GoalFamilyVecEnv(FamilyVecEnv, Protocol):
    """A FamilyVecEnv with goals, as HER needs."""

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


def resolve_device(device: str | torch.device) -> torch.device:
    """``torch.device(device)``, checked to exist here: ValueError naming the device when it
    is not a device, or is a CUDA device on a machine where CUDA is not available (or has
    fewer devices than its index)."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"device {device!r} is not a torch device ({exc})") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(
                f"device {str(device)!r} was asked for, but CUDA is not available on this "
                "machine (torch.cuda.is_available() is False); use device 'cpu'"
            )
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ValueError(
                f"device {str(device)!r} does not exist; this machine has "
                f"{torch.cuda.device_count()} CUDA device(s)"
            )
    elif dev.type != "cpu":
        raise ValueError(f"device {str(device)!r} is not supported; use 'cpu' or 'cuda[:N]'")
    return dev


def to_device(x: Any, device: torch.device) -> Any:
    """``x`` (a tensor, a CascadeObs, or a dict / tuple / list of them) on ``device``; other
    values unchanged."""
    if torch.is_tensor(x) or isinstance(x, CascadeObs):
        return x.to(device)
    if isinstance(x, dict):
        return {k: to_device(v, device) for k, v in x.items()}
    if isinstance(x, (tuple, list)):
        return type(x)(to_device(v, device) for v in x)
    return x


# ----------------------------------------------------------------------------------------------
# Observation helpers

OBS_FIELDS = ("link", "n_links", "limb", "n_limbs", "external")


def obs_tensors(obs: CascadeObs) -> dict[str, torch.Tensor]:
    return {f: getattr(obs, f) for f in OBS_FIELDS}


def obs_from_tensors(d: dict[str, torch.Tensor], depth: int) -> CascadeObs:
    return CascadeObs(d["link"], d["n_links"], d["limb"], d["n_limbs"], d["external"], depth)


def obs_cat(items: Sequence[CascadeObs]) -> CascadeObs:
    """Concatenate along the batch dimension."""
    return CascadeObs(
        *(torch.cat([getattr(o, f) for o in items]) for f in OBS_FIELDS), items[0].depth
    )


def obs_where(mask: torch.Tensor, a: CascadeObs, b: CascadeObs) -> CascadeObs:
    """Row-wise select: rows of ``a`` where ``mask`` (B,) is true, else rows of ``b``."""
    out = []
    for f in OBS_FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        m = mask.view((-1,) + (1,) * (x.dim() - 1))
        out.append(torch.where(m, x, y))
    return CascadeObs(*out, a.depth)


def obs_clone(obs: CascadeObs) -> CascadeObs:
    return CascadeObs(*(getattr(obs, f).clone() for f in OBS_FIELDS), obs.depth)


# ----------------------------------------------------------------------------------------------
# Running normalisation


class RunningMeanStd:
    """Running mean / variance over the leading dimension (parallel Welford, float64)."""

    def __init__(
        self, shape: tuple[int, ...], eps: float = 1e-4, device: str | torch.device = "cpu"
    ):
        self.device = torch.device(device)
        self.mean = torch.zeros(shape, dtype=torch.float64, device=self.device)
        self.var = torch.ones(shape, dtype=torch.float64, device=self.device)
        self.count = torch.tensor(eps, dtype=torch.float64, device=self.device)

    def update(self, x: torch.Tensor) -> None:
        """x: (N, *shape)."""
        if x.shape[0] == 0:
            return
        x = x.detach().to(device=self.device, dtype=torch.float64)
        b_mean = x.mean(0)
        b_var = x.var(0, unbiased=False)
        n = torch.tensor(float(x.shape[0]), dtype=torch.float64, device=self.device)
        delta = b_mean - self.mean
        tot = self.count + n
        self.mean = self.mean + delta * n / tot
        m2 = self.var * self.count + b_var * n + delta * delta * self.count * n / tot
        self.var = m2 / tot
        self.count = tot

    def state(self, prefix: str) -> dict[str, torch.Tensor]:
        return {f"{prefix}mean": self.mean, f"{prefix}var": self.var, f"{prefix}count": self.count}

    def load(self, tensors: dict[str, torch.Tensor], prefix: str) -> None:
        self.mean = tensors[f"{prefix}mean"].to(self.device, copy=True)
        self.var = tensors[f"{prefix}var"].to(self.device, copy=True)
        self.count = tensors[f"{prefix}count"].to(self.device, copy=True)


class CascadeNormalizer:
    """Per-feature running normalisation of a CascadeObs: link features over real links only,
    limb features over real limbs only, external over all rows; results clipped to ``clip``;
    padding is set to zero. Statistics are shared across robots (one feature means the same
    thing for every robot of a family)."""

    def __init__(
        self,
        spec: ObsSpec,
        clip: float = 10.0,
        eps: float = 1e-8,
        device: str | torch.device = "cpu",
    ):
        self.clip, self.eps = clip, eps
        self.link = RunningMeanStd((spec.link_dim,), device=device)
        self.limb = RunningMeanStd((spec.limb_dim,), device=device)
        self.external = RunningMeanStd((spec.ext_dim,), device=device)

    @staticmethod
    def _masks(obs: CascadeObs) -> tuple[torch.Tensor, torch.Tensor]:
        B, L, K, _ = obs.link.shape
        dev = obs.n_links.device
        link_real = torch.arange(K, device=dev)[None, None] < obs.n_links[..., None]
        limb_real = torch.arange(L, device=dev)[None] < obs.n_limbs[:, None]
        return link_real, limb_real

    def update(self, obs: CascadeObs) -> None:
        link_real, limb_real = self._masks(obs)
        self.link.update(obs.link[link_real])
        if obs.limb.shape[-1]:
            self.limb.update(obs.limb[limb_real])
        if obs.external.shape[-1]:
            self.external.update(obs.external)

    def _norm(self, x: torch.Tensor, rms: RunningMeanStd) -> torch.Tensor:
        mean = rms.mean.to(x.dtype)
        std = torch.sqrt(rms.var + self.eps).to(x.dtype)
        return ((x - mean) / std).clamp(-self.clip, self.clip)

    def normalize(self, obs: CascadeObs) -> CascadeObs:
        link_real, limb_real = self._masks(obs)
        zero = torch.zeros((), dtype=obs.link.dtype, device=obs.link.device)
        link = torch.where(link_real[..., None], self._norm(obs.link, self.link), zero)
        limb = torch.where(limb_real[..., None], self._norm(obs.limb, self.limb), zero)
        ext = self._norm(obs.external, self.external)
        return CascadeObs(link, obs.n_links, limb, obs.n_limbs, ext, obs.depth)

    def state(self, prefix: str = "norm/") -> dict[str, torch.Tensor]:
        out = {}
        for name in ("link", "limb", "external"):
            out.update(getattr(self, name).state(f"{prefix}{name}/"))
        return out

    def load(self, tensors: dict[str, torch.Tensor], prefix: str = "norm/") -> None:
        for name in ("link", "limb", "external"):
            getattr(self, name).load(tensors, f"{prefix}{name}/")


class IdentityNormalizer:
    """Stands in for CascadeNormalizer when normalisation is off."""

    def update(self, obs: CascadeObs) -> None:
        pass

    def normalize(self, obs: CascadeObs) -> CascadeObs:
        return obs

    def state(self, prefix: str = "norm/") -> dict[str, torch.Tensor]:
        return {}

    def load(self, tensors: dict[str, torch.Tensor], prefix: str = "norm/") -> None:
        pass


# ----------------------------------------------------------------------------------------------
# Objective normalisation


def per_robot_mean(
    x: torch.Tensor, robot: torch.Tensor | None = None, n_robots: int | None = None
) -> torch.Tensor:
    """Mean of ``x`` (N,) per robot, then mean over the robots present.

    This is the paper's objective normalisation ("normalized to be independent of the number
    of subsystems", L_casnet ~ sum_e L^e): every training robot weighs the same in the loss,
    however many samples (or links) it contributes. ``robot=None`` gives the plain mean."""
    if robot is None:
        return x.mean()
    n = int(n_robots) if n_robots is not None else int(robot.max()) + 1
    sums = x.new_zeros(n).index_add(0, robot, x)
    counts = torch.bincount(robot, minlength=n).to(x.dtype)
    present = counts > 0
    return (sums[present] / counts[present]).mean()


# ----------------------------------------------------------------------------------------------
# Replay buffer


class ReplayBuffer:
    """Circular transition buffer for off-policy learning (raw observations; normalised when
    sampled). Storage is allocated at the first ``add`` from the observation shapes.

    Stores per transition: obs, actions (A,), reward, next_obs (the true next observation, i.e.
    ``final_obs`` for rows whose episode ended), terminated, robot id.
    """

    def __init__(self, capacity: int, action_dim: int, device: str | torch.device = "cpu"):
        if capacity < 1:
            raise ValueError(f"replay buffer capacity must be >= 1, got {capacity}")
        self.capacity, self.action_dim = int(capacity), int(action_dim)
        self.device = torch.device(device)
        self.pos, self.size = 0, 0
        self.data: dict[str, torch.Tensor] = {}
        self.depth = 1

    def _alloc(self, obs: CascadeObs) -> None:
        c, dev = self.capacity, self.device
        for pre in ("obs/", "next_obs/"):
            for f, t in obs_tensors(obs).items():
                self.data[pre + f] = torch.zeros(
                    (c,) + tuple(t.shape[1:]), dtype=t.dtype, device=dev
                )
        self.data["actions"] = torch.zeros(c, self.action_dim, device=dev)
        self.data["reward"] = torch.zeros(c, device=dev)
        self.data["terminated"] = torch.zeros(c, dtype=torch.bool, device=dev)
        self.data["robot"] = torch.zeros(c, dtype=torch.long, device=dev)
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
        n, dev = obs.batch_size, self.device
        idx = (self.pos + torch.arange(n, device=dev)) % self.capacity
        for pre, o in (("obs/", obs), ("next_obs/", next_obs)):
            for f, t in obs_tensors(o).items():
                self.data[pre + f][idx] = t.detach().to(dev, self.data[pre + f].dtype)
        self.data["actions"][idx] = actions.detach().to(dev, torch.float32)
        self.data["reward"][idx] = reward.detach().to(dev, torch.float32)
        self.data["terminated"][idx] = terminated.detach().to(dev, torch.bool)
        self.data["robot"][idx] = robot.to(dev)
        self.pos = int((self.pos + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int, generator: torch.Generator) -> dict[str, Any]:
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = torch.randint(
            0, self.size, (batch_size,), generator=generator, device=generator.device
        ).to(self.device)
        get = {k: v[idx] for k, v in self.data.items()}
        return {
            "obs": obs_from_tensors({f: get["obs/" + f] for f in OBS_FIELDS}, self.depth),
            "next_obs": obs_from_tensors({f: get["next_obs/" + f] for f in OBS_FIELDS}, self.depth),
            "actions": get["actions"],
            "reward": get["reward"],
            "terminated": get["terminated"],
            "robot": get["robot"],
        }

    def __len__(self) -> int:
        return self.size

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


# ----------------------------------------------------------------------------------------------
# Episode statistics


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


# ----------------------------------------------------------------------------------------------
# Logger


class Logger:
    """Namespaced scalar logger (``logger.record("train/approx_kl", x)``) writing one CSV row
    per ``dump(step)`` to ``<log_dir>/progress.csv`` and, if asked, TensorBoard events. It never
    prints; ``latest`` holds the last dumped values for the CLI to show.

    Every dumped row also carries ``time/steps`` (the step given to ``dump``) and
    ``time/elapsed_s`` (wall time of the run). A new logger (``resume_step=None``) starts a new
    progress.csv. With ``resume_step`` (the step count of the checkpoint a run resumes from), an
    existing progress.csv is kept up to that step and appended to: rows logged after the
    checkpoint are dropped (the resumed run logs them again), and the elapsed time continues
    from the last kept row.
    """

    def __init__(
        self,
        log_dir: str | os.PathLike,
        formats: Sequence[str] = ("csv", "tensorboard"),
        resume_step: int | None = None,
    ):
        unknown = set(formats) - {"csv", "tensorboard"}
        if unknown:
            raise ValueError(f"unknown logger formats {sorted(unknown)}; use 'csv', 'tensorboard'")
        self.dir = Path(log_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.formats = tuple(formats)
        self.pending: dict[str, float] = {}
        self.latest: dict[str, float] = {}
        self.csv_path = self.dir / "progress.csv"
        self.keys: list[str] = []
        self._tb = None
        self.t0 = time.perf_counter()
        self.elapsed_offset = 0.0
        if resume_step is not None and "csv" in self.formats and self.csv_path.exists():
            self._keep_rows_up_to(int(resume_step))

    def _keep_rows_up_to(self, step: int) -> None:
        with open(self.csv_path, newline="") as f:
            reader = csv.DictReader(f)
            header = list(reader.fieldnames or [])
            rows = [r for r in reader if _as_float(r.get("step"), math.inf) <= step]
        if not header:
            return
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=header)
        w.writeheader()
        w.writerows(rows)
        atomic_write_bytes(self.csv_path, buf.getvalue().encode())
        self.keys = header
        if rows and "time/elapsed_s" in header:
            self.elapsed_offset = _as_float(rows[-1].get("time/elapsed_s"), 0.0)

    def record(self, key: str, value: float) -> None:
        self.pending[key] = float(value)

    def record_dict(self, values: dict[str, float], prefix: str = "") -> None:
        for k, v in values.items():
            self.record(prefix + k, v)

    def dump(self, step: int) -> None:
        if not self.pending:
            return
        self.pending["time/steps"] = float(step)
        self.pending["time/elapsed_s"] = self.elapsed_offset + time.perf_counter() - self.t0
        row = {"step": step, **self.pending}
        if "csv" in self.formats:
            self._write_csv(row)
        if "tensorboard" in self.formats:
            if self._tb is None:
                from torch.utils.tensorboard import SummaryWriter

                self._tb = SummaryWriter(str(self.dir))
            for k, v in self.pending.items():
                self._tb.add_scalar(k, v, step)
            self._tb.flush()
        self.latest = dict(self.pending)
        self.pending = {}

    def _write_csv(self, row: dict) -> None:
        new = [k for k in row if k not in self.keys]
        if new:
            old_rows = []
            if self.csv_path.exists() and self.keys:
                with open(self.csv_path, newline="") as f:
                    old_rows = list(csv.DictReader(f))
            self.keys = (self.keys or ["step"]) + [k for k in new if k != "step"]
            with open(self.csv_path, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=self.keys)
                w.writeheader()
                w.writerows(old_rows)
                w.writerow(row)
        else:
            with open(self.csv_path, "a", newline="") as f:
                csv.DictWriter(f, fieldnames=self.keys).writerow(row)

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()
            self._tb = None


def _as_float(s: Any, default: float) -> float:
    try:
        return float(s)
    except (TypeError, ValueError):
        return default


# ----------------------------------------------------------------------------------------------
# Seeding


def seed_everything(seed: int, device: str | torch.device = "cpu") -> torch.Generator:
    """Seed Python, NumPy and torch's global RNG; return a fresh torch.Generator on ``device``
    for the algorithm's own sampling (actions, minibatches), seeded from ``seed``. (CPU and
    CUDA generators draw different streams from one seed: runs are reproducible per device.)"""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    return torch.Generator(device=torch.device(device)).manual_seed(seed + 1)


def rng_tensors(generator: torch.Generator, prefix: str = "rng/") -> dict[str, torch.Tensor]:
    return {f"{prefix}algo": generator.get_state(), f"{prefix}torch": torch.get_rng_state()}


def rng_json() -> dict:
    py = random.getstate()
    name, keys, pos, has_gauss, cached = np.random.get_state()
    return {
        "python": [py[0], list(py[1]), py[2]],
        "numpy": [name, keys.tolist(), int(pos), int(has_gauss), float(cached)],
    }


def restore_rng(
    generator: torch.Generator, tensors: dict, meta: dict, prefix: str = "rng/"
) -> bool:
    """Restore the saved RNG states; returns False when the algorithm's generator was saved on
    another kind of device (its state does not transfer; the caller reseeds it)."""
    same = meta.get("generator_device", "cpu") == generator.device.type
    if same:
        generator.set_state(tensors[f"{prefix}algo"].cpu())
    torch.set_rng_state(tensors[f"{prefix}torch"])
    if "python" in meta:
        v, s, g = meta["python"]
        random.setstate((v, tuple(s), g))
    if "numpy" in meta:
        name, keys, pos, has_gauss, cached = meta["numpy"]
        np.random.set_state((name, np.array(keys, dtype=np.uint32), pos, has_gauss, cached))
    return same


# ----------------------------------------------------------------------------------------------
# Checkpoints

CHECKPOINT_FORMAT = "casnet-warp-checkpoint"
CHECKPOINT_VERSION = 1
MANIFEST = "checkpoint.json"


class CheckpointError(ValueError):
    """A checkpoint is missing, corrupted, or does not match what loads it."""


#: ``learn`` stops with :class:`SimulationBlowUpError` once more than this fraction of the
#: episodes ended so far blew up (and at least :data:`MIN_SIM_ERRORS` did): a learner must not
#: go on training on, or learn to cause, simulations that diverge.
MAX_SIM_ERROR_FRACTION = 0.01
MIN_SIM_ERRORS = 10


class SimulationBlowUpError(ValueError):
    """Too many of a training run's episodes ended with the simulation blowing up.

    Attributes:
        counts: robot name -> blown-up episodes.
    """

    def __init__(self, counts: dict[str, int], episodes: int, step: int):
        self.counts = dict(counts)
        total = sum(self.counts.values())
        who = ", ".join(f"{n}: {c}" for n, c in sorted(self.counts.items(),
                                                       key=lambda kv: (-kv[1], kv[0])))
        super().__init__(
            f"training stopped at step {step}: the simulation blew up (non-finite or runaway "
            f"state) in {total} of the {episodes} episodes ended so far ({who}); more than "
            f"{MAX_SIM_ERROR_FRACTION:.0%} is refused. The robot file probably gives its joints "
            "too little armature or damping for the timestep (docs/robots.md); the run "
            "directory keeps its last checkpoint"
        )


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _to_saveable(tensors: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v.detach().cpu().contiguous().clone() for k, v in tensors.items()}


def save_checkpoint(
    directory: str | os.PathLike,
    meta: dict,
    tensors: dict[str, torch.Tensor],
    extra: dict[str, dict[str, torch.Tensor]] | None = None,
) -> Path:
    """Write a checkpoint: ``<part>-<tag>.safetensors`` files, then ``checkpoint.json`` (the
    manifest, holding ``meta``, file names and SHA-256 sums) atomically replaced last, then stale
    part files removed. A crash at any point leaves the previous checkpoint loadable.

    Args:
        directory: created if missing.
        meta: JSON-able description (algorithm, configs, counters).
        tensors: the "model" part (weights, optimizer tensors, RNG, normaliser, ...).
        extra: further parts, e.g. {"buffer": {...}}.
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    tag = f"{int(meta.get('counters', {}).get('num_steps', 0)):012d}-{secrets.token_hex(4)}"
    parts = {"model": tensors, **(extra or {})}
    files, sums = {}, {}
    for name, t in parts.items():
        data = st_save(_to_saveable(t))
        fname = f"{name}-{tag}.safetensors"
        atomic_write_bytes(d / fname, data)
        files[name], sums[name] = fname, _sha256(data)
    manifest = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "files": files,
        "sha256": sums,
        **meta,
    }
    atomic_write_bytes(d / MANIFEST, json.dumps(manifest, indent=1, sort_keys=True).encode())
    keep = set(files.values())
    for p in d.glob("*.safetensors"):
        if p.name not in keep:
            p.unlink(missing_ok=True)
    return d


def load_checkpoint(
    directory: str | os.PathLike, parts: Sequence[str] = ("model",)
) -> tuple[dict, dict[str, dict[str, torch.Tensor]]]:
    """Read and verify a checkpoint. Returns (manifest, {part: tensors}); parts absent from
    the checkpoint are left out. Raises CheckpointError with the reason."""
    from casnet_warp.safeio import MAX_JSON_BYTES, read_regular

    d = Path(directory)
    mpath = d / MANIFEST
    if d.is_symlink():
        raise CheckpointError(f"checkpoint folder {d} is a symbolic link: refused")
    if not os.path.lexists(mpath):
        raise CheckpointError(f"{d} holds no checkpoint ({MANIFEST} not found)")
    raw = read_regular(mpath, "checkpoint manifest", error=CheckpointError,
                       max_bytes=MAX_JSON_BYTES)
    try:
        manifest = json.loads(raw.decode("utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise CheckpointError(f"{mpath} is corrupted (not valid JSON: {exc})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{mpath} is not a casnet-warp checkpoint manifest")
    if manifest.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(
            f"{mpath} has checkpoint format version {manifest.get('version')}; this casnet-warp "
            f"reads version {CHECKPOINT_VERSION}"
        )
    _check_manifest(manifest, mpath)
    out = {}
    for part in parts:
        fname = manifest["files"].get(part)
        if fname is None:
            continue
        p = d / fname
        if not os.path.lexists(p):
            raise CheckpointError(f"checkpoint {d} is incomplete: {fname} is missing")
        data = read_regular(p, "checkpoint file", error=CheckpointError)
        if _sha256(data) != manifest["sha256"].get(part):
            raise CheckpointError(
                f"checkpoint file {p} is corrupted (SHA-256 does not match the manifest)"
            )
        try:
            out[part] = st_load(data)
        except (SafetensorError, ValueError, RuntimeError) as exc:
            raise CheckpointError(f"checkpoint file {p} is corrupted: {exc}") from None
    if "model" in parts and "model" not in out:
        raise CheckpointError(f"checkpoint {d} lists no model file")
    return manifest, out


def _check_manifest(manifest: dict, mpath: Path) -> None:
    """The manifest's file table and counters are what ``save_checkpoint`` writes: plain file
    names beside the manifest (never a path to another file), hex digests, non-negative
    integer counters."""
    from casnet_warp.safeio import check_plain_name

    files, sums = manifest.get("files"), manifest.get("sha256")
    if not isinstance(files, dict) or not isinstance(sums, dict):
        raise CheckpointError(f"{mpath}: 'files' and 'sha256' must be objects")
    for part, fname in files.items():
        check_plain_name(fname, f"{mpath}: files.{part}", error=CheckpointError)
        if not str(fname).endswith(".safetensors"):
            raise CheckpointError(f"{mpath}: files.{part} {fname!r} is not a .safetensors file")
        if not isinstance(sums.get(part), str) or not re.fullmatch(r"[0-9a-f]{64}", sums[part]):
            raise CheckpointError(f"{mpath}: sha256.{part} is not a SHA-256 hex digest")
    counters = manifest.get("counters")
    if not isinstance(counters, dict):
        raise CheckpointError(
            f"{mpath}: 'counters' (the step and iteration counts) is missing or not an object"
        )
    for key in ("num_steps", "iteration"):
        v = counters.get(key)
        if not isinstance(v, int) or isinstance(v, bool) or v < 0:
            raise CheckpointError(
                f"{mpath}: counters.{key} must be a non-negative integer, got {v!r}"
            )


def module_tensors(module: nn.Module, prefix: str) -> dict[str, torch.Tensor]:
    return {prefix + k: v for k, v in module.state_dict().items()}


def load_module(
    module: nn.Module, tensors: dict[str, torch.Tensor], prefix: str, what: str
) -> None:
    """Load ``prefix``-ed tensors into ``module`` strictly, with a clear error on mismatch."""
    own = module.state_dict()
    got = {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}
    missing = sorted(set(own) - set(got))
    unexpected = sorted(set(got) - set(own))
    shape = sorted(k for k in set(own) & set(got) if own[k].shape != got[k].shape)
    if missing or unexpected or shape:
        msg = [f"checkpoint does not match the {what} network:"]
        if missing:
            msg.append(f"missing {missing[:8]}{' ...' if len(missing) > 8 else ''}")
        if unexpected:
            msg.append(f"unexpected {unexpected[:8]}{' ...' if len(unexpected) > 8 else ''}")
        for k in shape[:8]:
            msg.append(f"{k}: checkpoint {tuple(got[k].shape)} vs network {tuple(own[k].shape)}")
        raise CheckpointError(" ".join(msg))
    module.load_state_dict(got, strict=True)


def optimizer_tensors(opt: torch.optim.Optimizer, prefix: str) -> tuple[dict, dict]:
    """Optimizer state as (tensors, JSON meta)."""
    sd = opt.state_dict()
    tensors, scalars = {}, {}
    for pid, st in sd["state"].items():
        for k, v in st.items():
            if torch.is_tensor(v):
                tensors[f"{prefix}state/{pid}/{k}"] = v
            else:
                scalars[f"{pid}/{k}"] = v
    groups = [
        {k: (list(v) if isinstance(v, tuple) else v) for k, v in g.items()}
        for g in sd["param_groups"]
    ]
    return tensors, {"param_groups": groups, "scalars": scalars}


def load_optimizer(
    opt: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], meta: dict, prefix: str, what: str
) -> None:
    state: dict[int, dict] = {}
    for k, v in tensors.items():
        if k.startswith(prefix + "state/"):
            pid, key = k[len(prefix) + 6 :].split("/", 1)
            state.setdefault(int(pid), {})[key] = v.clone()
    for k, v in meta.get("scalars", {}).items():
        pid, key = k.split("/", 1)
        state.setdefault(int(pid), {})[key] = v
    groups = []
    for g in meta["param_groups"]:
        g = dict(g)
        if "betas" in g:
            g["betas"] = tuple(g["betas"])
        groups.append(g)
    n_own = sum(len(g["params"]) for g in opt.param_groups)
    n_got = sum(len(g["params"]) for g in groups)
    if n_own != n_got:
        raise CheckpointError(
            f"checkpoint {what} optimizer holds {n_got} parameters, this network has {n_own}"
        )
    try:
        opt.load_state_dict({"state": state, "param_groups": groups})
    except (ValueError, KeyError, RuntimeError) as exc:
        raise CheckpointError(f"checkpoint {what} optimizer state does not fit: {exc}") from None


def config_to_json(cfg: Any) -> dict:
    d = dataclasses.asdict(cfg)
    return json.loads(json.dumps(d, default=lambda o: list(o) if isinstance(o, tuple) else str(o)))


def config_from_json(cls: type, d: dict) -> Any:
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise CheckpointError(f"checkpoint {cls.__name__} has unknown fields {unknown}")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in d:
            v = d[f.name]
            if isinstance(v, list) and isinstance(f.default, tuple):
                v = tuple(v)
            kwargs[f.name] = v
    return cls(**kwargs)


# ----------------------------------------------------------------------------------------------
# Algorithm base


@contextlib.contextmanager
def update_threads(n: int | None) -> Iterator[None]:
    """torch's intra-op thread count set to ``n`` within the block (None: unchanged).

    Batch learners switch between two regimes: rollouts run small networks on a few hundred
    rows beside the physics (which takes the other core), where more torch threads only
    contend; updates run the same networks on thousands of rows, where they pay."""
    if n is None or int(n) == torch.get_num_threads():
        yield
        return
    old = torch.get_num_threads()
    torch.set_num_threads(int(n))
    try:
        yield
    finally:
        torch.set_num_threads(old)


class Algorithm:
    """Common machinery: env/robot bookkeeping, the ``learn`` loop, ``save``/``load``.

    Subclasses set ``algo_name``, ``Config`` and ``actor_name`` (the attribute holding the
    policy network) and implement ``_build(net_cfgs)``, ``_iteration() -> metrics``,
    ``_predict``, and list their state in ``_modules``,
    ``_optimizers``, ``_extra_tensors`` / ``_load_extra`` and ``_buffer_tensors`` /
    ``_load_buffer``.

    ``learn(total_steps)`` runs until ``num_steps`` (environment transitions collected, summed
    over envs) reaches ``total_steps``: the count is absolute, so a resumed run given the same
    ``total_steps`` stops where the uninterrupted one would. Checkpoints are written every
    ``checkpoint_every`` iterations before the callback runs; ``callback(step, metrics)`` may
    return False to stop. Training episodes whose simulation blows up are counted per robot
    (``sim_errors``); past :data:`MAX_SIM_ERROR_FRACTION` of the episodes ended ``learn`` raises
    :class:`SimulationBlowUpError` naming the robots (before checkpointing that iteration).

    Device: networks, optimizer state, buffers, normaliser, episode statistics and the
    sampling generator live on ``device``. Observations from the env are moved there; actions
    go back to the env's device (``env.device``, else the CPU) before ``env.step``. Networks
    are initialised on the CPU (from the seeded global generator) and then moved, so the
    initial weights do not depend on the device. Checkpoints hold CPU tensors; ``load`` maps
    them to the device it is given.
    """

    algo_name = ""
    Config: type = object
    goal_env = False
    #: True when ``_iteration`` applies ``update_threads`` to its update phase itself (PPO:
    #: rollout on one thread, minibatch updates on ``update_threads``).
    split_threads = False
    actor_name = "policy"

    def __init__(
        self,
        env: FamilyVecEnv | None,
        arch: str = "casnet",
        net_kwargs: dict | None = None,
        config: Any = None,
        seed: int = 0,
        logger: Logger | None = None,
        device: str | torch.device = "cpu",
        _spec: ObsSpec | None = None,
        _net_cfgs: dict | None = None,
    ):
        self.device = resolve_device(device)
        self.config = config if config is not None else self.Config()
        if not isinstance(self.config, self.Config):
            raise TypeError(f"config must be a {self.Config.__name__}")
        self.arch = arch
        self.net_kwargs = dict(net_kwargs or {})
        self.seed = int(seed)
        self.logger = logger
        self.env = env
        self.generator = seed_everything(self.seed, self.device)
        self.num_steps = 0
        self.iteration = 0
        self.exact_resume = True
        #: torch threads of the update phase (``update_threads``); None: leave torch's count
        #: as it is. Learners whose iteration is one phase (``split_threads = False``) run the
        #: whole iteration with it.
        self.update_threads: int | None = None
        #: robot name -> training episodes whose simulation blew up (this process).
        self.sim_errors: dict[str, int] = {}
        self.episodes_ended = 0
        if env is not None:
            check_env(env, goal=self.goal_env)
            names, env_robot = robot_ids(env.robot_names)
            self.env_robot = env_robot.to(self.device)
            obs = env.reset(seed=self.seed)
            spec = ObsSpec.from_obs(obs, env.max_actuators, names)
            self._last_obs = obs.to(self.device)
        else:
            if _spec is None:
                raise ValueError("an algorithm needs an env (or a checkpoint's spec)")
            spec = _spec
            self.env_robot = torch.zeros(0, dtype=torch.long, device=self.device)
            self._last_obs = None
        self.spec = spec
        self._build(_net_cfgs)
        self._after_build()

    # -- hooks ---------------------------------------------------------------------------------
    def _build(self, net_cfgs: dict | None) -> None:
        raise NotImplementedError

    def _after_build(self) -> None:
        pass

    def _iteration(self) -> dict[str, float]:
        raise NotImplementedError

    def _modules(self) -> dict[str, nn.Module]:
        raise NotImplementedError

    def _net_roles(self) -> dict[str, str]:
        """Role ("policy"/"value"/"q") of each entry of ``_modules`` (for rebuilding)."""
        raise NotImplementedError

    def _optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {}

    def _extra_tensors(self) -> dict[str, torch.Tensor]:
        return {}

    def _load_extra(self, tensors: dict[str, torch.Tensor]) -> None:
        pass

    def _buffer_tensors(self) -> dict[str, torch.Tensor] | None:
        return None

    def _load_buffer(self, tensors: dict[str, torch.Tensor]) -> None:
        pass

    def _predict(
        self, obs: CascadeObs, deterministic: bool, robot: torch.Tensor | None, width: int
    ) -> torch.Tensor:
        """Actions (B, width) for raw observations already on ``self.device``."""
        raise NotImplementedError

    # -- public inference ----------------------------------------------------------------------
    @torch.no_grad()
    def predict(
        self,
        obs: CascadeObs,
        deterministic: bool = True,
        robot: torch.Tensor | None = None,
        num_actions: int | None = None,
    ) -> torch.Tensor:
        """Actions (B, A) in [-1, 1] for raw observations, on the device of ``obs``.

        ``A = num_actions`` if given, else the training width widened to the largest robot of
        ``obs``: CASNET acts for robots with more actuators than it was trained on (one decoder
        step per link); an MLP baseline cannot grow and raises ValueError for such a robot
        (its actions beyond its width, if ``num_actions`` asks for them, are zero). ``robot``
        ids (B,) for per-robot networks (default: the training env's, when ``obs`` has its
        batch size)."""
        out_device = obs.link.device
        obs = obs.to(self.device)
        n_max = int(obs.n_actuators().max()) if obs.batch_size else 0
        width = int(num_actions) if num_actions is not None else max(self.spec.max_actuators, n_max)
        if n_max > width:
            raise ValueError(
                f"num_actions={width} is fewer than the {n_max} actuators of a robot in obs"
            )
        net_width = max(width, self.spec.max_actuators)
        if self.arch != "casnet":
            if n_max > self.spec.max_actuators:
                raise ValueError(
                    f"the {self.arch} policy was built for at most {self.spec.max_actuators} "
                    f"actuators and cannot act for a robot with {n_max} (a zero-padded MLP "
                    "cannot grow; CASNET can)"
                )
            net_width = self.spec.max_actuators
        a = self._predict(obs, deterministic, self._robot_arg(robot, obs.batch_size), net_width)
        if a.shape[1] < width:
            a = torch.cat([a, a.new_zeros(a.shape[0], width - a.shape[1])], dim=1)
        return a[:, :width].to(out_device)

    @torch.no_grad()
    def represent(
        self, obs: CascadeObs, robot: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """The actor's representation of raw observations (normalised as for acting), on the
        device of ``obs``: for CASNET ``robot`` (B, H_robot), the robot-level representation,
        ``link_hidden`` (B, L, K, H1), the per-link hidden states, ``limb_code`` (B, L, H1),
        ``summary`` and ``meta`` (and ``limb_hidden`` (B, L, H2) for depth 2). HCP-I gives
        its learned per-robot embedding as ``robot`` (B, E) (and its flat input ``flat``).
        Raises ValueError for the Expert and HCP-E baselines, which learn no robot
        representation."""
        if self.arch not in ("casnet", "hcp_i"):
            raise ValueError(
                f"represent needs a CASNET (or HCP-I) policy; this {self.algo_name} uses the "
                f"{self.arch!r} MLP baseline, which learns no robot or per-link representation"
            )
        out_device = obs.link.device
        obs = obs.to(self.device)
        actor = getattr(self, self.actor_name)
        rep = actor.represent(
            self.normalizer.normalize(obs), self._robot_arg(robot, obs.batch_size)
        )
        return {k: v.to(out_device) for k, v in rep.items()}

    # -- helpers -------------------------------------------------------------------------------
    def _make(self, role: str, net_cfgs: dict | None, name: str, **defaults) -> nn.Module:
        from casnet_warp.nn import make_policy, make_q, make_value

        if net_cfgs is not None:
            if name not in net_cfgs:
                raise CheckpointError(f"checkpoint has no network {name!r}")
            return build_network(net_cfgs[name])
        kwargs = {**defaults, **self.net_kwargs.get(role, {})}
        maker = {"policy": make_policy, "value": make_value, "q": make_q}[role]
        # built on the CPU (seeded global generator), then moved: same weights on any device
        return maker(self.arch, self.spec, **kwargs).to(self.device)

    def _require_env(self) -> FamilyVecEnv:
        if self.env is None:
            raise ValueError("this algorithm was loaded without an env: pass one to train")
        return self.env

    def _env_device(self) -> torch.device:
        d = getattr(self.env, "device", None)
        return torch.device(d) if d is not None else torch.device("cpu")

    def _to_env(self, x: Any) -> Any:
        return to_device(x, self._env_device())

    def _from_env(self, x: Any) -> Any:
        return to_device(x, self.device)

    def _reset_env(self, seed: int | None = None) -> CascadeObs:
        return self._require_env().reset(seed=seed).to(self.device)

    def _step_env(self, actions: torch.Tensor):
        """``env.step`` with actions moved to the env's device; everything it returns (obs,
        reward, flags, tensors and observations in info) moved to ``self.device``."""
        env = self._require_env()
        out = check_step(env, env.step(self._to_env(actions)), env.num_envs)
        obs, rew, term, trunc, info = out
        self._count_sim_errors(env, term, trunc, info)
        return obs.to(self.device), *self._from_env((rew, term, trunc)), self._from_env(info)

    def _count_sim_errors(self, env, term, trunc, info: dict) -> None:
        self.episodes_ended += int((torch.as_tensor(term) | torch.as_tensor(trunc)).sum())
        bad = info.get("sim_error")
        if bad is None or not bool(torch.as_tensor(bad).any()):
            return
        for w in torch.as_tensor(bad).nonzero().flatten().tolist():
            name = env.robot_names[w]
            self.sim_errors[name] = self.sim_errors.get(name, 0) + 1

    def _check_sim_errors(self) -> None:
        n = sum(self.sim_errors.values())
        if n >= MIN_SIM_ERRORS and n > MAX_SIM_ERROR_FRACTION * self.episodes_ended:
            raise SimulationBlowUpError(self.sim_errors, self.episodes_ended, self.num_steps)

    def _robot_arg(self, robot: torch.Tensor | None, B: int) -> torch.Tensor | None:
        if robot is not None:
            return torch.as_tensor(robot, dtype=torch.long).to(self.device)
        if self.env is not None and B == self.env.num_envs:
            return self.env_robot
        return None

    # -- learn ---------------------------------------------------------------------------------
    def learn(
        self,
        total_steps: int,
        callback: Callable[[int, dict], bool | None] | None = None,
        checkpoint_dir: str | os.PathLike | None = None,
        checkpoint_every: int = 0,
    ):
        self._require_env()
        while self.num_steps < total_steps:
            if self.split_threads:
                metrics = self._iteration()
            else:
                with update_threads(self.update_threads):
                    metrics = self._iteration()
            self._check_sim_errors()
            self.iteration += 1
            metrics["time/num_steps"] = float(self.num_steps)
            metrics["time/iteration"] = float(self.iteration)
            if self.logger is not None:
                self.logger.record_dict(metrics)
                self.logger.dump(self.num_steps)
            if (
                checkpoint_dir is not None
                and checkpoint_every
                and self.iteration % checkpoint_every == 0
            ):
                self.save(checkpoint_dir)
            if callback is not None and callback(self.num_steps, metrics) is False:
                break
        return self

    # -- save / load ---------------------------------------------------------------------------
    def save(self, directory: str | os.PathLike, include_buffer: bool = True) -> Path:
        """Write weights, optimizer state, RNG states, normaliser, env state (if the env can
        give it), buffers (optional) and the JSON config to ``directory``."""
        tensors: dict[str, torch.Tensor] = {}
        optim_meta = {}
        for name, m in self._modules().items():
            tensors.update(module_tensors(m, f"net/{name}/"))
        for name, opt in self._optimizers().items():
            t, meta = optimizer_tensors(opt, f"optim/{name}/")
            tensors.update(t)
            optim_meta[name] = meta
        tensors.update(rng_tensors(self.generator))
        rng_meta = {**rng_json(), "generator_device": self.generator.device.type}
        tensors.update(self._extra_tensors())
        env_state = False
        if self.env is not None and hasattr(self.env, "get_state"):
            for k, v in self.env.get_state().items():
                tensors[f"env/{k}"] = v
            env_state = True
        if self._last_obs is not None:
            for f, t in obs_tensors(self._last_obs).items():
                tensors[f"last_obs/{f}"] = t
        roles = self._net_roles()
        meta = {
            "algo": self.algo_name,
            "arch": self.arch,
            "net_kwargs": self.net_kwargs,
            "config": config_to_json(self.config),
            "seed": self.seed,
            "spec": self.spec.to_dict(),
            "networks": {
                n: network_config(m, roles[n]) for n, m in self._modules().items() if n in roles
            },
            "optimizers": optim_meta,
            "rng": rng_meta,
            "counters": {"num_steps": self.num_steps, "iteration": self.iteration},
            "env_state": env_state,
            "env_robot_names": list(self.env.robot_names) if self.env is not None else [],
            "last_obs_depth": self._last_obs.depth if self._last_obs is not None else None,
        }
        extra = {}
        if include_buffer:
            buf = self._buffer_tensors()
            if buf is not None:
                extra["buffer"] = buf
        return save_checkpoint(directory, meta, tensors, extra)

    @classmethod
    def load(
        cls,
        directory: str | os.PathLike,
        env: FamilyVecEnv | None = None,
        logger: Logger | None = None,
        device: str | torch.device = "cpu",
    ):
        """Rebuild an algorithm from ``directory`` on ``device`` and resume it on ``env`` (or,
        without an env, for ``predict`` only). A checkpoint written on one device loads on any
        other; across device kinds (CPU <-> CUDA) the sampling generator cannot carry its state
        over and is reseeded, so the resume is then not bit-exact (``exact_resume`` False).
        Raises CheckpointError if the checkpoint is corrupted, was written by another
        algorithm, or does not fit ``env``; ValueError for a device that does not exist."""
        dev = resolve_device(device)
        try:
            return cls._load(directory, env, logger, dev)
        except (CheckpointError, SimulationBlowUpError):
            raise
        except (TypeError, KeyError, IndexError, AttributeError, RuntimeError,
                OverflowError, ValueError) as exc:
            # A manifest that passed the checks above may still hold values of the wrong
            # kind deep inside (optimizer groups, RNG states, network configs): a checkpoint
            # error naming it, not a traceback from torch or random.
            raise CheckpointError(
                f"checkpoint {directory} cannot be loaded (malformed manifest or tensors): "
                f"{type(exc).__name__}: {exc}"
            ) from None

    @classmethod
    def _load(cls, directory, env, logger, dev):
        manifest, parts = load_checkpoint(directory, ("model", "buffer"))
        if manifest.get("algo") != cls.algo_name:
            raise CheckpointError(
                f"checkpoint {directory} was written by {manifest.get('algo')!r}, "
                f"not {cls.algo_name!r}"
            )
        try:
            cfg = config_from_json(cls.Config, manifest["config"])
            saved_spec = ObsSpec.from_dict(manifest["spec"])
            net_cfgs = manifest["networks"]
            arch, seed = manifest["arch"], manifest["seed"]
            if not isinstance(arch, str) or not isinstance(seed, int) or isinstance(seed, bool):
                raise TypeError(f"arch {arch!r} must be a string and seed {seed!r} an integer")
        except KeyError as exc:
            raise CheckpointError(
                f"checkpoint {directory} has a malformed manifest: it lacks {exc}"
            ) from None
        except (TypeError, ValueError, AttributeError) as exc:
            raise CheckpointError(
                f"checkpoint {directory} has a malformed manifest: {exc}"
            ) from None
        if env is not None:
            check_env(env, goal=cls.goal_env)
            if list(env.robot_names) != manifest.get("env_robot_names"):
                raise CheckpointError(
                    f"checkpoint {directory} was trained on robots "
                    f"{manifest.get('env_robot_names')}"
                    f", the env holds {list(env.robot_names)}"
                )
        algo = cls(
            env,
            arch,
            manifest.get("net_kwargs"),
            cfg,
            seed,
            logger,
            device=dev,
            _spec=saved_spec,
            _net_cfgs=net_cfgs,
        )
        if env is not None and algo.spec != saved_spec:
            diff = {
                k: (getattr(saved_spec, k), getattr(algo.spec, k))
                for k in saved_spec.to_dict()
                if getattr(saved_spec, k) != getattr(algo.spec, k)
            }
            raise CheckpointError(
                f"checkpoint {directory} does not fit this env; (checkpoint, env) differ in {diff}"
            )
        algo.spec = saved_spec
        t = parts["model"]
        for name, m in algo._modules().items():
            load_module(m, t, f"net/{name}/", name)
        for name, opt in algo._optimizers().items():
            if name not in manifest.get("optimizers", {}):
                raise CheckpointError(f"checkpoint has no state for optimizer {name!r}")
            load_optimizer(opt, t, manifest["optimizers"][name], f"optim/{name}/", name)
        try:
            same_rng = restore_rng(algo.generator, t, manifest.get("rng", {}))
            algo._load_extra(t)
        except KeyError as exc:
            raise CheckpointError(f"checkpoint {directory} lacks {exc}") from None
        if not same_rng:
            it = int(manifest["counters"]["iteration"])
            algo.generator.manual_seed(algo.seed + 1 + 1000003 * (it + 1))
            algo.exact_resume = False
        if "buffer" in parts:
            algo._load_buffer(parts["buffer"])
        algo.num_steps = int(manifest["counters"]["num_steps"])
        algo.iteration = int(manifest["counters"]["iteration"])
        if env is not None:
            env_t = {k[4:]: v for k, v in t.items() if k.startswith("env/")}
            if manifest.get("env_state") and hasattr(env, "set_state") and "last_obs/link" in t:
                env.set_state(env_t)
                algo._last_obs = obs_from_tensors(
                    {f: t[f"last_obs/{f}"] for f in OBS_FIELDS}, manifest["last_obs_depth"]
                ).to(algo.device)
            else:
                # the env cannot be put back where it was: start fresh episodes
                algo._last_obs = algo._reset_env(seed=algo.seed + 1000003 * (algo.iteration + 1))
                algo.exact_resume = False
                algo._on_env_reset()
        return algo

    def _on_env_reset(self) -> None:
        """Called after ``load`` had to reset the env (reset per-env running state)."""


def explained_variance(pred: torch.Tensor, target: torch.Tensor) -> float:
    var = float(target.var())
    return float("nan") if var == 0 or math.isnan(var) else 1.0 - float((target - pred).var()) / var


@torch.no_grad()
def polyak_update(online: nn.Module, target: nn.Module, tau: float) -> None:
    """``target <- (1 - tau) * target + tau * online`` for every parameter and buffer.

    ``tau`` is the weight of the online network (SAC's convention; the paper's crawler table
    gives "Polyak 0.05" and the authors' code applies it as tau = 0.05). HER/DDPG's "polyak 0.95"
    is the weight of the *target*, i.e. tau = 1 - 0.95."""
    for p_t, p in zip(target.state_dict().values(), online.state_dict().values(), strict=True):
        if p_t.dtype.is_floating_point:
            p_t.mul_(1.0 - tau).add_(p, alpha=tau)
        else:
            p_t.copy_(p)
