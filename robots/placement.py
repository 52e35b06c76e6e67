"""Putting a user's floating robot on the family's ground: a floor, a start height, a heading.

Vendors' legged robot files (Unitree's ``go2.xml``, legged_gym's ``a1.urdf``) are the robot
alone: no floor, so an episode is a free fall, and they face +x (ROS REP 103) while the crawler
task rewards travel along +y. :func:`place_on_ground` and :func:`turn_robot` change that, on
request only (``casnet-warp eval RUN --robots FILE --ground --heading 90``).

* Ground: ``options.ground = True``, the floor the crawler family uses (:mod:`robots.mjcf`:
  a plane at z = 0, robot geoms colliding with it and not with each other). Timestep,
  integrator and frame skip stay the file's.
* Start height (the rule): the torso's start position ``Base.pos`` is moved along z so that
  the lowest point of the model's contact geometry (the torso's sphere or box and every link's
  capsule, as :func:`robots.mjcf.to_mjcf` writes them) at the task's start configuration
  (hinges at 0, torso upright, as the crawler task starts an episode) is at z = 0: resting on
  the floor, neither in it nor above it. x and y stay.
* Heading: the morphology is turned by ``heading_deg`` about the torso's +z (counter-clockwise
  seen from above) inside the torso frame, which stays the world's at the start: every limb's
  attachment point and frame, the torso's centre of mass, inertia tensor and box. 90 turns a
  file's +x (its forward) into +y (the crawler task's forward). A box torso can only be turned
  by a multiple of 90 deg (the model's torso box is axis-aligned).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from robots.geometry import clean_quat, quat_mul, rotated_inertial
from robots.model import Robot

__all__ = ["lowest_point", "place_on_ground", "turn_robot", "heading_rotation"]


def heading_rotation(heading_deg: float) -> np.ndarray:
    """Rotation (3, 3) by ``heading_deg`` about +z; exact at multiples of 90 deg."""
    h = float(heading_deg) % 360.0
    quarter = {0.0: (1.0, 0.0), 90.0: (0.0, 1.0), 180.0: (-1.0, 0.0), 270.0: (0.0, -1.0)}
    c, s = quarter.get(h, (math.cos(math.radians(h)), math.sin(math.radians(h))))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def turn_robot(robot: Robot, heading_deg: float) -> Robot:
    """``robot`` with its morphology turned by ``heading_deg`` about the torso's +z (module
    docstring). Only what is written in the torso frame changes: limbs' ``base_pos`` and
    ``base_quat``, the torso's inertial and box; links (in their limb frames), joints,
    actuators and names stay. MuJoCo's compile of the result puts every body at the original's
    position rotated about the torso's origin."""
    if not math.isfinite(heading_deg):
        raise ValueError(f"heading must be a finite angle in degrees, got {heading_deg}")
    h = float(heading_deg) % 360.0
    if h == 0.0:
        return robot
    rot = heading_rotation(h)
    base = robot.base
    box = base.box
    if box is not None:
        if h % 90.0 != 0.0:
            raise ValueError(f"robot {robot.name!r}: its torso is a box, which the model keeps "
                             f"axis-aligned, so it can be turned only by a multiple of 90 deg, "
                             f"not {heading_deg:g}")
        if h in (90.0, 270.0):
            box = (box[1], box[0], box[2])
    half = math.radians(h) / 2.0
    q = {90.0: (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)), 180.0: (0.0, 0.0, 0.0, 1.0),
         270.0: (math.sqrt(0.5), 0.0, 0.0, -math.sqrt(0.5))}.get(
        h, (math.cos(half), 0.0, 0.0, math.sin(half)))
    inertial = None if base.inertial is None else rotated_inertial(base.inertial, rot)
    limbs = tuple(
        dataclasses.replace(lb, base_pos=tuple(float(x) for x in rot @ np.asarray(lb.base_pos)),
                            base_quat=clean_quat(quat_mul(q, lb.base_quat)))
        for lb in robot.limbs)
    return robot.replace(limbs=limbs, base=dataclasses.replace(base, inertial=inertial, box=box))


def lowest_point(robot: Robot, data=None, model=None) -> float:
    """z of the lowest point of the robot's contact geometry (the torso's sphere or box, the
    links' capsules; not the floor), from MuJoCo's compile of :func:`robots.mjcf.to_mjcf`: at
    the start configuration (torso at ``Base.pos`` upright, hinges at 0), or at the state of
    ``data`` (an ``MjData`` of ``model``)."""
    import mujoco

    from robots.mjcf import FLOOR_NAME, to_mjcf

    if data is None:
        model = mujoco.MjModel.from_xml_string(to_mjcf(robot))
        data = mujoco.MjData(model)  # qpos0: the torso at Base.pos upright, hinges at 0
        mujoco.mj_kinematics(model, data)
    low = math.inf
    for g in range(model.ngeom):
        if mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) == FLOOR_NAME:
            continue
        z = float(data.geom_xpos[g][2])
        r = data.geom_xmat[g].reshape(3, 3)
        size = model.geom_size[g]
        t = int(model.geom_type[g])
        if t == int(mujoco.mjtGeom.mjGEOM_SPHERE):
            z -= size[0]
        elif t == int(mujoco.mjtGeom.mjGEOM_CAPSULE):
            z -= abs(r[2, 2]) * size[1] + size[0]
        elif t == int(mujoco.mjtGeom.mjGEOM_BOX):
            z -= float(np.abs(r[2, :]) @ size[:3])
        else:  # to_mjcf writes only these three
            raise ValueError(f"unexpected geom type {t} in the export of {robot.name!r}")
        low = min(low, z)
    return low


def place_on_ground(robot: Robot) -> tuple[Robot, str]:
    """``robot`` on the family's ground (module docstring): the floor on and the torso's start
    height set so that its contact geometry's lowest point at the start configuration is at
    z = 0. Returns ``(robot, note)``, the note saying what changed. A fixed base is refused; a
    robot that already has a ground keeps its start height."""
    if not robot.base.floating:
        raise ValueError(f"robot {robot.name!r} has a fixed base: a ground is for a floating "
                         "(legged) robot")
    if robot.options.ground:
        return robot, "already has a ground plane: start height kept"
    grounded = robot.replace(options=dataclasses.replace(robot.options, ground=True))
    x, y, z = (float(v) for v in robot.base.pos)
    low = lowest_point(grounded)
    z_new = float(z - low)
    base = grounded.base
    placed = grounded.replace(base=dataclasses.replace(base, pos=(x, y, z_new)))
    note = (f"ground plane added at z = 0 (the model's contact shapes: torso "
            f"{'box' if base.box is not None else 'sphere'}, link capsules); torso start height "
            f"{z:.4g} -> {z_new:.4g} m, so that the lowest point of the contact geometry at the "
            "start (hinges at 0) rests on the floor")
    return placed, note
