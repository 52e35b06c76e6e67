"""Short-horizon actor-critic (SHAC, Xu et al. 2022) and analytic policy gradient (APG)
through the differentiable Warp simulator.

SHAC
----
Every iteration runs a window of ``horizon`` (32) env steps in every world of a
:class:`~casnet_warp.envs.diffenv.DiffEnv` with the reparameterised stochastic policy
``a = tanh(mean + std * eps)`` and backpropagates the window's objective through the physics
(:func:`casnet_warp.sim.autograd.rollout`) into the policy:

    L_actor = -1/h * reduce_worlds( sum_t gamma^(t - t0) r_t + gamma^(t_end - t0 + 1) V'(s_end) )

summed over the episode segments inside the window (``t0``: the segment's first step; a segment
ends at the window's end or where an episode ends; ``V'`` is the target critic, evaluated on the
differentiable observation so its gradient reaches the actions; a terminated episode adds no
value, a truncated one the value of its true last observation). Windows are carried across
episode boundaries: the env keeps running, only the graph is cut between windows (states are
detached). The critic is then fitted to TD(lambda) targets of the window
(``critic_iterations`` passes over ``critic_minibatches`` minibatches) and the target critic
follows it by Polyak averaging. Gradients are clipped to a global norm (``max_grad_norm``).

Defaults follow the SHAC paper's code (Ant/Humanoid configs): horizon 32, gamma 0.99, lambda
0.95, Adam betas (0.7, 0.95), gradient norm 1.0, 16 critic iterations over 4 minibatches,
target critic ``alpha = 0.2`` (the weight kept by the old target in
``target <- alpha target + (1 - alpha) critic``), running observation normalisation, actor
log-std initialised to -1. Chosen here on the reachers (benchmarks/model_based.py): critic
learning rate 1e-3 (actor 2e-3 as SHAC's) and a constant learning rate (SHAC decays it
linearly; ``lr_schedule="linear"`` does that).

APG
---
:class:`APG` is the same machinery without a critic: the objective is the plain return of the
window, ``-1/h reduce(sum_t gamma^(t - t0) r_t)``, with ``horizon = 0`` meaning one whole
episode per window (the task's ``max_steps``; windows then start at episode starts, since the
env is reset when the algorithm is built and these tasks do not terminate). A positive
``horizon`` gives truncated-window APG (biased: nothing beyond the window is seen).

Objective normalisation (paper): with ``per_robot_loss`` the per-world objectives are averaged
per robot, then over robots (:func:`~casnet_warp.algos.updates.per_robot_mean`).

Interface: the :class:`~casnet_warp.algos.base.Algorithm` one (``learn(total_steps,
callback)``, ``predict``, ``save``/``load`` as safetensors + JSON, same seed -> same run).
``env`` may be a :class:`~casnet_warp.envs.vector.FamilyVecEnv` on the warp backend (wrapped
in a DiffEnv here, so the train API can build it as for any algorithm) or a DiffEnv.
``num_steps`` counts env steps (world-steps) simulated, ``horizon * num_envs`` per iteration.
Networks run in the dtype of the env's observations (float64 for gradient checks).
"""

from __future__ import annotations

import copy
import os
import time
from dataclasses import dataclass

import torch

from casnet_warp.envs.diffenv import DiffEnv
from casnet_warp.nn.distributions import action_mask
from kinematics.cascade import CascadeObs

from .base import Algorithm
from .obs import obs_astype, obs_cat, obs_detach, obs_where
from .utils import adam

__all__ = ["SHAC", "SHACConfig", "APG", "APGConfig", "td_lambda_targets", "window_objective"]


@dataclass
class SHACConfig:
    """SHAC hyperparameters."""

    horizon: int = 32
    """Env steps per gradient window (0: one whole episode, the task's max_steps)."""
    gamma: float = 0.99
    """Discount."""
    td_lambda: float = 0.95
    """Lambda of the critic's TD(lambda) targets."""
    actor_lr: float = 2e-3
    """Adam learning rate of the policy."""
    critic_lr: float = 1e-3
    """Adam learning rate of the critic."""
    lr_schedule: str = "constant"
    """"constant" or "linear" (decay to 0 at learn's total_steps, as SHAC's code does)."""
    betas: tuple[float, float] = (0.7, 0.95)
    """Adam betas (SHAC's)."""
    max_grad_norm: float = 1.0
    """Global gradient-norm clip of actor and critic updates."""
    critic: bool = True
    """Bootstrap windows with a learned critic (SHAC); False: plain APG."""
    critic_iterations: int = 16
    """Passes over each window's data to fit the critic."""
    critic_minibatches: int = 4
    """Minibatches per critic pass."""
    target_critic_alpha: float = 0.2
    """Weight kept by the old target critic in each Polyak update."""
    log_std_init: float = -1.0
    """Initial log-std of the policy (when the network is built here)."""
    reward_scale: float = 1.0
    """Multiplier of the rewards inside the objectives."""
    reward: str = "auto"
    """DiffEnv reward when wrapping a FamilyVecEnv: "auto", "task" or "dense"."""
    normalize_obs: bool = True
    """Running normalisation of observations."""
    obs_clip: float = 10.0
    """Clip of normalised observations."""
    per_robot_loss: bool = True
    """Average objectives per robot, then over robots (objective normalisation)."""


@dataclass
class APGConfig(SHACConfig):
    """APG hyperparameters: SHAC's without the critic, one whole episode per window."""

    horizon: int = 0
    """Env steps per gradient window (0: one whole episode)."""
    critic: bool = False
    """APG has no critic."""
    lr_schedule: str = "constant"
    """"linear" or "constant"."""


def td_lambda_targets(
    rewards: torch.Tensor,
    next_values: torch.Tensor,
    ends: torch.Tensor,
    gamma: float,
    lam: float,
) -> torch.Tensor:
    """TD(lambda) value targets of one window.

    ``G_t = r_t + gamma * ((1 - lam) * V_{t+1} + lam * G_{t+1})``, and ``G_t = r_t + gamma *
    V_{t+1}`` where a segment ends at ``t`` (episode end or the window's last step; ``V_{t+1}``
    is then the value of the true last observation, 0 for a terminated episode).

    Args:
        rewards: (T, B); next_values: (T, B) value of the state after step t (target critic);
        ends: (T, B) bool, true where the segment ends after step t (the last row must be
            true).
    Returns:
        (T, B) targets.
    """
    if not bool(ends[-1].all()):
        raise ValueError("the last step of a window must end every segment")
    T = rewards.shape[0]
    out = torch.empty_like(rewards)
    g = next_values[-1]
    for t in reversed(range(T)):
        boot = torch.where(ends[t], next_values[t], (1.0 - lam) * next_values[t] + lam * g)
        g = rewards[t] + gamma * boot
        out[t] = g
    return out


def window_objective(
    rewards: list[torch.Tensor],
    ends: list[torch.Tensor],
    end_values: list[torch.Tensor] | None,
    gamma: float,
) -> torch.Tensor:
    """Per-world sum over a window's segments of the discounted return (plus, with
    ``end_values``, ``gamma^(n)`` times the value at each segment's end), (B,).

    Args:
        rewards: T tensors (B,); ends: T bool tensors (B,), the segment ends after step t
            (the last must be all true); end_values: T tensors (B,), value of the state
            after step t (used where ``ends[t]``), or None (APG).
    """
    B = rewards[0].shape[0]
    acc = rewards[0].new_zeros(B)
    disc = rewards[0].new_ones(B)
    total = rewards[0].new_zeros(B)
    for t, (r, e) in enumerate(zip(rewards, ends, strict=True)):
        acc = acc + disc * r
        seg = acc if end_values is None else acc + gamma * disc * end_values[t]
        total = total + torch.where(e, seg, torch.zeros((), dtype=seg.dtype))
        disc = torch.where(e, torch.ones((), dtype=disc.dtype), disc * gamma)
        acc = torch.where(e, torch.zeros((), dtype=acc.dtype), acc)
    return total


class SHAC(Algorithm):
    """SHAC with a policy, a critic and a target critic (built by architecture name)."""

    algo_name = "shac"
    Config = SHACConfig

    # -- construction ----------------------------------------------------------------------
    def __init__(self, env, *args, **kwargs):
        device = kwargs.get("device", args[5] if len(args) > 5 else "cpu")
        if torch.device(device).type != "cpu":
            raise ValueError(
                f"{type(self).__name__} runs on the CPU only (the differentiable Warp backend "
                f"and its rollout tensors live there), got device {str(device)!r}"
            )
        config = kwargs.get("config", args[2] if len(args) > 2 else None)
        cfg = config if config is not None else self.Config()
        if env is not None and not isinstance(env, DiffEnv):
            env = DiffEnv(env, reward=cfg.reward)
        self._total_steps: int | None = None
        super().__init__(env, *args, **kwargs)

    def _build(self, net_cfgs):
        cfg = self.config
        if cfg.horizon < 0:
            raise ValueError(f"horizon must be >= 0 (0: one whole episode), got {cfg.horizon}")
        if cfg.lr_schedule not in ("linear", "constant"):
            raise ValueError(f"lr_schedule must be 'linear' or 'constant', got {cfg.lr_schedule!r}")
        self.policy = self._make("policy", net_cfgs, "policy", log_std_init=cfg.log_std_init)
        dtype = self._last_obs.link.dtype if self._last_obs is not None else torch.float32
        self.policy.to(dtype)
        self.actor_optimizer = adam(
            self.policy.parameters(), lr=cfg.actor_lr, betas=tuple(cfg.betas)
        )
        if cfg.critic:
            self.value = self._make("value", net_cfgs, "value").to(dtype)
            self.target_value = copy.deepcopy(self.value)
            for p in self.target_value.parameters():
                p.requires_grad_(False)
            self.critic_optimizer = adam(
                self.value.parameters(), lr=cfg.critic_lr, betas=tuple(cfg.betas)
            )

    def _modules(self):
        mods = {"policy": self.policy}
        if self.config.critic:
            mods.update(value=self.value, target_value=self.target_value)
        return mods

    def _net_roles(self):
        roles = {"policy": "policy"}
        if self.config.critic:
            roles.update(value="value", target_value="value")
        return roles

    def _optimizers(self):
        opts = {"actor": self.actor_optimizer}
        if self.config.critic:
            opts["critic"] = self.critic_optimizer
        return opts

    @property
    def horizon(self) -> int:
        """Window length in env steps (a whole episode when the config says 0)."""
        if self.config.horizon:
            return int(self.config.horizon)
        task = getattr(self.env, "task", None)
        if task is None:
            raise ValueError("horizon 0 (whole episodes) needs an env with a task")
        return int(task.max_steps)

    # -- acting --------------------------------------------------------------------------------
    def _act(self, obs_n: CascadeObs, robot, deterministic: bool) -> torch.Tensor:
        A = self.spec.max_actuators
        mean, log_std = self.policy(obs_n, robot, A)
        mask = action_mask(obs_n.n_actuators(), A)
        u = mean
        if not deterministic:
            noise = torch.randn(mean.shape, generator=self.generator, dtype=mean.dtype)
            u = mean + torch.exp(log_std.expand_as(mean)) * noise
        return torch.where(mask, torch.tanh(u), torch.zeros((), dtype=u.dtype))

    def _predict(self, obs, deterministic, robot, width):
        """Actions (B, width) in (-1, 1) for raw observations (normaliser frozen): ``tanh``
        of the Gaussian mean, or of a sample."""
        dtype = next(self.policy.parameters()).dtype
        obs_n = self.normalizer.normalize(obs_astype(obs, dtype))
        mean, log_std = self.policy(obs_n, robot, width)
        u = mean
        if not deterministic:
            mask = action_mask(obs.n_actuators(), width)
            noise = torch.randn(mean.shape, generator=self.generator, dtype=mean.dtype)
            u = torch.where(mask, mean + torch.exp(log_std.expand_as(mean)) * noise, 0.0)
        return torch.tanh(u).to(torch.float32)

    # -- learning ------------------------------------------------------------------------------
    def learn(self, total_steps, callback=None, checkpoint_dir: str | os.PathLike | None = None,
              checkpoint_every: int = 0):
        self._total_steps = int(total_steps)
        return super().learn(total_steps, callback, checkpoint_dir, checkpoint_every)

    def _set_lr(self) -> float:
        cfg = self.config
        frac = 1.0
        if cfg.lr_schedule == "linear" and self._total_steps:
            frac = max(1.0 - self.num_steps / self._total_steps, 0.0)
        for g in self.actor_optimizer.param_groups:
            g["lr"] = cfg.actor_lr * frac
        if cfg.critic:
            for g in self.critic_optimizer.param_groups:
                g["lr"] = cfg.critic_lr * frac
        return frac

    def rollout_window(self, deterministic: bool = False) -> tuple[torch.Tensor, dict]:
        """Run one window of ``horizon`` differentiable steps from the env's current state.

        Returns:
            the actor loss (scalar, with the graph back to the policy parameters) and a dict
            with the critic's training data: ``obs`` (list of T normalised CascadeObs,
            detached), ``rew``, ``next_val``, ``ends`` ((T, B), detached), ``robot``.
        """
        cfg = self.config
        env: DiffEnv = self._require_env()
        robot = self.env_robot
        T = self.horizon
        env.detach()
        obs = env.observe()
        rewards, ends, end_vals = [], [], []
        obs_buf = []
        for t in range(T):
            if cfg.normalize_obs:
                self.normalizer.update(obs_detach(obs))
            obs_n = self.normalizer.normalize(obs)
            act = self._act(obs_n, robot, deterministic)
            obs, rew, term, trunc, info = env.diff_step(act)
            done = term | trunc
            self.tracker.step(rew.detach(), done)
            rew = rew * cfg.reward_scale
            end = done | (t == T - 1)
            if cfg.critic:
                nxt = obs
                if bool(done.any()):
                    nxt = obs_where(done, info["final_obs"], obs)
                v = self.target_value(self.normalizer.normalize(nxt), robot)
                v = torch.where(term, torch.zeros((), dtype=v.dtype), v)
                end_vals.append(v)
            obs_buf.append(obs_detach(obs_n))
            rewards.append(rew)
            ends.append(end)
        self.num_steps += T * env.num_envs
        self._last_obs = obs_detach(obs)
        per_world = window_objective(rewards, ends, end_vals if cfg.critic else None, cfg.gamma)
        loss = -self._reduce(robot)(per_world) / T
        data = {
            "obs": obs_buf,
            "rew": torch.stack([r.detach() for r in rewards]),
            "ends": torch.stack(ends),
            "next_val": torch.stack([v.detach() for v in end_vals]) if cfg.critic else None,
            "robot": robot,
        }
        return loss, data

    def _iteration(self):
        cfg = self.config
        t0 = time.perf_counter()
        frac = self._set_lr()
        self.policy.train()
        loss, data = self.rollout_window()
        t1 = time.perf_counter()
        self.actor_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        params = list(self.policy.parameters())
        grads = [p.grad for p in params if p.grad is not None]
        finite = all(bool(torch.isfinite(g).all()) for g in grads)
        gn = torch.nn.utils.clip_grad_norm_(params, cfg.max_grad_norm) if finite else torch.nan
        if finite:
            # a non-finite gradient (never seen on these tasks) skips the step instead of
            # poisoning Adam's moments
            self.actor_optimizer.step()
        t2 = time.perf_counter()
        metrics = {
            "train/actor_loss": float(loss.detach()),
            "train/actor_grad_norm": float(gn),
            "train/grad_finite": float(finite),
            "train/log_std": float(self.policy.log_std.detach().mean())
            if hasattr(self.policy, "log_std") else float("nan"),
            "train/lr_frac": frac,
            "train/window_reward_mean": float(data["rew"].mean()) / cfg.reward_scale,
        }
        if cfg.critic:
            metrics.update(self._fit_critic(data))
        metrics.update(self.tracker.pop_stats())
        t3 = time.perf_counter()
        metrics["time/rollout_s"] = t1 - t0
        metrics["time/backward_s"] = t2 - t1
        metrics["time/critic_s"] = t3 - t2
        metrics["time/fps"] = self.horizon * self.env.num_envs / max(t3 - t0, 1e-9)
        return metrics

    def _fit_critic(self, data: dict) -> dict[str, float]:
        cfg = self.config
        with torch.no_grad():
            targets = td_lambda_targets(
                data["rew"], data["next_val"], data["ends"], cfg.gamma, cfg.td_lambda
            )
        T, B = targets.shape
        obs = obs_cat(data["obs"])
        target = targets.reshape(-1)
        robot = data["robot"].repeat(T)
        N = T * B
        mb = max(N // max(cfg.critic_minibatches, 1), 1)
        params = list(self.value.parameters())
        losses = []
        for _ in range(cfg.critic_iterations):
            perm = torch.randperm(N, generator=self.generator)
            for start in range(0, N - mb + 1, mb):
                idx = perm[start: start + mb]
                v = self.value(obs.index(idx), robot[idx])
                err = (v - target[idx].to(v.dtype)) ** 2
                loss = self._reduce(robot[idx])(err)
                self.critic_optimizer.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
                self.critic_optimizer.step()
                losses.append(float(loss.detach()))
        a = cfg.target_critic_alpha
        # SHAC's form, alpha kept by the target: polyak_update(tau=1 - alpha) would round
        # 1 - (1 - alpha) differently and change the run
        with torch.no_grad():
            for pt, p in zip(self.target_value.parameters(), self.value.parameters(),
                             strict=True):
                pt.mul_(a).add_(p, alpha=1.0 - a)
        return {
            "train/value_loss": sum(losses) / max(len(losses), 1),
            "train/target_value_mean": float(target.mean()),
        }


class APG(SHAC):
    """Analytic policy gradient: backpropagation through whole episodes (or fixed windows)
    of the differentiable simulator, no critic (see the module docstring)."""

    algo_name = "apg"
    Config = APGConfig

    def _build(self, net_cfgs):
        if self.config.critic:
            raise ValueError("APG has no critic: use SHAC for a critic-bootstrapped window")
        super()._build(net_cfgs)

