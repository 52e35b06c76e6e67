"""Differentiable reacher, manipulator and crawler tasks on the Warp backend.

:class:`DiffEnv` wraps a :class:`~casnet_warp.envs.vector.FamilyVecEnv` whose simulator is a
:class:`~casnet_warp.sim.warp_backend.WarpSimulator` (or, for the crawlers, a
:class:`~casnet_warp.sim.warp_legged.LeggedWarpSimulator`) and steps it through
:func:`casnet_warp.sim.autograd.rollout`, so that rewards and observations are torch functions
of the actions: ``reward.backward()`` reaches the actions (and through them a policy) across
as many steps as the caller keeps the graph for. It is the same task as the wrapped env:

* **Physics**: one ``rollout`` call per env step, started from the previous step's
  (differentiable) state. The simulator's own state is synchronised after every step
  (detached), so the wrapped env's bookkeeping, ``get_state`` / ``set_state`` and resets keep
  working.
* **Rewards** are computed in torch from the rollout's tip-site positions (the simulator's
  ``site_xpos``; no separate forward kinematics): the reacher's is the task reward of
  :func:`casnet_warp.envs.tasks.reacher_reward` (``-|tip - goal| - w mean(ctrl^2)``); the
  manipulator's sparse success indicator has zero gradient almost everywhere, so the
  differentiable manipulator uses the dense variant ``-|tip - goal| - w mean(ctrl^2)`` in 3-D
  (``w = dense_ctrl_weight``, 0 by default) and reports success beside it. The crawler's is
  its task reward (:func:`crawler_diff_reward`: ``forward_weight * torso y velocity +
  survive_bonus * healthy - ctrl_weight * sum(ctrl^2) / n_legs``, the same values as
  :func:`casnet_warp.envs.tasks.crawler_reward`); its gradient comes from the forward velocity
  and the control cost (the healthy indicator is piecewise constant), and a crawler episode
  ends as in the wrapped env (below the healthy band only with ``terminate_when_unhealthy``).
* **Observations** are built by the wrapped env's :class:`~kinematics.features.ObsBuilder`
  from the differentiable ``qpos``/``qvel``/tip sites, so CASNET gets a
  :class:`~kinematics.cascade.CascadeObs` whose tensors carry the graph.
* **Episodes**: same-step autoreset with the wrapped env's goals, start states and per-world
  generators (:mod:`casnet_warp.envs.vector`); a reset world restarts from a constant state
  (no gradient across an episode boundary), ``info["final_obs"]`` keeps the graph of the
  ended episode's last observation (a critic's bootstrap value needs it).

Gradient windows: the state is held inside the wrapper between ``diff_step`` calls; call
:meth:`DiffEnv.detach` to cut the graph (SHAC does so at the start of every window), after
which the next step starts from the simulator's (detached) state.
"""

from __future__ import annotations

import torch

from casnet_warp.envs.tasks import (
    CrawlerTask,
    ManipulatorTask,
    ReacherTask,
    reacher_reward,
)
from kinematics.cascade import CascadeObs

__all__ = ["DiffEnv", "REWARDS", "crawler_diff_reward", "dense_goal_reward"]

#: Reward choices: ``"auto"`` (the task reward where it is differentiable, else ``"dense"``),
#: ``"task"`` (the family's own reward) and ``"dense"`` (negative goal distance).
REWARDS = ("auto", "task", "dense")


def dense_goal_reward(
    tip: torch.Tensor, goal: torch.Tensor, ctrl: torch.Tensor, nu: torch.Tensor,
    ctrl_weight: float = 0.0,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Dense goal-reaching reward (B,): ``-|tip - goal| - ctrl_weight * mean_j(ctrl_j^2)``.

    Args:
        tip: (B, G) achieved position; goal: (B, G) desired position.
        ctrl: (B, nu_max) clamped controls (padding ignored); nu: (B,) actuators per world.
    """
    return reacher_reward(tip, goal, ctrl, nu, ctrl_weight)


def crawler_diff_reward(
    y_before: torch.Tensor, y_after: torch.Tensor, z_after: torch.Tensor, ctrl: torch.Tensor,
    nu: torch.Tensor, dt: torch.Tensor, z_lo: torch.Tensor, z_hi: torch.Tensor,
    forward_weight: float = 2.0, survive_bonus: float = 1.0, ctrl_weight: float = 0.5,
    *, n_legs: torch.Tensor,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The crawler task reward (B,) as a differentiable torch function (same arguments and
    values as :func:`casnet_warp.envs.tasks.crawler_reward`): the forward speed and the
    control cost ``sum(ctrl^2) / n_legs`` are differentiable, the healthy indicator has zero
    gradient."""
    speed = (y_after - y_before) / dt.to(y_after.dtype)
    healthy = ((z_after >= z_lo.to(z_after)) & (z_after <= z_hi.to(z_after))).detach()
    valid = torch.arange(ctrl.shape[1], device=ctrl.device)[None, :] < nu[:, None]
    cost = ((ctrl * ctrl) * valid).sum(1) / n_legs.clamp_min(1).to(ctrl.dtype)
    survive = survive_bonus * healthy.to(speed.dtype)
    reward = forward_weight * speed + survive - ctrl_weight * cost
    return reward, {"forward_speed": speed, "survive": survive, "ctrl_cost": cost}


class DiffEnv:
    """A differentiable view of a reacher, manipulator or crawler :class:`FamilyVecEnv`.

    Args:
        env: a FamilyVecEnv on the ``"warp"`` backend (reacher, manipulator or crawler task).
        reward: ``"auto"``, ``"task"`` or ``"dense"`` (see the module docstring); ``"task"``
            is refused for the manipulator (its sparse reward has no gradient).
        dense_ctrl_weight: control-cost weight of the dense manipulator reward.

    Attributes:
        env: the wrapped env; ``sim``: its WarpSimulator; ``num_envs``, ``max_actuators``,
        ``robot_names``, ``task``, ``builder``, ``nu`` (num_envs,): as the wrapped env's.
        reward_kind: ``"task"`` or ``"dense"`` (resolved).
    """

    autoreset_mode = "same-step"

    def __init__(self, env, reward: str = "auto", dense_ctrl_weight: float = 0.0):
        from casnet_warp.sim.warp_backend import WarpSimulator
        from casnet_warp.sim.warp_legged import LeggedWarpSimulator

        if not isinstance(getattr(env, "sim", None), WarpSimulator | LeggedWarpSimulator):
            got = type(getattr(env, "sim", None)).__name__
            raise ValueError(
                f"a differentiable env needs a FamilyVecEnv on the 'warp' backend (the only "
                f"differentiable simulator), got one on {got}"
            )
        if reward not in REWARDS:
            raise ValueError(f"unknown reward {reward!r}; choose from {', '.join(REWARDS)}")
        task = env.task
        if isinstance(task, ReacherTask):
            kind = "task" if reward in ("auto", "task") else "dense"
        elif isinstance(task, ManipulatorTask):
            if reward == "task":
                raise ValueError(
                    "the manipulator's task reward (1 within 5 cm of the goal, else 0) has zero "
                    "gradient almost everywhere; use reward='dense' (negative distance)"
                )
            kind = "dense"
        elif isinstance(task, CrawlerTask):
            if reward == "dense":
                raise ValueError("the crawler task has no goal: use reward='auto' or 'task'")
            kind = "task"
        else:
            raise ValueError(
                f"no differentiable version of the {env.family!r} task (reacher, manipulator "
                "and crawler only)"
            )
        self.env = env
        self.sim = env.sim
        self.task = task
        self.reward_kind = kind
        self.dense_ctrl_weight = float(dense_ctrl_weight)
        self.num_envs = env.num_envs
        self.max_actuators = env.max_actuators
        self.robot_names = env.robot_names
        self.builder = env.builder
        self.nu = env.nu
        self.family = env.family
        self.dtype = self.sim._torch_dtype
        a = self.max_actuators
        self._valid = torch.arange(a)[None, :] < self.nu[:, None]
        self._lo = env.ctrl_low.to(self.dtype)
        self._hi = env.ctrl_high.to(self.dtype)
        self._nu_sim = self.sim.nu_max
        self._state: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None

    # --- protocol -----------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> CascadeObs:
        """Reset every world (see ``FamilyVecEnv.reset``); cuts the graph."""
        self._state = None
        return self.env.reset(seed)

    def step(self, actions) -> tuple[CascadeObs, torch.Tensor, torch.Tensor, torch.Tensor, dict]:
        """One env step without a graph (the protocol's ``step``): same values as
        :meth:`diff_step`, returned detached, rewards float32."""
        with torch.no_grad():
            obs, rew, term, trunc, info = self.diff_step(torch.as_tensor(actions))
        self._state = None
        return obs, rew.detach().to(torch.float32), term, trunc, info

    def get_state(self) -> dict[str, torch.Tensor]:
        return self.env.get_state()

    def set_state(self, state: dict[str, torch.Tensor]) -> None:
        self._state = None
        self.env.set_state(state)

    def close(self) -> None:
        self.env.close()

    # --- differentiable stepping --------------------------------------------------------------
    def detach(self) -> None:
        """Cut the graph: the next step starts from the simulator's current state."""
        self._state = None

    def state(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The current (qpos, qvel) (num_envs, nq_max) and tip sites (num_envs, nsite_max, 3),
        carrying the graph since the last :meth:`detach`."""
        if self._state is None:
            s = self.sim
            self._state = (s.qpos.detach().clone(), s.qvel.detach().clone(),
                           s.site_xpos.detach().clone())
        return self._state

    def observe(self) -> CascadeObs:
        """Observation of the current state (differentiable since the last detach)."""
        q, v, site = self.state()
        return self._build(q, v, site)

    def _build(self, q, v, site) -> CascadeObs:
        goal = self.env.goal if self.builder.features.needs_goal else None
        return self.builder.build(q, v, goal=goal, site_xpos=site)

    def _ctrl(self, actions: torch.Tensor) -> torch.Tensor:
        shape = (self.num_envs, self.max_actuators)
        if tuple(actions.shape) != shape:
            raise ValueError(
                f"actions must have shape {shape} (num_envs, max_actuators), got "
                f"{tuple(actions.shape)}"
            )
        a = actions.to(self.dtype)
        bad = ~torch.isfinite(a.detach()) & self._valid
        if bool(bad.any()):
            idx = torch.nonzero(bad).tolist()[:10]
            raise ValueError(f"actions hold NaN or inf at (world, actuator) {idx}")
        a = torch.where(self._valid, a, torch.zeros((), dtype=a.dtype))
        return torch.minimum(torch.maximum(a, self._lo), self._hi)

    def _reward(self, site: torch.Tensor, ctrl: torch.Tensor):
        goal = self.env.goal.to(site.dtype)
        g = goal.shape[1]
        tip = site[:, 0, :g]
        if self.reward_kind == "task":
            return reacher_reward(tip, goal, ctrl, self.nu, self.task.ctrl_weight)
        rew, terms = dense_goal_reward(tip, goal, ctrl, self.nu, self.dense_ctrl_weight)
        if isinstance(self.task, ManipulatorTask):
            terms["is_success"] = (terms["distance"].detach()
                                   < self.task.distance_threshold).to(site.dtype)
        return rew, terms

    def diff_step(self, actions: torch.Tensor):
        """One differentiable env step.

        Args:
            actions: (num_envs, max_actuators) controls (clamped to the ctrlrange; padded
                entries ignored), may require grad.

        Returns:
            obs (CascadeObs, differentiable), reward (num_envs,) in the simulator's dtype
            (differentiable), terminated (num_envs,) bool (always false: these tasks do not
            terminate), truncated (num_envs,) bool, info: the reward terms, episode_return /
            episode_length, and on steps where episodes end final_obs (differentiable) and
            _final_obs.
        """
        from casnet_warp.sim.autograd import rollout

        env, sim = self.env, self.sim
        if env.rngs is None:
            raise RuntimeError("call reset() before step()")
        ctrl = self._ctrl(torch.as_tensor(actions))
        q0, v0, _ = self.state()
        c = ctrl
        if self._nu_sim != c.shape[1]:
            c = torch.nn.functional.pad(c, (0, self._nu_sim - c.shape[1]))
        B = self.num_envs
        crawler = isinstance(self.task, CrawlerTask)
        # A crawler world the simulator freezes ends its episode (as in the wrapped env).
        qp, qv, st = rollout(sim, c[None], q0, v0, sites=True, check=not crawler)
        q, v, site = qp[0], qv[0], st[0]
        bad = torch.zeros(B, dtype=torch.bool)
        if crawler:
            bad = sim.rollout_bad.clone()
            reward, terms = crawler_diff_reward(
                q0[:, 1], q[:, 1], q[:, 2], ctrl, self.nu, env.dt, env._z_lo, env._z_hi,
                self.task.forward_weight, self.task.survive_bonus, self.task.ctrl_weight,
                n_legs=env._n_legs,
            )
            low = q[:, 2].detach() < env._z_lo.to(q.dtype)
            terminated = (low & self.task.terminate_when_unhealthy) | bad
            reward = torch.where(bad, torch.zeros((), dtype=reward.dtype), reward)
        else:
            reward, terms = self._reward(site, ctrl)
            terminated = torch.zeros(B, dtype=torch.bool)
        env.elapsed += 1
        truncated = (env.elapsed >= self.task.max_steps) & ~terminated
        env.episode_return += reward.detach().to(torch.float64)
        info: dict = {k: t.detach() for k, t in terms.items()}
        info["sim_error"] = bad
        info["episode_return"] = env.episode_return.to(env.dtype)
        info["episode_length"] = env.elapsed.clone()
        # the wrapped env reads and resets the simulator's state
        sim.reset(qpos=q.detach(), qvel=v.detach())
        obs = self._build(q, v, site)
        done = terminated | truncated
        if bool(done.any()):
            info["final_obs"] = obs
            info["_final_obs"] = done.clone()
            env.reset_worlds(done)
            d = done[:, None]
            q = torch.where(d, sim.qpos.detach().to(q.dtype), q)
            v = torch.where(d, sim.qvel.detach().to(v.dtype), v)
            site = torch.where(d[..., None], sim.site_xpos.detach().to(site.dtype), site)
            obs = self._build(q, v, site)
        self._state = (q, v, site)
        return obs, reward, terminated, truncated, info
