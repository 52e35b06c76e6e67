"""Soft actor-critic (Haarnoja et al. 2018) on a family vector env.

Paper's crawler table: learning rate 3e-4, batch 256, "Polyak 0.05", gamma 0.99, alpha 0.2.
Polyak convention: the authors' code updates ``target <- (1 - 0.05) * target + 0.05 * online``
(``tau = 0.05`` is the weight of the online network), after every gradient step; we do the same.
Left open by the paper, from the authors' crawler trainer: the update-to-data ratio, one
gradient step of batch 256 after each step of *all* training robots (``updates_per_step = 1``
per tick of ``update_unit = "all_robots"``: n_robots transitions; their 19 crawlers, one world
each, made 200,000 such steps and 200,000 updates), uniform random actions until the buffer
holds ``learning_starts`` = 2,560 transitions (their 10 batches) and a buffer of 1.5 M
transitions. ``update_unit = "world"`` counts per world step instead (SAC's paper and SB3 on
one env: a vector step over N worlds is followed by N gradient steps); the legacy
``updates_per_env_step`` sets that ratio. 2x256 ReLU MLPs for the Expert / HCP baselines'
actor and critics (``MLP_NET``; CASNET keeps its own widths).

- Twin Q critics with action input per actuator (``CasnetQ`` feeds each actuator's action into
  its link's encoder input; the authors' Q networks ignored the action), target critics,
  clipped double-Q target ``r + gamma (1 - terminated) (min Q'(s', a') - alpha log pi(a'|s'))``;
  truncated transitions bootstrap from the true final observation.
- tanh-squashed Gaussian actor; log-prob summed over real actuators with the exact tanh
  correction (``casnet_warp.nn.distributions``).
- Temperature fixed (``alpha = 0.2``, the paper) or learned (``learn_alpha``) towards a target
  entropy of ``target_entropy_per_actuator * n_actuators`` of each sample's robot (SB3's -|A|,
  per robot).
- Objective normalisation: losses averaged per robot then over robots (``per_robot_loss``).

Losses are pure functions: ``sac_target``, ``sac_critic_loss``, ``sac_actor_loss``,
``sac_temperature_loss``.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass

import torch
import torch.nn as nn

from casnet_warp.nn import q_values
from casnet_warp.nn.distributions import action_mask, tanh_gaussian_rsample

from .base import Algorithm
from .buffers import ReplayBuffer
from .obs import obs_where
from .updates import UPDATE_UNITS, Reduce, clock_ticks, polyak_update, updates_owed
from .utils import adam

# bounds on the (state-independent) log-std, as in SB3's SAC
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0

#: Widths of the MLP baselines' networks (Expert, HCP-E, HCP-I) under SAC unless ``net_kwargs``
#: say otherwise: SAC's paper and SB3's MlpPolicy, two hidden layers of 256 with ReLU.
MLP_NET = {"policy": {"hidden": (256, 256), "activation": "relu"},
           "q": {"hidden": (256, 256), "activation": "relu"}}


@dataclass
class SACConfig:
    """SAC hyperparameters."""

    lr: float = 3e-4
    """Adam learning rate of actor, critics and temperature (paper)."""
    buffer_size: int = 1_500_000
    """Replay capacity in transitions (the authors' crawler trainer: 1.5 M)."""
    batch_size: int = 256
    """Minibatch size (paper)."""
    gamma: float = 0.99
    """Discount (paper)."""
    tau: float = 0.05
    """Target update weight of the online critic (paper's "Polyak 0.05")."""
    alpha: float = 0.2
    """Entropy temperature (paper); initial value when learned."""
    learn_alpha: bool = False
    """Learn the temperature towards the target entropy."""
    target_entropy_per_actuator: float = -1.0
    """Target entropy per actuator when learning alpha."""
    learning_starts: int = 2560
    """Transitions collected with uniform random actions before learning."""
    updates_per_step: float = 1.0
    """Gradient steps per tick of the update clock ``update_unit`` (the authors': 1). After
    learning starts, ``n_updates == floor(updates_per_step * ticks)`` at the end of every vector
    step, ticks counting the transitions collected since (the step that started it included)
    in ``update_unit``."""
    update_unit: str = "all_robots"
    """What a tick of the update clock is (``casnet_warp.algos.updates.UPDATE_UNITS``):
    ``"all_robots"``: one step of every training robot (n_robots transitions; one vector step
    with one world per robot; the authors' crawler trainer), ``"world"``: one world step (one
    transition; SAC's paper, SB3)."""
    updates_per_env_step: float | None = None
    """Legacy: gradient steps per *world* step; when set it replaces ``updates_per_step`` and
    ``update_unit`` (``"world"``), as runs configured before the clock had a unit did."""
    steps_per_iteration: int = 50
    """Vector-env steps per ``learn`` iteration (logging / checkpoint granularity)."""
    per_robot_loss: bool = True
    """Average losses per robot, then over robots (objective normalisation)."""
    normalize_obs: bool = False
    """Running observation normalisation (the authors' SAC used none)."""
    obs_clip: float = 10.0
    """Clip of normalised observations."""

    #: allowed values of the string fields (checked by the config and at construction)
    CHOICES = {"update_unit": UPDATE_UNITS}

    def schedule(self) -> tuple[float, str]:
        """The update clock in force: (gradient steps per tick, unit)."""
        if self.updates_per_env_step is not None:
            return float(self.updates_per_env_step), "world"
        if self.update_unit not in UPDATE_UNITS:
            raise ValueError(f"update_unit must be one of {', '.join(UPDATE_UNITS)}, got "
                             f"{self.update_unit!r}")
        return float(self.updates_per_step), self.update_unit


def sac_target(
    reward: torch.Tensor,
    terminated: torch.Tensor,
    next_q1: torch.Tensor,
    next_q2: torch.Tensor,
    next_log_prob: torch.Tensor,
    alpha: float | torch.Tensor,
    gamma: float,
) -> torch.Tensor:
    """Soft clipped double-Q target (N,): r + gamma (1 - d) (min(Q1', Q2') - alpha log pi')."""
    soft_v = torch.min(next_q1, next_q2) - alpha * next_log_prob
    return reward + gamma * (1.0 - terminated.to(reward.dtype)) * soft_v


def sac_critic_loss(
    q1: torch.Tensor, q2: torch.Tensor, target: torch.Tensor, reduce: Reduce = torch.mean
) -> torch.Tensor:
    """reduce((Q1 - y)^2) + reduce((Q2 - y)^2), y detached."""
    y = target.detach()
    return reduce((q1 - y) ** 2) + reduce((q2 - y) ** 2)


def sac_actor_loss(
    log_prob: torch.Tensor,
    q1_pi: torch.Tensor,
    q2_pi: torch.Tensor,
    alpha: float | torch.Tensor,
    reduce: Reduce = torch.mean,
) -> torch.Tensor:
    """reduce(alpha log pi(a|s) - min(Q1, Q2)(s, a)), a ~ pi reparameterised."""
    return reduce(alpha * log_prob - torch.min(q1_pi, q2_pi))


def sac_temperature_loss(
    log_alpha: torch.Tensor,
    log_prob: torch.Tensor,
    target_entropy: torch.Tensor | float,
    reduce: Reduce = torch.mean,
) -> torch.Tensor:
    """-reduce(log_alpha (log pi + H_target)) with log pi detached (SB3's form): its gradient
    raises alpha when the entropy -log pi is below the target."""
    return -reduce(log_alpha * (log_prob.detach() + target_entropy))


class _Temperature(nn.Module):
    def __init__(self, alpha: float):
        super().__init__()
        self.log_alpha = nn.Parameter(torch.tensor(float(alpha)).log())


class SAC(Algorithm):
    """SAC with twin Q critics; networks built by architecture name."""

    algo_name = "sac"
    Config = SACConfig
    actor_name = "actor"
    mlp_net = MLP_NET
    #: Run the twin critics (and the twin targets) as one stacked pass (``nn.q_values``);
    #: False: one call per network, the path before (same function, other rounding).
    stack_networks = True

    def _build(self, net_cfgs):
        cfg = self.config
        self.actor = self._make("policy", net_cfgs, "actor")
        self.q1 = self._make("q", net_cfgs, "q1")
        self.q2 = self._make("q", net_cfgs, "q2")
        self.q1_target = copy.deepcopy(self.q1).requires_grad_(False)
        self.q2_target = copy.deepcopy(self.q2).requires_grad_(False)
        self.temperature = _Temperature(cfg.alpha).to(self.device)
        self.actor_opt = adam(self.actor.parameters(), lr=cfg.lr)
        self.critic_opt = adam(
            list(self.q1.parameters()) + list(self.q2.parameters()), lr=cfg.lr
        )
        self.alpha_opt = adam(self.temperature.parameters(), lr=cfg.lr)
        self.buffer = ReplayBuffer(cfg.buffer_size, self.spec.max_actuators, self.device)
        self.n_updates = 0
        # transitions collected since learning started (the update schedule's clock)
        self.learn_transitions = 0

    def _modules(self):
        return {
            "actor": self.actor,
            "q1": self.q1,
            "q2": self.q2,
            "q1_target": self.q1_target,
            "q2_target": self.q2_target,
            "temperature": self.temperature,
        }

    def _net_roles(self):
        return {"actor": "policy", "q1": "q", "q2": "q", "q1_target": "q", "q2_target": "q"}

    def _optimizers(self):
        return {"actor": self.actor_opt, "critic": self.critic_opt, "alpha": self.alpha_opt}

    def _extra_tensors(self):
        return {
            **super()._extra_tensors(),
            "algo/n_updates": torch.tensor(self.n_updates),
            "algo/learn_transitions": torch.tensor(self.learn_transitions),
        }

    def _load_extra(self, t):
        super()._load_extra(t)
        self.n_updates = int(t["algo/n_updates"])
        self.learn_transitions = int(t["algo/learn_transitions"])

    @property
    def alpha(self) -> torch.Tensor:
        return self.temperature.log_alpha.exp().detach()

    def _predict(self, obs, deterministic, robot, A):
        """Actions (B, A) in (-1, 1): tanh(mean) or a sample."""
        mean, log_std = self.actor(self.normalizer.normalize(obs), robot, A)
        log_std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        mask = action_mask(obs.n_actuators(), A)
        if deterministic:
            return torch.where(mask, torch.tanh(mean), mean.new_zeros(()))
        return tanh_gaussian_rsample(mean, log_std, mask, self.generator)[0]

    def _random_actions(self, obs) -> torch.Tensor:
        A = self.spec.max_actuators
        a = torch.rand(obs.batch_size, A, generator=self.generator, device=self.device)
        a = a * 2.0 - 1.0
        return torch.where(action_mask(obs.n_actuators(), A), a, a.new_zeros(()))

    def _iteration(self):
        cfg = self.config
        env = self._require_env()
        t0 = time.perf_counter()
        stats: dict[str, list[float]] = {}
        obs = self._last_obs
        for _ in range(cfg.steps_per_iteration):
            if len(self.buffer) < cfg.learning_starts:
                act = self._random_actions(obs)
            else:
                with torch.no_grad():
                    act = self._predict(obs, False, self.env_robot, self.spec.max_actuators)
            nxt, rew, term, trunc, info = self._step_env(act)
            term, trunc = term.bool(), trunc.bool()
            done = term | trunc
            true_next = obs_where(done, info["final_obs"], nxt) if bool(done.any()) else nxt
            if cfg.normalize_obs:
                self.normalizer.update(obs)
            self.buffer.add(obs, act, rew, true_next, term, self.env_robot)
            self.tracker.step(rew, done)
            obs = nxt
            self.num_steps += env.num_envs
            if len(self.buffer) >= cfg.learning_starts:
                self.learn_transitions += env.num_envs
                for _ in range(self.updates_due()):
                    for k, v in self._update().items():
                        stats.setdefault(k, []).append(v)
        self._last_obs = obs
        out = {f"train/{k}": sum(v) / len(v) for k, v in stats.items()}
        out.update(self.tracker.pop_stats())
        out["train/alpha"] = float(self.alpha)
        out["time/fps"] = (
            cfg.steps_per_iteration * env.num_envs / max(time.perf_counter() - t0, 1e-9)
        )
        return out

    def updates_due(self) -> int:
        """Gradient steps owed now: ``floor(ratio * ticks) - n_updates`` with (ratio, unit) =
        ``config.schedule()`` and ticks = ``learn_transitions`` in that unit (exact in integers
        for ratios like 1, 0.25 or 2)."""
        ratio, unit = self.config.schedule()
        ticks = clock_ticks(unit, self.learn_transitions, self.spec.n_robots)
        return updates_owed(ratio, ticks, self.n_updates, "updates_per_step")

    def _twin(self, qs, obs, actions, robot) -> tuple[torch.Tensor, torch.Tensor]:
        """Q1, Q2 (B,) of the critic pair ``qs`` on the same inputs."""
        if self.stack_networks:
            v = q_values(qs, obs, actions, robot)
            return v[0], v[1]
        return qs[0](obs, actions, robot), qs[1](obs, actions, robot)

    def _update(self) -> dict[str, float]:
        cfg = self.config
        A = self.spec.max_actuators
        b = self.buffer.sample(cfg.batch_size, self.generator)
        obs = self.normalizer.normalize(b.obs)
        nxt = self.normalizer.normalize(b.next_obs)
        robot = b.robot
        reduce = self._reduce(robot)
        alpha = self.alpha
        mask_next = action_mask(nxt.n_actuators(), A)
        with torch.no_grad():
            m2, ls2 = self.actor(nxt, robot, A)
            ls2 = ls2.clamp(LOG_STD_MIN, LOG_STD_MAX)
            a2, lp2 = tanh_gaussian_rsample(m2, ls2, mask_next, self.generator)
            nq1, nq2 = self._twin([self.q1_target, self.q2_target], nxt, a2, robot)
            y = sac_target(b.reward, b.terminated, nq1, nq2, lp2, alpha, cfg.gamma)
        q1, q2 = self._twin([self.q1, self.q2], obs, b.actions, robot)
        critic_loss = sac_critic_loss(q1, q2, y, reduce)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()

        mask = action_mask(obs.n_actuators(), A)
        m, ls = self.actor(obs, robot, A)
        ls = ls.clamp(LOG_STD_MIN, LOG_STD_MAX)
        a_pi, lp = tanh_gaussian_rsample(m, ls, mask, self.generator)
        self.q1.requires_grad_(False)
        self.q2.requires_grad_(False)
        actor_loss = sac_actor_loss(lp, *self._twin([self.q1, self.q2], obs, a_pi, robot),
                                    alpha, reduce)
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        self.q1.requires_grad_(True)
        self.q2.requires_grad_(True)

        out = {
            "critic_loss": float(critic_loss.detach()),
            "actor_loss": float(actor_loss.detach()),
            "q_mean": float(q1.detach().mean()),
            "entropy": float(-lp.detach().mean()),
        }
        if cfg.learn_alpha:
            target_ent = cfg.target_entropy_per_actuator * obs.n_actuators().to(lp.dtype)
            al = sac_temperature_loss(self.temperature.log_alpha, lp, target_ent, reduce)
            self.alpha_opt.zero_grad(set_to_none=True)
            al.backward()
            self.alpha_opt.step()
            out["alpha_loss"] = float(al.detach())
        polyak_update(self.q1, self.q1_target, cfg.tau)
        polyak_update(self.q2, self.q2_target, cfg.tau)
        self.n_updates += 1
        return out
