"""Published robot files: which load, which are refused and why, checked against MuJoCo.

:func:`survey` reads every ``.urdf`` / ``.xml`` file under the given paths with
:func:`robots.io.load_robot` and, for each one that loads, measures how far our forward
kinematics (:func:`robots.model.forward_kinematics`) is from MuJoCo's own compile of the same
file (:func:`mujoco_reference`: MuJoCo's URDF loader for URDF, MuJoCo's MJCF compiler for
MJCF), over random configurations: every link frame (MuJoCo's joint anchor ``xanchor``) and,
for URDF, each limb's end effector against the body MuJoCo makes of the chosen tool frame.
``casnet-warp robots survey PATH...`` prints the result (docs/robots.md quotes it).
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from lxml import etree

from robots.io import format_of, load_robot
from robots.mjcf_reader import compiled_text
from robots.model import Robot, forward_kinematics
from robots.xmlsafe import read_file_bytes, read_xml

# mujoco is imported where a file is compiled as the reference.


@dataclass
class SurveyEntry:
    """One file: ``status`` is ``"loads"`` or ``"refused"``; ``reason`` the refusal message;
    ``kinematics_error`` the largest distance (m) to MuJoCo's compile (``None``: not loaded,
    or MuJoCo itself could not compile it, ``reference_error`` says why)."""

    path: str
    status: str
    dof: int = 0
    limbs: tuple[int, ...] = ()
    reason: str = ""
    kinematics_error: float | None = None
    reference_error: str = ""
    notes: list[str] = field(default_factory=list)
    #: Largest distance (m) between the link frames and tips of MuJoCo's compile of
    #: ``to_mjcf(robot)`` and those of MuJoCo's compile of the original (``None``: not checked).
    export_error: float | None = None
    #: What export -> read (MJCF and URDF) renamed (:func:`name_changes`); empty: every name kept.
    renamed: list[str] = field(default_factory=list)


def robot_files(paths) -> list[Path]:
    """Every ``.urdf`` / ``.xml`` file under ``paths`` (files or folders), sorted; MJCF files
    that only hold parts (no ``<worldbody>``, e.g. dm_control's ``common/``) are left out."""
    out: list[Path] = []
    for p in map(Path, paths):
        files = [p] if not p.is_dir() else sorted(
            f for f in p.rglob("*") if f.suffix.lower() in (".urdf", ".xml"))
        for f in files:
            if f.suffix.lower() == ".xml":
                try:  # a regular file within the size cap, never a FIFO or device
                    if b"<worldbody" not in read_file_bytes(f):
                        continue
                except (OSError, ValueError):
                    pass  # kept: the survey lists it as refused, saying why
            out.append(f)
    return out


def mujoco_reference(path: str | Path, *, balanceinertia: bool = True,
                     fixed_joints: tuple[str, ...] = (), inertiafromgeom: str | None = None,
                     kinematics_only: bool = False, root: str | Path | None = None):
    """MuJoCo's compile of a robot file (``mujoco.MjModel``), opening no other file.

    URDF: MuJoCo's URDF loader after removing visuals and mesh collisions (the meshes are not
    at hand), with ``fusestatic="false"`` (fixed tool frames stay bodies, by name) and
    ``balanceinertia="true"`` (some published files have tensors MuJoCo refuses; kinematics do
    not depend on them; ``balanceinertia=False`` for dynamics); ``fixed_joints`` become
    ``fixed`` joints, as the reader's option of that name does; ``inertiafromgeom`` sets that
    compiler attribute; ``kinematics_only`` replaces every URDF ``<inertial>`` by a unit one
    (for files whose tensors MuJoCo refuses even balanced: kinematics do not use them). MJCF:
    the file as :func:`robots.mjcf_reader.from_mjcf` compiles it (``root``: as its option)."""
    import mujoco
    if format_of(path) == "mjcf":
        return mujoco.MjModel.from_xml_string(compiled_text(path, root))
    root = read_xml(path)
    for el in list(root.iter("visual")) + list(root.iter("gazebo")) + list(
            root.iter("transmission")):
        el.getparent().remove(el)
    for el in list(root.iter("collision")):
        if el.find(".//mesh") is not None:
            el.getparent().remove(el)
    if kinematics_only:
        for el in list(root.iter("inertial")):
            el.getparent().remove(el)
        for link in root.iter("link"):
            inertial = etree.SubElement(link, "inertial")
            etree.SubElement(inertial, "mass", value="1")
            etree.SubElement(inertial, "inertia", ixx="0.001", iyy="0.001", izz="0.001",
                             ixy="0", ixz="0", iyz="0")
    for el in root.iter("joint"):
        if el.get("name") in fixed_joints:
            el.set("type", "fixed")
            for sub in el.findall("mimic"):
                el.remove(sub)
    # A URDF may carry its own <mujoco> block (MuJoCo refuses two): reuse it and its compiler.
    mj = root.find("mujoco")
    if mj is None:
        mj = etree.SubElement(root, "mujoco")
    comp = mj.find("compiler")
    if comp is None:
        comp = etree.SubElement(mj, "compiler")
    for attr in ("meshdir", "assetdir", "texturedir"):
        comp.attrib.pop(attr, None)
    comp.attrib.update({"fusestatic": "false", "discardvisual": "true",
                        "balanceinertia": "true" if balanceinertia else "false"})
    if inertiafromgeom is not None:
        comp.set("inertiafromgeom", inertiafromgeom)
    return mujoco.MjModel.from_xml_string(etree.tostring(root, encoding="unicode"))


def random_configurations(robot: Robot, n: int, seed: int = 0) -> list[np.ndarray]:
    """``n`` hinge configurations (dof,) uniform in the joint ranges ([-pi, pi) unlimited)."""
    rng = np.random.default_rng(seed)
    lo = np.array([lk.joint.range[0] if lk.joint.limited else -np.pi for lk in robot.links])
    hi = np.array([lk.joint.range[1] if lk.joint.limited else np.pi for lk in robot.links])
    return [lo + (hi - lo) * rng.random(robot.dof) for _ in range(n)]


def kinematics_error(robot: Robot, model, qpos_list) -> float:
    """Largest distance (m) between our link frames / tool frames and MuJoCo's over
    ``qpos_list``. MuJoCo's joints are found by the name of the body they move (our link
    name); a fixed base sits where the file puts it in both."""
    import mujoco

    data = mujoco.MjData(model)
    jnt = joint_ids(robot, model)
    tips = {}
    for limb, link in dict(robot.tags.get("tip_links", {})).items():
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, link)
        if b >= 0:
            tips[limb] = b
    err = 0.0
    for q in qpos_list:
        data.qpos[:] = model.qpos0
        data.qpos[[model.jnt_qposadr[j] for j in jnt]] = q
        mujoco.mj_kinematics(model, data)
        fk = forward_kinematics(robot, np.asarray(q))
        for lk, j in zip(robot.links, jnt, strict=True):
            err = max(err, float(np.linalg.norm(fk[lk.name][0] - data.xanchor[j])))
        for limb in robot.limbs:
            if limb.name in tips:
                p = data.xpos[tips[limb.name]]
                err = max(err, float(np.linalg.norm(fk[limb.tip_site][0] - p)))
    return err


def export_error(robot: Robot, model, qpos_list) -> float:
    """Largest distance (m) between MuJoCo's compile of ``to_mjcf(robot)`` and ``model``
    (MuJoCo's compile of the original file) over ``qpos_list``: each link's joint anchor, found
    by the joint's name in the export and by :func:`joint_ids` in the original, and each limb's
    tip site against the original's tip body (``tags["tip_links"]``) or site of that name."""
    import mujoco

    from robots.mjcf import to_mjcf

    ours = mujoco.MjModel.from_xml_string(to_mjcf(robot))
    do, dr = mujoco.MjData(ours), mujoco.MjData(model)
    jr = joint_ids(robot, model)
    jo = [mujoco.mj_name2id(ours, mujoco.mjtObj.mjOBJ_JOINT, lk.joint_name) for lk in robot.links]
    tips = []
    for limb in robot.limbs:
        s = mujoco.mj_name2id(ours, mujoco.mjtObj.mjOBJ_SITE, limb.tip_site)
        link = dict(robot.tags.get("tip_links", {})).get(limb.name)
        b = -1 if link is None else mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, link)
        if b >= 0:
            tips.append((s, "body", b))
        elif limb.tip_name is not None:
            rs = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, limb.tip_name)
            if rs >= 0:
                tips.append((s, "site", rs))
    err = 0.0
    for q in qpos_list:
        dr.qpos[:] = model.qpos0
        dr.qpos[[model.jnt_qposadr[j] for j in jr]] = q
        do.qpos[:] = ours.qpos0
        do.qpos[[ours.jnt_qposadr[j] for j in jo]] = q
        free = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
        if robot.base.floating and free:  # the torso where the original's free joint puts it
            do.qpos[:7] = dr.qpos[model.jnt_qposadr[free[0]]:model.jnt_qposadr[free[0]] + 7]
        mujoco.mj_kinematics(model, dr)
        mujoco.mj_kinematics(ours, do)
        for a, b in zip(jo, jr, strict=True):
            err = max(err, float(np.linalg.norm(do.xanchor[a] - dr.xanchor[b])))
        for s, kind, i in tips:
            ref = dr.xpos[i] if kind == "body" else dr.site_xpos[i]
            err = max(err, float(np.linalg.norm(do.site_xpos[s] - ref)))
    return err


def robot_names(robot: Robot) -> dict[str, list[str]]:
    """The names a robot file gets from the robot: bodies (base, links), joints, tip sites."""
    joints = [lk.joint_name for lk in robot.links]
    if robot.base.floating:
        joints = [robot.base.free_joint_name] + joints
    return {"bodies": [robot.base.body_name] + [lk.name for lk in robot.links],
            "joints": joints, "sites": [lb.tip_site for lb in robot.limbs]}


def name_changes(robot: Robot, folder: str | Path) -> list[str]:
    """Names that change through export -> read, MJCF and URDF (files written in ``folder``):
    ``"<format> <kind>: <before> -> <after>"``; empty when every body, joint and site keeps
    its name."""
    from robots.io import save_robot

    out = []
    before = robot_names(robot)
    for fmt, suffix in (("mjcf", ".xml"), ("urdf", ".urdf")):
        again = load_robot(save_robot(robot, Path(folder) / f"names{suffix}", fmt))
        after = robot_names(again)
        for kind in before:
            if before[kind] != after[kind]:
                out.append(f"{fmt} {kind}: {before[kind]} -> {after[kind]}")
    return out


def joint_ids(robot: Robot, model) -> list[int]:
    """MuJoCo's joint id for each of our links (``robot.links`` order): the joint of the body
    named like the link, else (an unnamed MJCF body) the next hinge in MuJoCo's order."""
    import mujoco

    jnt: list[int] = []
    hinges = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    for lk in robot.links:
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, lk.name)
        if b >= 0 and model.body_jntnum[b] == 1:
            jnt.append(int(model.body_jntadr[b]))
            continue
        # An unnamed MJCF body (the reader names it "<limb>_link<i>"): the next hinge in
        # MuJoCo's depth-first order after the previous link's.
        later = [j for j in hinges if not jnt or j > jnt[-1]]
        if not later:
            raise ValueError(f"MuJoCo's model has no joint for link {lk.name!r}")
        jnt.append(later[0])
    return jnt


def survey(paths, *, floating: bool | None = None, inertia_from_geometry: bool = False,
           configurations: int = 5, root: str | Path | None = None) -> list[SurveyEntry]:
    """Load every robot file under ``paths`` (see :func:`robot_files`); see the module
    docstring. ``floating`` / ``inertia_from_geometry`` are passed to the URDF reader,
    ``root`` to both readers (a folder enclosing the files that their references may reach)."""
    out = []
    for f in robot_files(paths):
        kw = {"root": root}
        if format_of(f) == "urdf":
            kw.update({"floating": floating, "inertia_from_geometry": inertia_from_geometry,
                       "strict": False})
        try:
            robot = load_robot(f, **kw)
        except (ValueError, OSError) as exc:
            out.append(SurveyEntry(str(f), "refused", reason=str(exc)))
            continue
        e = SurveyEntry(str(f), "loads", dof=robot.dof,
                        limbs=tuple(len(lb.links) for lb in robot.limbs),
                        notes=list(robot.tags.get("import_notes", [])))
        try:
            model = mujoco_reference(f, root=root)
        except ValueError as exc:
            e.reference_error = str(exc).strip().splitlines()[0]
            if format_of(f) != "urdf":
                out.append(e)
                continue
            # MuJoCo refuses some published inertia tensors (not positive definite): compare
            # the kinematics with unit inertials instead.
            try:
                model = mujoco_reference(f, kinematics_only=True)
            except ValueError as exc2:
                e.reference_error = str(exc2).strip().splitlines()[0]
                out.append(e)
                continue
        qs = random_configurations(robot, configurations)
        e.kinematics_error = kinematics_error(robot, model, qs)
        try:
            e.export_error = export_error(robot, model, qs)
            with tempfile.TemporaryDirectory() as tmp:
                e.renamed = name_changes(robot, tmp)
        except ValueError as exc:  # a written file MuJoCo or a reader refuses: say so
            e.renamed = [f"export failed: {str(exc).strip().splitlines()[0]}"]
        out.append(e)
    return out


__all__ = ["SurveyEntry", "export_error", "joint_ids", "kinematics_error", "mujoco_reference",
           "name_changes", "random_configurations", "robot_files", "robot_names", "survey"]
