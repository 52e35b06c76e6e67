"""URDF output for the morphology model (the reader: :mod:`robots.urdf_reader`).

Writer: :func:`to_urdf` builds the robot with yourdfpy's model classes and lets yourdfpy
serialise it; the result loads in yourdfpy and in pytorch-kinematics
(``pk.build_chain_from_urdf``).

* Root link ``"base"`` for a fixed base, ``"torso"`` for a floating one. URDF has no free
  joint, so a floating robot's URDF is its kinematic tree with the torso as root (forward
  kinematics relative to the torso); that the base floats, and its initial position, are
  stated in the extension below.
* Link ``name`` for every model link, joint ``Link.joint_name`` (``"<link>_joint"`` unless named
  from a file), root link ``Base.body_name``; the URDF joint frame is the
  model's link frame: ``origin xyz`` = the parent link's end (``Limb.base_pos`` for a limb's
  first link), ``rpy`` from ``Link.quat`` (composed with ``Limb.base_quat`` for a first link).
* ``revolute`` with ``<limit lower upper>`` for a limited joint, ``continuous`` for an unlimited
  one; ``<dynamics damping friction>`` = damping, frictionloss; ``<limit effort>`` = the
  actuator's torque limit (0 for a passive joint), ``velocity`` = :data:`VELOCITY_LIMIT` (URDF
  requires one, the model has none).
* ``<inertial>`` with the full tensor about the centre of mass; collision and visual geometry a
  cylinder along the link (URDF has no capsule; the reader maps it back to the capsule radius).
* Per limb an extra fixed joint ``"<limb>_tip_joint"`` to a massless link ``"<limb>_tip"`` at the
  end-effector site.
* Per actuator a standard ``<transmission>`` (``SimpleTransmission``, ``mechanicalReduction`` =
  gear), which ROS tools understand.

What URDF cannot say (armature, exact ``ctrlrange`` and ``gear``, simulation options, frame
skip, family/split/tags, that the base floats and where it starts, the split of a first link's
orientation into ``Limb.base_quat`` and ``Link.quat``) goes into one namespaced extension
element ``<casnet:robot xmlns:casnet="urn:casnet-warp:urdf:1">``. yourdfpy drops unknown
elements when it parses, so the writer adds the extension to yourdfpy's XML afterwards, and the
reader takes it from its own parse. The element sits inside a ``<gazebo>`` block: URDF parsers
that warn on unknown tags (pytorch-kinematics' does, on stderr) accept ``<gazebo>`` as raw
content, and a namespaced element there is a valid custom element of the SDF that Gazebo makes
of it. ``to_urdf(robot, extension=False)`` writes plain URDF without it.

Reader: :func:`robots.urdf_reader.from_urdf` reads a user's URDF (see its docstring).
"""

from __future__ import annotations

import math

import numpy as np
import yourdfpy
from lxml import etree

from robots.geometry import (
    quat_mul,
)
from robots.model import (
    Inertial,
    Robot,
    quat_to_mat,
)
from robots.xmlwrite import format_number as _f
from robots.xmlwrite import format_vector as _v
from robots.xmlwrite import sub_element as _sub
from robots.xmlwrite import tags_json

NS = "urn:casnet-warp:urdf:1"
EXT = f"{{{NS}}}"
#: ``<limit velocity>`` written for every joint (rad/s); the model has no velocity limit.
VELOCITY_LIMIT = 1000.0
TRANSMISSION_TYPE = "transmission_interface/SimpleTransmission"
HARDWARE_INTERFACE = "hardware_interface/EffortJointInterface"


def _pose(pos, rot: np.ndarray | None = None) -> np.ndarray:
    t = np.eye(4)
    if rot is not None:
        t[:3, :3] = rot
    t[:3, 3] = np.asarray(pos, dtype=np.float64)
    return t


def _z_to(d: np.ndarray) -> np.ndarray:
    """A rotation taking +z to the unit vector d (the cylinder's axis)."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, d))
    if c > 1.0 - 1e-15:
        return np.eye(3)
    if c < -1.0 + 1e-15:
        return np.diag([1.0, -1.0, -1.0])
    axis = np.cross(z, d)
    axis = axis / np.linalg.norm(axis)
    ang = math.atan2(np.linalg.norm(np.cross(z, d)), c)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(ang) * k + (1 - math.cos(ang)) * (k @ k)


def _inertial(inertial: Inertial | None) -> yourdfpy.Inertial | None:
    if inertial is None:
        return None
    return yourdfpy.Inertial(
        origin=_pose(inertial.com), mass=float(inertial.mass), inertia=inertial.matrix()
    )


def _geoms(origin: np.ndarray, geometry: yourdfpy.Geometry):
    # Unnamed: valid URDF either way, but pytorch-kinematics warns about a name attribute.
    return (
        [yourdfpy.Visual(name=None, origin=origin, geometry=geometry)],
        [yourdfpy.Collision(name=None, origin=origin, geometry=geometry)],
    )


def to_urdf(robot: Robot, extension: bool = True) -> str:
    """URDF text of ``robot`` (loads in yourdfpy and pytorch-kinematics).

    Args:
        robot: the robot.
        extension: add the ``<casnet:robot>`` element that lets
            :func:`robots.urdf_reader.from_urdf` restore what
            URDF cannot express (see the module docstring).

    Returns:
        The XML document as a string.
    """
    # No robot.validate(): a Robot is validated when built and is frozen.
    base_name = robot.base.body_name
    names = {base_name} | {lk.name for lk in robot.links}
    for limb in robot.limbs:
        if limb.tip_site in names:
            raise ValueError(
                f"cannot write URDF: tip link name {limb.tip_site!r} of limb {limb.name!r} "
                "clashes with a link name"
            )
        names.add(limb.tip_site)

    links: list[yourdfpy.Link] = []
    joints: list[yourdfpy.Joint] = []
    base_geom = (yourdfpy.Geometry(sphere=yourdfpy.Sphere(float(robot.base.radius)))
                 if robot.base.box is None else
                 yourdfpy.Geometry(box=yourdfpy.Box(np.array([2.0 * h for h in robot.base.box]))))
    vis, col = _geoms(_pose((0, 0, 0)), base_geom)
    links.append(
        yourdfpy.Link(base_name, inertial=_inertial(robot.base.inertial), visuals=vis,
                      collisions=col)
    )
    for limb in robot.limbs:
        parent = base_name
        origin_pos = np.asarray(limb.base_pos, dtype=np.float64)
        for i, link in enumerate(limb.links):
            quat = quat_mul(limb.base_quat, link.quat) if i == 0 else link.quat
            d = np.asarray(link.direction, dtype=np.float64)
            geom = yourdfpy.Geometry(
                cylinder=yourdfpy.Cylinder(radius=float(link.radius), length=float(link.length))
            )
            vis, col = _geoms(_pose(link.end / 2.0, _z_to(d)), geom)
            links.append(
                yourdfpy.Link(
                    link.name,
                    inertial=_inertial(link.mass_properties()),
                    visuals=vis,
                    collisions=col,
                )
            )
            j = link.joint
            effort = 0.0 if link.actuator is None else float(link.actuator.torque_limit)
            if j.actuatorfrcrange is not None:
                effort = min(effort, max(abs(x) for x in j.actuatorfrcrange))
            limit = yourdfpy.Limit(effort=effort, velocity=VELOCITY_LIMIT)
            if j.range is not None:
                limit.lower, limit.upper = float(j.range[0]), float(j.range[1])
            joints.append(
                yourdfpy.Joint(
                    name=link.joint_name,
                    type="revolute" if j.limited else "continuous",
                    parent=parent,
                    child=link.name,
                    origin=_pose(origin_pos, quat_to_mat(quat)),
                    axis=np.asarray(j.axis, dtype=np.float64),
                    dynamics=yourdfpy.Dynamics(
                        damping=float(j.damping), friction=float(j.frictionloss)
                    ),
                    limit=limit,
                )
            )
            parent = link.name
            origin_pos = link.end
        last = limb.links[-1]
        tip = np.asarray(last.direction, dtype=np.float64) * (last.length + limb.tip_offset)
        links.append(yourdfpy.Link(limb.tip_site))
        joints.append(
            yourdfpy.Joint(
                name=f"{limb.tip_site}_joint",
                type="fixed",
                parent=parent,
                child=limb.tip_site,
                origin=_pose(tip),
            )
        )

    model = yourdfpy.URDF(
        robot=yourdfpy.Robot(name=robot.name, links=links, joints=joints),
        build_scene_graph=False,
        load_meshes=False,
    )
    root = model.write_xml().getroot()
    for link in robot.links:
        if link.actuator is None:
            continue
        tr = _sub(root, "transmission", name=f"{link.name}_transmission")
        _sub(tr, "type").text = TRANSMISSION_TYPE
        tj = _sub(tr, "joint", name=link.joint_name)
        _sub(tj, "hardwareInterface").text = HARDWARE_INTERFACE
        ta = _sub(tr, "actuator", name=f"{link.name}_motor")
        _sub(ta, "mechanicalReduction").text = _f(link.actuator.gear)
    if extension:
        root.append(_extension(robot))
    etree.indent(root, space="  ")
    return etree.tostring(root, encoding="unicode", xml_declaration=False) + "\n"


def _extension(robot: Robot) -> etree._Element:
    gazebo = etree.Element("gazebo")
    ext = etree.SubElement(gazebo, EXT + "robot", nsmap={"casnet": NS})
    ext.set("version", "1")
    ext.set("family", robot.family)
    if robot.split is not None:
        ext.set("split", robot.split)
    ext.set("tags", tags_json(robot.tags))
    o = robot.options
    _sub(
        ext,
        EXT + "options",
        timestep=_f(o.timestep),
        integrator=o.integrator,
        frame_skip=str(int(o.frame_skip)),
        gravity=_v(o.gravity),
        ground="true" if o.ground else "false",
    )
    b = robot.base
    base_el = _sub(ext, EXT + "base", floating="true" if b.floating else "false", pos=_v(b.pos))
    if b.floating and b.joint_name:  # URDF has no free joint: its name from a file goes here
        base_el.set("joint_name", b.joint_name)
    if b.floating and (b.damping or b.armature):  # ... and its damping and armature
        base_el.set("damping", _f(b.damping))
        base_el.set("armature", _f(b.armature))
    for limb in robot.limbs:
        _sub(ext, EXT + "limb", name=limb.name, base_quat=_v(limb.base_quat))
    for link in robot.links:
        j = link.joint
        attrs = {"name": link.joint_name, "armature": _f(j.armature)}
        if j.stiffness != 0.0:
            attrs.update(stiffness=_f(j.stiffness), springref=_f(j.springref))
        if j.actuatorfrcrange is not None:
            attrs["actuatorfrcrange"] = _v(j.actuatorfrcrange)
        a = link.actuator
        if a is None:
            attrs["actuated"] = "false"
        else:
            attrs.update(actuated="true", gear=_f(a.gear), ctrlrange=_v(a.ctrlrange))
            if a.kind != "motor":
                attrs["kind"] = a.kind
            if a.kind == "position":
                attrs.update(kp=_f(a.kp), kv=_f(a.kv))
            elif a.kind == "velocity":
                attrs["kv"] = _f(a.kv)
            elif a.kind == "general":
                attrs.update(gain=_f(a.gain), bias=_v(a.bias))
            if a.forcerange is not None:
                attrs["forcerange"] = _v(a.forcerange)
        _sub(ext, EXT + "joint", **attrs)
    return gazebo


def export_notes(robot: Robot, extension: bool = True) -> list[str]:
    """What of ``robot`` plain URDF cannot say: joint springs, joint actuator force limits,
    servo gains and actuator force ranges. :func:`to_urdf` keeps them in the casnet
    extension (read back by :func:`robots.urdf_reader.from_urdf`); other URDF tools (ROS,
    MuJoCo's URDF compile) ignore it, so they see unsprung joints driven by plain effort
    limits. One line per kind of dropped feature, naming the joints."""
    where = ("kept only in the casnet extension (other URDF tools ignore it)" if extension
             else "dropped (no casnet extension)")
    found: dict[str, list[str]] = {}
    for lk in robot.links:
        j, a = lk.joint, lk.actuator
        name = f"{lk.name}_joint"
        if j.stiffness != 0.0:
            found.setdefault("joint springs (stiffness, springref)", []).append(name)
        if j.actuatorfrcrange is not None:
            found.setdefault("joint actuatorfrcrange", []).append(name)
        if a is not None and a.kind != "motor":
            found.setdefault(f"{a.kind} actuators (gains and bias)", []).append(name)
        if a is not None and a.forcerange is not None:
            found.setdefault("actuator forceranges", []).append(name)
    return [f"URDF has no {what}: {where}; joints {', '.join(names)}"
            for what, names in found.items()]


__all__ = ["NS", "VELOCITY_LIMIT", "to_urdf"]
