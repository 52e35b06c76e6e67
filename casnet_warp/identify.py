"""Morphology identification: recover a robot's link lengths, damping and gear from a recorded
trajectory by gradient-based fitting through the differentiable Warp simulator.

Given a robot of known *topology* (limbs, joint axes, link directions, armature, friction
loss, masses per unit length) but unknown design-of-variation values, and a recording of it
(:class:`Trajectory`: ``qpos``, ``qvel``, ``ctrl`` over time, plus the tip-site positions when
the recording has them), :func:`identify` finds the per-link ``length``, ``damping`` and
``gear`` whose simulation reproduces the recording, and returns the identified
:class:`~robots.model.Robot` with a fit report (:class:`IdentificationResult`).

Problem. The recording is cut into short overlapping windows (``window_s`` seconds, starting
every ``stride`` samples); every window is simulated from its recorded start state under the
recorded controls, all windows at once as the worlds of one batched
:class:`~casnet_warp.sim.warp_backend.WarpSimulator` in float64 (short windows keep the
problem well conditioned: a long free run diverges from the data for any error and its loss
surface is rugged; since the whole state is measured, each window needs no free initial
state, which makes this the "known initial states" form of multiple shooting). The residuals
are the simulated minus recorded ``qpos``, ``qvel`` and tip sites after every step of every
window, each channel divided by the recorded signal's standard deviation. Parameters are
optimised as ``log(p / p_init)`` (positive, scale-free).

Optimisers (``method``):

* ``"lm"`` (default): Levenberg-Marquardt. The residual Jacobian comes from the simulator's
  reverse-mode gradients (:func:`casnet_warp.sim.autograd.rollout`) in one batched pass: every
  window is replicated once per residual component, each replica with its own copy of the
  parameters, and the backward pass of the sum of "replica c's component c" yields row c of
  every window's Jacobian at once. The damping is isotropic in the log-parameters, each step
  carries a geodesic acceleration (Transtrum & Sethna's correction for curved valleys, one
  extra forward pass), and a rejected step is retried at half and a quarter of its length
  before the damping grows. Without these, plain LM crawls along curved valleys on 7-DOF arms
  (docs/model_based.md has the measured iteration counts).
* ``"lbfgs"`` and ``"adam"``: plain gradient descent on the squared residuals (torch
  optimisers, the same gradients). They are here for comparison: on arms whose consecutive links
  are collinear (a roll joint about the link's own axis) the split of length between those
  links is seen only through tiny inertia changes, a valley with a condition number above 1e6
  that L-BFGS and Adam crawl along for thousands of evaluations (docs/model_based.md has the
  numbers).

Identifiability (measured, docs/model_based.md). Joint data alone determine damping and gear
well, but link lengths only weakly where the links' inertia is small next to the motor
armature (a reacher's links weigh 30 g against an armature of 1 kg m^2: a 2 % length error
changes its accelerations by ~1e-5): exact data still give them, noisy data do not. The
tip-site positions fix them through the kinematics, so a length identification without
recorded sites is refused unless ``check_identifiable=False``. Friction loss and
armature are taken from the topology robot (the differentiable rollout exposes gradients for
``length``, ``damping`` and ``gear`` only). A robot read from an MJCF/URDF file carries explicit
mass properties; where they are exactly a capsule's (files written by this project), the fit
recomputes them from the length (:func:`capsule_links`), otherwise they stay fixed while the
lengths change (kinematic identification only: the length split between collinear links is
then unobservable).

Trajectory files are safetensors (``qpos``, ``qvel``, ``ctrl``, optional ``site_xpos``) with the
JSON description (robot, timestep, frame_skip, integrator, gravity) in the header's metadata
under ``"casnet_warp"``: one file, no pickle.

:func:`evaluate_with_morphology` runs a trained policy on the true robot while its
observations describe another morphology (identified, true, initial guess), so a CASNET policy
conditioned on the identified robot can be compared with one conditioned on the true robot.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save as safetensors_bytes

from casnet_warp.envs import FamilyVecEnv
from casnet_warp.safeio import atomic_write
from casnet_warp.sim.base import SimulationError
from kinematics.features import ObsBuilder
from robots.model import Link, Robot, capsule_inertial

# The simulators are imported where a rollout is built: importing one compiles or loads its
# Warp kernels, and reading a trajectory file needs none.

__all__ = [
    "IDENTIFIABLE",
    "METHODS",
    "TRAJECTORY_FORMAT",
    "IdentificationResult",
    "Trajectory",
    "add_noise",
    "capsule_links",
    "evaluate_with_morphology",
    "excitation",
    "identify",
    "load_trajectory",
    "perturb_robot",
    "record_trajectory",
    "robot_params",
    "save_trajectory",
    "with_params",
]

#: Parameters :func:`identify` can recover (per link).
IDENTIFIABLE = ("length", "damping", "gear")
METHODS = ("lm", "lbfgs", "adam")
TRAJECTORY_FORMAT = "casnet-warp-trajectory"
TRAJECTORY_VERSION = 1
_META_KEY = "casnet_warp"
#: Floor of a channel's residual scale (rad, rad/s, m), so a channel that barely moves is not
#: weighted by the inverse of its noise.
MIN_SCALE = 1e-3
#: Most worlds simulated by one Jacobian pass (larger problems are split into chunks).
MAX_JACOBIAN_WORLDS = 4096
#: Finite-difference step (a fraction of the LM step) and acceptance ratio of the geodesic
#: acceleration.
GEODESIC_H = 0.1
GEODESIC_ALPHA = 0.75


# ----------------------------------------------------------------------------------------------
# Robot parameters


def robot_params(robot: Robot) -> dict[str, np.ndarray]:
    """Per-link ``length``, ``damping``, ``gear`` of a robot, each (dof,) float64 (gear 0 for
    a passive joint)."""
    links = robot.links
    return {
        "length": np.array([lk.length for lk in links], dtype=np.float64),
        "damping": np.array([lk.joint.damping for lk in links], dtype=np.float64),
        "gear": np.array(
            [lk.actuator.gear if lk.actuator is not None else 0.0 for lk in links],
            dtype=np.float64,
        ),
    }


def with_params(robot: Robot, name: str | None = None, **values) -> Robot:
    """A copy of ``robot`` with per-link ``length`` / ``damping`` / ``gear`` replaced.

    Args:
        robot: the template.
        name: the new robot's name (default: the template's).
        **values: parameter name -> (dof,) values (or a scalar for every link).
    """
    unknown = set(values) - set(IDENTIFIABLE)
    if unknown:
        raise ValueError(f"unknown parameters {sorted(unknown)}; known: {', '.join(IDENTIFIABLE)}")
    n = robot.dof
    vals = {}
    for k, v in values.items():
        a = np.broadcast_to(np.asarray(v, dtype=np.float64), (n,))
        if not np.all(np.isfinite(a)) or not np.all(a > 0):
            raise ValueError(f"{k} values must be finite and > 0, got {a.tolist()}")
        vals[k] = a

    def change(i: int, lk: Link) -> Link:
        ch = {}
        if "length" in vals:
            ch["length"] = float(vals["length"][i])
        if "damping" in vals:
            ch["joint"] = dataclasses.replace(lk.joint, damping=float(vals["damping"][i]))
        if "gear" in vals and lk.actuator is not None:
            ch["actuator"] = dataclasses.replace(lk.actuator, gear=float(vals["gear"][i]))
        return dataclasses.replace(lk, **ch)

    return robot.map_links(change).replace(name=name or robot.name, tags=dict(robot.tags))


def perturb_robot(
    robot: Robot,
    fraction: float = 0.25,
    seed: int = 0,
    params: Sequence[str] = IDENTIFIABLE,
    name: str | None = None,
) -> Robot:
    """``robot`` with each selected per-link value multiplied by ``1 + fraction`` or
    ``1 - fraction`` (random sign per value, from ``seed``): a start ``fraction`` off."""
    rng = np.random.default_rng(seed)
    cur = robot_params(robot)
    out = {}
    for k in params:
        if k not in IDENTIFIABLE:
            raise ValueError(f"unknown parameter {k!r}; known: {', '.join(IDENTIFIABLE)}")
        sign = rng.choice([-1.0, 1.0], size=robot.dof)
        out[k] = cur[k] * (1.0 + fraction * sign)
    return with_params(robot, name=name, **out)


# ----------------------------------------------------------------------------------------------
# Trajectories


@dataclass
class Trajectory:
    """A recorded trajectory of one fixed-base robot, sampled every ``dt`` seconds.

    Attributes:
        qpos: (T + 1, nq) hinge angles at the samples (row 0: the start state).
        qvel: (T + 1, nv) hinge velocities.
        ctrl: (T, nu) controls held from sample t to t + 1.
        site_xpos: (T + 1, nsite, 3) tip-site world positions, or None if not recorded.
        timestep: physics timestep of the recording (s); frame_skip: physics steps per sample.
        integrator: ``"RK4"`` or ``"Euler"``; gravity: (3,) m/s^2.
        robot: name of the recorded robot (informational); meta: free-form JSON-able notes.
    """

    qpos: torch.Tensor
    qvel: torch.Tensor
    ctrl: torch.Tensor
    site_xpos: torch.Tensor | None
    timestep: float
    frame_skip: int
    integrator: str = "RK4"
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    robot: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.validate()

    @property
    def dt(self) -> float:
        return self.timestep * self.frame_skip

    @property
    def n_steps(self) -> int:
        return int(self.ctrl.shape[0])

    @property
    def duration(self) -> float:
        return self.n_steps * self.dt

    def validate(self) -> None:
        def arr(name, x, ndim):
            if not isinstance(x, torch.Tensor):
                raise ValueError(f"trajectory {name} must be a tensor, got {type(x).__name__}")
            if x.ndim != ndim:
                raise ValueError(f"trajectory {name} must have {ndim} dimensions, got "
                                 f"shape {tuple(x.shape)}")
            if not x.dtype.is_floating_point or not bool(torch.isfinite(x).all()):
                raise ValueError(f"trajectory {name} must hold finite real numbers")

        arr("qpos", self.qpos, 2)
        arr("qvel", self.qvel, 2)
        arr("ctrl", self.ctrl, 2)
        T = self.ctrl.shape[0]
        if T < 1:
            raise ValueError("trajectory ctrl must hold at least one step")
        for name, x in (("qpos", self.qpos), ("qvel", self.qvel)):
            if x.shape[0] != T + 1:
                raise ValueError(f"trajectory {name} must have T + 1 = {T + 1} rows (ctrl has "
                                 f"T = {T}), got {x.shape[0]}")
        if self.site_xpos is not None:
            arr("site_xpos", self.site_xpos, 3)
            if self.site_xpos.shape[0] != T + 1 or self.site_xpos.shape[2] != 3:
                raise ValueError(f"trajectory site_xpos must be ({T + 1}, nsite, 3), got "
                                 f"{tuple(self.site_xpos.shape)}")
        if not (math.isfinite(self.timestep) and self.timestep > 0):
            raise ValueError(f"trajectory timestep must be > 0, got {self.timestep!r}")
        if not isinstance(self.frame_skip, int) or self.frame_skip < 1:
            raise ValueError(f"trajectory frame_skip must be an integer >= 1, got "
                             f"{self.frame_skip!r}")
        if self.integrator not in ("RK4", "Euler"):
            raise ValueError(f"trajectory integrator must be 'RK4' or 'Euler', got "
                             f"{self.integrator!r}")
        if len(tuple(self.gravity)) != 3:
            raise ValueError(f"trajectory gravity must have 3 entries, got {self.gravity!r}")

    def description(self) -> dict:
        return {
            "format": TRAJECTORY_FORMAT,
            "version": TRAJECTORY_VERSION,
            "robot": self.robot,
            "timestep": self.timestep,
            "frame_skip": self.frame_skip,
            "integrator": self.integrator,
            "gravity": list(self.gravity),
            "n_steps": self.n_steps,
            "has_sites": self.site_xpos is not None,
            "meta": self.meta,
        }

    def head(self, seconds: float) -> Trajectory:
        """The first ``seconds`` of the recording (at least one step)."""
        T = max(1, min(self.n_steps, int(round(seconds / self.dt))))
        return dataclasses.replace(
            self, qpos=self.qpos[: T + 1], qvel=self.qvel[: T + 1], ctrl=self.ctrl[:T],
            site_xpos=None if self.site_xpos is None else self.site_xpos[: T + 1],
        )


def save_trajectory(traj: Trajectory, path: str | os.PathLike) -> Path:
    """Write ``traj`` as one safetensors file (arrays float64, JSON description in the
    header metadata), atomically."""
    tensors = {
        "qpos": traj.qpos.detach().to(torch.float64).contiguous(),
        "qvel": traj.qvel.detach().to(torch.float64).contiguous(),
        "ctrl": traj.ctrl.detach().to(torch.float64).contiguous(),
    }
    if traj.site_xpos is not None:
        tensors["site_xpos"] = traj.site_xpos.detach().to(torch.float64).contiguous()
    data = safetensors_bytes(tensors, metadata={_META_KEY: json.dumps(traj.description())})
    return atomic_write(path, data, "trajectory")


def load_trajectory(path: str | os.PathLike) -> Trajectory:
    """Read a trajectory file written by :func:`save_trajectory` (or by any tool writing the
    same layout). Raises FileNotFoundError / ValueError naming what is wrong."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"trajectory file not found: {path}")
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except (SafetensorError, OSError, ValueError) as exc:
        raise ValueError(f"{path} is not a safetensors trajectory file: {exc}") from None
    if _META_KEY not in meta:
        raise ValueError(f"{path} has no {_META_KEY!r} description in its safetensors metadata")
    try:
        d = json.loads(meta[_META_KEY])
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: the trajectory description is not valid JSON: {exc}") from None
    if not isinstance(d, dict) or d.get("format") != TRAJECTORY_FORMAT:
        raise ValueError(f"{path} is not a {TRAJECTORY_FORMAT} file")
    if d.get("version") != TRAJECTORY_VERSION:
        raise ValueError(f"{path} has trajectory format version {d.get('version')}; this "
                         f"casnet-warp reads version {TRAJECTORY_VERSION}")
    missing = [k for k in ("qpos", "qvel", "ctrl") if k not in tensors]
    missing += [k for k in ("timestep", "frame_skip") if k not in d]
    if missing:
        raise ValueError(f"{path} lacks {missing}")
    try:
        return Trajectory(
            qpos=tensors["qpos"].to(torch.float64),
            qvel=tensors["qvel"].to(torch.float64),
            ctrl=tensors["ctrl"].to(torch.float64),
            site_xpos=tensors["site_xpos"].to(torch.float64) if "site_xpos" in tensors else None,
            timestep=float(d["timestep"]),
            frame_skip=int(d["frame_skip"]),
            integrator=str(d.get("integrator", "RK4")),
            gravity=tuple(float(g) for g in d.get("gravity", (0.0, 0.0, -9.81))),
            robot=str(d.get("robot", "")),
            meta=dict(d.get("meta", {})),
        )
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: {exc}") from None


def add_noise(traj: Trajectory, qpos_std: float = 1e-3, qvel_std: float = 1e-2,
              site_std: float = 1e-3, seed: int = 0) -> Trajectory:
    """``traj`` with independent Gaussian sensor noise on ``qpos`` (rad), ``qvel`` (rad/s)
    and ``site_xpos`` (m); the controls stay exact (they are commanded)."""
    g = torch.Generator().manual_seed(int(seed))

    def noisy(x, std):
        if x is None or std == 0:
            return x
        return x + std * torch.randn(x.shape, generator=g, dtype=x.dtype)

    meta = {**traj.meta, "noise": {"qpos": qpos_std, "qvel": qvel_std, "site": site_std,
                                   "seed": seed}}
    return dataclasses.replace(traj, qpos=noisy(traj.qpos, qpos_std),
                               qvel=noisy(traj.qvel, qvel_std),
                               site_xpos=noisy(traj.site_xpos, site_std), meta=meta)


def excitation(robot: Robot, n_steps: int, dt: float, seed: int = 0, amplitude: float = 0.9,
               n_sines: int = 4, f_lo: float = 0.3, f_hi: float = 3.0) -> np.ndarray:
    """A random multisine control signal (n_steps, nu): per actuator a sum of ``n_sines``
    sines of random frequency in [f_lo, f_hi] Hz and phase, peak at most ``amplitude`` times
    the control range's half-width (so clamping never cuts it), centred in the range.

    The default amplitude drives a manipulator well past its friction loss (at 0.5 its joints
    stick most of the time and move < 0.1 rad in a second, which leaves the lengths barely
    observable and the fit non-smooth) while keeping the reachers inside their joint ranges."""
    rng = np.random.default_rng(seed)
    acts = [lk.actuator for lk in robot.links if lk.actuator is not None]
    t = np.arange(n_steps) * dt
    out = np.zeros((n_steps, len(acts)))
    for j, a in enumerate(acts):
        lo, hi = a.ctrlrange
        w = rng.uniform(0.5, 1.0, n_sines)
        w = w / w.sum()
        s = sum(wk * np.sin(2 * np.pi * rng.uniform(f_lo, f_hi) * t + rng.uniform(0, 2 * np.pi))
                for wk in w)
        out[:, j] = 0.5 * (lo + hi) + amplitude * 0.5 * (hi - lo) * s
    return out


def record_trajectory(
    robot: Robot,
    seconds: float = 1.0,
    seed: int = 0,
    backend: str = "mujoco",
    ctrl: np.ndarray | torch.Tensor | None = None,
    frame_skip: int | None = None,
    amplitude: float = 0.9,
    sites: bool = True,
) -> Trajectory:
    """Simulate ``robot`` from rest at q = 0 under ``ctrl`` (default: :func:`excitation`)
    and record the trajectory.

    Args:
        robot: a fixed-base robot.
        seconds: duration (ignored when ``ctrl`` is given).
        seed: of the excitation signal.
        backend: ``"mujoco"`` (MuJoCo C, the independent reference; default) or ``"warp"``
            (float64).
        ctrl: (T, nu) controls to apply instead of the excitation.
        frame_skip: physics steps per sample (default: the robot's).
        amplitude: of the excitation (fraction of the control half-range).
        sites: record the tip-site positions.
    """
    fs = int(frame_skip or robot.options.frame_skip)
    rob = robot.replace(options=dataclasses.replace(robot.options, frame_skip=fs))
    dt = rob.options.timestep * fs
    if ctrl is None:
        T = max(1, int(round(seconds / dt)))
        ctrl = excitation(rob, T, dt, seed, amplitude)
    ctrl = torch.as_tensor(np.asarray(ctrl), dtype=torch.float64)
    if ctrl.ndim != 2 or ctrl.shape[1] != rob.nu:
        raise ValueError(f"ctrl must have shape (T, {rob.nu}), got {tuple(ctrl.shape)}")
    if backend == "mujoco":
        from casnet_warp.sim.mujoco_backend import MujocoSimulator

        sim = MujocoSimulator([rob], 1)
    elif backend == "warp":
        from casnet_warp.sim.warp_backend import WarpSimulator

        sim = WarpSimulator([rob], 1, dtype="float64")
    else:
        raise ValueError(f"backend must be 'mujoco' or 'warp', got {backend!r}")
    sim.reset()
    n, nu = rob.dof, rob.nu
    qs, vs, ss = [sim.qpos[0, :n].clone()], [sim.qvel[0, :n].clone()], [sim.site_xpos[0].clone()]
    pad = sim.ctrl.shape[1]
    for t in range(ctrl.shape[0]):
        c = torch.zeros(1, pad, dtype=sim.qpos.dtype)
        c[0, :nu] = ctrl[t]
        sim.step(c)
        bad = sim.bad_worlds()
        if bad:
            raise RuntimeError(f"the recording of {robot.name!r} became non-finite at step {t}")
        qs.append(sim.qpos[0, :n].clone())
        vs.append(sim.qvel[0, :n].clone())
        ss.append(sim.site_xpos[0].clone())
    close = getattr(sim, "close", None)
    if callable(close):
        close()
    o = rob.options
    return Trajectory(
        qpos=torch.stack(qs).to(torch.float64),
        qvel=torch.stack(vs).to(torch.float64),
        ctrl=ctrl,
        site_xpos=torch.stack(ss).to(torch.float64)[:, : len(rob.limbs)] if sites else None,
        timestep=o.timestep,
        frame_skip=fs,
        integrator=o.integrator,
        gravity=tuple(o.gravity),
        robot=robot.name,
        meta={"backend": backend, "seed": seed, "amplitude": amplitude},
    )


# ----------------------------------------------------------------------------------------------
# Identification


@dataclass
class IdentificationResult:
    """What :func:`identify` found.

    Attributes:
        robot: the identified robot (the topology robot with the identified values, its own
            simulation options).
        params: identified values, name -> (dof,); initial: the starting values.
        std_error: relative standard error of each identified value (from the Gauss-Newton
            covariance ``s^2 (J^T J)^-1`` at the optimum, ``s^2`` the residual variance), name
            -> (dof,); ``inf`` where the data do not determine a value.
        loss_initial, loss_final: mean squared normalised residual at the start and end.
        free_run_rmse_initial, free_run_rmse_final: RMS qpos error (rad) of a free simulation of
            the whole recording from its first state, with the initial / identified values.
        iterations, evaluations: optimiser iterations and simulator passes (forward +
            backward); wall_s: seconds; method: the optimiser; converged: the stopping test
            was met (not the iteration limit); history: loss after every iteration.
        windows, window_steps: number and length (samples) of the fitting windows.
    """

    robot: Robot
    params: dict[str, np.ndarray]
    initial: dict[str, np.ndarray]
    std_error: dict[str, np.ndarray]
    loss_initial: float
    loss_final: float
    free_run_rmse_initial: float
    free_run_rmse_final: float
    iterations: int
    evaluations: int
    wall_s: float
    method: str
    converged: bool
    history: list[float]
    windows: int
    window_steps: int

    def errors(self, true_robot: Robot) -> dict[str, np.ndarray]:
        """Relative errors ``|identified - true| / true`` per parameter, each (dof,)."""
        true = robot_params(true_robot)
        return {k: np.abs(v - true[k]) / np.abs(true[k]) for k, v in self.params.items()}

    def to_dict(self) -> dict:
        """A JSON-able fit report."""
        def lst(d):
            return {k: [float(x) for x in v] for k, v in d.items()}

        return {
            "robot": self.robot.name,
            "method": self.method,
            "params": lst(self.params),
            "initial": lst(self.initial),
            "std_error_rel": {k: [float(x) if math.isfinite(x) else None for x in v]
                              for k, v in self.std_error.items()},
            "loss_initial": self.loss_initial,
            "loss_final": self.loss_final,
            "free_run_rmse_initial": self.free_run_rmse_initial,
            "free_run_rmse_final": self.free_run_rmse_final,
            "iterations": self.iterations,
            "evaluations": self.evaluations,
            "wall_s": self.wall_s,
            "converged": self.converged,
            "windows": self.windows,
            "window_steps": self.window_steps,
            "history": [float(x) for x in self.history],
        }


def capsule_links(robot: Robot, rtol: float = 1e-6) -> tuple[Robot, int]:
    """``robot`` with every explicit link inertial that is exactly its capsule's (at some
    density) replaced by that density, so the link's mass follows its length again.

    Robot files hold explicit mass properties (the readers return them), which would keep a
    link's mass fixed while identification changes its length; the project's writers emit the
    capsule's own values, which this recognises. Returns the robot and how many links changed.
    """
    n = 0

    def as_capsule(_: int, lk: Link) -> Link:
        nonlocal n
        ine = lk.inertial
        if ine is None:
            return lk
        unit = capsule_inertial(lk.length, lk.radius, 1.0, lk.direction)
        rho = ine.mass / unit.mass
        ref = capsule_inertial(lk.length, lk.radius, rho, lk.direction)
        scale = max(abs(x) for x in ref.inertia)
        same = (np.allclose(ine.com, ref.com, rtol=rtol, atol=rtol * lk.length)
                and np.allclose(ine.inertia, ref.inertia, rtol=rtol, atol=rtol * scale))
        if not same:
            return lk
        n += 1
        return dataclasses.replace(lk, inertial=None, density=float(rho))

    out = robot.map_links(as_capsule)
    if not n:
        return robot, 0
    return out.replace(tags=dict(robot.tags)), n


def _check_topology(robot: Robot, traj: Trajectory) -> None:
    if robot.base.floating or robot.options.ground:
        raise ValueError(
            f"robot {robot.name!r} has a floating base or ground contact: identification runs "
            "on the warp backend, which simulates fixed-base robots without contact"
        )
    n = robot.dof
    if traj.qpos.shape[1] != n or traj.qvel.shape[1] != n:
        raise ValueError(
            f"the trajectory has {traj.qpos.shape[1]} joints, the topology robot "
            f"{robot.name!r} has {n}: not the same topology"
        )
    if traj.ctrl.shape[1] != robot.nu:
        raise ValueError(
            f"the trajectory has {traj.ctrl.shape[1]} controls, the topology robot "
            f"{robot.name!r} has {robot.nu} actuators"
        )
    if traj.site_xpos is not None and traj.site_xpos.shape[1] != len(robot.limbs):
        raise ValueError(
            f"the trajectory has {traj.site_xpos.shape[1]} tip sites, the topology robot "
            f"{robot.name!r} has {len(robot.limbs)} limbs"
        )


def _init_values(topology: Robot, init) -> dict[str, np.ndarray]:
    vals = robot_params(topology)
    if init is None:
        return vals
    if isinstance(init, Robot):
        if init.dof != topology.dof:
            raise ValueError(f"init robot {init.name!r} has {init.dof} joints, the topology "
                             f"robot has {topology.dof}")
        return robot_params(init)
    if isinstance(init, dict):
        for k, v in init.items():
            if k not in IDENTIFIABLE:
                raise ValueError(f"init: unknown parameter {k!r}; known: "
                                 f"{', '.join(IDENTIFIABLE)}")
            vals[k] = np.broadcast_to(np.asarray(v, dtype=np.float64), (topology.dof,)).copy()
        return vals
    raise TypeError(f"init must be None, a Robot or a dict, got {type(init).__name__}")


class _Problem:
    """The windowed least-squares problem: residuals and their Jacobian through the sim."""

    def __init__(self, robot: Robot, traj: Trajectory, keys: Sequence[str],
                 init: dict[str, np.ndarray], window: int, stride: int, use_sites: bool):
        from casnet_warp.sim.warp_backend import WarpSimulator

        self.robot = robot
        self.keys = tuple(keys)
        n = robot.dof
        self.n = n
        T = traj.n_steps
        W = int(window)
        starts = list(range(0, T - W + 1, int(stride)))
        if not starts:
            raise ValueError(f"the trajectory ({T} steps) is shorter than one window ({W} steps)")
        self.starts = starts
        self.nwin = len(starts)
        self.W = W
        f64 = torch.float64
        self.q0 = traj.qpos[starts].to(f64)
        self.v0 = traj.qvel[starts].to(f64)
        nu_max = max(robot.nu, 1)
        ctrl = torch.zeros(T, nu_max, dtype=f64)
        ctrl[:, : robot.nu] = traj.ctrl
        self.ctrl = torch.stack([ctrl[s: s + W] for s in starts], 1)  # (W, nwin, nu)
        self.tq = torch.stack([traj.qpos[s + 1: s + W + 1] for s in starts], 1)
        self.tv = torch.stack([traj.qvel[s + 1: s + W + 1] for s in starts], 1)
        self.use_sites = use_sites
        if use_sites:
            self.ts = torch.stack([traj.site_xpos[s + 1: s + W + 1] for s in starts], 1)
            self.ss = traj.site_xpos.std(0).clamp_min(MIN_SCALE)  # (nsite, 3)
        self.sq = traj.qpos.std(0).clamp_min(MIN_SCALE)
        self.sv = traj.qvel.std(0).clamp_min(MIN_SCALE)
        self.nsite = len(robot.limbs)
        # residual components per window
        self.m = W * (2 * n + (3 * self.nsite if use_sites else 0))
        self.P = len(self.keys) * n
        self.init = {k: torch.as_tensor(v, dtype=f64) for k, v in init.items()}
        self.fixed = {k: self.init[k] for k in IDENTIFIABLE if k not in self.keys}
        self._make_sim = lambda nw: WarpSimulator([robot], nw, dtype="float64")
        self.sim = self._make_sim(self.nwin)
        self._jsims: dict[int, object] = {}
        self.evaluations = 0

    def _params(self, theta: torch.Tensor, nw: int) -> dict[str, torch.Tensor]:
        """theta: (P,) shared or (nw, P) per world -> per-world parameter tensors."""
        th = theta.reshape(-1, len(self.keys), self.n)
        out = {}
        for i, k in enumerate(self.keys):
            out[k] = (self.init[k][None] * torch.exp(th[:, i])).expand(nw, self.n)
        for k, v in self.fixed.items():
            out[k] = v[None].expand(nw, self.n)
        return out

    def _residuals(self, sim, theta, rep: int) -> torch.Tensor:
        """(rep * nwin, m) residuals of the windows replicated ``rep`` times (world index =
        copy * nwin + window)."""
        from casnet_warp.sim.autograd import rollout

        nw = rep * self.nwin

        def r(x):
            return x.repeat((1, rep) + (1,) * (x.dim() - 2))

        qp, qv, st = rollout(sim, r(self.ctrl), self.q0.repeat(rep, 1), self.v0.repeat(rep, 1),
                             params=self._params(theta, nw), sites=True)
        self.evaluations += 1
        parts = [((qp - r(self.tq)) / self.sq).permute(1, 0, 2).reshape(nw, -1),
                 ((qv - r(self.tv)) / self.sv).permute(1, 0, 2).reshape(nw, -1)]
        if self.use_sites:
            ds = (st[:, :, : self.nsite] - r(self.ts)) / self.ss
            parts.append(ds.permute(1, 0, 2, 3).reshape(nw, -1))
        return torch.cat(parts, 1)

    def residuals(self, theta: torch.Tensor) -> torch.Tensor:
        """(nwin * m,) residual vector (differentiable in theta (P,))."""
        return self._residuals(self.sim, theta, 1).reshape(-1)

    def jacobian(self, theta: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Residuals (nwin * m,) and their Jacobian (nwin * m, P) at theta (P,)."""
        m, nwin = self.m, self.nwin
        per_chunk = max(1, MAX_JACOBIAN_WORLDS // nwin)
        J = torch.empty(nwin, m, self.P, dtype=torch.float64)
        r0 = None
        for c0 in range(0, m, per_chunk):
            rep = min(per_chunk, m - c0)
            sim = self._jsims.get(rep)
            if sim is None:
                sim = self._jsims[rep] = self._make_sim(rep * nwin)
            th = theta.detach()[None].expand(rep * nwin, self.P).clone().requires_grad_(True)
            res = self._residuals(sim, th, rep)  # (rep * nwin, m)
            sel = torch.zeros(rep, m, dtype=torch.float64)
            sel[torch.arange(rep), torch.arange(c0, c0 + rep)] = 1.0
            (res * sel.repeat_interleave(nwin, 0)).sum().backward()
            J[:, c0: c0 + rep] = th.grad.reshape(rep, nwin, self.P).permute(1, 0, 2)
            if r0 is None:
                r0 = res.detach()[:nwin]
        return r0.reshape(-1), J.reshape(nwin * m, self.P)

    def values(self, theta: torch.Tensor) -> dict[str, np.ndarray]:
        th = theta.detach().reshape(len(self.keys), self.n)
        out = {k: (v.numpy().copy()) for k, v in self.init.items()}
        for i, k in enumerate(self.keys):
            out[k] = (self.init[k] * torch.exp(th[i])).numpy()
        return out


def _free_run_rmse(robot: Robot, traj: Trajectory, values: dict[str, np.ndarray]) -> float:
    from casnet_warp.sim.autograd import rollout
    from casnet_warp.sim.warp_backend import WarpSimulator

    sim = WarpSimulator([robot], 1, dtype="float64")
    n = robot.dof
    ctrl = torch.zeros(traj.n_steps, 1, max(robot.nu, 1), dtype=torch.float64)
    ctrl[:, 0, : robot.nu] = traj.ctrl
    params = {k: torch.as_tensor(values[k], dtype=torch.float64)[None] for k in IDENTIFIABLE}
    with torch.no_grad():
        try:
            qp, _ = rollout(sim, ctrl, traj.qpos[:1, :n], traj.qvel[:1, :n], params=params)
        except RuntimeError:
            return math.inf
    return float(((qp[:, 0] - traj.qpos[1:]) ** 2).mean().sqrt())


def _lm(prob: _Problem, steps: int, tol: float, history: list[float]):
    """Levenberg-Marquardt on theta (log-ratios)."""
    theta = torch.zeros(prob.P, dtype=torch.float64)
    r, J = prob.jacobian(theta)
    R = r.numel()
    cost = float(r @ r) / R
    history.append(cost)
    mu = 1e-3
    it = 0
    converged = False
    small = 0
    while it < steps:
        it += 1
        A = J.T @ J
        g = J.T @ r
        # isotropic damping in log-parameter space (Marquardt's diagonal scaling damps the
        # poorly seen directions hardest and crawled along them, measured)
        D = torch.eye(A.shape[0], dtype=A.dtype) * float(torch.diag(A).max())
        accepted = False
        while mu < 1e12:
            try:
                delta = -torch.linalg.solve(A + mu * D, g)
            except RuntimeError:
                mu *= 10.0
                continue
            # geodesic acceleration (Transtrum & Sethna 2012): the residuals' second
            # directional derivative along the step (one extra forward pass) bends the step
            # along curved valleys; kept where it is small next to the step (their test)
            try:
                with torch.no_grad():
                    rh = prob.residuals(theta + GEODESIC_H * delta)
                rvv = (2.0 / GEODESIC_H) * ((rh - r) / GEODESIC_H - J @ delta)
                acc = -torch.linalg.solve(A + mu * D, J.T @ rvv)
                if 2.0 * float(acc.norm()) <= GEODESIC_ALPHA * float(delta.norm()):
                    delta = delta + 0.5 * acc
            except (RuntimeError, SimulationError):
                pass
            # at most a factor e per step in any value
            delta = delta / max(1.0, float(delta.abs().max()))
            # the full step, then half of it: where the residuals bend (joint limits, friction
            # loss) the half step often descends at a damping that the full step overshoots
            for frac in (1.0, 0.5, 0.25):
                trial = theta + frac * delta
                try:
                    with torch.no_grad():
                        rt = prob.residuals(trial)
                    ct = float(rt @ rt) / R
                except SimulationError:
                    ct = math.inf
                if math.isfinite(ct) and ct < cost:
                    accepted = True
                    break
            if accepted:
                break
            mu *= 10.0
        if not accepted:
            converged = True  # no descent direction left at this precision
            break
        rel = (cost - ct) / max(cost, 1e-300)
        theta = trial
        r, J = prob.jacobian(theta)
        cost = float(r @ r) / R
        history.append(cost)
        mu = max(mu / 10.0, 1e-15)
        small = small + 1 if (rel < tol or float(delta.abs().max()) < 1e-10) else 0
        if small >= 3 or cost < 1e-28:
            converged = True
            break
    return theta, J, r, it, converged


def _gradient_descent(prob: _Problem, method: str, steps: int, lr: float | None, tol: float,
                      history: list[float]):
    theta = torch.zeros(prob.P, dtype=torch.float64, requires_grad=True)

    def loss_fn():
        r = prob.residuals(theta)
        return (r * r).mean()

    with torch.no_grad():
        history.append(float(loss_fn()))
    it = 0
    converged = False
    if method == "lbfgs":
        opt = torch.optim.LBFGS([theta], lr=lr or 1.0, max_iter=20, history_size=50,
                                line_search_fn="strong_wolfe", tolerance_grad=1e-15,
                                tolerance_change=1e-18)

        def closure():
            opt.zero_grad()
            loss = loss_fn()
            loss.backward()
            return loss

        for it in range(1, steps + 1):  # noqa: B007
            opt.step(closure)
            with torch.no_grad():
                history.append(float(loss_fn()))
            if abs(history[-2] - history[-1]) <= tol * max(history[-2], 1e-300):
                converged = True
                break
    else:
        opt = torch.optim.Adam([theta], lr=lr or 0.01)
        for it in range(1, steps + 1):  # noqa: B007
            opt.zero_grad()
            loss = loss_fn()
            loss.backward()
            opt.step()
            history.append(float(loss.detach()))
    th = theta.detach()
    r, J = prob.jacobian(th)
    return th, J, r, it, converged


def identify(
    topology_robot: Robot,
    traj: Trajectory,
    params: Sequence[str] = IDENTIFIABLE,
    init: Robot | dict | None = None,
    steps: int = 100,
    *,
    method: str = "lm",
    window_s: float = 0.2,
    stride: int | None = None,
    sites: bool | None = None,
    lr: float | None = None,
    tol: float = 1e-6,
    name: str | None = None,
    check_identifiable: bool = True,
    capsule_mass: bool = True,
) -> IdentificationResult:
    """Recover per-link parameters of ``topology_robot`` from a recorded trajectory.

    Args:
        topology_robot: the robot's structure; its values of the parameters not identified
            (and of friction loss, armature, radii, densities) are taken as known.
        traj: the recording (:class:`Trajectory`); its timestep, frame_skip, integrator and
            gravity are used for the simulation.
        params: which of ``"length"``, ``"damping"``, ``"gear"`` to identify.
        init: starting values: None (the topology robot's), a Robot of the same topology, or a
            dict name -> (dof,) values. Every identified value must start > 0.
        steps: optimiser iterations at most (LM / L-BFGS iterations, Adam steps).
        method: ``"lm"`` (default), ``"lbfgs"`` or ``"adam"`` (module docstring).
        window_s: fitting-window length in seconds (at least one sample).
        stride: samples between window starts (default: half a window).
        sites: fit the tip-site positions (default: when the recording has them; required
            for ``"length"``).
        lr: learning rate of ``"adam"`` (default 0.01) / ``"lbfgs"`` (default 1).
        tol: stop when the relative decrease of the loss stays below this.
        name: name of the identified robot (default: ``"<topology name>-identified"``).
        check_identifiable: refuse to identify lengths without tip sites (``False`` runs the
            fit anyway, to measure what joint data alone give).
        capsule_mass: links whose explicit mass properties are their capsule's (robot files)
            get them from the length during the fit (:func:`capsule_links`); ``False`` keeps
            explicit mass properties fixed.

    Returns:
        An :class:`IdentificationResult`.
    """
    if not isinstance(topology_robot, Robot):
        raise TypeError(f"topology_robot must be a robots.model.Robot, got "
                        f"{type(topology_robot).__name__}")
    if not isinstance(traj, Trajectory):
        raise TypeError(f"traj must be a Trajectory, got {type(traj).__name__}")
    keys = tuple(params)
    if not keys:
        raise ValueError("params is empty: name at least one of " + ", ".join(IDENTIFIABLE))
    bad = [k for k in keys if k not in IDENTIFIABLE]
    if bad or len(set(keys)) != len(keys):
        raise ValueError(f"params {list(keys)}: each must be one of {', '.join(IDENTIFIABLE)}, "
                         "without repeats")
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    _check_topology(topology_robot, traj)
    use_sites = traj.site_xpos is not None if sites is None else bool(sites)
    if use_sites and traj.site_xpos is None:
        raise ValueError("sites=True but the trajectory has no site_xpos")
    if "length" in keys and not use_sites and check_identifiable:
        raise ValueError(
            "link lengths are practically not identifiable from joint data alone: their "
            "inertia is small next to the armature, so exact data determine them but sensor "
            "noise does not (docs/model_based.md); record the tip sites (site_xpos), drop "
            "'length' from params, or pass check_identifiable=False to fit them anyway"
        )
    if "gear" in keys and any(lk.actuator is None for lk in topology_robot.links):
        raise ValueError("'gear' needs an actuator on every joint (the robot has passive joints)")
    init_vals = _init_values(topology_robot, init)
    for k in keys:
        if not np.all(np.isfinite(init_vals[k])) or not np.all(init_vals[k] > 0):
            raise ValueError(f"init {k} must be finite and > 0 (the fit scales it), got "
                             f"{init_vals[k].tolist()}")
    if capsule_mass:
        topology_robot, _ = capsule_links(topology_robot)
    o = topology_robot.options
    sim_robot = topology_robot.replace(options=dataclasses.replace(
        o, timestep=traj.timestep, frame_skip=traj.frame_skip, integrator=traj.integrator,
        gravity=tuple(traj.gravity)))
    W = max(1, min(traj.n_steps, int(round(window_s / traj.dt))))
    stride = max(1, int(stride) if stride is not None else max(1, W // 2))
    t0 = time.perf_counter()
    prob = _Problem(sim_robot, traj, keys, init_vals, W, stride, use_sites)
    history: list[float] = []
    if method == "lm":
        theta, J, r, it, converged = _lm(prob, steps, tol, history)
    else:
        theta, J, r, it, converged = _gradient_descent(prob, method, steps, lr, tol, history)
    values = prob.values(theta)
    # relative standard errors (d p / p = d theta) from s^2 (J^T J)^-1; a direction the data
    # do not see (eigenvalue below round-off) has unbounded variance
    R, P = J.shape
    s2 = float(r @ r) / max(R - P, 1)
    lam, V = torch.linalg.eigh(J.T @ J)
    thr = 1e-13 * float(lam.abs().max()) if lam.numel() else 0.0
    inv = torch.where(lam > thr, 1.0 / lam.clamp_min(1e-300), torch.full_like(lam, math.inf))
    w = V * V
    var = torch.where(w > 1e-24, w * inv[None, :], torch.zeros_like(w)).sum(1)
    se = torch.sqrt(torch.where(torch.isinf(var), var, var * s2))
    se = se.reshape(len(keys), prob.n).numpy()
    std_error = {k: se[i] for i, k in enumerate(keys)}
    ident = with_params(topology_robot, name=name or f"{topology_robot.name}-identified",
                        **{k: values[k] for k in keys})
    wall = time.perf_counter() - t0
    return IdentificationResult(
        robot=ident,
        params={k: values[k] for k in keys},
        initial={k: init_vals[k].copy() for k in keys},
        std_error=std_error,
        loss_initial=history[0],
        loss_final=history[-1],
        free_run_rmse_initial=_free_run_rmse(sim_robot, traj, init_vals),
        free_run_rmse_final=_free_run_rmse(sim_robot, traj, values),
        iterations=it,
        evaluations=prob.evaluations,
        wall_s=wall,
        method=method,
        converged=converged,
        history=history,
        windows=prob.nwin,
        window_steps=W,
    )


# ----------------------------------------------------------------------------------------------
# Policies conditioned on a morphology


def evaluate_with_morphology(
    algo,
    true_robot: Robot,
    morphologies: dict[str, Robot],
    *,
    worlds: int = 16,
    seed: int = 0,
    features: str = "paper",
    task: dict | None = None,
    backend: str = "warp",
    act: Callable | None = None,
) -> dict[str, dict[str, float]]:
    """Run a policy on ``true_robot`` with observations built from other morphologies.

    The physics, goals and rewards are the true robot's; only the static morphology features
    of the observation (link lengths, normalised damping / gear, ...) come from each
    candidate, the joint state and tip positions from the true simulation. Every candidate
    sees the same episodes (same seed, same goals). Pass ``true_robot`` itself as a candidate
    (say ``"true"``) for the reference.

    Args:
        algo: anything with ``predict(obs) -> actions`` (a trained algorithm), or give ``act``.
        true_robot: the robot that is simulated.
        morphologies: label -> Robot of the same topology (e.g. identified, true, initial).
        worlds: episodes per candidate (one per world).
        seed: episode seed (goals).
        features, task, backend: of the env (the task's family defaults otherwise).
        act: ``act(obs) -> actions`` instead of ``algo.predict``.

    Returns:
        label -> {"return": mean episode return, "return_std": its standard deviation,
        "success": mean final success (goal tasks only)}.
    """
    out = {}
    for label, rob in morphologies.items():
        if rob.dof != true_robot.dof or len(rob.limbs) != len(true_robot.limbs):
            raise ValueError(f"morphology {label!r} ({rob.name}) has another topology than "
                             f"{true_robot.name!r}")
        env = FamilyVecEnv([true_robot], worlds, backend=backend, features=features,
                           task=task, family=true_robot.family)
        builder = ObsBuilder([rob], env.world_robot, features, family=true_robot.family,
                             dtype=env.dtype)

        def observe(env=env, builder=builder):
            goal = env.goal if builder.features.needs_goal else None
            return builder.build(env.sim.qpos, env.sim.qvel, goal=goal,
                                 site_xpos=env.sim.site_xpos)

        def policy(o, env=env):
            if act is not None:
                return act(o)
            return algo.predict(o, num_actions=env.max_actuators)

        env.reset(seed=seed)
        obs = observe()
        ret = torch.zeros(worlds, dtype=torch.float64)
        success = None
        with torch.no_grad():
            for _ in range(env.task.max_steps):
                _, r, term, trunc, info = env.step(policy(obs))
                ret += r.double()
                if "is_success" in info:
                    success = info["is_success"].double()
                if bool((term | trunc).all()):
                    break
                obs = observe()
        res = {"return": float(ret.mean()), "return_std": float(ret.std(unbiased=False))}
        if success is not None:
            res["success"] = float(success.mean())
        out[label] = res
        env.close()
    return out
