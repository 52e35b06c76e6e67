"""MuJoCo's own compile of a robot file: the independent reference of the reader tests.

URDF goes through MuJoCo's URDF loader (``mujoco.MjModel.from_xml_string``) after removing
what MuJoCo would try to open (mesh geometry, visuals); MJCF is compiled as written (with
file textures replaced, as the reader does). Names: MuJoCo keeps URDF link names as body names,
so a test can look up our links (``fusestatic="false"`` keeps fixed tool frames as bodies too).
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
from lxml import etree

from robots.model import Robot, forward_kinematics
from robots.xmlsafe import read_xml


def urdf_model(path: str | Path, *, fusestatic: bool = False,
               inertiafromgeom: str | None = None) -> mujoco.MjModel:
    root = read_xml(path)
    for el in list(root.iter("visual")):
        el.getparent().remove(el)
    for el in list(root.iter("collision")):
        if el.find(".//mesh") is not None:
            el.getparent().remove(el)
    for el in list(root.iter("gazebo")) + list(root.iter("transmission")):
        el.getparent().remove(el)
    mj = etree.SubElement(root, "mujoco")
    comp = etree.SubElement(mj, "compiler", fusestatic="true" if fusestatic else "false",
                            discardvisual="true")
    if inertiafromgeom is not None:
        comp.set("inertiafromgeom", inertiafromgeom)
    return mujoco.MjModel.from_xml_string(etree.tostring(root, encoding="unicode"))


def kinematics_error(robot: Robot, model: mujoco.MjModel, qpos_list, tip_bodies=None) -> float:
    """Largest distance (m) between our forward kinematics and MuJoCo's body positions (every
    link frame by name, and each limb's tip against ``tip_bodies[limb]`` if given) over the
    configurations ``qpos_list`` ((dof,) each, our joint order; MuJoCo's joints are matched by
    the name of the body they move)."""
    data = mujoco.MjData(model)
    adr = []
    for lk in robot.links:
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, lk.name)
        assert b >= 0, f"MuJoCo has no body {lk.name!r}"
        assert model.body_jntnum[b] == 1, lk.name
        adr.append(model.jnt_qposadr[model.body_jntadr[b]])
    err = 0.0
    for q in qpos_list:
        data.qpos[:] = model.qpos0
        data.qpos[adr] = q
        mujoco.mj_kinematics(model, data)
        fk = forward_kinematics(robot, q)
        for lk in robot.links:
            b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, lk.name)
            err = max(err, float(np.linalg.norm(fk[lk.name][0] - data.xpos[b])))
        for limb in robot.limbs:
            name = (tip_bodies or {}).get(limb.name)
            if name is None:
                continue
            b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
            err = max(err, float(np.linalg.norm(fk[limb.tip_site][0] - data.xpos[b])))
    return err


def random_configurations(robot: Robot, n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    lo = np.array([lk.joint.range[0] if lk.joint.limited else -np.pi for lk in robot.links])
    hi = np.array([lk.joint.range[1] if lk.joint.limited else np.pi for lk in robot.links])
    return [lo + (hi - lo) * rng.random(robot.dof) for _ in range(n)]
