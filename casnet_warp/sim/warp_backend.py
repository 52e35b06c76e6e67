"""The project's own simulator: Warp kernels for batched fixed-base articulated robots.

:class:`WarpSimulator` steps a mixed batch (worlds of different DOF in one launch, one Warp
thread per world) of fixed-base trees (planar reachers, 3-D manipulators) with MuJoCo's
semantics for everything :func:`robots.mjcf.to_mjcf` writes: timestep, RK4 or semi-implicit
Euler (implicit damping), joint damping, armature, friction loss and joint limits (MuJoCo's
soft constraints with the default ``solref``/``solimp``, solved exactly), gear, control
clamping, gravity, joint springs, joint actuator force limits and position / velocity /
general (fixed gain, affine bias) actuators with force ranges. See ``docs/sim.md`` for the
model and the measured agreement with MuJoCo C.

State tensors are ``torch`` views of the Warp arrays (zero copy, CPU), padded as described
in :mod:`casnet_warp.sim.base`. Gradients: :meth:`WarpSimulator.rollout`
(:func:`casnet_warp.sim.autograd.rollout`). Kernels: :mod:`casnet_warp.sim.kernels.fixed`;
the chunked, threaded stepping: :class:`casnet_warp.sim.warp_batch.WarpBatch`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
import warp as wp

from casnet_warp.sim.base import expand_worlds, quiet_warp
from casnet_warp.sim.kernels import fixed as _kernels
from casnet_warp.sim.model_arrays import (
    DEFAULT_MAX_QVEL,
    FORCE_FLOAT,
    PARAMETERS,
    ModelArrays,
    compile_model,
)
from casnet_warp.sim.warp_batch import (
    CHUNKS_PER_THREAD,
    MIN_WORLDS_PER_THREAD,
    WarpBatch,
    warp_device,
)
from robots.model import Robot

# Model-struct fields that are float arrays of per-world data (cast to the sim's dtype).
_FLOAT_FIELDS = (
    "length",
    "radius",
    "density",
    "mass",
    "armature",
    "damping",
    "frictionloss",
    "range_lo",
    "range_hi",
    "gear",
    "ctrl_lo",
    "ctrl_hi",
    "site_offset",
    "timestep",
    "lim_k",
    "lim_b",
    "fr_b",
    *FORCE_FLOAT,
)
_INT_FIELDS = ("link_root", "link_limb", "capsule", "limited", "act_index", "site_link",
               "affine")
_PLANAR_FLOAT = ("pl_sign",)
_PLANAR_VEC2 = ("pl_dir", "pl_root", "pl_grav")
_PLANAR_VEC3 = ("pl_e1", "pl_e2", "pl_n")
_VEC3_FIELDS = ("root_pos", "axis", "direction", "com", "gravity", "frame_axis")
# Model-array name -> struct field name where they differ.
_STRUCT_NAME = {"mass": "mass_in", "com": "com_in"}
#: Arrays computed from the parameters by the set-up kernels.
DERIVED = ("body_mass", "body_com", "body_inertia", "body_planar", "invweight0")


class WarpSimulator(WarpBatch):
    """Batched simulator on the project's Warp kernels (CPU).

    Args:
        robots: distinct fixed-base robots (no ground); all share one integrator and
            frame_skip (timestep and gravity may differ).
        worlds_per_robot: worlds of each robot (an int for all, or one per robot), laid out
            robot-major (:func:`casnet_warp.sim.base.expand_worlds`).
        dtype: ``"float32"`` (default) or ``"float64"``.
        nlink_max: pad to this many links (default: the largest robot's DOF); batches with
            the same value share compiled kernels.
        max_qvel: a world whose |qvel| exceeds this bound (rad/s), or whose state becomes
            non-finite, is frozen at its last good state and reported by :meth:`bad_worlds`.
        raise_on_bad: raise :class:`~casnet_warp.sim.base.SimulationError` from ``step`` as
            soon as a world goes bad (otherwise call :meth:`check`).
        nthread: CPU threads that step the batch (Warp releases the GIL while a kernel runs;
            the worlds are cut into ``CHUNKS_PER_THREAD`` contiguous chunks per thread that
            the threads take in turn). Default: 2 (or the CPU count if smaller) when there are at
            least ``2 * MIN_WORLDS_PER_THREAD`` worlds, else 1.
        capture: replay each chunk's step launch from a captured Warp CPU graph.
        planar: use the planar dynamics where all of a robot's joint axes are parallel
            (exact, faster); ``False`` runs the general 3-D path everywhere.

    Attributes (besides :class:`~casnet_warp.sim.base.Simulator`'s):
        xpos: (nworld, nlink_max, 3) world positions of the link frames (joint centres).
        params: dict of (nworld, nlink_max) tensors ``length``, ``damping``, ``gear``; edit
            them in place, then call :meth:`update_model` (or use :meth:`set_params`).
        timestep: (nworld,) physics timestep; frame_skip: physics steps per ``step``.
        rollout_bad: (nworld,) bool, the worlds the last differentiable rollout froze.
    """

    def __init__(
        self,
        robots: Sequence[Robot],
        worlds_per_robot: int | Sequence[int] = 1,
        *,
        dtype: str = "float32",
        nlink_max: int | None = None,
        max_qvel: float = DEFAULT_MAX_QVEL,
        raise_on_bad: bool = False,
        nthread: int | None = None,
        capture: bool = True,
        planar: bool = True,
        device: str = "cpu",
    ):
        quiet_warp()
        wp.init()
        self.wp_device = warp_device(device)
        self.robots = list(robots)
        world_robot = expand_worlds(self.robots, worlds_per_robot)
        self.model: ModelArrays = compile_model(self.robots, world_robot, nlink_max, planar)
        self.nworld = self.model.nworld
        self.dtype = dtype
        self.nlink_max = self.model.nlink_max
        self.nu_max = self.model.nu_max
        self.nsite_max = self.model.nsite_max
        self.integrator = self.model.integrator
        self.frame_skip = self.model.frame_skip
        self._set_kernels(
            _kernels.build(dtype, self.nlink_max, self.integrator, False), max_qvel, raise_on_bad
        )

        a = self.model.arrays
        nw, n = self.nworld, self.nlink_max
        self._wp: dict[str, wp.array] = {}
        dev = self.wp_device
        for name in _FLOAT_FIELDS:
            self._wp[_STRUCT_NAME.get(name, name)] = wp.array(a[name], dtype=self._S, device=dev)
        for name in _INT_FIELDS:
            self._wp[name] = wp.array(a[name].astype(np.int32), dtype=int,
                                      device=self.wp_device)
        self._wp["ndof"] = wp.array(a["ndof"].astype(np.int32), dtype=int,
                                    device=self.wp_device)
        self._wp["planar"] = wp.array(a["planar"].astype(np.int32), dtype=int,
                                      device=self.wp_device)
        self._wp["extra"] = wp.array(a["extra"].astype(np.int32), dtype=int,
                                     device=self.wp_device)
        for name in _PLANAR_FLOAT:
            self._wp[name] = wp.array(a[name], dtype=self._S, device=self.wp_device)
        for name in _PLANAR_VEC2:
            self._wp[name] = wp.array(a[name], dtype=self._k.vec2, device=self.wp_device)
        for name in _PLANAR_VEC3:
            self._wp[name] = wp.array(a[name], dtype=self._k.vec3, device=self.wp_device)
        for name in _VEC3_FIELDS:
            self._wp[_STRUCT_NAME.get(name, name)] = wp.array(a[name], dtype=self._k.vec3,
                                                              device=dev)
        for name in ("frame_rot", "frame_qk", "frame_qk2"):
            self._wp[name] = wp.array(a[name], dtype=self._k.mat33, device=self.wp_device)
        self._wp["inertia_in"] = wp.array(a["inertia"], dtype=self._k.vec6, device=self.wp_device)
        self._wp["body_mass"] = wp.zeros((nw, n), dtype=self._S, device=self.wp_device)
        self._wp["body_com"] = wp.zeros((nw, n), dtype=self._k.vec3, device=self.wp_device)
        self._wp["body_inertia"] = wp.zeros((nw, n), dtype=self._k.mat33, device=self.wp_device)
        self._wp["invweight0"] = wp.zeros((nw, n), dtype=self._S, device=self.wp_device)
        self._wp["body_planar"] = wp.zeros((nw, n), dtype=self._k.vec3, device=self.wp_device)

        # State.
        self._alloc_state(n, n)
        self._reset_views: tuple | None = None
        self._xpos = wp.zeros((nw, n), dtype=self._k.vec3, device=self.wp_device)
        self.xpos = wp.to_torch(self._xpos)
        self.params = {k: wp.to_torch(self._wp[k]) for k in PARAMETERS}
        self.timestep = wp.to_torch(self._wp["timestep"])

        self.world_robot = torch.as_tensor(self.model.world_robot, dtype=torch.long)
        self.nq = torch.as_tensor(a["ndof"], dtype=torch.long)
        self.nv = self.nq.clone()
        self.nu = torch.as_tensor(a["nu"], dtype=torch.long)
        self.nsite = torch.as_tensor(a["nsite"], dtype=torch.long)
        self._qmask = torch.arange(n)[None, :] < self.nq[:, None]  # (nworld, nlink_max)
        self._vmask = self._pmask = self._qmask  # qvel and parameters: the same entries

        self._model_full = self.model_struct()
        self._init_stepping(nthread, capture)
        self.rollout_bad = torch.zeros(nw, dtype=torch.bool)

        self.update_model()
        self.reset()

    # ------------------------------------------------------------------ model
    def model_struct(self, overrides: dict[str, wp.array] | None = None, lo=0, hi=None):
        """The Warp model struct over worlds [lo, hi), with some arrays replaced."""
        m = self._k.Model()
        arrays = dict(self._wp)
        if overrides:
            arrays.update(overrides)
        hi = self.nworld if hi is None else hi
        full = lo == 0 and hi == self.nworld
        for name, arr in arrays.items():
            setattr(m, name, arr if full else arr[lo:hi])
        return m

    def update_model(self) -> None:
        """Recompute what depends on the parameters (link inertia from the capsule at the
        current length, MuJoCo's ``dof_invweight0``) and the kinematics; call after editing
        :attr:`params` in place."""
        w = self._wp
        m = self._model_full
        wp.launch(
            self._k.inertia,
            dim=(self.nworld, self.nlink_max),
            inputs=[m],
            outputs=[w["body_mass"], w["body_com"], w["body_inertia"], w["body_planar"]],
            device=self.wp_device,
        )
        wp.launch(self._k.invweight, dim=self.nworld, inputs=[m], outputs=[w["invweight0"]],
                  device=self.wp_device)
        self._positions()

    def set_params(self, **values: torch.Tensor | np.ndarray | float) -> None:
        """Set per-world parameters (``length``, ``damping``, ``gear``): each value is a
        scalar or broadcastable to (nworld, nlink_max); padded entries stay untouched."""
        for k, v in values.items():
            if k not in PARAMETERS:
                raise ValueError(f"unknown parameter {k!r}: allowed {', '.join(PARAMETERS)}")
            t = torch.as_tensor(v, dtype=self._torch_dtype)
            t = torch.broadcast_to(t, (self.nworld, self.nlink_max))
            if not torch.isfinite(t[self._qmask]).all():
                raise ValueError(f"parameter {k!r} must be finite")
            if k == "length" and not (t[self._qmask] > 0).all():
                raise ValueError("parameter 'length' must be > 0")
            if k in ("damping",) and not (t[self._qmask] >= 0).all():
                raise ValueError(f"parameter {k!r} must be >= 0")
            p = self.params[k]
            p[self._qmask] = t[self._qmask]
        self.update_model()

    # ------------------------------------------------------------------ state
    def _state_layout(self) -> tuple:
        n = self.nlink_max
        return (
            (self.qpos, "qpos", n, self._qmask, None),
            (self.qvel, "qvel", n, self._qmask, None),
        )

    def reset_row(self, qpos: np.ndarray | None = None, qvel: np.ndarray | None = None) -> None:
        """:meth:`reset` of a one-world simulator to rows already checked, without torch:
        ``qpos``/``qvel`` (nlink_max,) finite numpy (entries past the robot's DOF ignored;
        None: zeros). Used by the single-robot env."""
        if self.nworld != 1:
            raise ValueError(f"reset_row needs a one-world simulator, this one has {self.nworld}")
        if self._reset_views is None:
            # the kinematics launch recorded once (its arguments are these same arrays)
            kin = wp.launch(self._k.kinematics, dim=self.nworld,
                            inputs=[self._model_full, self._qpos],
                            outputs=[self._site, self._xpos], device=self.wp_device,
                            record_cmd=True)
            self._reset_views = (self._qpos.numpy(), self._qvel.numpy(), self._ctrl.numpy(),
                                 self._cls.numpy(), int(self.nq[0]), kin)
        qp, qv, ctrl, cls, n, kin = self._reset_views
        for state, val in ((qp, qpos), (qv, qvel)):
            state[0] = 0.0
            if val is not None:
                state[0, :n] = val[:n]
        ctrl[0] = 0.0
        self._bad_np[0] = 0
        cls[0] = 0
        kin.launch()

    def _positions(self) -> None:
        wp.launch(
            self._k.kinematics,
            dim=self.nworld,
            inputs=[self._model_full, self._qpos],
            outputs=[self._site, self._xpos],
            device=self.wp_device,
        )

    # ------------------------------------------------------------------ stepping
    def _step_args(self, lo: int, hi: int) -> list:
        m = self.model_struct(lo=lo, hi=hi)
        qp, qv, ci, co, b, c = (
            x[lo:hi]
            for x in (self._qpos, self._qvel, self._ctrl_in, self._ctrl, self._bad, self._cls)
        )
        return [
            m,
            self._S(self.max_qvel),
            self.frame_skip,
            qp,
            qv,
            ci,
            b,
            c,
            1,
            qp,
            qv,
            co,
            b,
            c,
            self._site[lo:hi],
            self._xpos[lo:hi],
        ]

    # ------------------------------------------------------------------ tests and tools
    def dynamics_terms(self, qpos=None, qvel=None):
        """Mass matrix, bias forces and zero-control qacc at the given (or current) state.

        Returns:
            (M (nworld, nlink_max, nlink_max), qfrc_bias (nworld, nlink_max),
            qacc (nworld, nlink_max)) as torch tensors (copies).
        """
        k = self._k
        nw, n = self.nworld, self.nlink_max
        qp = wp.from_torch(
            (
                self.qpos if qpos is None else torch.as_tensor(qpos, dtype=self._torch_dtype)
            ).to(self.qpos.device).contiguous()
        )
        qv = wp.from_torch(
            (
                self.qvel if qvel is None else torch.as_tensor(qvel, dtype=self._torch_dtype)
            ).to(self.qvel.device).contiguous()
        )
        M = wp.zeros((nw, n, n), dtype=self._S, device=self.wp_device)
        C = wp.zeros((nw, n), dtype=self._S, device=self.wp_device)
        acc = wp.zeros((nw, n), dtype=self._S, device=self.wp_device)
        m = self.model_struct()
        wp.launch(k.terms, dim=nw, inputs=[m, qp, qv], outputs=[M, C, acc],
                  device=self.wp_device)
        return wp.to_torch(M).clone(), wp.to_torch(C).clone(), wp.to_torch(acc).clone()

    # ------------------------------------------------------------------ rollout hooks
    # (rollout: state and parameters (nworld, nlink_max), parameters ``length``, ``damping``,
    # ``gear``)
    _rollout_names = PARAMETERS

    @property
    def _xpos_width(self) -> int:
        return self.nlink_max

    def _rollout_widths(self) -> tuple[int, int, int]:
        n = self.nlink_max
        return n, n, n

    def _rollout_kernels(self):
        return _kernels.build(self.dtype, self.nlink_max, self.integrator, True)

    def _rollout_model(self, k, params: dict[str, wp.array]):
        """With the rollout's own parameters, the quantities that depend on them (link mass
        properties, ``dof_invweight0``) are recomputed on the tape into new arrays."""
        if not params:
            return self.model_struct()
        nw, n = self.nworld, self.nlink_max

        def z(dtype):
            return wp.zeros((nw, n), dtype=dtype, device=self.wp_device, requires_grad=True)

        d = {
            "body_mass": z(k.scalar),
            "body_com": z(k.vec3),
            "body_inertia": z(k.mat33),
            "body_planar": z(k.vec3),
            "invweight0": z(k.scalar),
        }
        m = self.model_struct(overrides={**params, **d})
        wp.launch(
            k.inertia,
            dim=(nw, n),
            inputs=[m],
            outputs=[d["body_mass"], d["body_com"], d["body_inertia"], d["body_planar"]],
            device=self.wp_device,
        )
        wp.launch(k.invweight, dim=nw, inputs=[m], outputs=[d["invweight0"]], device=self.wp_device)
        return m


__all__ = ["CHUNKS_PER_THREAD", "DERIVED", "MIN_WORLDS_PER_THREAD", "WarpSimulator"]
