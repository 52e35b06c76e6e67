"""Tasks of the three families: rewards, terminations, goals, episode lengths, start states.

Every function here is vectorised over a batch of worlds (torch, one row per world) and takes
plain tensors, so rewards can be checked against hand-computed values. Controls ``ctrl`` are
the clamped motor commands in [-1, 1] (``ctrlrange``); a motor's torque is ``gear * ctrl``, so
``ctrl`` is the torque normalised by the actuator's torque limit. The paper gives every reacher
and crawler actuator the same limit, so normalised and raw torque differ by one constant.

Normalisation per number of subsystems (the paper's "objective function design"): no reward
term sums over links or legs. Distances, speeds and the survival bonus are per robot; torque
penalties are means over the robot's actuators for reachers (mean of squares) and per leg for
crawlers (sum of squares over the number of legs, the authors' rule); the manipulator
reward is a per-robot success indicator. A robot with six links and one with two thus earn
comparable rewards for comparable behaviour.

Reacher (paper, appendix "Planar reachers"): ``r = -|fingertip - goal| - mean_j(ctrl_j^2)``
("negative sum of the distance between the robot's finger and the goal and squared average
torque per actuator"; the authors' code: ``-dist - sum(a^2) / n_links``). The distance is
measured in the plane after the step (the state the action led to; the authors' code measured
it before the step). 300 steps, no termination. Start: all hinges at 0, at rest. Goal: the
fingertip position of a configuration drawn uniformly within the joint ranges (first joint
unlimited: [-pi, pi)), as the authors' code does (it draws absolute link angles uniformly,
which differs only in the |q| > 3 rad band that the limited joints cannot reach), so every goal
is reachable; 2-D (x, y).

Crawler (paper, appendix "Crawling robots"; the authors' env ``Quadruped_10.py`` and its
siblings): ``r = w_fwd * v_y + b * [z_lo <= z <= z_hi] - w_ctrl * sum_j(ctrl_j^2) / n_legs``
with ``v_y`` the torso's average +y velocity over the env step ((y_after - y_before) /
(timestep * frame_skip); the authors' ``speed * cos(angle to the goal [0, 1])`` is the same
number), ``z`` the torso height after the step, ``b = 1`` the survival bonus, ``w_fwd = 2``
and ``w_ctrl = 0.5`` (the authors' weights; their control cost divides the sum of squares by
the number of legs, not of actuators). The band is ``z_lo = robot.tags["healthy_min_z"]``
(the authors' 0.2 m; also the default) and ``z_hi = robot.tags.get("healthy_max_z", inf)``
(the authors have no upper bound). 512 steps (the paper's episodes "last 512 time-steps";
the authors' trainers run 1,000), no termination: the authors end an episode when
``z < 0.2``, but their torsos (a sphere of radius 0.25, a box of half height 0.07 whose legs
hold it up) hardly ever get there, and a torso outside the band earns 0 in either rule;
``terminate_when_unhealthy=True`` gives the authors' ending. Start: torso at
``Robot.base.pos`` upright (z = 0.75 for the paper's crawlers), hinges at 0 as the authors
start them, not clipped into their ranges (``clip_start=False``): the ankles start 10 deg
outside theirs and the limit kicks them in; in the authors' Ant and here that swings the legs
down and the robot lands standing, the torso near 0.62 m. Plus uniform noise of
+-``reset_noise`` rad on the hinges and ``reset_noise`` * N(0, 1) on every velocity
(gymnasium Ant's scheme, without moving the torso; the authors' env starts without noise).

Manipulator (paper: "sparse reward setting of +1 reward for reaching the goal and 0
otherwise"): ``r = 1[|fingertip - goal| < 0.05 m]`` (the authors' distance threshold), 50 steps,
no termination on success (hindsight relabelling needs whole episodes; the authors' code
reports success as "done" but its training loop runs the 50 steps). Goal: the fingertip of a
configuration uniform within the joint ranges (reachable by construction), 3-D. Start: hinges
at 0, at rest. :meth:`ManipulatorTask.compute_reward` is the vectorised reward for HER.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from robots.model import Robot

__all__ = [
    "Task",
    "ReacherTask",
    "CrawlerTask",
    "ManipulatorTask",
    "make_task",
    "reacher_reward",
    "crawler_reward",
    "manipulator_reward",
    "healthy_band",
]

DEFAULT_HEALTHY_MIN_Z = 0.2
DEFAULT_HEALTHY_MAX_Z = math.inf


def _mean_over_actuators(x: torch.Tensor, nu: torch.Tensor) -> torch.Tensor:
    """Mean of x (B, nu_max) over each row's first nu[b] entries (padding ignored)."""
    valid = torch.arange(x.shape[1], device=x.device)[None, :] < nu[:, None]
    return (x * valid).sum(1) / nu.clamp_min(1).to(x.dtype)


def reacher_reward(
    fingertip: torch.Tensor, goal: torch.Tensor, ctrl: torch.Tensor, nu: torch.Tensor,
    ctrl_weight: float = 1.0,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Reacher reward (B,) and its terms.

    Args:
        fingertip: (B, 2) fingertip (x, y) after the step.
        goal: (B, 2) goal (x, y).
        ctrl: (B, nu_max) clamped controls of the step (padding ignored).
        nu: (B,) actuators per world.
    """
    dist = torch.linalg.vector_norm(fingertip - goal, dim=-1)
    ctrl_cost = _mean_over_actuators(ctrl * ctrl, nu)
    reward = -dist - ctrl_weight * ctrl_cost
    return reward, {"distance": dist, "ctrl_cost": ctrl_cost}


def crawler_reward(
    y_before: torch.Tensor, y_after: torch.Tensor, z_after: torch.Tensor, ctrl: torch.Tensor,
    nu: torch.Tensor, dt: torch.Tensor, z_lo: torch.Tensor, z_hi: torch.Tensor,
    forward_weight: float = 2.0, survive_bonus: float = 1.0, ctrl_weight: float = 0.5,
    *, n_legs: torch.Tensor,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Crawler reward (B,) and its terms (see the module docstring).

    Args:
        y_before, y_after: (B,) torso y before / after the env step, m.
        z_after: (B,) torso height after the step, m.
        ctrl: (B, nu_max) clamped controls; nu: (B,) actuators per world (padding ignored).
        dt: (B,) env-step duration (timestep * frame_skip), s.
        z_lo, z_hi: (B,) survival band of the torso height, m.
        n_legs: (B,) legs per world (the control cost is ``sum(ctrl^2) / n_legs``).
    """
    speed = (y_after - y_before) / dt
    healthy = (z_after >= z_lo) & (z_after <= z_hi)
    valid = torch.arange(ctrl.shape[1], device=ctrl.device)[None, :] < nu[:, None]
    cost = ((ctrl * ctrl) * valid).sum(1) / n_legs.clamp_min(1).to(ctrl.dtype)
    survive = survive_bonus * healthy.to(speed.dtype)
    reward = forward_weight * speed + survive - ctrl_weight * cost
    return reward, {"forward_speed": speed, "survive": survive, "ctrl_cost": cost}


def manipulator_reward(
    achieved: torch.Tensor | np.ndarray, desired: torch.Tensor | np.ndarray,
    threshold: float = 0.05,
):
    """Sparse goal reward: 1 where |achieved - desired| < threshold, else 0; shape (...,).

    Works on torch tensors (returns a tensor of achieved's dtype) and numpy arrays (returns
    float32), any leading shape, as hindsight relabelling calls it on batches."""
    if isinstance(achieved, torch.Tensor):
        d = torch.linalg.vector_norm(achieved - torch.as_tensor(desired).to(achieved), dim=-1)
        return (d < threshold).to(achieved.dtype)
    a = np.asarray(achieved, dtype=np.float64)
    d = np.linalg.norm(a - np.asarray(desired, dtype=np.float64), axis=-1)
    return (d < threshold).astype(np.float32)


def healthy_band(robot: Robot) -> tuple[float, float]:
    """The crawler survival band (z_lo, z_hi) of the torso height, m."""
    lo = float(robot.tags.get("healthy_min_z", DEFAULT_HEALTHY_MIN_Z))
    hi = float(robot.tags.get("healthy_max_z", DEFAULT_HEALTHY_MAX_Z))
    if not lo < hi:
        raise ValueError(f"robot {robot.name!r}: healthy band [{lo}, {hi}] is empty")
    return lo, hi


@dataclass(frozen=True)
class Task:
    """What a family's episode is: length, goal, start state, reward and termination.

    Attributes:
        family: ``"reacher"``, ``"crawler"`` or ``"manipulator"``.
        max_steps: episode length (truncation), env steps.
        goal_dim: G, 0 when the task has no goal.
        reset_noise: scale of the start-state noise (see the module docstring).
        clip_start: whether start hinge angles are clipped into the joint ranges (else a
            hinge may start outside its range and the limit pushes it in, as in the authors'
            crawler envs).
    """

    family: str = ""
    max_steps: int = 1
    goal_dim: int = 0
    reset_noise: float = 0.0
    clip_start: bool = True

    def start_bounds(self, robot: Robot) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) (dof,) the start hinge angles are clipped to (+-inf: not clipped)."""
        if not self.clip_start:
            return np.full(robot.dof, -np.inf), np.full(robot.dof, np.inf)
        lo = np.array([lk.joint.range[0] if lk.joint.limited else -np.inf for lk in robot.links])
        hi = np.array([lk.joint.range[1] if lk.joint.limited else np.inf for lk in robot.links])
        return lo, hi

    def start_hinges(self, robot: Robot, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Start hinge angles (dof,) and velocities (nv,) (nv includes a free joint's 6)."""
        lo, hi = self.start_bounds(robot)
        q = np.clip(np.zeros(robot.dof), lo, hi)
        nv = robot.dof + (6 if robot.base.floating else 0)
        v = np.zeros(nv)
        if self.reset_noise > 0:
            q = np.clip(q + rng.uniform(-self.reset_noise, self.reset_noise, robot.dof), lo, hi)
            v = v + self.reset_noise * rng.standard_normal(nv)
        return q, v

    def sample_goal_configuration(self, robot: Robot, rng: np.random.Generator) -> np.ndarray:
        """Hinge angles (dof,) whose fingertip is the goal: uniform within the joint ranges,
        [-pi, pi) for an unlimited joint."""
        lo = np.array([lk.joint.range[0] if lk.joint.limited else -math.pi for lk in robot.links])
        hi = np.array([lk.joint.range[1] if lk.joint.limited else math.pi for lk in robot.links])
        return lo + (hi - lo) * rng.random(robot.dof)


@dataclass(frozen=True)
class ReacherTask(Task):
    family: str = "reacher"
    max_steps: int = 300
    goal_dim: int = 2
    ctrl_weight: float = 1.0


@dataclass(frozen=True)
class CrawlerTask(Task):
    family: str = "crawler"
    max_steps: int = 512
    goal_dim: int = 0
    reset_noise: float = 0.1
    clip_start: bool = False
    forward_weight: float = 2.0
    survive_bonus: float = 1.0
    ctrl_weight: float = 0.5
    terminate_when_unhealthy: bool = False


@dataclass(frozen=True)
class ManipulatorTask(Task):
    family: str = "manipulator"
    max_steps: int = 50
    goal_dim: int = 3
    distance_threshold: float = 0.05

    def compute_reward(self, achieved_goal, desired_goal, info=None):
        """Vectorised sparse reward for HER (numpy or torch, any leading shape)."""
        return manipulator_reward(achieved_goal, desired_goal, self.distance_threshold)


_TASKS = {"reacher": ReacherTask, "crawler": CrawlerTask, "manipulator": ManipulatorTask}


def make_task(family: str, **overrides) -> Task:
    """The default task of a family, with field overrides (e.g. ``max_steps=100``)."""
    if family not in _TASKS:
        raise KeyError(f"no task for family {family!r}; known: {', '.join(_TASKS)}")
    task = _TASKS[family](**overrides)
    if task.max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {task.max_steps}")
    return task
