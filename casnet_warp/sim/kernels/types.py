"""Scalar types and the model structs of the simulator's kernels.

Every array of a model struct holds per-world data with the world as its leading dimension;
fixed-base arrays are ``(nworld, nlink_max)`` (link ``i`` of world ``w``, padded past the
world's ``ndof``), legged arrays ``(nworld, nleg_max * K)`` by *slot* ``l * K + k`` (leg
``l``, link ``k``) or ``(nworld, nh_max)`` in MuJoCo's dof order (``damping``, ``gear``),
torso arrays ``(nworld,)``. The host-side layout and the meaning of each field:
:mod:`casnet_warp.sim.model_arrays` and ``LeggedWarpSimulator._compile``. The two structs
declare some of the same fields (frames, inertias, joint and actuator data): they are field
tables of different layouts (links vs slots), not shared logic.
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


@functools.cache
def fixed_model(dtype: str, nlink: int):
    """The Warp struct of per-world fixed-base model arrays for one (dtype, nlink) (cached)."""
    S = scalar(dtype)
    vec2 = wp.types.vector(2, S)
    vec3 = wp.types.vector(3, S)
    vec6 = wp.types.vector(6, S)
    mat33 = wp.types.matrix((3, 3), S)

    @wp.struct
    class Model:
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

    return Model


@functools.cache
def legged_model(dtype: str, nleg: int):
    """The Warp struct of per-world legged model arrays (cached)."""
    S = scalar(dtype)
    vec3 = wp.types.vector(3, S)
    mat33 = wp.types.matrix((3, 3), S)

    @wp.struct
    class LeggedModel:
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

    return LeggedModel
