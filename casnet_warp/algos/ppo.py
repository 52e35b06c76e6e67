"""Proximal policy optimisation (clipped surrogate, GAE) on a family vector env.

Hyperparameters the paper states (reacher table): learning rate 3e-4, clip range 0.2, gamma
0.99, lambda 0.95, "batch size 4". What it leaves open follows the authors' reacher code: 300
steps per env per rollout (one reacher episode), the rollout split into 4 minibatches (their
"batch size"), 1 epoch, value coefficient 0.5, no entropy bonus. Gradient-norm clipping at 0.5,
Adam eps 1e-5 and per-minibatch advantage normalisation follow SB3 / cleanrl.

Objective normalisation (paper, "Objective function design"): with ``per_robot_loss`` every loss
term is averaged per robot, then over robots (``per_robot_mean``), so a robot contributing more
samples does not dominate. The log-probability of an action is the sum over the robot's real
actuators (the joint density); the entropy bonus uses the entropy *per actuator* so that it does
not grow with the number of links. Normalising rewards by the number of subsystems is the env's
job (the reacher reward already averages the control cost per actuator).

Losses are pure functions (``ppo_policy_loss``, ``ppo_value_loss``, ``ppo_entropy_loss``) that
take a ``reduce`` function, so that they are testable on tiny tensors.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import torch

from casnet_warp.nn.distributions import (
    action_mask,
    gaussian_entropy,
    gaussian_log_prob,
    gaussian_sample,
)
from kinematics.cascade import CascadeObs

from .base import Algorithm
from .gae import bootstrap_values, gae
from .obs import obs_flatten, obs_stack
from .updates import Reduce, explained_variance
from .utils import adam, update_threads


@dataclass
class PPOConfig:
    """PPO hyperparameters."""

    n_steps: int = 300
    """Steps per env per rollout."""
    n_epochs: int = 1
    """Passes over each rollout."""
    n_minibatches: int = 4
    """Minibatches per epoch (the paper's "batch size 4")."""
    lr: float = 3e-4
    """Adam learning rate (paper)."""
    gamma: float = 0.99
    """Discount (paper)."""
    gae_lambda: float = 0.95
    """GAE lambda (paper)."""
    clip_range: float = 0.2
    """Surrogate clip range (paper)."""
    clip_range_vf: float | None = None
    """Clip value updates around the old values (None: no clipping)."""
    vf_coef: float = 0.5
    """Weight of the value loss."""
    ent_coef: float = 0.0
    """Weight of the entropy bonus (entropy per actuator)."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip."""
    adam_eps: float = 1e-5
    """Adam epsilon."""
    normalize_advantage: str = "batch"
    """"batch" (per minibatch), "robot" (per robot within the minibatch) or "none"."""
    per_robot_loss: bool = True
    """Average losses per robot, then over robots (objective normalisation)."""
    normalize_obs: bool = True
    """Running normalisation of observations."""
    obs_clip: float = 10.0
    """Clip of normalised observations."""
    target_kl: float | None = None
    """Stop the epoch loop early when the approximate KL exceeds this."""


def ppo_policy_loss(
    log_prob: torch.Tensor,
    old_log_prob: torch.Tensor,
    advantages: torch.Tensor,
    clip_range: float,
    reduce: Reduce = torch.mean,
) -> tuple[torch.Tensor, dict[str, float]]:
    """Clipped surrogate loss ``-reduce(min(r A, clip(r, 1-eps, 1+eps) A))``, r = exp(lp - lp_old).

    All inputs (N,). Returns the loss and {clip_fraction, approx_kl} (approx_kl is the
    low-variance estimator E[(r - 1) - log r])."""
    log_ratio = log_prob - old_log_prob
    ratio = torch.exp(log_ratio)
    surr1 = ratio * advantages
    surr2 = torch.clamp(ratio, 1.0 - clip_range, 1.0 + clip_range) * advantages
    loss = -reduce(torch.min(surr1, surr2))
    with torch.no_grad():
        stats = {
            "clip_fraction": float(((ratio - 1.0).abs() > clip_range).to(ratio.dtype).mean()),
            "approx_kl": float(((ratio - 1.0) - log_ratio).mean()),
        }
    return loss, stats


def ppo_value_loss(
    values: torch.Tensor,
    returns: torch.Tensor,
    old_values: torch.Tensor | None = None,
    clip_range_vf: float | None = None,
    reduce: Reduce = torch.mean,
) -> torch.Tensor:
    """``reduce((R - V)^2)``; with ``clip_range_vf``, the pessimistic max of the clipped and
    unclipped squared errors, V clipped to ``old_values +- clip_range_vf``."""
    err = (returns - values) ** 2
    if clip_range_vf is not None:
        if old_values is None:
            raise ValueError("clipped value loss needs old_values")
        v_clip = old_values + torch.clamp(values - old_values, -clip_range_vf, clip_range_vf)
        err = torch.max(err, (returns - v_clip) ** 2)
    return reduce(err)


def ppo_entropy_loss(entropy: torch.Tensor, reduce: Reduce = torch.mean) -> torch.Tensor:
    """``-reduce(entropy)`` (minimising it maximises entropy)."""
    return -reduce(entropy)


def normalize_advantages(
    adv: torch.Tensor, mode: str, robot: torch.Tensor | None = None, eps: float = 1e-8
) -> torch.Tensor:
    if mode == "none":
        return adv
    if mode == "batch":
        return (adv - adv.mean()) / (adv.std(unbiased=False) + eps)
    if mode == "robot":
        if robot is None:
            return normalize_advantages(adv, "batch")
        # per-robot mean and (biased) std by scatter-add: no Python loop over robots
        n = int(robot.max()) + 1 if robot.numel() else 0
        counts = torch.bincount(robot, minlength=n).to(adv.dtype).clamp_min(1)
        mean = adv.new_zeros(n).index_add_(0, robot, adv) / counts
        dev = adv - mean[robot]
        var = adv.new_zeros(n).index_add_(0, robot, dev * dev) / counts
        return dev / (var.sqrt()[robot] + eps)
    raise ValueError(f"normalize_advantage must be 'batch', 'robot' or 'none', got {mode!r}")


class PPO(Algorithm):
    """PPO with a policy and a separate value network (both built by architecture name)."""

    algo_name = "ppo"
    Config = PPOConfig
    split_threads = True

    def _build(self, net_cfgs):
        self.policy = self._make("policy", net_cfgs, "policy")
        self.value = self._make("value", net_cfgs, "value")
        params = list(self.policy.parameters()) + list(self.value.parameters())
        self.optimizer = adam(params, lr=self.config.lr, eps=self.config.adam_eps)

    def _modules(self):
        return {"policy": self.policy, "value": self.value}

    def _net_roles(self):
        return {"policy": "policy", "value": "value"}

    def _optimizers(self):
        return {"adam": self.optimizer}

    def _predict(self, obs, deterministic, robot, A):
        """Actions (B, A) in [-1, 1] for raw observations (normaliser frozen): the Gaussian
        mean (clipped) or a sample."""
        obs_n = self.normalizer.normalize(obs)
        mean, log_std = self.policy(obs_n, robot, A)
        if deterministic:
            a = mean
        else:
            mask = action_mask(obs.n_actuators(), A)
            a = gaussian_sample(mean, log_std, mask, self.generator)
        return a.clamp(-1.0, 1.0)

    def _iteration(self):
        t0 = time.perf_counter()
        flat_obs, flat = self.collect_rollout()
        rollout_s = time.perf_counter() - t0
        with update_threads(self.update_threads):
            metrics = self._update(flat_obs, flat)
        metrics["train/explained_variance"] = explained_variance(flat["val"], flat["ret"])
        metrics.update(self.tracker.pop_stats())
        n = flat["act"].shape[0]
        metrics["time/rollout_s"] = rollout_s
        metrics["time/update_s"] = time.perf_counter() - t0 - rollout_s
        metrics["time/fps"] = n / max(time.perf_counter() - t0, 1e-9)
        return metrics

    def collect_rollout(self) -> tuple[CascadeObs, dict[str, torch.Tensor]]:
        """Run ``n_steps`` in every env and compute advantages.

        Returns the normalised observations (T*B rows, time-major) and a dict of (T*B,)
        tensors: act (T*B, A), lp, val, adv, ret, robot; plus (T, B) rew, term, trunc,
        next_val (the bootstrap values used by GAE)."""
        cfg = self.config
        env = self._require_env()
        T, B, A = cfg.n_steps, env.num_envs, self.spec.max_actuators
        robot = self.env_robot
        obs_buf, act_buf, lp_buf, val_buf = [], [], [], []
        rew_buf, term_buf, trunc_buf, fval_buf = [], [], [], []
        obs = self._last_obs
        with torch.no_grad():
            for _ in range(T):
                if cfg.normalize_obs:
                    self.normalizer.update(obs)
                obs_n = self.normalizer.normalize(obs)
                mean, log_std = self.policy(obs_n, robot, A)
                mask = action_mask(obs.n_actuators(), A)
                act = gaussian_sample(mean, log_std, mask, self.generator)
                lp = gaussian_log_prob(mean, log_std, act, mask)
                v = self.value(obs_n, robot)
                nxt, rew, term, trunc, info = self._step_env(act.clamp(-1.0, 1.0))
                term, trunc = term.bool(), trunc.bool()
                # bootstrap a time-limit end from the true last observation of the episode;
                # a terminated one is never bootstrapped (its value is unused)
                fval = torch.zeros(B, device=self.device)
                if bool(trunc.any()):
                    idx = trunc.nonzero().squeeze(-1)
                    fo = self.normalizer.normalize(info["final_obs"].index(idx))
                    fval[idx] = self.value(fo, robot[idx])
                obs_buf.append(obs_n)
                act_buf.append(act)
                lp_buf.append(lp)
                val_buf.append(v)
                rew_buf.append(rew.float())
                term_buf.append(term)
                trunc_buf.append(trunc)
                fval_buf.append(fval)
                self.tracker.step(rew, term | trunc)
                obs = nxt
            last_v = self.value(self.normalizer.normalize(obs), robot)
        self._last_obs = obs
        self.num_steps += T * B

        values = torch.stack(val_buf)
        rew = torch.stack(rew_buf)
        term, trunc = torch.stack(term_buf), torch.stack(trunc_buf)
        next_values = bootstrap_values(values, last_v, torch.stack(fval_buf), term | trunc)
        adv, ret = gae(rew, values, next_values, term, trunc, cfg.gamma, cfg.gae_lambda)
        flat = {
            "act": torch.cat(act_buf),
            "lp": torch.cat(lp_buf),
            "val": values.reshape(-1),
            "adv": adv.reshape(-1),
            "ret": ret.reshape(-1),
            "robot": robot.repeat(T),
            "rew": rew,
            "term": term,
            "trunc": trunc,
            "next_val": next_values,
        }
        return obs_flatten(obs_stack(obs_buf)), flat

    def _update(self, obs: CascadeObs, d: dict[str, torch.Tensor]) -> dict[str, float]:
        cfg = self.config
        N = d["act"].shape[0]
        A = self.spec.max_actuators
        mb = max(N // cfg.n_minibatches, 1)
        params = list(self.policy.parameters()) + list(self.value.parameters())
        stats: dict[str, list[float]] = {}
        self.policy.train()
        stop = False
        for _ in range(cfg.n_epochs):
            perm = torch.randperm(N, generator=self.generator, device=self.device)
            for start in range(0, N - mb + 1, mb):
                idx = perm[start : start + mb]
                o = obs.index(idx)
                robot = d["robot"][idx]
                reduce = self._reduce(robot)
                mean, log_std = self.policy(o, robot, A)
                n_act = o.n_actuators()
                mask = action_mask(n_act, A)
                lp = gaussian_log_prob(mean, log_std, d["act"][idx], mask)
                ent = gaussian_entropy(log_std, mask) / n_act.clamp_min(1)
                adv = normalize_advantages(d["adv"][idx], cfg.normalize_advantage, robot)
                pl, pstats = ppo_policy_loss(lp, d["lp"][idx], adv, cfg.clip_range, reduce)
                v = self.value(o, robot)
                vl = ppo_value_loss(v, d["ret"][idx], d["val"][idx], cfg.clip_range_vf, reduce)
                el = ppo_entropy_loss(ent, reduce)
                loss = pl + cfg.vf_coef * vl + cfg.ent_coef * el
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                gn = torch.nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
                self.optimizer.step()
                for k, val in (
                    ("policy_loss", float(pl.detach())),
                    ("value_loss", float(vl.detach())),
                    ("entropy_per_actuator", float(-el.detach())),
                    ("grad_norm", float(gn)),
                    *pstats.items(),
                ):
                    stats.setdefault(k, []).append(val)
                if cfg.target_kl is not None and pstats["approx_kl"] > 1.5 * cfg.target_kl:
                    stop = True
                    break
            if stop:
                break
        out = {f"train/{k}": sum(v) / len(v) for k, v in stats.items()}
        out["train/log_std"] = float(self.policy.log_std.detach().mean())
        out["train/lr"] = self.optimizer.param_groups[0]["lr"]
        return out
