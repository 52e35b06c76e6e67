"""DDPG (Lillicrap et al. 2016) with hindsight experience replay on a goal family vector env.

Paper's manipulator table: learning rate 1e-4, 40 updates per episode, 50 steps per episode,
batch 64, "Polyak 0.95", gamma 0.98, replay_k 4. Polyak convention: as in the HER baselines and
the authors' code, 0.95 is the weight of the *target*: ``target <- 0.95 target + 0.05 online``.

Update-to-data ratio, as the authors' manipulator trainer counts it: a *cycle* is one
50-step episode of every training arm at once, then 40 gradient steps of batch 64, then one
soft target update; 250 epochs x 50 cycles = 625,000 steps of every arm and 500,000 gradient
steps. Here ``updates_per_episode`` (40) gradient steps per tick of ``update_unit =
"all_robots"`` (one episode of every training robot: one vector episode with one world per
robot) and a soft target update every ``target_update_every`` (40) gradient steps, i.e. once
per cycle. ``update_unit = "world"`` counts per episode of one world instead (the HER
baselines' per-worker count: 40 x the worlds of a vector episode); the legacy
``updates_per_world_episode`` sets that ratio.

Left open by the paper, from the authors' code / the HER baselines: Gaussian exploration noise
0.2 and random actions with probability 0.3, an action L2 penalty of weight 1 in the actor loss,
running normalisation of observations (clip 10, the authors'), 3x256 ReLU MLPs for the Expert / HCP
baselines (``MLP_NET``; CASNET keeps its own widths), and the TD target clipped to the range of
returns the reward allows (``target_clip="reward_range"``: ``[min(0, r_lo), max(0, r_hi)] /
(1 - gamma)`` from the env's ``reward_range``; the baselines' ``[-1 / (1 - gamma), 0]`` for
their -1/0 reward, ``[0, 1 / (1 - gamma)]`` for the manipulators' 0/1 reward).

Episode protocol: every ``episode_steps`` env steps all envs are reset (``env.reset()``), so
episodes are synchronous; an env ending an episode earlier is an error (set its time limit to at
least ``episode_steps``). The critic is a Q network with each actuator's action entering its
link's encoder input (``CasnetQ``). Losses are averaged per robot then over robots
(``per_robot_loss``). Losses are pure functions: ``ddpg_target``, ``ddpg_critic_loss``,
``ddpg_actor_loss``.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass

import torch

from casnet_warp.nn import policy_means, q_values
from casnet_warp.nn.distributions import action_mask, masked_sum

from .base import Algorithm
from .her import HerReplayBuffer
from .obs import obs_stack, obs_where
from .updates import UPDATE_UNITS, Reduce, clock_ticks, polyak_update, updates_owed
from .utils import adam

#: Widths of the MLP baselines' networks (Expert, HCP-E, HCP-I) under DDPG+HER unless
#: ``net_kwargs`` say otherwise: the HER baselines' three hidden layers of 256 with ReLU.
MLP_NET = {"policy": {"hidden": (256, 256, 256), "activation": "relu"},
           "q": {"hidden": (256, 256, 256), "activation": "relu"}}


def return_range(reward_range: tuple[float, float], gamma: float) -> tuple[float, float]:
    """Bounds of a discounted return (hence of Q) when every reward lies in ``reward_range``
    and episodes may end at any step: ``[min(0, lo), max(0, hi)] / (1 - gamma)``."""
    lo, hi = float(reward_range[0]), float(reward_range[1])
    if not lo <= hi or not 0.0 <= gamma < 1.0:
        raise ValueError(f"need lo <= hi and 0 <= gamma < 1, got {reward_range}, {gamma}")
    return min(0.0, lo) / (1.0 - gamma), max(0.0, hi) / (1.0 - gamma)


@dataclass
class DDPGHERConfig:
    """DDPG + HER hyperparameters."""

    lr_actor: float = 1e-4
    """Actor learning rate (paper)."""
    lr_critic: float = 1e-4
    """Critic learning rate (paper)."""
    batch_size: int = 64
    """Minibatch size (paper)."""
    gamma: float = 0.98
    """Discount (paper)."""
    polyak: float = 0.95
    """Weight of the target network in the soft update (paper; HER convention)."""
    episode_steps: int = 50
    """Steps per episode (paper)."""
    updates_per_episode: float = 40.0
    """Gradient steps per tick of the update clock ``update_unit`` (the paper's "40 updates per
    episode"). A vector episode is followed by ``floor(updates_per_episode * ticks) -
    n_updates`` steps, ticks counting the world-episodes collected in ``update_unit``."""
    update_unit: str = "all_robots"
    """What a tick of the update clock is (``casnet_warp.algos.updates.UPDATE_UNITS``):
    ``"all_robots"``: one episode of every training robot (n_robots world-episodes; one vector
    episode with one world per robot: the authors' cycle), ``"world"``: one world's episode
    (the HER baselines' per-worker count)."""
    updates_per_world_episode: float | None = None
    """Legacy: gradient steps per episode of one world; when set it replaces
    ``updates_per_episode`` and ``update_unit`` (``"world"``), as runs configured before the
    clock had a unit did. After E world-episodes ``n_updates == floor(ratio * E)``."""
    target_update_every: int | None = 40
    """Soft-update the target networks after every this many gradient steps (the authors:
    once per cycle of 40); None: once after each vector episode's updates."""
    replay_k: int = 4
    """HER future-goal ratio (paper)."""
    buffer_episodes: int = 20_000
    """Replay capacity in episodes (one per env per vector episode)."""
    noise_eps: float = 0.2
    """Std of Gaussian exploration noise."""
    random_eps: float = 0.3
    """Probability of a uniformly random action."""
    action_l2: float = 1.0
    """Weight of the mean squared action in the actor loss."""
    target_clip: tuple[float, float] | str | None = "reward_range"
    """Clamp of the TD target: ``"reward_range"`` (from the env's ``reward_range``, module
    docstring; no clamp when the env has none), explicit bounds (lo, hi), or None."""
    normalize_obs: bool = True
    """Running observation normalisation."""
    obs_clip: float = 10.0
    """Clip of normalised observations (the authors' ``clip_range`` 10; the HER baselines'
    5)."""
    episodes_per_iteration: int = 1
    """Vector episodes per ``learn`` iteration."""
    per_robot_loss: bool = True
    """Average losses per robot, then over robots (objective normalisation)."""

    #: allowed values of the string fields (checked by the config and at construction)
    CHOICES = {"update_unit": UPDATE_UNITS}

    def schedule(self) -> tuple[float, str]:
        """The update clock in force: (gradient steps per tick, unit)."""
        if self.updates_per_world_episode is not None:
            return float(self.updates_per_world_episode), "world"
        if self.update_unit not in UPDATE_UNITS:
            raise ValueError(f"update_unit must be one of {', '.join(UPDATE_UNITS)}, got "
                             f"{self.update_unit!r}")
        return float(self.updates_per_episode), self.update_unit


def ddpg_target(
    reward: torch.Tensor,
    terminated: torch.Tensor,
    next_q: torch.Tensor,
    gamma: float,
    clip: tuple[float, float] | None = None,
) -> torch.Tensor:
    """y = r + gamma (1 - d) Q'(s', mu'(s')), optionally clamped to ``clip``."""
    y = reward + gamma * (1.0 - terminated.to(reward.dtype)) * next_q
    return y if clip is None else y.clamp(clip[0], clip[1])


def ddpg_critic_loss(
    q: torch.Tensor, target: torch.Tensor, reduce: Reduce = torch.mean
) -> torch.Tensor:
    return reduce((q - target.detach()) ** 2)


def ddpg_actor_loss(
    q_pi: torch.Tensor,
    actions: torch.Tensor,
    mask: torch.Tensor,
    action_l2: float,
    reduce: Reduce = torch.mean,
) -> torch.Tensor:
    """-reduce(Q(s, mu(s))) + action_l2 * reduce(mean over real actuators of mu(s)^2)."""
    n = mask.sum(-1).clamp_min(1).to(actions.dtype)
    l2 = masked_sum(actions * actions, mask) / n
    return -reduce(q_pi) + action_l2 * reduce(l2)


class DDPGHER(Algorithm):
    """DDPG with a HER buffer; the actor is a policy network whose squashed mean is the action."""

    algo_name = "ddpg_her"
    Config = DDPGHERConfig
    goal_env = True
    actor_name = "actor"
    mlp_net = MLP_NET
    # every vector episode starts with a reset of all worlds: no running episodes to track
    track_episodes = False
    #: Run the target actor with the actor, and the target critic with the critic, as one
    #: stacked pass each (``nn.policy_means`` / ``nn.q_values``; the actor's pass moves before
    #: the critic step, which does not change the actor); False: one call per network, the
    #: path before (same function, other rounding). None: stacked on a GPU only. The stacked
    #: pass also runs the backward of the target members, whose gradients nobody needs: on the
    #: CPU that is 41% more matrix FLOPs for the manipulators study's CASNET job and measured
    #: slower there (docs/throughput.md); on a GPU the saved launches should outweigh it.
    stack_networks: bool | None = None

    def _build(self, net_cfgs):
        cfg = self.config
        self.actor = self._make("policy", net_cfgs, "actor")
        self.critic = self._make("q", net_cfgs, "critic")
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = adam(self.actor.parameters(), lr=cfg.lr_actor)
        self.critic_opt = adam(self.critic.parameters(), lr=cfg.lr_critic)
        env = self.env
        self.buffer = HerReplayBuffer(
            cfg.buffer_episodes,
            cfg.episode_steps,
            self.spec.max_actuators,
            self._env_fn("with_goal") if env is not None else _no_env,
            self._env_fn("compute_reward") if env is not None else _no_env,
            cfg.replay_k,
            device=self.device,
        )
        self.n_updates = 0
        self.world_episodes = 0
        self.q_clip = self._target_clip()

    def _target_clip(self) -> tuple[float, float] | None:
        clip = self.config.target_clip
        if clip is None:
            return None
        if isinstance(clip, str):
            if clip != "reward_range":
                raise ValueError(f"target_clip must be 'reward_range', (lo, hi) or None, got "
                                 f"{clip!r}")
            rr = getattr(self.env, "reward_range", None)
            return None if rr is None else return_range(rr, self.config.gamma)
        lo, hi = (float(x) for x in clip)
        if not lo <= hi:
            raise ValueError(f"target_clip needs lo <= hi, got {clip!r}")
        return lo, hi

    def _modules(self):
        return {
            "actor": self.actor,
            "critic": self.critic,
            "actor_target": self.actor_target,
            "critic_target": self.critic_target,
        }

    def _net_roles(self):
        return {"actor": "policy", "critic": "q", "actor_target": "policy", "critic_target": "q"}

    def _optimizers(self):
        return {"actor": self.actor_opt, "critic": self.critic_opt}

    def _extra_tensors(self):
        return {**super()._extra_tensors(), "algo/n_updates": torch.tensor(self.n_updates),
                "algo/world_episodes": torch.tensor(self.world_episodes)}

    def _load_extra(self, t):
        super()._load_extra(t)
        self.n_updates = int(t["algo/n_updates"])
        self.world_episodes = int(t["algo/world_episodes"])

    def _env_fn(self, name: str) -> Callable:
        """The env's goal function ``name`` on algorithm-device tensors: arguments moved to the
        env's device, the result moved back."""
        fn = getattr(self.env, name)

        def call(*args):
            return self._from_env(fn(*self._to_env(args)))

        return call

    def _act(self, net, obs_n, robot, A=None):
        A = self.spec.max_actuators if A is None else A
        mean, _ = net(obs_n, robot, A)
        return self._squash(mean, obs_n)

    @staticmethod
    def _squash(mean, obs_n):
        """tanh(mean) at real actuators, 0 at padding; and the (B, A) actuator mask."""
        mask = action_mask(obs_n.n_actuators(), mean.shape[-1])
        return torch.where(mask, torch.tanh(mean), mean.new_zeros(())), mask

    def _predict(self, obs, deterministic, robot, A):
        """Deterministic actions tanh(mu(s)) (B, A); ``deterministic=False`` adds the
        exploration noise."""
        a, mask = self._act(self.actor, self.normalizer.normalize(obs), robot, A)
        if deterministic:
            return a
        return self._explore(a, mask)

    def _explore(self, a, mask):
        cfg = self.config
        g = self.generator
        dev = a.device
        a = (a + cfg.noise_eps * torch.randn(a.shape, generator=g, device=dev)).clamp(-1.0, 1.0)
        rnd = torch.rand(a.shape, generator=g, device=dev) * 2.0 - 1.0
        use = torch.rand(a.shape[0], generator=g, device=dev) < cfg.random_eps
        a = torch.where(use[:, None], rnd, a)
        return torch.where(mask, a, a.new_zeros(()))

    def _collect_episode(self) -> dict[str, float]:
        cfg = self.config
        env = self._require_env()
        T = cfg.episode_steps
        obs = self._reset_env()
        robot = self.env_robot
        achieved_goal = self._env_fn("achieved_goal")
        with_goal = self._env_fn("with_goal")
        obs_seq, ag_seq, act_seq, term_seq = [obs], [achieved_goal(obs)], [], []
        goal = self._env_fn("desired_goal")(obs)
        success = None
        for t in range(T):
            with torch.no_grad():
                act = self._predict(obs, False, robot, self.spec.max_actuators)
            nxt, rew, term, trunc, info = self._step_env(act)
            done = term.bool() | trunc.bool()
            if bool(done.any()):
                if t < T - 1:
                    raise ValueError(
                        f"an episode ended after {t + 1} steps; DDPG+HER needs episodes of "
                        f"episode_steps={T} steps (set the env's time limit to at least that)"
                    )
                nxt_true = obs_where(done, info["final_obs"], nxt)
            else:
                nxt_true = nxt
            obs_seq.append(nxt_true)
            ag_seq.append(achieved_goal(nxt_true))
            act_seq.append(act)
            term_seq.append(term.bool())
            if "is_success" in info:
                success = info["is_success"]
            obs = nxt
        self._last_obs = obs
        stacked = obs_stack(obs_seq, dim=1)
        ag = torch.stack(ag_seq, dim=1)
        self.buffer.add_episodes(
            stacked, ag, goal, torch.stack(act_seq, dim=1), torch.stack(term_seq, dim=1), robot
        )
        if self.config.normalize_obs:
            # statistics over both goal distributions the critic will see: the episode's own
            # goal and achieved goals (what relabelling substitutes)
            flat = [o for o in obs_seq]
            for o, a in zip(flat, ag_seq, strict=True):
                self.normalizer.update(o)
                self.normalizer.update(with_goal(o, a))
        self.num_steps += T * env.num_envs
        out = {}
        if success is not None:
            out["rollout/success_rate"] = float(success.float().mean())
        final_r = self._env_fn("compute_reward")(ag[:, -1], goal, {"robot": robot})
        out["rollout/final_reward"] = float(final_r.mean())
        return out

    def updates_due(self) -> int:
        """Gradient steps owed after the episodes collected so far: ``floor(ratio * ticks) -
        n_updates`` with (ratio, unit) = ``config.schedule()`` and ticks = ``world_episodes``
        in that unit."""
        ratio, unit = self.config.schedule()
        ticks = clock_ticks(unit, self.world_episodes, self.spec.n_robots)
        return updates_owed(ratio, ticks, self.n_updates, "updates_per_episode")

    def _update(self) -> dict[str, float]:
        cfg = self.config
        b = self.buffer.sample(cfg.batch_size, self.generator)
        obs = self.normalizer.normalize(b.obs)
        nxt = self.normalizer.normalize(b.next_obs)
        robot = b.robot
        reduce = self._reduce(robot)
        stack = self.stack_networks
        if stack is None:
            stack = self.device.type == "cuda"
        if stack:
            means, _ = policy_means([self.actor_target, self.actor], [nxt, obs], robot,
                                    self.spec.max_actuators)
            a2 = self._squash(means[0].detach(), nxt)[0]
            a_pi, mask = self._squash(means[1], obs)
            v = q_values([self.critic_target, self.critic], [nxt, obs], [a2, b.actions], robot)
            next_q, q = v[0].detach(), v[1]
        else:
            with torch.no_grad():
                a2, _ = self._act(self.actor_target, nxt, robot)
                next_q = self.critic_target(nxt, a2, robot)
            q = self.critic(obs, b.actions, robot)
        y = ddpg_target(b.reward, b.terminated, next_q, cfg.gamma, self.q_clip)
        critic_loss = ddpg_critic_loss(q, y, reduce)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()

        if not stack:
            a_pi, mask = self._act(self.actor, obs, robot)
        self.critic.requires_grad_(False)
        actor_loss = ddpg_actor_loss(
            self.critic(obs, a_pi, robot), a_pi, mask, cfg.action_l2, reduce
        )
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        self.critic.requires_grad_(True)
        self.n_updates += 1
        return {
            "critic_loss": float(critic_loss.detach()),
            "actor_loss": float(actor_loss.detach()),
            "q_mean": float(q.detach().mean()),
        }

    def _iteration(self):
        cfg = self.config
        t0 = time.perf_counter()
        out: dict[str, float] = {}
        stats: dict[str, list[float]] = {}
        every = cfg.target_update_every
        if every is not None and every < 1:
            raise ValueError(f"target_update_every must be >= 1 or None, got {every}")
        for _ in range(cfg.episodes_per_iteration):
            out.update(self._collect_episode())
            self.world_episodes += self._require_env().num_envs
            n_up = self.updates_due()
            for i in range(n_up):
                for k, v in self._update().items():
                    stats.setdefault(k, []).append(v)
                # with a schedule: after every `every`-th gradient step of the whole run
                if (self.n_updates % every == 0) if every else (i + 1 == n_up):
                    polyak_update(self.actor, self.actor_target, 1.0 - cfg.polyak)
                    polyak_update(self.critic, self.critic_target, 1.0 - cfg.polyak)
        out.update({f"train/{k}": sum(v) / len(v) for k, v in stats.items()})
        out["time/iteration_s"] = time.perf_counter() - t0
        return out


def _no_env(*args, **kwargs):
    raise ValueError("this DDPG+HER was loaded without an env: pass one to train")
