"""The family vector env: many robots x worlds stepped in one backend call, CascadeObs out.

Satisfies the env protocol of :mod:`casnet_warp.envs.protocol` (``reset(seed) -> CascadeObs``,
``step(actions (num_envs, max_actuators)) -> (obs, reward, terminated, truncated, info)``,
``num_envs``, ``max_actuators``, ``robot_names``, and for goal tasks ``achieved_goal``,
``desired_goal``, ``with_goal``, ``compute_reward``) with same-step autoreset (gymnasium 1.x
``AutoresetMode.SAME_STEP``): a world whose episode ends is reset inside the same ``step``;
the returned row is the new episode's first observation and ``info["final_obs"]`` holds the
ended episode's last one (``info["_final_obs"]`` marks the rows).

Randomness is per world: world ``w``, the ``k``-th world of robot ``name``, draws from
``numpy.random.Generator(PCG64(SeedSequence([seed, crc32(name), k])))``, reseeded by
``reset(seed)`` and advanced by each of its own episode resets. A world's episodes therefore
depend only on the seed, its robot and its replica index, not on which other robots share the
env: the single-robot env (:mod:`casnet_warp.envs.single`) is the replica-0 world of its robot,
and gives the same observations for the same seed.

Actions: ``(num_envs, max_actuators)``, row ``b`` uses its first ``nu[b]`` entries (the rest are
ignored, may be anything finite or not). A wrong shape or a NaN/inf among the used entries is
refused with a ValueError naming the expected shape or the offending (world, actuator) indices;
values outside ``ctrlrange`` are clamped to it, as MuJoCo does with ``ctrllimited``.
"""

from __future__ import annotations

import secrets
import zlib
from collections.abc import Sequence

import numpy as np
import torch
from gymnasium.vector import AutoresetMode

from casnet_warp.envs.tasks import (
    CrawlerTask,
    ManipulatorTask,
    ReacherTask,
    Task,
    crawler_reward,
    healthy_band,
    make_task,
    manipulator_reward,
    reacher_reward,
)
from casnet_warp.sim import default_backend, make_simulator
from casnet_warp.sim.base import Simulator, expand_worlds
from kinematics.cascade import CascadeObs
from kinematics.chains import FamilyKinematics
from kinematics.features import FeatureSet, ObsBuilder
from robots.model import Robot

__all__ = ["FamilyVecEnv", "world_rng"]

def world_rng(seed: int, robot_name: str, replica: int) -> np.random.Generator:
    """The generator of the ``replica``-th world of ``robot_name`` under ``seed``."""
    ss = np.random.SeedSequence([int(seed), zlib.crc32(robot_name.encode()), int(replica)])
    return np.random.Generator(np.random.PCG64(ss))


def _pcg_words(g: np.random.Generator) -> list[int]:
    st = g.bit_generator.state
    if st["bit_generator"] != "PCG64":
        raise ValueError(f"cannot save a {st['bit_generator']} generator")
    words = []
    for v in (st["state"]["state"], st["state"]["inc"]):
        words.extend((v >> (32 * i)) & 0xFFFFFFFF for i in range(4))
    return words + [int(st["has_uint32"]), int(st["uinteger"])]


def _pcg_from_words(words: list[int]) -> np.random.Generator:
    def join(ws):
        return sum(int(w) << (32 * i) for i, w in enumerate(ws))

    bg = np.random.PCG64()
    bg.state = {
        "bit_generator": "PCG64",
        "state": {"state": join(words[0:4]), "inc": join(words[4:8])},
        "has_uint32": int(words[8]),
        "uinteger": int(words[9]),
    }
    return np.random.Generator(bg)


def _resolve(robot: Robot | str) -> Robot:
    if isinstance(robot, Robot):
        return robot
    if isinstance(robot, str):
        from robots import registry

        return registry.get(robot)
    raise TypeError(f"robots must be Robot objects or registry names, got {type(robot).__name__}")


class FamilyVecEnv:
    """Vector env over a mixed family: ``worlds_per_robot`` worlds of each robot, robot-major.

    Args:
        robots: Robot objects or registry names, all of one family (or give ``family``).
        worlds_per_robot: worlds of each robot (int, or one per robot).
        backend: ``"warp"``, ``"mjwarp"`` or ``"mujoco"``; default
            :func:`casnet_warp.sim.default_backend` (``"mujoco"`` for robots with contact).
        features: feature-set name (``"paper"``, ``"rich"``) or a FeatureSet.
        task: a Task, or a dict of overrides of the family's default task.
        family: family whose task and features apply (default: the robots').
        seed: seed of the first ``reset()`` when it is called without one.
        autoreset: same-step autoreset (the protocol); ``False`` leaves ended worlds running
            until :meth:`reset` / :meth:`reset_worlds` (used by the single-robot env).
        sim: an existing Simulator over exactly these robots and worlds (else one is built).
        device, dtype: of the observations.
        sim_device: where the simulator this env builds runs (``make_simulator``'s
            ``device``; ``"cpu"`` unless given; MuJoCo C runs on the CPU only). Ignored with
            ``sim``.

    Attributes:
        num_envs, max_actuators, robot_names (per world), robots, world_robot (num_envs,),
        nu (num_envs,), builder (:class:`ObsBuilder`), kinematics (:class:`FamilyKinematics`),
        task, sim, goal (num_envs, G), elapsed (num_envs,) steps into the episode,
        failure_reward (num_envs,) the per-step reward a blown-up episode is scored with.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}
    autoreset_mode = "same-step"

    def __init__(
        self,
        robots: Sequence[Robot | str],
        worlds_per_robot: int | Sequence[int] = 1,
        *,
        backend: str | None = None,
        features: str | FeatureSet = "paper",
        task: Task | dict | None = None,
        family: str | None = None,
        seed: int | None = None,
        autoreset: bool = True,
        sim: Simulator | None = None,
        device: str | torch.device = "cpu",
        dtype: torch.dtype = torch.float32,
        sim_device: str = "cpu",
    ):
        self.robots = [_resolve(r) for r in robots]
        if not self.robots:
            raise ValueError("FamilyVecEnv needs at least one robot")
        if family is None:
            fams = sorted({r.family for r in self.robots})
            if len(fams) != 1:
                raise ValueError(f"robots of several families {fams}: pass family=...")
            family = fams[0]
        self.family = family
        if isinstance(task, Task):
            self.task = task
        else:
            self.task = make_task(family, **(task or {}))
        wr = expand_worlds(self.robots, worlds_per_robot)
        self.backend = backend or default_backend(self.robots)
        self.sim = sim if sim is not None else make_simulator(
            self.robots, worlds_per_robot, backend=self.backend, device=str(sim_device))
        if list(self.sim.world_robot.tolist()) != wr:
            raise ValueError("the simulator's world_robot does not match robots x worlds_per_robot")
        self.num_envs = len(wr)
        self.world_robot = torch.as_tensor(wr, dtype=torch.long)
        self.robot_names = [self.robots[i].name for i in wr]
        counts: dict[str, int] = {}
        self.replica = []
        for n in self.robot_names:
            self.replica.append(counts.get(n, 0))
            counts[n] = counts.get(n, 0) + 1
        self.device = torch.device(device)
        self.dtype = dtype
        self.kinematics = FamilyKinematics(self.robots, wr, dtype=dtype, device=self.device)
        self.builder = ObsBuilder(self.robots, wr, features, family=family,
                                  kinematics=self.kinematics, dtype=dtype, device=self.device)
        self.autoreset = bool(autoreset)
        self._default_seed = seed

        nu = torch.tensor([r.nu for r in self.robots], dtype=torch.long)[self.world_robot]
        self.nu = nu
        self.max_actuators = int(nu.max())
        a = self.max_actuators
        lo = torch.zeros(self.num_envs, a, dtype=torch.float64)
        hi = torch.zeros(self.num_envs, a, dtype=torch.float64)
        for w, ri in enumerate(wr):
            for j, lk in enumerate(self.robots[ri].links):
                lo[w, j], hi[w, j] = lk.actuator.ctrlrange
        self.ctrl_low, self.ctrl_high = lo, hi
        self._valid = torch.arange(a)[None, :] < nu[:, None]
        self.dt = torch.tensor(
            [r.options.timestep * r.options.frame_skip for r in self.robots], dtype=torch.float64
        )[self.world_robot]
        if isinstance(self.task, CrawlerTask):
            band = torch.tensor([healthy_band(r) for r in self.robots], dtype=torch.float64)
            self._z_lo, self._z_hi = band[self.world_robot, 0], band[self.world_robot, 1]
            self._n_legs = torch.tensor([r.n_legs for r in self.robots],
                                        dtype=torch.long)[self.world_robot]
        self.failure_reward = self._failure_rewards()
        self.goal_dim = self.task.goal_dim
        #: Bounds of every step's reward where the task fixes them (the manipulators' 0/1
        #: success reward), else None; DDPG+HER clips its TD target to the returns they allow.
        self.reward_range: tuple[float, float] | None = (
            (0.0, 1.0) if isinstance(self.task, ManipulatorTask) else None)
        self.goal = torch.zeros(self.num_envs, self.goal_dim, dtype=dtype)
        self.elapsed = torch.zeros(self.num_envs, dtype=torch.long)
        self.episode_return = torch.zeros(self.num_envs, dtype=torch.float64)
        self.rngs: list[np.random.Generator] | None = None
        self._last_obs: CascadeObs | None = None
        self._goal_kinematics: FamilyKinematics | None = None

    def _failure_rewards(self) -> torch.Tensor:
        """(num_envs,) float64 reward per remaining step of an episode whose simulation blew
        up: the reward's lower bound where the task has one, so that a blow-up never scores
        better than the worst the robot could do. Reacher: ``-2 R - ctrl_weight * mean(max
        ctrl^2)`` (tip and goal both lie within the reach R = link lengths + tip offset of the
        base); manipulator: 0 (no success); crawler: 0 (the episode ends as a fall does)."""
        out = torch.zeros(len(self.robots), dtype=torch.float64)
        if isinstance(self.task, ReacherTask):
            for i, r in enumerate(self.robots):
                reach = max(sum(lk.length for lk in limb.links) + limb.tip_offset
                            for limb in r.limbs)
                c2 = [max(lo * lo, hi * hi) for lk in r.links if lk.actuator is not None
                      for lo, hi in [lk.actuator.ctrlrange]]
                ctrl = sum(c2) / len(c2) if c2 else 0.0
                out[i] = -2.0 * reach - self.task.ctrl_weight * ctrl
        return out[self.world_robot]

    # --- seeding and resets --------------------------------------------------------------------
    def seed_worlds(self, seed: int) -> None:
        """Reseed every world's generator (see the module docstring)."""
        self.rngs = [world_rng(seed, n, k) for n, k in zip(self.robot_names, self.replica,
                                                           strict=True)]

    def _initial_rows(self, ids: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        nq, nv = self.sim.qpos.shape[1], self.sim.qvel.shape[1]
        qpos = torch.zeros(len(ids), nq, dtype=torch.float64)
        qvel = torch.zeros(len(ids), nv, dtype=torch.float64)
        qgoal = torch.zeros(len(ids), nq, dtype=torch.float64)
        for i, w in enumerate(ids.tolist()):
            robot = self.robots[int(self.world_robot[w])]
            rng = self.rngs[w]
            # Draw order per world (part of the seeding contract): goal, then start noise.
            qg = self.task.sample_goal_configuration(robot, rng) if self.goal_dim else None
            q, v = self.task.start_hinges(robot, rng)
            off = 0
            if robot.base.floating:
                for rows in (qpos, qgoal):
                    rows[i, :3] = torch.tensor(robot.base.pos, dtype=torch.float64)
                    rows[i, 3] = 1.0
                off = 7
            qpos[i, off: off + robot.dof] = torch.from_numpy(q)
            qvel[i, : v.shape[0]] = torch.from_numpy(v)
            if qg is not None:
                qgoal[i, off: off + robot.dof] = torch.from_numpy(qg)
        return qpos, qvel, qgoal

    def reset_worlds(self, mask: torch.Tensor) -> None:
        """Start new episodes in the worlds where ``mask`` (num_envs,) is true, drawing from
        their generators."""
        if self.rngs is None:
            self.seed_worlds(self._fresh_seed())
        mask = torch.as_tensor(mask, dtype=torch.bool)
        ids = torch.nonzero(mask).flatten().numpy()
        if len(ids) == 0:
            return
        qpos, qvel, qgoal = self._initial_rows(ids)
        if self.goal_dim:
            idx = torch.from_numpy(ids)
            if self._goal_kinematics is None:
                # float64, then rounded: a goal does not depend on which worlds reset with it
                self._goal_kinematics = FamilyKinematics(self.robots, self.world_robot,
                                                         dtype=torch.float64)
            fk = self._goal_kinematics.forward(qgoal, worlds=idx)
            self.goal[idx] = fk.tip_pos[:, 0, : self.goal_dim].to(self.goal.dtype).cpu()
        self.sim.reset(mask=mask, qpos=qpos, qvel=qvel)
        self.elapsed[mask] = 0
        self.episode_return[mask] = 0.0

    def _fresh_seed(self) -> int:
        if self._default_seed is not None:
            s, self._default_seed = self._default_seed, None
            return int(s)
        return secrets.randbits(63)

    def reset(self, seed: int | None = None) -> CascadeObs:
        """Reset every world; reseed them first when ``seed`` is given (or on the first call).

        Returns:
            CascadeObs of all worlds (num_envs rows)."""
        if seed is not None:
            self.seed_worlds(seed)
        elif self.rngs is None:
            self.seed_worlds(self._fresh_seed())
        self.reset_worlds(torch.ones(self.num_envs, dtype=torch.bool))
        obs = self._observe()
        self._last_obs = obs
        return obs

    # --- stepping ------------------------------------------------------------------------------
    def _observe(self, fk=None) -> CascadeObs:
        goal = self.goal if self.builder.features.needs_goal else None
        return self.builder.build(self.sim.qpos, self.sim.qvel, goal=goal, fk=fk,
                                  site_xpos=self.sim.site_xpos)

    def check_actions(self, actions) -> torch.Tensor:
        """Validated, clamped controls (num_envs, max_actuators) float64, padding zeroed."""
        a = torch.as_tensor(actions)
        shape = (self.num_envs, self.max_actuators)
        if tuple(a.shape) != shape:
            raise ValueError(
                f"actions must have shape {shape} (num_envs, max_actuators), got "
                f"{tuple(a.shape)}"
            )
        if not (a.dtype.is_floating_point or a.dtype in (torch.int32, torch.int64)):
            raise ValueError(f"actions must be real numbers, got dtype {a.dtype}")
        a = a.detach().to(device="cpu", dtype=torch.float64)
        bad = ~torch.isfinite(a) & self._valid
        if bool(bad.any()):
            idx = torch.nonzero(bad).tolist()
            shown = ", ".join(f"({w}, {j})" for w, j in idx[:10])
            more = f" and {len(idx) - 10} more" if len(idx) > 10 else ""
            raise ValueError(
                f"actions hold NaN or inf at (world, actuator) {shown}{more}; robots: "
                f"{sorted({self.robot_names[w] for w, _ in idx})}"
            )
        a = torch.where(self._valid, a, torch.zeros((), dtype=torch.float64))
        return torch.minimum(torch.maximum(a, self.ctrl_low), self.ctrl_high)

    def step(self, actions) -> tuple[CascadeObs, torch.Tensor, torch.Tensor, torch.Tensor, dict]:
        """One env step of every world (see the module docstring for autoreset).

        Returns:
            obs (CascadeObs), reward (num_envs,) float32, terminated (num_envs,) bool,
            truncated (num_envs,) bool, info dict of (num_envs, ...) tensors: the reward terms,
            ``episode_return``/``episode_length`` (valid where the episode ended),
            ``sim_error`` (worlds whose simulation blew up: the simulator froze them; they are
            terminated with :attr:`failure_reward` for every step they had left, robot names
            in ``robot_names``), for goal tasks
            ``achieved_goal``/``desired_goal``/``is_success`` of this transition, and on
            steps where episodes end ``final_obs``/``_final_obs``.
        """
        if self.rngs is None:
            raise RuntimeError("call reset() before step()")
        ctrl = self.check_actions(actions)
        crawler = isinstance(self.task, CrawlerTask)
        if crawler:
            y_before = self.sim.qpos[:, 1].detach().to(torch.float64).clone()
        self.sim.step(ctrl.to(self.sim.qpos.dtype))
        bad = torch.zeros(self.num_envs, dtype=torch.bool)
        for w, _ in self.sim.bad_worlds():
            bad[w] = True
        qpos = self.sim.qpos.detach().to(torch.float64)
        nu = self.nu
        info: dict = {}
        if isinstance(self.task, ReacherTask):
            tip = self.sim.site_xpos[:, 0, :2].detach().to(torch.float64)
            reward, terms = reacher_reward(tip, self.goal.to(torch.float64), ctrl, nu,
                                           self.task.ctrl_weight)
            terminated = torch.zeros(self.num_envs, dtype=torch.bool)
        elif crawler:
            reward, terms = crawler_reward(
                y_before, qpos[:, 1], qpos[:, 2], ctrl, nu, self.dt, self._z_lo, self._z_hi,
                self.task.forward_weight, self.task.survive_bonus, self.task.ctrl_weight,
                n_legs=self._n_legs,
            )
            terminated = (qpos[:, 2] < self._z_lo) & self.task.terminate_when_unhealthy
        elif isinstance(self.task, ManipulatorTask):
            tip = self.sim.site_xpos[:, 0, :3].detach().to(torch.float64)
            reward = manipulator_reward(tip, self.goal.to(torch.float64),
                                        self.task.distance_threshold)
            terms = {"distance": torch.linalg.vector_norm(tip - self.goal.to(tip), dim=-1)}
            terminated = torch.zeros(self.num_envs, dtype=torch.bool)
            info["achieved_goal"] = tip.to(self.dtype)
            info["desired_goal"] = self.goal.clone()
        else:
            raise TypeError(f"no step rule for task {type(self.task).__name__}")
        # A blown-up world ends its episode with the failure reward for every step it had
        # left (this one included): never a better return than the worst possible episode.
        left = (self.task.max_steps - self.elapsed).clamp(min=1).to(torch.float64)
        reward = torch.where(bad, (self.failure_reward * left).to(reward.dtype), reward)
        if "achieved_goal" in info:
            info["is_success"] = torch.where(bad, torch.zeros((), dtype=reward.dtype),
                                             reward).to(self.dtype)
        terminated = terminated | bad
        self.elapsed += 1
        truncated = (self.elapsed >= self.task.max_steps) & ~terminated
        self.episode_return += reward
        info.update({k: v.to(self.dtype) for k, v in terms.items()})
        info["sim_error"] = bad
        done = terminated | truncated
        info["episode_return"] = self.episode_return.to(self.dtype)
        info["episode_length"] = self.elapsed.clone()
        obs = self._observe()
        if self.autoreset and bool(done.any()):
            info["final_obs"] = obs
            info["_final_obs"] = done.clone()
            self.reset_worlds(done)
            obs = self._observe()
        self._last_obs = obs
        return obs, reward.to(torch.float32), terminated, truncated, info

    # --- goal-env protocol (HER) ------------------------------------------------------------
    def _ext_slice(self, name: str) -> slice:
        sl = self.builder.external_slices()
        if name not in sl:
            raise ValueError(
                f"the feature set has no external {name!r} (external: "
                f"{list(self.builder.features.external)})"
            )
        return sl[name]

    def achieved_goal(self, obs: CascadeObs) -> torch.Tensor:
        """(B, G) fingertip positions held in ``obs.external``."""
        return obs.external[:, self._ext_slice("fingertip")]

    def desired_goal(self, obs: CascadeObs) -> torch.Tensor:
        """(B, G) desired goals held in ``obs.external``."""
        return obs.external[:, self._ext_slice("goal")]

    def with_goal(self, obs: CascadeObs, goal: torch.Tensor) -> CascadeObs:
        """``obs`` with another desired goal (B, G)."""
        return self.builder.relabel(obs, goal)

    def compute_reward(self, achieved, desired, info: dict | None = None) -> torch.Tensor:
        """Vectorised task reward of (achieved, desired) goals (goal tasks only)."""
        if not isinstance(self.task, ManipulatorTask):
            raise ValueError(f"compute_reward needs a goal-conditioned task, not {self.family}")
        return self.task.compute_reward(torch.as_tensor(achieved), torch.as_tensor(desired),
                                        info)

    # --- checkpoint state (optional part of the protocol) --------------------------------------
    def get_state(self) -> dict[str, torch.Tensor]:
        """Everything a resumed run needs to continue these episodes: simulator ``qpos`` /
        ``qvel``, goals, step counters, returns and every world's generator state (PCG64,
        as (num_envs, 10) int64: state and increment in 32-bit words, then the cached
        32-bit draw). Restoring is exact for the contact-free backends; MuJoCo's contact
        solver warm start is not part of the state, so a crawler resumes up to solver
        tolerance."""
        if self.rngs is None:
            raise RuntimeError("call reset() before get_state()")
        rng = torch.tensor([_pcg_words(g) for g in self.rngs], dtype=torch.int64)
        return {
            "qpos": self.sim.qpos.detach().to(torch.float64).clone(),
            "qvel": self.sim.qvel.detach().to(torch.float64).clone(),
            "goal": self.goal.clone(),
            "elapsed": self.elapsed.clone(),
            "episode_return": self.episode_return.clone(),
            "rng": rng,
        }

    def set_state(self, state: dict[str, torch.Tensor]) -> None:
        """Restore what :meth:`get_state` returned (same robots and worlds)."""
        need = ("qpos", "qvel", "goal", "elapsed", "episode_return", "rng")
        missing = [k for k in need if k not in state]
        if missing:
            raise KeyError(f"env state lacks {missing}")
        if tuple(state["rng"].shape) != (self.num_envs, 10):
            raise ValueError(
                f"env state is for {state['rng'].shape[0]} worlds, this env has {self.num_envs}"
            )
        self.rngs = [_pcg_from_words(row) for row in state["rng"].tolist()]
        self.sim.reset(qpos=state["qpos"], qvel=state["qvel"])
        self.goal = state["goal"].to(self.dtype).clone()
        self.elapsed = state["elapsed"].to(torch.long).clone()
        self.episode_return = state["episode_return"].to(torch.float64).clone()
        self._last_obs = self._observe()

    # --- helpers -------------------------------------------------------------------------------
    def flat(self, obs: CascadeObs) -> torch.Tensor:
        """Flat per-world observations (num_envs, max flat_dim), see ObsBuilder.flatten."""
        return self.builder.flatten(obs)

    @property
    def last_obs(self) -> CascadeObs | None:
        return self._last_obs

    def close(self) -> None:
        close = getattr(self.sim, "close", None)
        if callable(close):
            close()
