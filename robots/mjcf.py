"""MJCF (MuJoCo XML) output for the morphology model (the reader: :mod:`robots.mjcf_reader`).

Writer: :func:`to_mjcf` turns a :class:`~robots.model.Robot` into MJCF that
``mujoco.MjModel.from_xml_string`` compiles. Every other layer relies on its names:

* body = ``link.name``; hinge joint ``Link.joint_name`` (``"<link>_joint"`` unless the joint
  has a name from a file); actuator ``"<link>_motor"`` (a ``<motor>``, ``<position>``,
  ``<velocity>`` or ``<general>`` element by ``Actuator.kind``, with ``forcerange`` if set;
  joint springs and ``actuatorfrcrange`` on the joint); capsule geom ``"<link>_geom"``;
  end-effector site ``Limb.tip_site`` (``"<limb>_tip"`` unless named from a file);
* floating base: body ``"torso"`` with free joint ``"root"``; fixed base: body ``"base"``
  (``Base.body_name`` / ``Base.free_joint_name``: a file's names when read from one);
* joints and actuators in ``Robot.links`` order, so MuJoCo's hinge ``qpos`` equals ours (for a
  floating base after the 7 free-joint coordinates).

Everything is written explicitly, no ``<default>`` classes: ``<compiler angle="radian"
inertiafromgeom="false" autolimits="false">`` so geoms never add mass (MuJoCo's default
``inertiafromgeom="auto"`` already lets an explicit ``<inertial>`` win, but "false" makes it
impossible for a geom to contribute by accident), ``limited`` / ``ctrllimited`` are always
stated, floats are written with ``repr`` so the file holds the model's exact doubles.

Contacts: a robot without ground has no contacts at all (every geom ``contype=conaffinity=0``),
which is what the project's own simulator implements for fixed-base chains. With
``options.ground`` the floor has ``contype=conaffinity=1`` and every robot geom ``contype=1
conaffinity=0`` (the gymnasium Ant scheme): robot geoms collide with the floor and never with
each other, not only with their parent (MuJoCo's default parent-child filter covers adjacent
bodies only). Contact parameters are MuJoCo's defaults except ``condim=3`` and
``friction="1 0.5 0.5"`` (Ant).

Metadata the physics does not need but a round trip does goes into ``<custom>``:
``<numeric name="casnet_frame_skip">`` and ``<text>`` entries ``casnet_family``,
``casnet_split`` and ``casnet_tags`` (JSON). The robot name is ``<mujoco model=...>``.
A limb whose ``base_quat`` is not the identity also gets a site ``"<limb>_mount"`` on the base
at the limb's attachment frame, so a reader can split the first body's orientation into
``Limb.base_quat`` and ``Link.quat`` again.

Reader: :func:`robots.mjcf_reader.from_mjcf` reads a user's MJCF (see its docstring for what is
supported and the errors for everything else).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
from lxml import etree

from robots.geometry import (
    mat_to_quat,
    quat_mul,
)
from robots.model import (
    IDENTITY_QUAT,
    Actuator,
    Inertial,
    Robot,
)
from robots.xmlwrite import format_number as _f
from robots.xmlwrite import format_vector as _v
from robots.xmlwrite import sub_element as _sub
from robots.xmlwrite import tags_json

# mujoco is imported where a file is compiled (reading, custom fields): writing MJCF needs it not.

#: ``<flag>`` names of ``<option>`` that :func:`to_mjcf` may disable (MuJoCo's names).
DISABLE_FLAGS = (
    "constraint",
    "equality",
    "frictionloss",
    "limit",
    "contact",
    "spring",
    "damper",
    "gravity",
    "clampctrl",
    "warmstart",
    "filterparent",
    "actuation",
    "refsafe",
    "sensor",
    "midphase",
    "eulerdamp",
)

CUSTOM_PREFIX = "casnet_"
FLOOR_NAME = "floor"
FLOOR_SIZE = 40.0
LINK_FRICTION = (1.0, 0.5, 0.5)
SITE_SIZE = 0.01


def _is_identity(q: tuple[float, ...]) -> bool:
    return tuple(float(x) for x in q) == IDENTITY_QUAT


def _inertial_el(parent: etree._Element, inertial: Inertial) -> None:
    _sub(
        parent,
        "inertial",
        pos=_v(inertial.com),
        mass=_f(inertial.mass),
        fullinertia=_v(inertial.inertia),
    )


def _geom_contact(ground: bool) -> dict[str, str]:
    if not ground:
        return {"contype": "0", "conaffinity": "0"}
    return {"contype": "1", "conaffinity": "0", "condim": "3", "friction": _v(LINK_FRICTION)}


def custom_text(model: Any, name: str) -> str | None:
    """The ``<custom><text name=...>`` string of a compiled ``mujoco.MjModel`` (None if absent)."""
    import mujoco

    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXT, name)
    if i < 0:
        return None
    adr, size = int(model.text_adr[i]), int(model.text_size[i])
    return bytes(model.text_data[adr : adr + size]).rstrip(b"\0").decode("utf-8")


def custom_numeric(model: Any, name: str) -> np.ndarray | None:
    """The ``<custom><numeric name=...>`` data (1-D array) of a compiled model (None if absent)."""
    import mujoco

    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    if i < 0:
        return None
    adr, size = int(model.numeric_adr[i]), int(model.numeric_size[i])
    return np.array(model.numeric_data[adr : adr + size], dtype=np.float64)


def _actuator_attrs(link_name: str, a: Actuator) -> dict[str, str]:
    """Attributes of the ``<motor>`` / ``<position>`` / ``<velocity>`` / ``<general>``
    element of ``a`` (the element's tag is ``a.kind``)."""
    attrs = {
        "name": f"{link_name}_motor",
        "joint": f"{link_name}_joint",
        "gear": _f(a.gear),
        "ctrllimited": "true",
        "ctrlrange": _v(a.ctrlrange),
    }
    if a.kind == "position":
        attrs.update(kp=_f(a.kp), kv=_f(a.kv))
    elif a.kind == "velocity":
        attrs["kv"] = _f(a.kv)
    elif a.kind == "general":
        attrs.update(gaintype="fixed", gainprm=_f(a.gain), biastype="affine",
                     biasprm=_v(a.bias))
    if a.forcerange is not None:
        attrs.update(forcelimited="true", forcerange=_v(a.forcerange))
    return attrs


def to_mjcf(robot: Robot, disable: Iterable[str] = ()) -> str:
    """MJCF text of ``robot`` (compiles with ``mujoco.MjModel.from_xml_string``).

    Args:
        robot: the robot.
        disable: ``<option><flag>`` names to set to ``"disable"``, e.g. ``("limit",
            "frictionloss")`` for a variant without joint limits and dry friction. Any name of
            :data:`DISABLE_FLAGS`.

    Returns:
        The XML document as a string.
    """
    # No robot.validate(): a Robot is validated when built and is frozen.
    disable = tuple(disable)
    for flag in disable:
        if flag not in DISABLE_FLAGS:
            raise ValueError(
                f"unknown MJCF option flag {flag!r} to disable: allowed {', '.join(DISABLE_FLAGS)}"
            )
    opts = robot.options
    ground = opts.ground

    root = etree.Element("mujoco", model=robot.name)
    _sub(root, "compiler", angle="radian", inertiafromgeom="false", autolimits="false")
    option = _sub(
        root,
        "option",
        timestep=_f(opts.timestep),
        integrator=opts.integrator,
        gravity=_v(opts.gravity),
    )
    if disable:
        _sub(option, "flag", **{flag: "disable" for flag in disable})

    custom = _sub(root, "custom")
    _sub(custom, "numeric", name=CUSTOM_PREFIX + "frame_skip", data=str(int(opts.frame_skip)))
    _sub(custom, "text", name=CUSTOM_PREFIX + "family", data=robot.family)
    if robot.split is not None:
        _sub(custom, "text", name=CUSTOM_PREFIX + "split", data=robot.split)
    _sub(custom, "text", name=CUSTOM_PREFIX + "tags", data=tags_json(robot.tags))

    world = _sub(root, "worldbody")
    if ground:
        _sub(
            world,
            "geom",
            name=FLOOR_NAME,
            type="plane",
            pos="0 0 0",
            size=_v((FLOOR_SIZE, FLOOR_SIZE, 0.1)),
            contype="1",
            conaffinity="1",
            condim="3",
            friction=_v(LINK_FRICTION),
        )

    base = robot.base
    base_name = base.body_name
    body = _sub(world, "body", name=base_name, pos=_v(base.pos))
    if base.floating and (base.damping or base.armature):
        # <freejoint> takes no damping or armature: the general form does.
        _sub(body, "joint", name=base.free_joint_name, type="free", damping=_f(base.damping),
             armature=_f(base.armature))
    elif base.floating:
        _sub(body, "freejoint", name=base.free_joint_name)
    if base.inertial is not None:
        _inertial_el(body, base.inertial)
    _sub(
        body,
        "geom",
        name=f"{base_name}_geom",
        type="sphere" if base.box is None else "box",
        size=_f(base.radius) if base.box is None else _v(base.box),
        **_geom_contact(ground),
    )

    for limb in robot.limbs:
        if not _is_identity(limb.base_quat):
            _sub(
                body,
                "site",
                name=f"{limb.name}_mount",
                pos=_v(limb.base_pos),
                quat=_v(limb.base_quat),
                size=_f(SITE_SIZE),
            )
        parent = body
        pos: tuple[float, ...] = tuple(limb.base_pos)
        for i, link in enumerate(limb.links):
            quat = quat_mul(limb.base_quat, link.quat) if i == 0 else link.quat
            attrs = {"name": link.name, "pos": _v(pos)}
            if not _is_identity(quat):
                attrs["quat"] = _v(quat)
            lb = _sub(parent, "body", **attrs)
            j = link.joint
            jattrs = {
                "name": link.joint_name,
                "type": "hinge",
                "pos": "0 0 0",
                "axis": _v(j.axis),
                "limited": "true" if j.limited else "false",
            }
            if j.range is not None:
                jattrs["range"] = _v(j.range)
            jattrs.update(
                damping=_f(j.damping), frictionloss=_f(j.frictionloss), armature=_f(j.armature)
            )
            if j.stiffness != 0.0:
                jattrs.update(stiffness=_f(j.stiffness), springref=_f(j.springref))
            if j.actuatorfrcrange is not None:
                jattrs.update(actuatorfrclimited="true",
                              actuatorfrcrange=_v(j.actuatorfrcrange))
            _sub(lb, "joint", **jattrs)
            _inertial_el(lb, link.mass_properties())
            if link.length > 0:
                shape = {"type": "capsule", "fromto": _v((0.0, 0.0, 0.0, *link.end))}
            else:  # MuJoCo refuses a zero-length fromto; the capsule is then a sphere
                shape = {"type": "sphere", "pos": "0 0 0"}
            _sub(
                lb,
                "geom",
                name=f"{link.name}_geom",
                **shape,
                size=_f(link.radius),
                **_geom_contact(ground),
            )
            parent = lb
            pos = tuple(link.end)
        last = limb.links[-1]
        tip = np.asarray(last.direction, dtype=np.float64) * (last.length + limb.tip_offset)
        _sub(parent, "site", name=limb.tip_site, pos=_v(tip), size=_f(SITE_SIZE))

    actuators = _sub(root, "actuator")
    for link in robot.links:
        a = link.actuator
        if a is None:
            continue
        _sub(actuators, a.kind, **{**_actuator_attrs(link.name, a), "joint": link.joint_name})

    etree.indent(root, space="  ")
    return etree.tostring(root, encoding="unicode") + "\n"


__all__ = [
    "DISABLE_FLAGS",
    "custom_numeric",
    "custom_text",
    "mat_to_quat",
    "quat_mul",
    "to_mjcf",
]
