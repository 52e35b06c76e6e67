"""A gymnasium env per robot (``"casnet_warp/<robot name>"``), on top of the family vector env.

:class:`CasnetEnv` is the replica-0 world of a one-robot :class:`~casnet_warp.envs.vector.
FamilyVecEnv` without autoreset, so its observations equal the vector env's for that robot
under the same seed, and every number (physics, rewards, goals) comes from the same code.

Spaces: action ``Box(-1, 1, (nu,), float32)`` (the MJCF ``ctrlrange``; values outside are
clamped, NaN/inf and wrong shapes are refused with a ValueError). Observation: a flat
``Box(-inf, inf, (D,), float32)`` (``ObsBuilder.flatten``: external features, then per limb its
limb features and its links' features, base to tip), or for goal-conditioned tasks
(manipulators, default) a ``Dict`` with ``observation`` (the flat vector without the
goal-dependent external columns), ``achieved_goal`` (fingertip, (G,)) and ``desired_goal``
((G,)), the layout Stable-Baselines3's HER expects, with a vectorised :meth:`compute_reward`.
CASNET reads :meth:`cascade_obs` (a one-row CascadeObs).

Speed (``fast=True``, the default): one world needs none of the batched machinery, so
:meth:`CasnetEnv.step` does the vector env's step for its one row in numpy (control clamping,
reward, termination; the observation is one gather from a buffer holding the static features,
filled once, and slots the step writes the state into) and calls the simulator directly; on the
``mujoco`` backend the simulator is :class:`~casnet_warp.sim.mujoco_backend.MujocoWorld`
(``mj_step`` with the frame skip on one ``MjData``, no thread pool; bit-identical to
``MujocoSimulator``). :meth:`CasnetEnv.reset` is ``FamilyVecEnv.reset_worlds`` for the one world
in numpy: the same draws from the world's generator in the same order, the same start rows,
the goal's forward kinematics along the base-to-fingertip frames with the same float64
operations in the same order as ``FamilyKinematics.forward`` (bit-identical), and the
simulator's ``reset_row``. Observations, goals, terminations and truncations equal the
vector-env path (``fast=False``) exactly; rewards and the info terms are the same float64
formulas summed in another order, so they can differ in the last bit of a float64 before the
rounding to float32 (``tests/test_single_fast.py`` checks both paths step by step and over many
resets; ``benchmarks/single_env.py`` measures them against gymnasium's MuJoCo envs). Feature
sets with forward-kinematics features (``link_end``, limb ``tip``) build their observation
through the vector env's ``ObsBuilder`` on the fast path too; a task that overrides
``start_hinges`` or ``sample_goal_configuration`` has them called.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from casnet_warp.envs.tasks import CrawlerTask, ManipulatorTask, ReacherTask, Task
from casnet_warp.envs.vector import FamilyVecEnv, _resolve
from casnet_warp.sim import default_backend
from kinematics.cascade import CascadeObs
from kinematics.chains import FamilyKinematics
from kinematics.features import FeatureSet
from robots.model import Robot

# Features the fast path writes itself (the rest of a flat observation is static).
_FAST_LINK = {"qpos", "qvel", "sincos", "length", "range", "axis", "axis_local", "damping",
              "frictionloss", "armature", "gear", "damping_norm", "frictionloss_norm",
              "gear_norm"}
_FAST_LIMB = {"base_loc", "base_loc3"}

__all__ = ["CasnetEnv"]


def _rot_rot(a: list, b: list) -> list:
    """``a @ b`` of two 3x3 float64 matrices (row lists), summed as torch's small-matrix
    ``bmm`` kernel sums (k = 0, 1, 2 in turn, separate multiply and add)."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return [
        [a0[0] * b0[0] + a0[1] * b1[0] + a0[2] * b2[0], a0[0] * b0[1] + a0[1] * b1[1]
         + a0[2] * b2[1], a0[0] * b0[2] + a0[1] * b1[2] + a0[2] * b2[2]],
        [a1[0] * b0[0] + a1[1] * b1[0] + a1[2] * b2[0], a1[0] * b0[1] + a1[1] * b1[1]
         + a1[2] * b2[1], a1[0] * b0[2] + a1[1] * b1[2] + a1[2] * b2[2]],
        [a2[0] * b0[0] + a2[1] * b1[0] + a2[2] * b2[0], a2[0] * b0[1] + a2[1] * b1[1]
         + a2[2] * b2[1], a2[0] * b0[2] + a2[1] * b1[2] + a2[2] * b2[2]],
    ]


def _rot_vec(a: list, v: list) -> list:
    """``a @ v`` of a 3x3 matrix and a 3-vector (lists), summed as :func:`_rot_rot`."""
    return [a[0][0] * v[0] + a[0][1] * v[1] + a[0][2] * v[2],
            a[1][0] * v[0] + a[1][1] * v[1] + a[1][2] * v[2],
            a[2][0] * v[0] + a[2][1] * v[1] + a[2][2] * v[2]]


class CasnetEnv(gym.Env):
    """One robot of a paper family (or a user's robot) as a gymnasium env.

    Args:
        robot: a registry name (``"Reacher-v21"``) or a Robot.
        backend: simulator backend (default per family, see ``FamilyVecEnv``).
        features: feature-set name or FeatureSet.
        task: a Task or overrides of the family's default task (e.g. ``{"max_steps": 100}``).
        family: family whose task/features apply (for a user's robot of family ``"custom"``).
        goal_conditioned: Dict observations (default: True for goal tasks with a fingertip
            feature, i.e. manipulators).
        render_mode: only ``None`` (no rendering).
        fast: step the one world directly (see the module docstring); ``False`` steps it
            through the one-world vector env (the reference the fast path is tested against).
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        robot: str | Robot,
        *,
        backend: str | None = None,
        features: str | FeatureSet = "paper",
        task: Task | dict | None = None,
        family: str | None = None,
        goal_conditioned: bool | None = None,
        render_mode: str | None = None,
        fast: bool = True,
    ):
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r} is not supported (only None)")
        self.render_mode = None
        sim = None
        if fast:
            r = _resolve(robot)
            if (backend or default_backend([r])) == "mujoco":
                from casnet_warp.sim.mujoco_backend import MujocoWorld

                sim = MujocoWorld(r)
        self._vec = FamilyVecEnv([robot], 1, backend=backend, features=features, task=task,
                                 family=family, autoreset=False, sim=sim)
        self.robot = self._vec.robots[0]
        self.task = self._vec.task
        self.builder = self._vec.builder
        self.nu = self.robot.nu
        self._action_shape = (self.nu,)
        self.action_space = spaces.Box(-1.0, 1.0, (self.nu,), dtype=np.float32)
        lo = np.array([lk.actuator.ctrlrange[0] for lk in self.robot.links], dtype=np.float32)
        hi = np.array([lk.actuator.ctrlrange[1] for lk in self.robot.links], dtype=np.float32)
        if not (np.all(lo == -1.0) and np.all(hi == 1.0)):
            self.action_space = spaces.Box(lo, hi, dtype=np.float32)
        self.flat_dim = int(self.builder.flat_dim[0])
        sl = self.builder.external_slices()
        has_goal = isinstance(self.task, ManipulatorTask) and "fingertip" in sl and "goal" in sl
        if goal_conditioned is None:
            goal_conditioned = has_goal
        if goal_conditioned and not has_goal:
            raise ValueError(
                "goal_conditioned observations need a goal task whose features hold 'goal' "
                "and 'fingertip'"
            )
        self.goal_conditioned = bool(goal_conditioned)
        if self.goal_conditioned:
            drop = set()
            for n in ("goal", "goal_delta"):
                if n in sl:
                    drop.update(range(sl[n].start, sl[n].stop))
            self._obs_cols = np.array([i for i in range(self.flat_dim) if i not in drop])
            self._tip = sl["fingertip"]
            self._goal = sl["goal"]
            g = self.task.goal_dim
            inf = np.float32(np.inf)
            self.observation_space = spaces.Dict({
                "observation": spaces.Box(-inf, inf, (len(self._obs_cols),), np.float32),
                "achieved_goal": spaces.Box(-inf, inf, (g,), np.float32),
                "desired_goal": spaces.Box(-inf, inf, (g,), np.float32),
            })
        else:
            self.observation_space = spaces.Box(-np.inf, np.inf, (self.flat_dim,), np.float32)
        self._obs: CascadeObs | None = None
        self._started = False
        self.fast = bool(fast)
        if self.fast:
            self._compile_fast()

    # --- the fast path ---------------------------------------------------------------------------
    def _compile_fast(self) -> None:
        vec, b, sim = self._vec, self.builder, self._vec.sim
        fs = b.features
        self._flat_fast = set(fs.link) <= _FAST_LINK and set(fs.limb) <= _FAST_LIMB
        self._lo = vec.ctrl_low[0, : self.nu].numpy().copy()
        self._hi = vec.ctrl_high[0, : self.nu].numpy().copy()
        self._nu_max = vec.max_actuators
        self._dt = float(vec.dt[0])
        if isinstance(self.task, CrawlerTask):
            self._z_lo, self._z_hi = float(vec._z_lo[0]), float(vec._z_hi[0])
            self._n_legs = int(vec._n_legs[0])
        self._step_row = getattr(sim, "step_row", None)
        self._ctrl_buf = torch.zeros(1, self._nu_max, dtype=sim.qpos.dtype)
        self._ctrl_np = self._ctrl_buf.numpy()
        # numpy views of the simulator's state (its tensors live as long as it does)
        self._qpos_np = sim.qpos.detach().numpy()
        self._qvel_np = sim.qvel.detach().numpy()
        self._site_np = sim.site_xpos.detach().numpy()
        self._vec_views: tuple = ()
        self._kind = ("reacher" if isinstance(self.task, ReacherTask) else
                      "crawler" if isinstance(self.task, CrawlerTask) else
                      "manipulator" if isinstance(self.task, ManipulatorTask) else None)
        self._compile_reset()
        if not self._flat_fast:
            return
        # Static features from the builder itself, in a buffer followed by slots for the
        # state-dependent ones; an observation is one gather from it.
        nq, nv = sim.qpos.shape[1], sim.qvel.shape[1]
        z = b.build(torch.zeros(1, nq), torch.zeros(1, nv),
                    goal=torch.zeros(1, b.goal_dim) if fs.needs_goal else None,
                    site_xpos=torch.zeros(1, b.max_limbs, 3))
        template = b.flatten(z)[0, : self.flat_dim].numpy().astype(np.float32)
        lay = {k: (p.numpy(), c.numpy()) for k, (p, c) in b.flat_layout(0).items()}
        n = self.flat_dim
        index = np.arange(n)
        self._q_slot = slice(n, n + nq)
        self._v_slot = slice(n + nq, n + nq + nv)
        if "qpos" in lay:
            index[lay["qpos"][0]] = n + lay["qpos"][1]
        if "qvel" in lay:
            index[lay["qvel"][0]] = n + nq + lay["qvel"][1]
        end = n + nq + nv
        self._trig = None
        if "sin" in lay:
            (ps, cs), (pc, cc) = lay["sin"], lay["cos"]
            self._trig = (cs, slice(end, end + len(cs)), cc,
                          slice(end + len(cs), end + len(cs) + len(cc)))
            index[ps] = np.arange(end, end + len(cs))
            index[pc] = np.arange(end + len(cs), end + len(cs) + len(cc))
            end += len(cs) + len(cc)
        sl = b.external_slices()
        g = b.goal_dim
        floating = np.float32(float(self.robot.base.floating))
        ext = []  # (buffer slot, function of (qpos32, qvel32, goal32, tip32))
        for name, part in sl.items():
            if name == "goal":
                fn = lambda q, v, goal, tip: goal  # noqa: E731
            elif name == "fingertip":
                fn = lambda q, v, goal, tip: tip[:g]  # noqa: E731
            elif name == "goal_delta":
                fn = lambda q, v, goal, tip: goal - tip[:g]  # noqa: E731
            elif name == "torso_height":
                fn = lambda q, v, goal, tip: q[2:3] * floating  # noqa: E731
            elif name == "torso_quat":
                fn = lambda q, v, goal, tip: q[3:7] * floating  # noqa: E731
            elif name == "torso_linvel":
                fn = lambda q, v, goal, tip: v[0:3] * floating  # noqa: E731
            elif name == "torso_angvel":
                fn = lambda q, v, goal, tip: v[3:6] * floating  # noqa: E731
            else:
                continue  # static
            width = part.stop - part.start
            index[part] = np.arange(end, end + width)
            ext.append((slice(end, end + width), fn))
            end += width
        self._ext_fill = ext
        self._buf = np.zeros(end, dtype=np.float32)
        self._buf[:n] = template
        self._index = index
        if self.goal_conditioned:
            self._gathers = (index[self._obs_cols], index[self._tip], index[self._goal])

    def _compile_reset(self) -> None:
        """What :meth:`_fast_reset` needs: the start rows, the draw bounds (as the task's
        ``start_hinges``/``sample_goal_configuration`` build them per call) and the goal's
        forward-kinematics chain (the frames from the base to the first limb's tip)."""
        vec, robot, task, sim = self._vec, self.robot, self.task, self._vec.sim
        self._reset_row = getattr(sim, "reset_row", None)
        self._mask1 = torch.ones(1, dtype=torch.bool)
        nq, nv = sim.qpos.shape[1], sim.qvel.shape[1]
        floating = bool(robot.base.floating)
        self._qpos0 = np.zeros(nq)
        if floating:
            self._qpos0[:3] = robot.base.pos
            self._qpos0[3] = 1.0
        self._qvel_width = nv
        self._hinge_off = 7 if floating else 0
        cls = type(task)
        self._own_draws = (cls.start_hinges is Task.start_hinges
                           and cls.sample_goal_configuration is Task.sample_goal_configuration)
        links = robot.links
        self._start_lo, self._start_hi = task.start_bounds(robot)
        self._start_q = np.clip(np.zeros(robot.dof), self._start_lo, self._start_hi)
        self._start_nv = robot.dof + (6 if floating else 0)
        glo = np.array([lk.joint.range[0] if lk.joint.limited else -math.pi for lk in links])
        ghi = np.array([lk.joint.range[1] if lk.joint.limited else math.pi for lk in links])
        self._goal_lo, self._goal_span = glo, ghi - glo
        self._goal_chain = None
        if not vec.goal_dim:
            return
        gk = vec._goal_kinematics
        if gk is None:
            # the vector env's own goal kinematics (float64, built as in its reset_worlds)
            gk = FamilyKinematics(vec.robots, vec.world_robot, dtype=torch.float64)
            vec._goal_kinematics = gk
        if floating:
            return  # goals through the vector env's kinematics
        # FamilyKinematics.forward of one fixed-base world, for its tip frame only: the same
        # float64 operations in the same order (the plan's static matrices, torch's sin/cos
        # of the whole frame vector), rounded to the goal's float32 as there.
        plan = gk._plan(gk.world_robot)
        scratch = gk.n_frames_max
        parent = gk.parent[0].tolist()
        path, f = [], int(gk.tip_frame[0, 0])
        while f != scratch:
            path.append(f)
            f = parent[f]
        path.reverse()
        qcol = plan["qcol"][0].numpy()
        cols = np.where(qcol < 0, nq, qcol)  # column nq of the padded row is zero
        self._goal_chain = (
            cols, np.array(path),
            plan["static_rot"].numpy()[path], plan["srot_k"].numpy()[path],
            plan["srot_kk"].numpy()[path], plan["static_pos"].numpy()[path, :, 0].tolist(),
            plan["fixed_pos"][0].tolist(),
        )

    def _goal_of(self, qrow: np.ndarray) -> np.ndarray:
        """The goal (G,) float32 of the padded goal configuration ``qrow`` (nq,) float64."""
        vec = self._vec
        g = vec.goal_dim
        if self._goal_chain is None:
            fk = vec._goal_kinematics.forward(torch.from_numpy(qrow)[None],
                                              worlds=torch.zeros(1, dtype=torch.long))
            return fk.tip_pos[0, 0, :g].to(torch.float32).numpy()
        cols, path, srot, srk, srkk, spos, bpos = self._goal_chain
        theta = torch.from_numpy(np.append(qrow, 0.0)[cols])
        sn = torch.sin(theta).numpy()[path]
        cs = (1 - torch.cos(theta)).numpy()[path]
        lrot = (srot + sn[:, None, None] * srk + cs[:, None, None] * srkk).tolist()
        rot = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]  # the fixed base
        d = _rot_vec(rot, spos[0])
        pos = [bpos[0] + d[0], bpos[1] + d[1], bpos[2] + d[2]]
        rot = _rot_rot(rot, lrot[0])
        for i in range(1, len(path)):
            d = _rot_vec(rot, spos[i])
            pos = [pos[0] + d[0], pos[1] + d[1], pos[2] + d[2]]
            rot = _rot_rot(rot, lrot[i])
        return np.array(pos[:g], dtype=np.float32)

    def _fast_reset(self) -> None:
        """``FamilyVecEnv.reset_worlds`` of the one world, in numpy: the same draws from the
        world's generator in the same order (goal, then start noise), the same start rows and
        goal, the simulator reset directly."""
        vec, robot, task = self._vec, self.robot, self.task
        if vec.rngs is None:
            vec.seed_worlds(vec._fresh_seed())
        rng = vec.rngs[0]
        dof = robot.dof
        if self._own_draws:
            qg = self._goal_lo + self._goal_span * rng.random(dof) if vec.goal_dim else None
            q = self._start_q
            v = np.zeros(self._start_nv)
            n = task.reset_noise
            if n > 0:
                q = np.clip(q + rng.uniform(-n, n, dof), self._start_lo, self._start_hi)
                v = v + n * rng.standard_normal(self._start_nv)
        else:
            qg = task.sample_goal_configuration(robot, rng) if vec.goal_dim else None
            q, v = task.start_hinges(robot, rng)
        off = self._hinge_off
        qpos = self._qpos0.copy()
        qpos[off: off + dof] = q
        qvel = np.zeros(self._qvel_width)
        qvel[: v.shape[0]] = v
        goal, elapsed, ret = self._views()
        if qg is not None:
            qrow = self._qpos0.copy()
            qrow[off: off + dof] = qg
            goal[:] = self._goal_of(qrow)
        if self._reset_row is not None:
            self._reset_row(qpos, qvel)
        else:
            vec.sim.reset(mask=self._mask1, qpos=torch.from_numpy(qpos)[None],
                          qvel=torch.from_numpy(qvel)[None])
        elapsed[0] = 0
        ret[0] = 0.0

    def _views(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """numpy views (goal (G,), elapsed (1,), episode_return (1,)) of the vector env's
        tensors, renewed when it replaced them (``set_state``)."""
        vec = self._vec
        v = self._vec_views
        if not v or v[0] is not vec.goal or v[1] is not vec.elapsed or \
                v[2] is not vec.episode_return:
            v = (vec.goal, vec.elapsed, vec.episode_return, vec.goal.numpy()[0],
                 vec.elapsed.numpy(), vec.episode_return.numpy())
            self._vec_views = v
        return v[3], v[4], v[5]

    def _fast_obs(self):
        """The observation (of the observation space) of the current state."""
        if not self._flat_fast:
            return self._split(self._flat_of(self.cascade_obs()))
        buf = self._buf
        buf[self._q_slot] = self._qpos_np[0]  # rounded to float32 as astype does
        buf[self._v_slot] = self._qvel_np[0]
        q = buf[self._q_slot]
        trig = self._trig
        if trig is not None:
            cs, ss, cc, sc = trig
            buf[ss] = np.sin(q[cs])
            buf[sc] = np.cos(q[cc])
        if self._ext_fill:
            v = buf[self._v_slot]
            tip = self._site_np[0, 0].astype(np.float32)
            goal = self._views()[0]
            for slot, fn in self._ext_fill:
                buf[slot] = fn(q, v, goal, tip)
        if self.goal_conditioned:
            io, it, ig = self._gathers
            return {"observation": buf[io], "achieved_goal": buf[it], "desired_goal": buf[ig]}
        return buf[self._index]

    def _fast_step(self, a: np.ndarray):
        """:meth:`step` on the fast path; ``a`` (nu,) finite float64, this env's own copy
        (clamped in place)."""
        task = self.task
        kind = self._kind
        ctrl = np.minimum(np.maximum(a, self._lo, out=a), self._hi, out=a)
        qpos = self._qpos_np[0]
        if kind == "crawler":
            y_before = float(qpos[1])
        if self._step_row is not None:
            bad = self._step_row(ctrl)
        else:
            self._ctrl_np[0, : self.nu] = ctrl
            self._vec.sim.step(self._ctrl_buf)
            bad = bool(self._vec.sim.bad_worlds())
        goal, elapsed, ret = self._views()
        info: dict[str, Any] = {}
        cc = float(ctrl @ ctrl) / self.nu
        f32 = np.float32
        if kind == "reacher":
            tx, ty = self._site_np[0, 0, :2].tolist()
            gx, gy = goal.tolist()
            dx, dy = tx - gx, ty - gy
            dist = math.sqrt(dx * dx + dy * dy)
            reward = -dist - task.ctrl_weight * cc
            info["distance"] = float(f32(dist))
            info["ctrl_cost"] = float(f32(cc))
            terminated = False
        elif kind == "crawler":
            y, z = float(qpos[1]), float(qpos[2])
            speed = (y - y_before) / self._dt
            healthy = self._z_lo <= z <= self._z_hi
            cost = cc * self.nu / self._n_legs
            survive = task.survive_bonus * float(healthy)
            reward = task.forward_weight * speed + survive - task.ctrl_weight * cost
            info["forward_speed"] = float(f32(speed))
            info["survive"] = float(f32(survive))
            info["ctrl_cost"] = float(f32(cost))
            terminated = z < self._z_lo and bool(task.terminate_when_unhealthy)
        elif kind == "manipulator":
            tip = self._site_np[0, 0, :3]
            tx, ty, tz = tip.tolist()
            gx, gy, gz = goal.tolist()
            dx, dy, dz = tx - gx, ty - gy, tz - gz
            dist = math.sqrt(dx * dx + dy * dy + dz * dz)
            reward = float(dist < task.distance_threshold)
            terminated = False
            info["achieved_goal"] = tip.astype(np.float32)
            info["desired_goal"] = goal.copy()
            info["is_success"] = reward
            info["distance"] = float(f32(dist))
        else:
            raise TypeError(f"no step rule for task {type(task).__name__}")
        steps = int(elapsed[0])
        if bad:
            # as FamilyVecEnv.step: the failure reward for every step the episode had left
            # (this one included), never a better return than the worst possible episode
            reward = float(self._vec.failure_reward[0]) * max(int(task.max_steps) - steps, 1)
            if "is_success" in info:
                info["is_success"] = 0.0
        terminated = bool(terminated or bad)
        steps += 1
        elapsed[0] = steps
        truncated = steps >= task.max_steps and not terminated
        ret[0] += reward
        info["sim_error"] = bad
        self._obs = None
        return self._fast_obs(), float(f32(reward)), terminated, truncated, info

    # --- gymnasium API ---------------------------------------------------------------------------
    def _flat_of(self, obs: CascadeObs) -> np.ndarray:
        flat = self.builder.flatten(obs)[0, : self.flat_dim].detach().cpu().numpy()
        return flat.astype(np.float32, copy=True)

    def _split(self, flat: np.ndarray):
        """The observation of the space from a flat vector (its first ext_dim entries are the
        external features)."""
        if not self.goal_conditioned:
            return flat
        return {
            "observation": flat[self._obs_cols],
            "achieved_goal": flat[self._tip].copy(),
            "desired_goal": flat[self._goal].copy(),
        }

    def _convert(self, obs: CascadeObs):
        return self._split(self._flat_of(obs))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is None and self._vec.rngs is None:
            # Unseeded first reset: a seed drawn from gymnasium's fresh generator.
            seed = int(self.np_random.integers(2**63 - 1))
        if self.fast:
            # vec.reset without its CascadeObs (built on demand by cascade_obs)
            if seed is not None:
                self._vec.seed_worlds(seed)
            self._fast_reset()
            self._obs = None
            self._started = True
            self._np_random = self._vec.rngs[0]
            return self._fast_obs(), {}
        obs = self._vec.reset(seed=seed)
        # The world's own generator is this env's generator (goals, start noise).
        self._np_random = self._vec.rngs[0]
        self._obs = obs
        self._started = True
        return self._convert(obs), {}

    def _check_action(self, action) -> np.ndarray:
        a = np.asarray(action)
        if a.shape == self._action_shape and a.dtype.kind == "f":
            a = a.astype(np.float64)
            if math.isfinite(a @ a):  # else an entry is NaN/inf (or overflows: checked below)
                return a
            if np.isfinite(a).all():
                return a
        if a.shape != (self.nu,):
            raise ValueError(
                f"action must have shape ({self.nu},) for {self.robot.name} (one control per "
                f"actuator), got {a.shape}"
            )
        if not np.issubdtype(a.dtype, np.number):
            raise ValueError(f"action must hold numbers, got dtype {a.dtype}")
        bad = np.flatnonzero(~np.isfinite(a.astype(np.float64)))
        if bad.size:
            raise ValueError(
                f"action holds NaN or inf at actuator indices {bad.tolist()} "
                f"({[self.robot.links[i].name for i in bad]})"
            )
        return a.astype(np.float64)

    def step(self, action):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        a = self._check_action(action)
        if self.fast:
            return self._fast_step(a)
        padded = torch.zeros(1, self._vec.max_actuators, dtype=torch.float64)
        padded[0, : self.nu] = torch.from_numpy(a)
        obs, reward, terminated, truncated, info = self._vec.step(padded)
        self._obs = obs
        out_info: dict[str, Any] = {}
        for k, v in info.items():
            if k in ("final_obs", "_final_obs", "episode_return", "episode_length"):
                continue
            v = v[0]
            out_info[k] = v.detach().cpu().numpy().copy() if v.ndim else v.item()
        return (self._convert(obs), float(reward[0]), bool(terminated[0]), bool(truncated[0]),
                out_info)

    def compute_reward(self, achieved_goal, desired_goal, info=None):
        """Vectorised reward of goal pairs (..., G) -> (...,) float32 (HER)."""
        if not isinstance(self.task, ManipulatorTask):
            raise ValueError("compute_reward is defined for goal-conditioned tasks only")
        return self.task.compute_reward(np.asarray(achieved_goal), np.asarray(desired_goal), info)

    # --- CASNET access ---------------------------------------------------------------------------
    def cascade_obs(self) -> CascadeObs:
        """The current observation in the cascade layout (batch of one)."""
        if not self._started:
            raise RuntimeError("call reset() before cascade_obs()")
        if self._obs is None:
            vec = self._vec
            goal = vec.goal if self.builder.features.needs_goal else None
            self._obs = self.builder.build(vec.sim.qpos, vec.sim.qvel, goal=goal,
                                           site_xpos=vec.sim.site_xpos)
        return self._obs

    @property
    def vector_env(self) -> FamilyVecEnv:
        """The one-world vector env underneath (its simulator, goals, generators, step
        counters and returns are this env's; on the fast path its ``last_obs`` is not
        refreshed by :meth:`step`: use :meth:`cascade_obs`)."""
        return self._vec

    def close(self) -> None:
        self._vec.close()
