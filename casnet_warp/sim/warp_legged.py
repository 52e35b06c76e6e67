"""The warp backend for floating-base legged robots (the crawlers): torso on MuJoCo's free
joint, hinge legs, smooth differentiable ground contact.

:class:`LeggedWarpSimulator` steps a mixed batch of crawlers (quadrupeds and hexapods, any
leg DOF up to 3) on the CPU, one Warp thread per world, with MuJoCo's semantics for what
:func:`robots.mjcf.to_mjcf` writes (free joint conventions, RK4, gravity, armature, damping,
gear, control clamping, joint springs and actuator force limits, servo and general
affine actuators, joint limits and friction loss as MuJoCo's soft constraints) except
the ground contact, which is a smooth penalty model instead of MuJoCo's constraint solver
(``docs/sim.md``, "Floating base and ground contact", gives the equations, the parameters
derived from MuJoCo's default ``solref`` and the measured gap to MuJoCo C).

State layout (:mod:`casnet_warp.sim.base`): ``qpos`` (nworld, 7 + nh_max) =
``[x, y, z, qw, qx, qy, qz, hinges...]``, ``qvel`` (nworld, 6 + nh_max) = ``[linear velocity
of the torso origin (world frame), angular velocity (torso frame), hinge rates...]``, both
exactly MuJoCo's ``qpos``/``qvel`` of the same MJCF. Gradients:
:meth:`LeggedWarpSimulator.rollout` (:func:`casnet_warp.sim.autograd.rollout`; parameters
``damping`` and ``gear``). Kernels: :mod:`casnet_warp.sim.kernels.legged`; the chunked,
threaded stepping: :class:`casnet_warp.sim.warp_batch.WarpBatch`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
import warp as wp

from casnet_warp.sim.autograd import rollout
from casnet_warp.sim.base import expand_worlds, quiet_warp
from casnet_warp.sim.kernels import legged as _kernels
from casnet_warp.sim.kernels.types import K as _K
from casnet_warp.sim.model_arrays import (
    DEFAULT_MAX_QVEL,
    SOLREF,
    force_arrays,
    force_rows,
    reference_constants,
)
from casnet_warp.sim.warp_batch import WarpBatch, warp_device
from robots.geometry import quat_mul
from robots.model import Robot, quat_to_mat

#: Parameters of a legged simulator that rollouts can differentiate (per world, per hinge).
LEGGED_PARAMETERS = ("damping", "gear")
#: Length scale (m) of the softplus onset of the contact penetration: half of MuJoCo's default
#: ``solimp`` width (1 mm), over which MuJoCo's own impedance ramps up.
CONTACT_SOFTNESS = 5.0e-4


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def contact_constants(timestep: float) -> tuple[float, float]:
    """(k, b) of the contact's reference dynamics ``zdd = -k pen - b zd`` (1/s^2, 1/s).

    MuJoCo's contact row with ``solref = (timeconst, dampratio)`` and impedance ``imp`` drives
    the constrained acceleration towards ``imp (-B v - K imp r)`` with ``K = 1 / (dmax^2
    timeconst^2 dampratio^2)``, ``B = 2 / (dmax timeconst)``; for a deep contact
    (``imp = dmax``) that is ``k = K dmax^2 = 1 / (timeconst dampratio)^2`` and ``b = B dmax
    = 2 / timeconst``: a critically damped spring of natural frequency ``1 / timeconst``.
    ``timeconst = max(solref[0], 2 timestep)`` (MuJoCo's refsafe).
    """
    tc = max(SOLREF[0], 2.0 * timestep)
    return 1.0 / (tc * SOLREF[1]) ** 2, 2.0 / tc


def is_legged(robot: Robot) -> bool:
    """Whether ``robot`` is a floating-base robot that this backend simulates."""
    return bool(robot.base.floating)


def _check(robot: Robot, nleg: int) -> None:
    if not robot.base.floating:
        raise ValueError(f"{robot.name}: the legged warp simulator needs a floating base")
    if robot.base.inertial is None:
        raise ValueError(f"{robot.name}: the floating torso needs explicit mass properties")
    if robot.options.integrator != "RK4":
        raise ValueError(
            f"{robot.name}: the legged warp simulator integrates with RK4 only, "
            f"got {robot.options.integrator}"
        )
    if len(robot.limbs) > nleg:
        raise ValueError(f"{robot.name} has {len(robot.limbs)} legs, more than nleg_max={nleg}")
    for limb in robot.limbs:
        if len(limb.links) > _K:
            raise ValueError(
                f"{robot.name}: leg {limb.name} has {len(limb.links)} links, at most {_K} "
                "are supported"
            )


class LeggedWarpSimulator(WarpBatch):
    """Batched floating-base simulator with smooth ground contact on Warp kernels (CPU).

    Args:
        robots: distinct floating-base robots (crawlers; RK4, one frame_skip for all).
        worlds_per_robot: worlds of each robot (int or one per robot), robot-major.
        dtype: ``"float32"`` (default) or ``"float64"``.
        nleg_max: compile for this many legs (default: the largest robot's); batches with the
            same value share compiled kernels.
        max_qvel: a world whose |qvel| exceeds this bound, or whose state becomes non-finite,
            is frozen and reported by :meth:`bad_worlds`.
        raise_on_bad: raise from ``step`` as soon as a world goes bad.
        capture: replay the step launch from a captured Warp CPU graph (one per chunk).
        nthread: CPU threads that step the batch: the worlds are cut into
            ``CHUNKS_PER_THREAD`` contiguous chunks per thread, taken by the threads in turn
            (Warp releases the GIL while a kernel runs; one Warp thread per world and no
            cross-world reads, so the result does not depend on the split). Default: 2 (or
            the CPU count if smaller) with at least ``2 * MIN_WORLDS_PER_THREAD`` worlds,
            else 1. Differentiable rollouts run on one thread.

    Attributes (besides :class:`~casnet_warp.sim.base.Simulator`'s):
        params: dict of (nworld, nh_max) tensors ``damping`` and ``gear`` (hinge order);
            edit in place (no derived quantities depend on them) or use :meth:`set_params`.
        timestep: (nworld,) physics timestep; frame_skip: physics steps per ``step``.
        nh_max: most hinges of a world; nq_max = 7 + nh_max, nv_max = 6 + nh_max.
        rollout_bad: (nworld,) bool, the worlds the last differentiable rollout froze.
    """

    legged = True

    def __init__(
        self,
        robots: Sequence[Robot],
        worlds_per_robot: int | Sequence[int] = 1,
        *,
        dtype: str = "float32",
        nleg_max: int | None = None,
        max_qvel: float = DEFAULT_MAX_QVEL,
        raise_on_bad: bool = False,
        capture: bool = True,
        nthread: int | None = None,
        device: str = "cpu",
    ):
        quiet_warp()
        wp.init()
        self.wp_device = warp_device(device)
        self.robots = list(robots)
        if not self.robots:
            raise ValueError("need at least one robot")
        nleg = max(len(r.limbs) for r in self.robots) if nleg_max is None else int(nleg_max)
        for r in self.robots:
            _check(r, nleg)
        skips = {r.options.frame_skip for r in self.robots}
        if len(skips) > 1:
            raise ValueError(
                "all robots of one warp simulator must use the same frame_skip, got "
                + ", ".join(f"{r.name}: {r.options.frame_skip}" for r in self.robots)
            )
        world_robot = expand_worlds(self.robots, worlds_per_robot)
        self.nworld = nw = len(world_robot)
        self.nleg_max = nleg
        self.dtype = dtype
        self.frame_skip = int(self.robots[0].options.frame_skip)
        self.integrator = "RK4"
        self._set_kernels(_kernels.build(dtype, nleg, False), max_qvel, raise_on_bad)
        self.nh_max = max(r.dof for r in self.robots)
        self.nq_max = 7 + self.nh_max
        self.nv_max = 6 + self.nh_max
        self.nu_max = max(max(r.nu for r in self.robots), 1)
        self.nsite_max = nleg

        arrays = self._compile(world_robot)
        self._wp: dict[str, wp.array] = {}
        vec3, S = self._k.vec3, self._S
        mat33 = wp.types.matrix((3, 3), S)
        for name, val in arrays.items():
            if val.dtype.kind == "i":
                self._wp[name] = wp.array(val.astype(np.int32), dtype=int, device=self.wp_device)
            elif name in _MAT33:
                self._wp[name] = wp.array(val, dtype=mat33, device=self.wp_device)
            elif name in _VEC3:
                self._wp[name] = wp.array(val, dtype=vec3, device=self.wp_device)
            else:
                self._wp[name] = wp.array(val, dtype=S, device=self.wp_device)
        self._wp["invweight0"] = wp.zeros((nw, _K * nleg), dtype=S, device=self.wp_device)

        self._alloc_state(self.nq_max, self.nv_max)
        # The step kernel's link-frame output, which the legged kernels do not write.
        self._no_xpos = wp.zeros((nw, 1), dtype=vec3, device=self.wp_device)
        self.params = {k: wp.to_torch(self._wp[k]) for k in LEGGED_PARAMETERS}
        self.timestep = wp.to_torch(self._wp["timestep"])

        self.world_robot = torch.as_tensor(world_robot, dtype=torch.long)
        nh = torch.as_tensor([self.robots[i].dof for i in world_robot], dtype=torch.long)
        self.nh = nh
        self.nq = nh + 7
        self.nv = nh + 6
        self.nu = torch.as_tensor([self.robots[i].nu for i in world_robot], dtype=torch.long)
        self.nsite = torch.as_tensor(
            [len(self.robots[i].limbs) for i in world_robot], dtype=torch.long
        )
        self._hmask = torch.arange(self.nh_max)[None, :] < nh[:, None]
        self._pmask = self._hmask  # the parameters' entries
        self._qmask = torch.arange(self.nq_max)[None, :] < self.nq[:, None]
        self._vmask = torch.arange(self.nv_max)[None, :] < self.nv[:, None]
        self._qpos0 = torch.zeros((nw, self.nq_max), dtype=self._torch_dtype)
        for w, i in enumerate(world_robot):
            self._qpos0[w, :3] = torch.as_tensor(self.robots[i].base.pos, dtype=torch.float64)
            self._qpos0[w, 3] = 1.0
        self._model = self.model_struct()
        self._invweight()
        self._model = self.model_struct()
        self._init_stepping(nthread, capture)
        self.rollout_bad = torch.zeros(nw, dtype=torch.bool)
        self.reset()

    # ------------------------------------------------------------------ model
    def _compile(self, world_robot: list[int]) -> dict[str, np.ndarray]:
        nw, nl = len(world_robot), self.nleg_max
        ns = nl * _K
        f = lambda *s: np.zeros((nw, *s), dtype=np.float64)  # noqa: E731
        i_ = lambda *s: np.zeros((nw, *s), dtype=np.int64)  # noqa: E731
        a = {
            "nh": i_(),
            "leg_n": i_(nl),
            "slot_dof": np.full((nw, ns), -1, dtype=np.int64),
            "frame_pos": f(ns, 3),
            "frame_rot": np.tile(np.eye(3), (nw, ns, 1, 1)),
            "frame_qk": f(ns, 3, 3),
            "frame_qk2": f(ns, 3, 3),
            "frame_axis": f(ns, 3),
            "seg": f(ns, 3),
            "radius": f(ns),
            "body_mass": f(ns),
            "body_com": f(ns, 3),
            "body_inertia": f(ns, 3, 3),
            "armature": f(ns),
            "frictionloss": f(ns),
            "limited": i_(ns),
            "range_lo": f(ns),
            "range_hi": f(ns),
            "act_index": np.full((nw, ns), -1, dtype=np.int64),
            "ctrl_lo": f(ns),
            "ctrl_hi": f(ns),
            "c_mass": f(ns),
            "damping": f(self.nh_max),
            "gear": f(self.nh_max),
            "torso_mass": f(),
            "torso_com": f(3),
            "torso_inertia": f(3, 3),
            "torso_radius": f(),
            "torso_box": f(3),
            "torso_c_mass": f(),
            "torso_damping": f(),
            "torso_armature": f(),
            "site_slot": np.full((nw, nl), -1, dtype=np.int64),
            "site_offset": f(nl, 3),
            "timestep": f(),
            "gravity": f(3),
            "lim_k": f(),
            "lim_b": f(),
            "fr_b": f(),
            "c_k": f(),
            "c_b": f(),
            "c_mu": f(),
            "c_soft": f(),
            "c_enable": i_(),
            **force_arrays(nw, ns),
        }
        from robots.mjcf import LINK_FRICTION

        for w, ri in enumerate(world_robot):
            r = self.robots[ri]
            base = r.base
            total = base.inertial.mass + sum(lk.mass_properties().mass for lk in r.links)
            a["nh"][w] = r.dof
            d = 0
            u = 0
            for li, limb in enumerate(r.limbs):
                a["leg_n"][w, li] = len(limb.links)
                for k, link in enumerate(limb.links):
                    s = li * _K + k
                    a["slot_dof"][w, s] = d
                    if k == 0:
                        a["frame_pos"][w, s] = limb.base_pos
                        q = quat_mul(limb.base_quat, link.quat)
                    else:
                        a["frame_pos"][w, s] = limb.links[k - 1].end
                        q = link.quat
                    Q = quat_to_mat(q)
                    ax = np.asarray(link.joint.axis, dtype=np.float64)
                    Kx = _skew(ax)
                    a["frame_rot"][w, s] = Q
                    a["frame_qk"][w, s] = Q @ Kx
                    a["frame_qk2"][w, s] = Q @ Kx @ Kx
                    a["frame_axis"][w, s] = Q @ ax
                    a["seg"][w, s] = link.end
                    a["radius"][w, s] = link.radius
                    mp = link.mass_properties()
                    a["body_mass"][w, s] = mp.mass
                    a["body_com"][w, s] = mp.com
                    a["body_inertia"][w, s] = mp.matrix()
                    j = link.joint
                    a["armature"][w, s] = j.armature
                    a["frictionloss"][w, s] = j.frictionloss
                    a["limited"][w, s] = int(j.limited)
                    if j.range is not None:
                        a["range_lo"][w, s], a["range_hi"][w, s] = j.range
                    a["damping"][w, d] = j.damping
                    if link.actuator is not None:
                        a["act_index"][w, s] = u
                        a["gear"][w, d] = link.actuator.gear
                        a["ctrl_lo"][w, s], a["ctrl_hi"][w, s] = link.actuator.ctrlrange
                        u += 1
                    force_rows(a, w, s, link)
                    a["c_mass"][w, s] = total / len(r.limbs)
                    d += 1
                last = limb.links[-1]
                a["site_slot"][w, li] = li * _K + len(limb.links) - 1
                a["site_offset"][w, li] = (last.length + limb.tip_offset) * np.asarray(
                    last.direction, dtype=np.float64
                )
            a["torso_mass"][w] = base.inertial.mass
            a["torso_damping"][w] = base.damping
            a["torso_armature"][w] = base.armature
            a["torso_com"][w] = base.inertial.com
            a["torso_inertia"][w] = base.inertial.matrix()
            a["torso_radius"][w] = base.radius
            if base.box is not None:
                a["torso_box"][w] = base.box
            a["torso_c_mass"][w] = total
            o = r.options
            a["timestep"][w] = o.timestep
            a["gravity"][w] = o.gravity
            a["lim_k"][w], a["lim_b"][w], a["fr_b"][w] = reference_constants(o.timestep)
            a["c_k"][w], a["c_b"][w] = contact_constants(o.timestep)
            # MuJoCo combines two geoms' sliding friction by the maximum.
            a["c_mu"][w] = LINK_FRICTION[0]
            a["c_soft"][w] = CONTACT_SOFTNESS
            a["c_enable"][w] = int(o.ground)
        return a

    def model_struct(self, overrides: dict[str, wp.array] | None = None):
        """The Warp model struct, with some arrays replaced (rollout parameters)."""
        m = self._k.Model()
        arrays = dict(self._wp)
        if overrides:
            arrays.update(overrides)
        for name in _FIELDS:
            setattr(m, name, arrays[name])
        return m

    def _invweight(self) -> None:
        """MuJoCo's dof_invweight0 of the hinges: diag(M(qpos0)^-1) (slot order)."""
        M, _ = self.dynamics_terms(self._qpos0, torch.zeros(self.nworld, self.nv_max))
        iw = np.zeros((self.nworld, _K * self.nleg_max))
        sd = self._wp["slot_dof"].numpy()
        for w in range(self.nworld):
            n = int(self.nv[w])
            Minv = np.linalg.inv(M[w, :n, :n].double().numpy())
            for s in range(sd.shape[1]):
                if sd[w, s] >= 0:
                    iw[w, s] = Minv[6 + sd[w, s], 6 + sd[w, s]]
        self._wp["invweight0"].assign(iw.astype(np.float32 if self.dtype == "float32" else
                                                np.float64))

    def set_params(self, **values) -> None:
        """Set per-world ``damping`` / ``gear`` (scalar or broadcastable to (nworld, nh_max))."""
        for k, v in values.items():
            if k not in LEGGED_PARAMETERS:
                raise ValueError(
                    f"unknown parameter {k!r}: allowed {', '.join(LEGGED_PARAMETERS)}"
                )
            t = torch.broadcast_to(
                torch.as_tensor(v, dtype=self._torch_dtype), (self.nworld, self.nh_max)
            )
            if not torch.isfinite(t[self._hmask]).all():
                raise ValueError(f"parameter {k!r} must be finite")
            if k == "damping" and not (t[self._hmask] >= 0).all():
                raise ValueError("parameter 'damping' must be >= 0")
            self.params[k][self._hmask] = t[self._hmask]

    def update_model(self) -> None:
        """Nothing derives from the parameters here (kept for interface parity)."""

    # ------------------------------------------------------------------ state
    def initial_qpos(self) -> torch.Tensor:
        """(nworld, nq_max) each robot's initial state: torso at ``base.pos``, zero hinges."""
        return self._qpos0.clone()

    def _state_layout(self) -> tuple:
        return (
            (self.qpos, "qpos", self.nq_max, self._qmask, self._qpos0),
            (self.qvel, "qvel", self.nv_max, self._vmask, None),
        )

    def _positions(self) -> None:
        wp.launch(self._k.sites, dim=self.nworld, inputs=[self._model, self._qpos],
                  outputs=[self._site], device=self.wp_device)

    # ------------------------------------------------------------------ stepping
    def _step_args(self, lo: int = 0, hi: int | None = None) -> list:
        """Arguments of the step kernel over worlds [lo, hi) (views of the full arrays)."""
        hi = self.nworld if hi is None else hi
        if lo == 0 and hi == self.nworld:
            m = self._model
        else:
            m = self._k.Model()
            for name in _FIELDS:
                setattr(m, name, self._wp[name][lo:hi])
        qp, qv, ci, co, b, c, site, xpos = (
            x[lo:hi] for x in (self._qpos, self._qvel, self._ctrl_in, self._ctrl, self._bad,
                               self._cls, self._site, self._no_xpos)
        )
        return [m, self._S(self.max_qvel), self.frame_skip, qp, qv, ci, b, c, 1, qp, qv, co,
                b, c, site, xpos]

    # ------------------------------------------------------------------ tests and tools
    def dynamics_terms(self, qpos=None, qvel=None, contact: bool = False):
        """Mass matrix and zero-control ``qfrc_smooth`` at the given (or current) state.

        Returns:
            (M (nworld, nv_max, nv_max), f (nworld, nv_max)) torch copies; ``f = -qfrc_bias
            - damping qd`` (plus the contact forces if ``contact``), MuJoCo's dof order.
        """
        def arr(x, default):
            t = default if x is None else torch.as_tensor(x, dtype=self._torch_dtype)
            return wp.from_torch(t.to(self.qpos.device, self._torch_dtype).contiguous())

        qp = arr(qpos, self.qpos)
        qv = arr(qvel, self.qvel)
        M = wp.zeros((self.nworld, self.nv_max, self.nv_max), dtype=self._S,
                     device=self.wp_device)
        f = wp.zeros((self.nworld, self.nv_max), dtype=self._S, device=self.wp_device)
        wp.launch(self._k.terms, dim=self.nworld, inputs=[self._model, qp, qv, int(contact)],
                  outputs=[M, f], device=self.wp_device)
        return wp.to_torch(M).clone(), wp.to_torch(f).clone()

    # ------------------------------------------------------------------ rollout hooks
    # (rollout: qpos0 (nworld, nq_max), qvel0 (nworld, nv_max), parameters ``damping`` and
    # ``gear`` (nworld, nh_max))
    _rollout_names = LEGGED_PARAMETERS
    _rollout_kind = " for a legged simulator"

    def _rollout_widths(self) -> tuple[int, int, int]:
        return self.nq_max, self.nv_max, self.nh_max

    def _rollout_kernels(self):
        return _kernels.build(self.dtype, self.nleg_max, True)


_MAT33 = ("frame_rot", "frame_qk", "frame_qk2", "body_inertia", "torso_inertia")
_VEC3 = ("frame_pos", "frame_axis", "seg", "body_com", "torso_com", "torso_box", "site_offset",
         "gravity")
_FIELDS = (
    "nh", "leg_n", "slot_dof", "frame_pos", "frame_rot", "frame_qk", "frame_qk2",
    "frame_axis", "seg", "radius", "body_mass", "body_com", "body_inertia", "armature",
    "frictionloss", "limited", "range_lo", "range_hi", "act_index", "ctrl_lo", "ctrl_hi",
    "invweight0", "c_mass", "damping", "gear", "torso_mass", "torso_com", "torso_inertia",
    "torso_radius", "torso_box", "torso_c_mass", "torso_damping", "torso_armature",
    "site_slot", "site_offset", "timestep", "gravity",
    "lim_k", "lim_b", "fr_b", "c_k", "c_b", "c_mu", "c_soft", "c_enable",
    *force_arrays(1, 1),
)

#: The legged simulator's rollout (the same function: :func:`casnet_warp.sim.autograd.rollout`
#: dispatches on the simulator).
rollout_legged = rollout

__all__ = [
    "CONTACT_SOFTNESS",
    "LEGGED_PARAMETERS",
    "LeggedWarpSimulator",
    "contact_constants",
    "is_legged",
]
