"""Compile a mixed list of robots into per-world model arrays for the Warp backend.

Every per-link quantity becomes an array of shape ``(nworld, nlink_max)`` (vectors
``(nworld, nlink_max, 3)``), padded past each world's own link count with values that keep
the padded rows inert (zero mass, unit axis, no actuator). Rows are per *world*, not per
robot, so morphology parameters (link lengths, damping, gear) may differ between worlds of
the same robot and gradients flow per world.

A fixed-base robot is a set of serial chains (limbs) hanging from a base that does not move.
Link ``i`` (in :attr:`robots.model.Robot.links` order) is the child of link ``i - 1`` unless
it is the first link of its limb, in which case its parent is the base. This is all the tree
structure the kernels need: ``link_root[w, i]`` says which links start a limb.

Constraint constants follow MuJoCo's defaults for what :func:`robots.mjcf.to_mjcf` writes
(no ``solref``/``solimp`` attributes, so MuJoCo's defaults apply), see ``docs/sim.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from robots.geometry import quat_mul
from robots.model import Robot, quat_to_mat

#: MuJoCo's default ``solref`` (time constant, damping ratio) of joint limits and friction loss.
SOLREF = (0.02, 1.0)
#: MuJoCo's default ``solimp`` (dmin, dmax, width, midpoint, power).
SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)

#: Default bound on |qvel| (rad/s) above which a world counts as exploded. MuJoCo itself only
#: rejects |qvel| > 1e10; 1e4 rad/s is far above anything these robots reach under their
#: torque limits (a reacher link spins at < 100 rad/s) and far below float32 trouble.
DEFAULT_MAX_QVEL = 1.0e4

#: Largest number of links (hinge DOF) per world the kernels are built for.
MAX_LINKS = 16


@dataclass
class ModelArrays:
    """Per-world model arrays (numpy, float64; the backend casts to its dtype).

    Sizes: ``nworld`` worlds, ``nlink_max`` links (= hinge DOF) per world at most,
    ``nu_max`` actuators, ``nsite_max`` tip sites (one per limb).

    Attributes:
        robots: the distinct robots.
        world_robot: (nworld,) int, index into ``robots``.
        ndof, nu, nsite: (nworld,) int, valid lengths per world.
        link_root: (nworld, nlink_max) int, 1 if the link is the first of its limb.
        link_limb: (nworld, nlink_max) int, limb index of the link (-1 for padding).
        frame_rot: (nworld, nlink_max, 3, 3) rotation of the link frame (before the joint
            turns) relative to its parent link frame; for a limb's first link, relative to
            the world (fixed base: ``base_quat * link.quat``).
        frame_qk, frame_qk2: (nworld, nlink_max, 3, 3) ``frame_rot @ K`` and
            ``frame_rot @ K @ K`` with K the cross-product matrix of the joint axis (the
            joint rotation by Rodrigues' formula without a matrix product per step).
        frame_axis: (nworld, nlink_max, 3) ``frame_rot @ axis``: the joint axis in the parent
            frame (in the world for a limb's first link).
        root_pos: (nworld, nlink_max, 3) world position of a limb's attachment point (valid
            where ``link_root``).
        axis: (nworld, nlink_max, 3) joint axis in the link frame.
        direction: (nworld, nlink_max, 3) unit vector along which the link extends.
        length: (nworld, nlink_max) link length (differentiable parameter).
        radius, density: (nworld, nlink_max) capsule radius and density.
        capsule: (nworld, nlink_max) int, 1 if the link's mass properties come from its
            capsule (recomputed from ``length``), 0 if they are explicit (held fixed).
        mass: (nworld, nlink_max) explicit mass (used where ``capsule == 0``).
        com: (nworld, nlink_max, 3) explicit centre of mass in the link frame.
        inertia: (nworld, nlink_max, 6) explicit inertia about the com (xx, yy, zz, xy, xz, yz).
        armature, damping, frictionloss: (nworld, nlink_max).
        limited: (nworld, nlink_max) int; range_lo, range_hi: (nworld, nlink_max).
        act_index: (nworld, nlink_max) int, column of ``ctrl`` driving the joint, -1 if passive.
        gear: (nworld, nlink_max) (0 where passive); ctrl_lo, ctrl_hi: (nworld, nlink_max).
        affine: (nworld, nlink_max) int, 1 if the link's actuator is not a plain motor
            (:attr:`robots.model.Actuator.is_motor` false): its force is ``act_gain * u +
            act_bias0 + act_bias1 gear q + act_bias2 gear qd``, clamped to ``[act_frc_lo,
            act_frc_hi]``, times ``gear``; act_gain, act_bias0, act_bias1, act_bias2,
            act_frc_lo, act_frc_hi: (nworld, nlink_max) (gain 1, bias 0, range +-inf for a
            motor, a passive joint and padding).
        jnt_frc_lo, jnt_frc_hi: (nworld, nlink_max) the joint's ``actuatorfrcrange`` (+-inf
            where unlimited).
        stiffness, springref: (nworld, nlink_max) the joint spring (N m / rad, rad).
        extra: (nworld,) int, 1 if a world has any of: an affine actuator, a joint actuator
            force limit, a spring (the kernels skip those terms in other worlds).
        site_link: (nworld, nsite_max) int, link carrying the tip site (-1 for padding).
        site_offset: (nworld, nsite_max) tip offset beyond the link end.
        timestep: (nworld,); gravity: (nworld, 3).
        planar: (nworld,) int, 1 where every joint axis is parallel to one plane normal ``n``
            (the kernels then use a planar version of the same dynamics).
        pl_sign: (nworld, nlink_max) +-1, joint axis along +n or -n; pl_e1, pl_e2, pl_n:
            (nworld, nlink_max, 3) the plane basis (e1, e2, n) in each link's frame at
            q = 0; pl_dir: (nworld, nlink_max, 2) the link direction in the plane at q = 0;
            pl_root: (nworld, nlink_max, 2) a limb's attachment point in the plane;
            pl_grav: (nworld, 2) gravity in the plane.
        lim_k, lim_b: (nworld,) MuJoCo's reference-acceleration stiffness and damping of a
            joint limit (from ``solref``/``solimp`` and the timestep); fr_b: (nworld,) damping
            of a friction-loss constraint.
        integrator: ``"RK4"`` or ``"Euler"`` (one for the whole batch).
        frame_skip: physics steps per ``step`` (one for the whole batch).
    """

    robots: list[Robot]
    world_robot: np.ndarray
    nlink_max: int
    nu_max: int
    nsite_max: int
    integrator: str
    frame_skip: int
    arrays: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def nworld(self) -> int:
        return int(self.world_robot.shape[0])

    def __getattr__(self, name: str) -> np.ndarray:
        arrays = self.__dict__.get("arrays")
        if arrays is not None and name in arrays:
            return arrays[name]
        raise AttributeError(name)


def _check_supported(robot: Robot) -> None:
    if robot.base.floating:
        raise ValueError(
            f"robot {robot.name!r} has a floating base: the warp backend simulates fixed-base "
            "trees only (use backend='mujoco' or 'mjwarp' for crawlers)"
        )
    if robot.options.ground:
        raise ValueError(
            f"robot {robot.name!r} has a ground plane (contacts): the warp backend has no "
            "contact model (use backend='mujoco' or 'mjwarp')"
        )


def reference_constants(timestep: float) -> tuple[float, float, float]:
    """MuJoCo's (K, B) of a joint limit and B of a friction-loss row for ``timestep``.

    MuJoCo (``mj_makeImpedance``): ``timeconst = max(solref[0], 2 * timestep)`` (refsafe),
    ``K = 1 / (dmax^2 timeconst^2 dampratio^2)``, ``B = 2 / (dmax timeconst)`` with
    ``dmax = solimp[1]``; the limit's reference acceleration is ``-B v - K imp r``.
    """
    tc = max(SOLREF[0], 2.0 * timestep)
    dr = SOLREF[1]
    dmax = SOLIMP[1]
    k = 1.0 / (dmax * dmax * tc * tc * dr * dr)
    b = 2.0 / (dmax * tc)
    return k, b, b


def compile_model(
    robots: Sequence[Robot],
    world_robot: Sequence[int],
    nlink_max: int | None = None,
    planar: bool = True,
) -> ModelArrays:
    """Build the padded per-world arrays of a mixed batch.

    Args:
        robots: distinct robots (fixed base, no ground).
        world_robot: (nworld,) index into ``robots`` for each world.
        nlink_max: pad to this many links (default: the largest robot's DOF). Padding more
            than needed lets batches of different robots share compiled kernels.

    Returns:
        The :class:`ModelArrays`.
    """
    robots = list(robots)
    if not robots:
        raise ValueError("need at least one robot")
    for r in robots:
        _check_supported(r)
    wr = np.asarray(world_robot, dtype=np.int64)
    if wr.ndim != 1 or wr.size == 0:
        raise ValueError("world_robot must be a non-empty 1-D sequence of robot indices")
    if wr.min() < 0 or wr.max() >= len(robots):
        raise ValueError(f"world_robot holds indices outside [0, {len(robots)})")
    integrators = {r.options.integrator for r in robots}
    if len(integrators) > 1:
        raise ValueError(
            "all robots of one warp simulator must use the same integrator, got "
            + ", ".join(f"{r.name}: {r.options.integrator}" for r in robots)
        )
    skips = {r.options.frame_skip for r in robots}
    if len(skips) > 1:
        raise ValueError(
            "all robots of one warp simulator must use the same frame_skip, got "
            + ", ".join(f"{r.name}: {r.options.frame_skip}" for r in robots)
        )
    need = max(r.dof for r in robots)
    n = need if nlink_max is None else int(nlink_max)
    if n < need:
        raise ValueError(f"nlink_max = {n} is smaller than the largest robot's DOF {need}")
    if n > MAX_LINKS:
        raise ValueError(f"robots with more than {MAX_LINKS} links are not supported (got {n})")
    nu_max = max(max(r.nu for r in robots), 1)
    nsite_max = max(len(r.limbs) for r in robots)

    # Per-robot rows first, then gather per world.
    nr = len(robots)
    z = lambda *s: np.zeros((nr, *s), dtype=np.float64)  # noqa: E731
    zi = lambda *s: np.zeros((nr, *s), dtype=np.int64)  # noqa: E731
    a = {
        "ndof": zi(),
        "nu": zi(),
        "nsite": zi(),
        "link_root": zi(n),
        "link_limb": np.full((nr, n), -1, dtype=np.int64),
        "frame_rot": np.tile(np.eye(3), (nr, n, 1, 1)),
        "root_pos": z(n, 3),
        "axis": np.tile(np.array([0.0, 0.0, 1.0]), (nr, n, 1)),
        "direction": np.tile(np.array([1.0, 0.0, 0.0]), (nr, n, 1)),
        "length": z(n),
        "radius": z(n),
        "density": z(n),
        "capsule": zi(n),
        "mass": z(n),
        "com": z(n, 3),
        "inertia": z(n, 6),
        "armature": z(n),
        "damping": z(n),
        "frictionloss": z(n),
        "limited": zi(n),
        "range_lo": z(n),
        "range_hi": z(n),
        "act_index": np.full((nr, n), -1, dtype=np.int64),
        "gear": z(n),
        "ctrl_lo": z(n),
        "ctrl_hi": z(n),
        **force_arrays(nr, n),
        "site_link": np.full((nr, nsite_max), -1, dtype=np.int64),
        "site_offset": z(nsite_max),
        "timestep": z(),
        "gravity": z(3),
        "lim_k": z(),
        "lim_b": z(),
        "fr_b": z(),
        "planar": zi(),
        "pl_sign": np.ones((nr, n)),
        "pl_dir": z(n, 2),
        "pl_e1": z(n, 3),
        "pl_e2": z(n, 3),
        "pl_n": z(n, 3),
        "pl_root": z(n, 2),
        "pl_grav": z(2),
    }
    for ri, r in enumerate(robots):
        a["ndof"][ri] = r.dof
        a["nu"][ri] = r.nu
        a["nsite"][ri] = len(r.limbs)
        base = np.asarray(r.base.pos, dtype=np.float64)
        i = 0
        u = 0
        for li, limb in enumerate(r.limbs):
            for k, link in enumerate(limb.links):
                if k == 0:
                    a["link_root"][ri, i] = 1
                    a["root_pos"][ri, i] = base + np.asarray(limb.base_pos, dtype=np.float64)
                    a["frame_rot"][ri, i] = quat_to_mat(quat_mul(limb.base_quat, link.quat))
                else:
                    a["frame_rot"][ri, i] = quat_to_mat(link.quat)
                a["link_limb"][ri, i] = li
                a["axis"][ri, i] = link.joint.axis
                a["direction"][ri, i] = link.direction
                a["length"][ri, i] = link.length
                a["radius"][ri, i] = link.radius
                a["density"][ri, i] = link.density
                a["capsule"][ri, i] = 1 if link.inertial is None else 0
                mp = link.mass_properties()
                a["mass"][ri, i] = mp.mass
                a["com"][ri, i] = mp.com
                a["inertia"][ri, i] = mp.inertia
                j = link.joint
                a["armature"][ri, i] = j.armature
                a["damping"][ri, i] = j.damping
                a["frictionloss"][ri, i] = j.frictionloss
                if j.range is not None:
                    a["limited"][ri, i] = 1
                    a["range_lo"][ri, i], a["range_hi"][ri, i] = j.range
                if link.actuator is not None:
                    a["act_index"][ri, i] = u
                    a["gear"][ri, i] = link.actuator.gear
                    a["ctrl_lo"][ri, i], a["ctrl_hi"][ri, i] = link.actuator.ctrlrange
                    u += 1
                force_rows(a, ri, i, link)
                i += 1
            a["site_link"][ri, li] = i - 1
            a["site_offset"][ri, li] = limb.tip_offset
        o = r.options
        if planar:
            _planar_rows(a, ri, r.dof, o.gravity)
        a["timestep"][ri] = o.timestep
        a["gravity"][ri] = o.gravity
        a["lim_k"][ri], a["lim_b"][ri], a["fr_b"][ri] = reference_constants(o.timestep)

    ax = a["axis"]
    K = np.zeros((nr, n, 3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -ax[..., 2], ax[..., 1], -ax[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = ax[..., 2], -ax[..., 1], ax[..., 0]
    a["frame_qk"] = a["frame_rot"] @ K
    a["frame_qk2"] = a["frame_qk"] @ K
    a["frame_axis"] = np.einsum("rnij,rnj->rni", a["frame_rot"], ax)
    per_world = {k: np.ascontiguousarray(v[wr]) for k, v in a.items()}
    return ModelArrays(
        robots=robots,
        world_robot=wr,
        nlink_max=n,
        nu_max=nu_max,
        nsite_max=nsite_max,
        integrator=robots[0].options.integrator,
        frame_skip=robots[0].options.frame_skip,
        arrays=per_world,
    )


def force_rows(a: dict[str, np.ndarray], row: int, i: int, link) -> None:
    """Fill the affine-actuator, joint-force-limit and spring entries of ``link`` at
    ``a[...][row, i]`` (fixed-base link ``i`` or legged slot ``i``) and the world flag."""
    act, j = link.actuator, link.joint
    if act is not None and not act.is_motor:
        gain, bias = act.gain_bias()
        a["affine"][row, i] = 1
        a["act_gain"][row, i] = gain
        a["act_bias0"][row, i], a["act_bias1"][row, i], a["act_bias2"][row, i] = bias
        if act.forcerange is not None:
            a["act_frc_lo"][row, i], a["act_frc_hi"][row, i] = act.forcerange
        a["extra"][row] = 1
    if j.actuatorfrcrange is not None:
        a["jnt_frc_lo"][row, i], a["jnt_frc_hi"][row, i] = j.actuatorfrcrange
        a["extra"][row] = 1
    if j.stiffness != 0.0:
        a["stiffness"][row, i] = j.stiffness
        a["springref"][row, i] = j.springref
        a["extra"][row] = 1


#: Per-link (legged: per-slot) float arrays of :func:`force_rows`, int ones, their fill.
FORCE_FLOAT = ("act_gain", "act_bias0", "act_bias1", "act_bias2", "act_frc_lo", "act_frc_hi",
               "jnt_frc_lo", "jnt_frc_hi", "stiffness", "springref")


def force_arrays(nw: int, n: int) -> dict[str, np.ndarray]:
    """Empty (motor, no limit, no spring) :func:`force_rows` arrays for ``nw`` rows of ``n``
    links or slots."""
    return {
        "affine": np.zeros((nw, n), dtype=np.int64),
        "act_gain": np.ones((nw, n)),
        "act_bias0": np.zeros((nw, n)),
        "act_bias1": np.zeros((nw, n)),
        "act_bias2": np.zeros((nw, n)),
        "act_frc_lo": np.full((nw, n), -np.inf),
        "act_frc_hi": np.full((nw, n), np.inf),
        "jnt_frc_lo": np.full((nw, n), -np.inf),
        "jnt_frc_hi": np.full((nw, n), np.inf),
        "stiffness": np.zeros((nw, n)),
        "springref": np.zeros((nw, n)),
        "extra": np.zeros(nw, dtype=np.int64),
    }


def _planar_rows(a: dict[str, np.ndarray], ri: int, dof: int, gravity) -> None:
    """Fill the planar rows of robot ``ri`` if all its joint axes are parallel at q = 0.

    If every world axis at q = 0 is +-n, rotating any joint turns everything beyond it about
    n, so the axes stay +-n for all q and each link's frame is ``Rot(n, phi_i) R_i(0)`` with
    ``phi_i`` the signed sum of the joint angles up to it.
    """
    rots = []
    for i in range(dof):
        fr = a["frame_rot"][ri, i]
        rots.append(fr if a["link_root"][ri, i] else rots[-1] @ fr)
    axes = [rots[i] @ a["axis"][ri, i] for i in range(dof)]
    nrm = axes[0] / np.linalg.norm(axes[0])
    signs = [float(np.dot(ax, nrm)) for ax in axes]
    if any(abs(abs(sg) - 1.0) > 1e-12 for sg in signs):
        return
    if abs(abs(nrm[2]) - 1.0) < 1e-15:
        # Keep x and y exactly for the usual z-normal robots (no roundoff in the basis).
        e1 = np.array([1.0, 0.0, 0.0])
        e2 = np.array([0.0, 1.0, 0.0]) * np.sign(nrm[2])
        nrm = np.array([0.0, 0.0, np.sign(nrm[2])])
    else:
        helper = np.array([1.0, 0.0, 0.0]) if abs(nrm[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = np.cross(helper, nrm)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(nrm, e1)
    a["planar"][ri] = 1
    for i in range(dof):
        rt = rots[i].T
        a["pl_sign"][ri, i] = 1.0 if signs[i] > 0 else -1.0
        a["pl_e1"][ri, i] = rt @ e1
        a["pl_e2"][ri, i] = rt @ e2
        a["pl_n"][ri, i] = rt @ nrm
        d = a["direction"][ri, i]
        a["pl_dir"][ri, i] = (np.dot(rt @ e1, d), np.dot(rt @ e2, d))
        p = a["root_pos"][ri, i]
        a["pl_root"][ri, i] = (np.dot(p, e1), np.dot(p, e2))
    g = np.asarray(gravity, dtype=np.float64)
    a["pl_grav"][ri] = (np.dot(g, e1), np.dot(g, e2))


#: Names of the per-world parameters the simulator exposes for optimisation.
PARAMETERS = ("length", "damping", "gear")


def capsule_mass_properties(length, radius, density):
    """Mass, com distance and (axial, transverse) moments of a capsule, numpy, vectorised.

    Same formula as :func:`robots.model.capsule_inertial` (and MuJoCo); used by tests and by
    the backend's numpy fallback paths.
    """
    r = np.asarray(radius, dtype=np.float64)
    h = np.asarray(length, dtype=np.float64) / 2.0
    rho = np.asarray(density, dtype=np.float64)
    m_cyl = rho * math.pi * r * r * 2.0 * h
    m_sph = rho * 4.0 / 3.0 * math.pi * r**3
    i_ax = m_cyl * r * r / 2.0 + m_sph * 2.0 * r * r / 5.0
    i_tr = m_cyl * (3.0 * r * r + 4.0 * h * h) / 12.0 + m_sph * (
        83.0 / 320.0 * r * r + (h + 3.0 * r / 8.0) ** 2
    )
    return m_cyl + m_sph, h, i_ax, i_tr


__all__ = [
    "DEFAULT_MAX_QVEL",
    "FORCE_FLOAT",
    "MAX_LINKS",
    "PARAMETERS",
    "SOLIMP",
    "SOLREF",
    "ModelArrays",
    "capsule_mass_properties",
    "compile_model",
    "force_arrays",
    "force_rows",
    "reference_constants",
]
