"""A tiny, fast family vector env in pure torch for learning tests: the batched chain reacher.

Each world holds one planar robot: one chain of links (cascade depth 1) or several chains
("arms", depth 2) whose bases sit on a circle of radius ``base_radius`` around the origin, each
arm pointing radially outward at rest. Joint dynamics are first order,
``q <- q + dt * max_speed * clip(a, -1, 1)`` (no inertia), so a step costs a handful of tensor
ops for the whole batch. Robots with different numbers of links (and arms) share one batch.

The robot's *fingertip* is its single arm's tip (depth 1) or the centroid of its arms' tips
(depth 2).

Observation (``CascadeObs``):
    link:     (B, L, K, 3) per link [joint angle q, joint velocity qdot, link length]
    limb:     depth 1: (B, 1, 0); depth 2: (B, L, 2) each arm's base location
    external: (B, 4) [goal_x, goal_y, tip_x - goal_x, tip_y - goal_y] (gymnasium's Reacher
              also observes fingertip minus target); ``include_tip=False`` leaves (B, 2).
Reward (dense): ``-|tip - goal| - ctrl_cost * mean(a^2)`` over the robot's actuators (the
paper's reacher reward, control cost averaged per actuator so it does not grow with DOF).
Reward (``sparse=True``): ``-1`` while ``|tip - goal| > success_radius``, else ``0`` (HER).
Goals: the fingertip of a uniformly random joint configuration (always reachable). Episodes
start at ``q = 0`` and are truncated after ``episode_steps``; with ``terminate_on_success`` an
episode also terminates when the tip is within ``success_radius``.

Implements the env and goal protocols of :mod:`casnet_warp.envs.protocol` with
same-step autoreset, plus ``get_state`` / ``set_state`` for exact checkpoint resume.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import torch

from casnet_warp.nn.casnet import actions_to_links
from kinematics.cascade import CascadeObs

DEFAULT_FAMILY: dict[str, list[float]] = {
    "chain1": [0.9],
    "chain2": [0.5, 0.4],
    "chain3": [0.4, 0.3, 0.25],
}

#: A depth-2 toy family: arms (limbs) of 1-2 links.
STAR_FAMILY: dict[str, list[list[float]]] = {
    "star3": [[0.5], [0.3, 0.2], [0.5]],
    "star4": [[0.3, 0.2], [0.5], [0.3, 0.2], [0.5]],
}


def arm_tips(
    q: torch.Tensor, lengths: torch.Tensor, real: torch.Tensor, base: torch.Tensor
) -> torch.Tensor:
    """Planar forward kinematics of arms rooted at ``base``, pointing radially at rest.

    Args:
        q, lengths: (B, L, K); real: (B, L, K) bool; base: (B, L, 2) (an arm based at the
            origin points along +x).
    Returns:
        (B, L, 2) arm tips.
    """
    zero = torch.zeros((), dtype=q.dtype)
    heading = torch.atan2(base[..., 1], base[..., 0])  # atan2(0, 0) = 0: +x
    ang = heading[..., None] + torch.cumsum(torch.where(real, q, zero), dim=-1)
    ln = torch.where(real, lengths, zero)
    return base + torch.stack([(ln * torch.cos(ang)).sum(-1), (ln * torch.sin(ang)).sum(-1)], -1)


def fingertip(
    q: torch.Tensor,
    lengths: torch.Tensor,
    real: torch.Tensor,
    base: torch.Tensor,
    n_limbs: torch.Tensor,
) -> torch.Tensor:
    """(B, 2) centroid of the real arms' tips (the tip itself for one arm)."""
    tips = arm_tips(q, lengths, real, base)
    limb_real = torch.arange(q.shape[1])[None] < n_limbs[:, None]
    tips = torch.where(limb_real[..., None], tips, torch.zeros((), dtype=tips.dtype))
    return tips.sum(1) / n_limbs[:, None].to(tips.dtype)


class ChainReacher:
    """Batched planar reacher family (see module docstring).

    Args:
        robots: name -> link lengths (one chain, depth 1) or name -> list of arms' link
            lengths (depth 2); every robot gets ``envs_per_robot`` worlds (robot-major).
        envs_per_robot: worlds per robot.
        episode_steps: time limit (truncation).
        dt, max_speed: joint update ``q += dt * max_speed * a``.
        ctrl_cost: weight of the mean squared action.
        sparse: sparse -1/0 reward.
        success_radius: distance counting as reached.
        terminate_on_success: end (terminated) an episode when reached.
        include_tip: observe ``tip - goal`` in ``external``.
        max_links: padding K (default: the family's longest arm); larger values let a policy
            built on this env meet bigger robots later.
        base_radius: distance of the arms' bases from the origin (depth 2).
        seed: initial seed of the env's generator.
    """

    autoreset_mode = "same-step"

    def __init__(
        self,
        robots: dict[str, Sequence] | None = None,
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
        base_radius: float = 0.1,
        seed: int = 0,
    ):
        robots = dict(DEFAULT_FAMILY if robots is None else robots)
        if not robots:
            raise ValueError("ChainReacher needs at least one robot")
        if envs_per_robot < 1:
            raise ValueError(f"envs_per_robot must be >= 1, got {envs_per_robot}")
        arms: dict[str, list[list[float]]] = {}
        nested = {name: bool(ls) and isinstance(ls[0], Sequence) for name, ls in robots.items()}
        if len(set(nested.values())) != 1:
            raise ValueError(
                "give every robot as one chain (list of lengths) or every robot as "
                "a list of arms, not a mix"
            )
        self.depth = 2 if next(iter(nested.values())) else 1
        for name, ls in robots.items():
            arms[name] = [list(a) for a in ls] if self.depth == 2 else [list(ls)]
            for a in arms[name]:
                if len(a) < 1 or any(x <= 0 for x in a):
                    raise ValueError(
                        f"robot {name!r}: every arm needs >= 1 link of positive length, got {ls}"
                    )
        kmax = max(len(a) for v in arms.values() for a in v)
        K = kmax if max_links is None else int(max_links)
        if K < kmax:
            raise ValueError(f"max_links={K} is below the longest arm's {kmax} links")
        L = max(len(v) for v in arms.values())
        self.robot_names = [n for n in arms for _ in range(envs_per_robot)]
        self.num_envs = B = len(self.robot_names)
        self.K, self.L = K, L
        self.n_links = torch.zeros(B, L, dtype=torch.long)
        self.lengths = torch.zeros(B, L, K)
        self.base = torch.zeros(B, L, 2)
        for b, name in enumerate(self.robot_names):
            n_arms = len(arms[name])
            for l, a in enumerate(arms[name]):
                self.n_links[b, l] = len(a)
                self.lengths[b, l, : len(a)] = torch.tensor(a, dtype=torch.float32)
                if self.depth == 2:
                    # arms ordered clockwise about +z, the first on +y (the paper's leg rule)
                    phi = math.pi / 2 - 2 * math.pi * l / n_arms
                    self.base[b, l] = base_radius * torch.tensor([math.cos(phi), math.sin(phi)])
        self.n_limbs = (self.n_links > 0).sum(1)
        self.n_act = self.n_links.sum(1)
        self.max_actuators = int(self.n_act.max())
        self.real = torch.arange(K)[None, None] < self.n_links[..., None]
        self.episode_steps, self.dt, self.max_speed = episode_steps, dt, max_speed
        self.ctrl_cost, self.sparse = ctrl_cost, sparse
        # the sparse -1/0 reward's bounds (DDPG+HER clips its TD target to what they allow)
        self.reward_range = (-1.0, 0.0) if sparse else None
        self.success_radius, self.terminate_on_success = success_radius, terminate_on_success
        self.include_tip = include_tip
        self.generator = torch.Generator().manual_seed(seed)
        self.q = torch.zeros(B, L, K)
        self.qdot = torch.zeros(B, L, K)
        self.goal = torch.zeros(B, 2)
        self.t = torch.zeros(B, dtype=torch.long)
        self._reset_rows(torch.ones(B, dtype=torch.bool))

    # -- internals -------------------------------------------------------------------------------
    def _tip_rows(self, q: torch.Tensor, rows: torch.Tensor | slice = slice(None)) -> torch.Tensor:
        return fingertip(
            q, self.lengths[rows], self.real[rows], self.base[rows], self.n_limbs[rows]
        )

    def _reset_rows(self, mask: torch.Tensor) -> None:
        rows = mask.nonzero().squeeze(-1)
        if rows.numel() == 0:
            return
        self.q[rows] = 0.0
        self.qdot[rows] = 0.0
        self.t[rows] = 0
        qg = (torch.rand(rows.numel(), self.L, self.K, generator=self.generator) * 2 - 1) * math.pi
        self.goal[rows] = self._tip_rows(qg, rows)

    def tip(self) -> torch.Tensor:
        """(num_envs, 2) current fingertips."""
        return self._tip_rows(self.q)

    def _obs(self) -> CascadeObs:
        B = self.num_envs
        zero = torch.zeros(())
        feats = torch.stack([self.q, self.qdot, self.lengths], dim=-1)
        link = torch.where(self.real[..., None], feats, zero)
        limb = self.base.clone() if self.depth == 2 else torch.zeros(B, self.L, 0)
        ext = [self.goal]
        if self.include_tip:
            ext.append(self.tip() - self.goal)
        return CascadeObs(
            link=link,
            n_links=self.n_links.clone(),
            limb=limb,
            n_limbs=self.n_limbs.clone(),
            external=torch.cat(ext, dim=-1),
            depth=self.depth,
        )

    # -- protocol --------------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> CascadeObs:
        """Reset every world; ``seed`` reseeds the env's generator."""
        if seed is not None:
            self.generator.manual_seed(int(seed))
        self._reset_rows(torch.ones(self.num_envs, dtype=torch.bool))
        return self._obs()

    def step(self, actions: torch.Tensor):
        """actions: (num_envs, max_actuators) in ``Robot.links`` order (arm by arm); entries
        past each robot's actuators are ignored."""
        B, A = self.num_envs, self.max_actuators
        if actions.shape != (B, A):
            raise ValueError(f"actions must be ({B}, {A}), got {tuple(actions.shape)}")
        a = actions_to_links(actions.detach().float().clamp(-1.0, 1.0), self.n_links, self.K)
        self.qdot = self.max_speed * a
        self.q = self.q + self.dt * self.qdot
        self.t += 1
        dist = torch.linalg.norm(self.tip() - self.goal, dim=-1)
        success = dist <= self.success_radius
        if self.sparse:
            reward = -(~success).float()
        else:
            reward = -dist - self.ctrl_cost * (a * a).sum((1, 2)) / self.n_act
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
        """Fingertip (B, 2) from the observation's joint angles, link lengths and arm bases."""
        K = obs.link.shape[2]
        real = torch.arange(K)[None, None] < obs.n_links[..., None]
        base = obs.limb if obs.depth == 2 else torch.zeros(obs.link.shape[:2] + (2,))
        return fingertip(obs.link[..., 0], obs.link[..., 2], real, base, obs.n_limbs)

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
        """Sparse reward (B,): -1 where the goal is not reached, 0 where it is."""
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


def evaluate(
    env, act_fn: Callable[[CascadeObs], torch.Tensor], episodes: int = 1, seed: int = 0
) -> float:
    """Mean undiscounted return over the first ``episodes`` episodes of every world, acting
    with ``act_fn(obs) -> actions``. Resets ``env``."""
    obs = env.reset(seed=seed)
    B = env.num_envs
    zero = torch.zeros((), dtype=torch.float64)
    ret = torch.zeros(B, dtype=torch.float64)
    done_count = torch.zeros(B, dtype=torch.long)
    total = torch.zeros(B, dtype=torch.float64)
    while bool((done_count < episodes).any()):
        obs, r, term, trunc, _ = env.step(act_fn(obs))
        active = done_count < episodes
        ret += torch.where(active, r.double(), zero)
        ended = term | trunc
        total += torch.where(ended & active, ret, zero)
        ret = torch.where(ended, torch.zeros_like(ret), ret)
        done_count += ended.long()
    return float(total.sum() / (B * episodes))


def random_policy_return(env, episodes: int = 1, seed: int = 0) -> float:
    """``evaluate`` with uniform random actions in [-1, 1] (a reference for thresholds)."""
    g = torch.Generator().manual_seed(seed)
    return evaluate(
        env,
        lambda obs: torch.rand(env.num_envs, env.max_actuators, generator=g) * 2 - 1,
        episodes,
        seed,
    )
