"""A tiny, fast family vector env in pure torch for learning tests: the batched chain reacher.

Each world holds one planar chain of ``n`` links (lengths from its robot) rooted at the origin,
with first-order joint dynamics ``q <- q + dt * max_speed * clip(a, -1, 1)`` (no inertia), so a
step costs a handful of tensor ops for the whole batch. Robots with different numbers of links
share one batch (padded to ``max_links``).

Observation (``CascadeObs``, depth 1, one limb per robot):
    link:     (B, 1, K, 3) per link [joint angle q, joint velocity qdot, link length]
    external: (B, 4) [goal_x, goal_y, tip_x - goal_x, tip_y - goal_y] (like gymnasium's
              Reacher, which also observes fingertip minus target); ``include_tip=False``
              leaves the goal only, (B, 2).
Reward (dense): ``-|tip - goal| - ctrl_cost * mean(a^2)`` over the robot's actuators (the
paper's reacher reward, control cost averaged per actuator so it does not grow with DOF).
Reward (``sparse=True``): ``-1`` while ``|tip - goal| > success_radius``, else ``0`` (HER).
Goals: the fingertip of a uniformly random joint configuration (always reachable). Episodes
start at ``q = 0`` and are truncated after ``episode_steps``; with ``terminate_on_success`` an
episode also terminates when the tip is within ``success_radius``.

Implements the ``FamilyVecEnv`` and goal protocols of ``casnet_warp.algos.common`` with
same-step autoreset, plus ``get_state`` / ``set_state`` for exact checkpoint resume.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from kinematics.cascade import CascadeObs

DEFAULT_FAMILY: dict[str, list[float]] = {
    "chain1": [0.9],
    "chain2": [0.5, 0.4],
    "chain3": [0.4, 0.3, 0.25],
}


def chain_fingertip(q: torch.Tensor, lengths: torch.Tensor, real: torch.Tensor) -> torch.Tensor:
    """Planar forward kinematics. q, lengths: (B, K); real: (B, K) bool -> tip (B, 2)."""
    zero = torch.zeros((), dtype=q.dtype)
    q = torch.where(real, q, zero)
    ang = torch.cumsum(q, dim=1)
    ln = torch.where(real, lengths, zero)
    return torch.stack([(ln * torch.cos(ang)).sum(1), (ln * torch.sin(ang)).sum(1)], dim=-1)


class ChainReacher:
    """Batched planar chain reacher (see module docstring).

    Args:
        robots: name -> link lengths; every robot gets ``envs_per_robot`` worlds (robot-major).
        envs_per_robot: worlds per robot.
        episode_steps: time limit (truncation).
        dt, max_speed: joint update ``q += dt * max_speed * a``.
        ctrl_cost: weight of the mean squared action.
        sparse: sparse -1/0 reward.
        success_radius: distance counting as reached.
        terminate_on_success: end (terminated) an episode when reached.
        include_tip: observe ``tip - goal`` in ``external``.
        max_links: padding K (default: the family's largest robot); larger values let a
            policy built for this env act on bigger robots later.
        seed: initial seed of the env's generator.
    """

    autoreset_mode = "same-step"

    def __init__(
        self,
        robots: dict[str, Sequence[float]] | None = None,
        envs_per_robot: int = 4,
        episode_steps: int = 50,
        dt: float = 0.1,
        max_speed: float = 2.0,
        ctrl_cost: float = 0.1,
        sparse: bool = False,
        success_radius: float = 0.1,
        terminate_on_success: bool = False,
        include_tip: bool = True,
        max_links: int | None = None,
        seed: int = 0,
    ):
        robots = dict(DEFAULT_FAMILY if robots is None else robots)
        if not robots:
            raise ValueError("ChainReacher needs at least one robot")
        if envs_per_robot < 1:
            raise ValueError(f"envs_per_robot must be >= 1, got {envs_per_robot}")
        for name, ls in robots.items():
            if len(ls) < 1 or any(x <= 0 for x in ls):
                raise ValueError(f"robot {name!r}: need >= 1 link with positive lengths, got {ls}")
        kmax = max(len(v) for v in robots.values())
        K = kmax if max_links is None else int(max_links)
        if K < kmax:
            raise ValueError(f"max_links={K} is below the largest robot's {kmax} links")
        self.robot_names = [n for n in robots for _ in range(envs_per_robot)]
        self.num_envs = len(self.robot_names)
        self.max_actuators = K
        self.K = K
        B = self.num_envs
        self.n = torch.tensor([len(robots[n]) for n in self.robot_names], dtype=torch.long)
        self.lengths = torch.zeros(B, K)
        for b, name in enumerate(self.robot_names):
            self.lengths[b, : len(robots[name])] = torch.tensor(robots[name], dtype=torch.float32)
        self.real = torch.arange(K)[None] < self.n[:, None]
        self.episode_steps, self.dt, self.max_speed = episode_steps, dt, max_speed
        self.ctrl_cost, self.sparse = ctrl_cost, sparse
        self.success_radius, self.terminate_on_success = success_radius, terminate_on_success
        self.include_tip = include_tip
        self.generator = torch.Generator().manual_seed(seed)
        self.q = torch.zeros(B, K)
        self.qdot = torch.zeros(B, K)
        self.goal = torch.zeros(B, 2)
        self.t = torch.zeros(B, dtype=torch.long)
        self._reset_rows(torch.ones(B, dtype=torch.bool))

    # -- internals -------------------------------------------------------------------------------
    def _sample_goals(self, n: int, rows: torch.Tensor) -> torch.Tensor:
        qg = (torch.rand(n, self.K, generator=self.generator) * 2.0 - 1.0) * torch.pi
        return chain_fingertip(qg, self.lengths[rows], self.real[rows])

    def _reset_rows(self, mask: torch.Tensor) -> None:
        rows = mask.nonzero().squeeze(-1)
        if rows.numel() == 0:
            return
        self.q[rows] = 0.0
        self.qdot[rows] = 0.0
        self.t[rows] = 0
        self.goal[rows] = self._sample_goals(rows.numel(), rows)

    def tip(self) -> torch.Tensor:
        return chain_fingertip(self.q, self.lengths, self.real)

    def _obs(self) -> CascadeObs:
        B = self.num_envs
        zero = torch.zeros(())
        feats = torch.stack([self.q, self.qdot, self.lengths], dim=-1)
        link = torch.where(self.real[..., None], feats, zero)[:, None]
        ext = [self.goal]
        if self.include_tip:
            ext.append(self.tip() - self.goal)
        return CascadeObs(
            link=link,
            n_links=self.n[:, None].clone(),
            limb=torch.zeros(B, 1, 0),
            n_limbs=torch.ones(B, dtype=torch.long),
            external=torch.cat(ext, dim=-1),
            depth=1,
        )

    # -- protocol --------------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> CascadeObs:
        """Reset every world; ``seed`` reseeds the env's generator."""
        if seed is not None:
            self.generator.manual_seed(int(seed))
        self._reset_rows(torch.ones(self.num_envs, dtype=torch.bool))
        return self._obs()

    def step(self, actions: torch.Tensor):
        """actions: (num_envs, max_actuators); entries past each robot's links are ignored."""
        B, K = self.num_envs, self.K
        if actions.shape != (B, K):
            raise ValueError(f"actions must be ({B}, {K}), got {tuple(actions.shape)}")
        a = torch.where(self.real, actions.detach().float().clamp(-1.0, 1.0), torch.zeros(()))
        self.qdot = self.max_speed * a
        self.q = self.q + self.dt * self.qdot
        self.t += 1
        dist = torch.linalg.norm(self.tip() - self.goal, dim=-1)
        success = dist <= self.success_radius
        if self.sparse:
            reward = -(~success).float()
        else:
            reward = -dist - self.ctrl_cost * (a * a).sum(1) / self.n
        terminated = success if self.terminate_on_success else torch.zeros(B, dtype=torch.bool)
        truncated = (self.t >= self.episode_steps) & ~terminated
        done = terminated | truncated
        info: dict = {"is_success": success, "distance": dist}
        if bool(done.any()):
            info["final_obs"] = self._obs()
            self._reset_rows(done)
        return self._obs(), reward, terminated, truncated, info

    # -- goal protocol ---------------------------------------------------------------------------
    def achieved_goal(self, obs: CascadeObs) -> torch.Tensor:
        """Fingertip (B, 2) from the observation's joint angles and link lengths."""
        K = obs.link.shape[2]
        real = torch.arange(K)[None] < obs.n_links[:, 0, None]
        return chain_fingertip(obs.link[:, 0, :, 0], obs.link[:, 0, :, 2], real)

    def desired_goal(self, obs: CascadeObs) -> torch.Tensor:
        return obs.external[:, :2]

    def with_goal(self, obs: CascadeObs, goal: torch.Tensor) -> CascadeObs:
        ext = [goal.to(obs.external.dtype)]
        if self.include_tip:
            ext.append(self.achieved_goal(obs) - goal)
        return CascadeObs(
            obs.link, obs.n_links, obs.limb, obs.n_limbs, torch.cat(ext, dim=-1), obs.depth
        )

    def compute_reward(
        self, achieved: torch.Tensor, desired: torch.Tensor, info: dict | None = None
    ) -> torch.Tensor:
        """Sparse reward (B,) for goals reached or not: -1 (not reached) or 0 (reached)."""
        return -(torch.linalg.norm(achieved - desired, dim=-1) > self.success_radius).float()

    # -- exact resume ----------------------------------------------------------------------------
    def get_state(self) -> dict[str, torch.Tensor]:
        return {
            "q": self.q.clone(),
            "qdot": self.qdot.clone(),
            "goal": self.goal.clone(),
            "t": self.t.clone(),
            "rng": self.generator.get_state(),
        }

    def set_state(self, state: dict[str, torch.Tensor]) -> None:
        for k in ("q", "qdot", "goal", "t"):
            if state[k].shape != getattr(self, k).shape:
                raise ValueError(f"env state {k!r} has shape {tuple(state[k].shape)}")
            setattr(self, k, state[k].clone())
        self.generator.set_state(state["rng"])


def random_policy_return(env: ChainReacher, episodes: int = 1, seed: int = 0) -> float:
    """Mean undiscounted episode return of uniform random actions in [-1, 1] (a reference for
    learning thresholds). Resets ``env``."""
    g = torch.Generator().manual_seed(seed)
    return evaluate(
        env,
        lambda obs: torch.rand(env.num_envs, env.max_actuators, generator=g) * 2 - 1,
        episodes,
        seed,
    )


def evaluate(env, act_fn, episodes: int = 1, seed: int = 0) -> float:
    """Mean undiscounted return over ``episodes`` full episodes per world, acting with
    ``act_fn(obs) -> actions``. Resets ``env``; counts each world's first ``episodes``
    episodes."""
    obs = env.reset(seed=seed)
    B = env.num_envs
    ret = torch.zeros(B, dtype=torch.float64)
    done_count = torch.zeros(B, dtype=torch.long)
    total = torch.zeros(B, dtype=torch.float64)
    while bool((done_count < episodes).any()):
        obs, r, term, trunc, _ = env.step(act_fn(obs))
        active = done_count < episodes
        ret += torch.where(active, r.double(), torch.zeros((), dtype=torch.float64))
        done = (term | trunc) & active
        total += torch.where(done, ret, torch.zeros((), dtype=torch.float64))
        ret = torch.where(term | trunc, torch.zeros_like(ret), ret)
        done_count += (term | trunc).long()
    return float(total.sum() / (B * episodes))
