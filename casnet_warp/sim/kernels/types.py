"""Scalar types and the model structs of the simulator's kernels.

Every array of a model struct holds per-world data with the world as its leading dimension;
fixed-base arrays are ``(nworld, nlink_max)`` (link ``i`` of world ``w``, padded past the
world's ``ndof``), legged arrays ``(nworld, nleg_max * K)`` by *slot* ``l * K + k`` (leg
``l``, link ``k``) or ``(nworld, nh_max)`` in MuJoCo's dof order (``damping``, ``gear``),
torso arrays ``(nworld,)``. The host-side layout and the meaning of each field:
:mod:`casnet_warp.sim.model_arrays` and ``LeggedWarpSimulator._compile``. The two structs
declare some of the same fields (frames, inertias, joint data) as field tables of different
layouts (links vs slots); the actuator and spring fields, alike in both, are declared once
(``_actuation_fields``).
"""

import functools

import warp as wp

#: Links per leg the legged kernels are built for (coxa, femur, tibia).
K = 3


def scalar(dtype: str):
    """The Warp scalar type of ``"float32"`` or ``"float64"``."""
    if dtype == "float32":
        return wp.float32
    if dtype == "float64":
        return wp.float64
    raise ValueError(f"dtype must be 'float32' or 'float64', got {dtype!r}")


def _actuation_fields(S) -> dict:
    """The per-link (fixed base) or per-slot (legged) fields of the joints' actuators and
    springs and the world's ``extra`` flag: both structs declare them alike, last."""
    return {
        "affine": wp.array2d(dtype=int),
        "act_gain": wp.array2d(dtype=S),
        "act_bias0": wp.array2d(dtype=S),
        "act_bias1": wp.array2d(dtype=S),
        "act_bias2": wp.array2d(dtype=S),
        "act_frc_lo": wp.array2d(dtype=S),
        "act_frc_hi": wp.array2d(dtype=S),
        "jnt_frc_lo": wp.array2d(dtype=S),
        "jnt_frc_hi": wp.array2d(dtype=S),
        "stiffness": wp.array2d(dtype=S),
        "springref": wp.array2d(dtype=S),
        "extra": wp.array(dtype=int),
    }


def _with_fields(cls, fields: dict):
    """``cls`` with ``fields`` appended to its annotations (which ``wp.struct`` reads)."""
    cls.__annotations__ = {**cls.__annotations__, **fields}
    return cls


@functools.cache
def fixed_model(dtype: str, nlink: int):
    """The Warp struct of per-world fixed-base model arrays for one (dtype, nlink) (cached)."""
    S = scalar(dtype)
    vec2 = wp.types.vector(2, S)
    vec3 = wp.types.vector(3, S)
    vec6 = wp.types.vector(6, S)
    mat33 = wp.types.matrix((3, 3), S)

    class Model:
        """Per-world fixed-base model arrays (host side: :mod:`..model_arrays`). Shapes:
        ``(nworld,)`` per world, ``(nworld, nlink)`` per link (link ``i`` in
        ``Robot.links`` order, padded past ``ndof[w]``), ``(nworld, nsite)`` per tip site.
        Units SI: m, kg, s, rad, N m.

        Attributes:
            ndof: (nworld,) links (hinge DOF) of the world.
            link_root: (nworld, nlink) 1 if the link is the first of its limb (parent: base).
            link_limb: (nworld, nlink) limb index of the link, -1 for padding.
            frame_rot: (nworld, nlink) 3x3, link frame at q = 0 relative to its parent link
                frame (a limb's first link: relative to the world).
            frame_qk, frame_qk2: (nworld, nlink) 3x3, ``frame_rot @ K`` and
                ``frame_rot @ K @ K`` (K: cross-product matrix of the joint axis; the
                joint rotation by Rodrigues' formula).
            frame_axis: (nworld, nlink) 3, ``frame_rot @ axis`` (parent frame).
            root_pos: (nworld, nlink) 3, m, world position of a limb's attachment point.
            axis: (nworld, nlink) 3, unit joint axis in the link frame.
            direction: (nworld, nlink) 3, unit vector along which the link extends.
            length: (nworld, nlink) m, link length (a differentiable parameter).
            radius: (nworld, nlink) m, capsule radius.
            density: (nworld, nlink) kg/m^3, capsule density.
            capsule: (nworld, nlink) 1: mass properties from the capsule at ``length``;
                0: the explicit ``mass_in``/``com_in``/``inertia_in``.
            mass_in: (nworld, nlink) kg, explicit mass.
            com_in: (nworld, nlink) 3, m, explicit centre of mass in the link frame.
            inertia_in: (nworld, nlink) 6, kg m^2, explicit inertia about the com
                (xx, yy, zz, xy, xz, yz).
            body_mass: (nworld, nlink) kg, the mass used (set-up kernel ``inertia``).
            body_com: (nworld, nlink) 3, m, the com used, link frame.
            body_inertia: (nworld, nlink) 3x3, kg m^2, the inertia used, about the com.
            invweight0: (nworld, nlink) 1/(kg m^2), diag(M(q = 0)^-1) (MuJoCo's
                ``dof_invweight0``), the scale of the constraint rows.
            armature: (nworld, nlink) kg m^2, rotor inertia on the mass matrix diagonal.
            damping: (nworld, nlink) N m s/rad, joint damping (a differentiable parameter).
            frictionloss: (nworld, nlink) N m, dry friction.
            limited: (nworld, nlink) 1 if the joint has a range.
            range_lo, range_hi: (nworld, nlink) rad, joint range.
            act_index: (nworld, nlink) column of ``ctrl`` driving the joint, -1 if passive.
            gear: (nworld, nlink) transmission ratio (N m per unit control of a motor; a
                differentiable parameter; 0 where passive).
            ctrl_lo, ctrl_hi: (nworld, nlink) control clamp.
            affine: (nworld, nlink) 1 if the actuator is not a plain motor (gain / bias
                / force range; :func:`.step.joint_force`).
            act_gain: (nworld, nlink) fixed gain (MuJoCo's ``gainprm[0]``; N m per unit
                control at gear 1), 1 for motors.
            act_bias0: (nworld, nlink) N m at gear 1, constant bias (``biasprm[0]``).
            act_bias1: (nworld, nlink) N m per (gear rad), bias on the actuator length
                ``gear q`` (``biasprm[1]``; ``-kp`` for a position servo).
            act_bias2: (nworld, nlink) N m s per (gear rad), bias on the actuator velocity
                ``gear qd`` (``biasprm[2]``; ``-kv``).
            act_frc_lo, act_frc_hi: (nworld, nlink) clamp of the actuator force before the
                gear (``forcerange``), +-inf where unlimited.
            jnt_frc_lo, jnt_frc_hi: (nworld, nlink) N m, clamp of the joint's actuator
                torque (``actuatorfrcrange``), +-inf where unlimited.
            stiffness: (nworld, nlink) N m/rad, joint spring.
            springref: (nworld, nlink) rad, the spring's rest angle.
            extra: (nworld,) 1 if the world has affine actuators, joint actuator force
                limits or springs (otherwise those terms are skipped).
            site_link: (nworld, nsite) link carrying tip site s, -1 for padding.
            site_offset: (nworld, nsite) m, the site's distance beyond its link's end.
            timestep: (nworld,) s, physics step.
            gravity: (nworld,) 3, m/s^2.
            lim_k: (nworld,) 1/s^2, joint limits' reference stiffness (MuJoCo's K from
                ``solref``/``solimp``).
            lim_b: (nworld,) 1/s, joint limits' reference damping (B).
            fr_b: (nworld,) 1/s, friction-loss rows' reference damping.
            planar: (nworld,) 1 if all joint axes are parallel to one normal n (planar
                dynamics).
            pl_sign: (nworld, nlink) +-1, the joint axis along +n or -n.
            pl_dir: (nworld, nlink) 2, the link direction in the plane at q = 0.
            pl_e1, pl_e2, pl_n: (nworld, nlink) 3, the plane basis in each link frame at
                q = 0.
            pl_root: (nworld, nlink) 2, m, a limb's attachment point in the plane.
            pl_grav: (nworld,) 2, m/s^2, gravity in the plane.
            body_planar: (nworld, nlink) 3, (kg m^2, m, m): inertia about n through the com
                and the com in the plane (set-up kernel ``inertia``).
        """

        ndof: wp.array(dtype=int)
        link_root: wp.array2d(dtype=int)
        link_limb: wp.array2d(dtype=int)
        frame_rot: wp.array2d(dtype=mat33)
        frame_qk: wp.array2d(dtype=mat33)
        frame_qk2: wp.array2d(dtype=mat33)
        frame_axis: wp.array2d(dtype=vec3)
        root_pos: wp.array2d(dtype=vec3)
        axis: wp.array2d(dtype=vec3)
        direction: wp.array2d(dtype=vec3)
        length: wp.array2d(dtype=S)
        radius: wp.array2d(dtype=S)
        density: wp.array2d(dtype=S)
        capsule: wp.array2d(dtype=int)
        mass_in: wp.array2d(dtype=S)
        com_in: wp.array2d(dtype=vec3)
        inertia_in: wp.array2d(dtype=vec6)
        body_mass: wp.array2d(dtype=S)
        body_com: wp.array2d(dtype=vec3)
        body_inertia: wp.array2d(dtype=mat33)
        invweight0: wp.array2d(dtype=S)
        armature: wp.array2d(dtype=S)
        damping: wp.array2d(dtype=S)
        frictionloss: wp.array2d(dtype=S)
        limited: wp.array2d(dtype=int)
        range_lo: wp.array2d(dtype=S)
        range_hi: wp.array2d(dtype=S)
        act_index: wp.array2d(dtype=int)
        gear: wp.array2d(dtype=S)
        ctrl_lo: wp.array2d(dtype=S)
        ctrl_hi: wp.array2d(dtype=S)
        site_link: wp.array2d(dtype=int)
        site_offset: wp.array2d(dtype=S)
        timestep: wp.array(dtype=S)
        gravity: wp.array(dtype=vec3)
        lim_k: wp.array(dtype=S)
        lim_b: wp.array(dtype=S)
        fr_b: wp.array(dtype=S)
        planar: wp.array(dtype=int)
        pl_sign: wp.array2d(dtype=S)
        pl_dir: wp.array2d(dtype=vec2)
        pl_e1: wp.array2d(dtype=vec3)
        pl_e2: wp.array2d(dtype=vec3)
        pl_n: wp.array2d(dtype=vec3)
        pl_root: wp.array2d(dtype=vec2)
        pl_grav: wp.array(dtype=vec2)
        body_planar: wp.array2d(dtype=vec3)

    return wp.struct(_with_fields(Model, _actuation_fields(S)))


@functools.cache
def legged_model(dtype: str, nleg: int):
    """The Warp struct of per-world legged model arrays (cached)."""
    S = scalar(dtype)
    vec3 = wp.types.vector(3, S)
    mat33 = wp.types.matrix((3, 3), S)

    class LeggedModel:
        """Per-world legged model arrays (host side: ``LeggedWarpSimulator._compile``).
        Shapes: ``(nworld,)`` per world; ``(nworld, nleg * K)`` per slot ``l * K + k`` (leg
        ``l``, link ``k``); ``(nworld, nh_max)`` per hinge in MuJoCo's dof order
        (``damping``, ``gear``: the differentiable parameters); ``(nworld, nleg)`` per leg.
        Units SI: m, kg, s, rad, N m.

        Attributes:
            nh: (nworld,) hinges of the world.
            leg_n: (nworld, nleg) links of leg l (0 for padding).
            slot_dof: (nworld, nleg * K) hinge (dof order) of slot s, -1 for padding.
            frame_pos: (nworld, nleg * K) 3, m, link frame origin in its parent frame (a
                leg's first link: in the torso frame).
            frame_rot: (nworld, nleg * K) 3x3, link frame at q = 0 relative to its parent.
            frame_qk, frame_qk2: (nworld, nleg * K) 3x3, ``frame_rot @ K``, ``frame_rot @
                K @ K`` (K: cross-product matrix of the joint axis).
            frame_axis: (nworld, nleg * K) 3, the joint axis in the parent frame.
            seg: (nworld, nleg * K) 3, m, the link's end (capsule end) in its frame.
            radius: (nworld, nleg * K) m, capsule radius (contact).
            body_mass: (nworld, nleg * K) kg.
            body_com: (nworld, nleg * K) 3, m, centre of mass in the link frame.
            body_inertia: (nworld, nleg * K) 3x3, kg m^2, about the com, link frame.
            armature: (nworld, nleg * K) kg m^2.
            frictionloss: (nworld, nleg * K) N m.
            limited: (nworld, nleg * K) 1 if the joint has a range.
            range_lo, range_hi: (nworld, nleg * K) rad.
            act_index: (nworld, nleg * K) column of ``ctrl``, -1 if passive.
            ctrl_lo, ctrl_hi: (nworld, nleg * K) control clamp.
            invweight0: (nworld, nleg * K) 1/(kg m^2), MuJoCo's ``dof_invweight0`` of the
                hinge (the constraint rows' scale).
            c_mass: (nworld, nleg * K) kg, mass scale of the link's contact force.
            damping: (nworld, nh_max) N m s/rad, dof order.
            gear: (nworld, nh_max) transmission ratio, dof order.
            torso_mass: (nworld,) kg; torso_com: (nworld,) 3, m, torso frame;
                torso_inertia: (nworld,) 3x3, kg m^2 about the com.
            torso_radius: (nworld,) m, torso sphere (contact).
            torso_c_mass: (nworld,) kg, mass scale of the torso's contact force.
            torso_damping, torso_armature: (nworld,) the free joint's damping and armature,
                one value on its 6 dofs (``Base.damping`` / ``Base.armature``).
            site_slot: (nworld, nleg) slot carrying leg l's tip site.
            site_offset: (nworld, nleg) 3, m, the tip site in that link's frame.
            timestep: (nworld,) s; gravity: (nworld,) 3, m/s^2.
            lim_k: (nworld,) 1/s^2; lim_b, fr_b: (nworld,) 1/s: the joint-limit and
                friction-loss reference constants (as fixed-base).
            c_k: (nworld,) 1/s^2, c_b: (nworld,) 1/s: the contact's reference stiffness and
                damping (``contact_constants``).
            c_mu: (nworld,) sliding friction coefficient.
            c_soft: (nworld,) m, softplus length of the contact penetration onset.
            c_enable: (nworld,) 1 if the world has ground contact.
            affine, act_gain, act_bias0, act_bias1, act_bias2, act_frc_lo, act_frc_hi,
                jnt_frc_lo, jnt_frc_hi, stiffness, springref: (nworld, nleg * K), slot
                order, as the fixed-base struct's fields of those names.
            extra: (nworld,) as the fixed-base struct's.
        """

        nh: wp.array(dtype=int)
        leg_n: wp.array2d(dtype=int)
        slot_dof: wp.array2d(dtype=int)
        frame_pos: wp.array2d(dtype=vec3)
        frame_rot: wp.array2d(dtype=mat33)
        frame_qk: wp.array2d(dtype=mat33)
        frame_qk2: wp.array2d(dtype=mat33)
        frame_axis: wp.array2d(dtype=vec3)
        seg: wp.array2d(dtype=vec3)
        radius: wp.array2d(dtype=S)
        body_mass: wp.array2d(dtype=S)
        body_com: wp.array2d(dtype=vec3)
        body_inertia: wp.array2d(dtype=mat33)
        armature: wp.array2d(dtype=S)
        frictionloss: wp.array2d(dtype=S)
        limited: wp.array2d(dtype=int)
        range_lo: wp.array2d(dtype=S)
        range_hi: wp.array2d(dtype=S)
        act_index: wp.array2d(dtype=int)
        ctrl_lo: wp.array2d(dtype=S)
        ctrl_hi: wp.array2d(dtype=S)
        invweight0: wp.array2d(dtype=S)
        c_mass: wp.array2d(dtype=S)
        damping: wp.array2d(dtype=S)
        gear: wp.array2d(dtype=S)
        torso_mass: wp.array(dtype=S)
        torso_com: wp.array(dtype=vec3)
        torso_inertia: wp.array(dtype=mat33)
        torso_radius: wp.array(dtype=S)
        torso_box: wp.array(dtype=vec3)
        torso_c_mass: wp.array(dtype=S)
        torso_damping: wp.array(dtype=S)
        torso_armature: wp.array(dtype=S)
        site_slot: wp.array2d(dtype=int)
        site_offset: wp.array2d(dtype=vec3)
        timestep: wp.array(dtype=S)
        gravity: wp.array(dtype=vec3)
        lim_k: wp.array(dtype=S)
        lim_b: wp.array(dtype=S)
        fr_b: wp.array(dtype=S)
        c_k: wp.array(dtype=S)
        c_b: wp.array(dtype=S)
        c_mu: wp.array(dtype=S)
        c_soft: wp.array(dtype=S)
        c_enable: wp.array(dtype=int)

    return wp.struct(_with_fields(LeggedModel, _actuation_fields(S)))
