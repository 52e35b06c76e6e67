"""URDF input for the morphology model: :func:`from_urdf` reads a user's URDF file (see its
docstring). The writer, whose ``casnet`` extension the reader restores, is :mod:`robots.urdf`.
"""

from __future__ import annotations

import ast
import dataclasses
import io
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import yourdfpy
from lxml import etree

from robots.geometry import (
    inertial_of,
    mat_to_quat,
    merge_inertial,
    quat_mul,
    rotated_inertial,
    unit_vector,
)
from robots.model import (
    IDENTITY_QUAT,
    Actuator,
    Base,
    Inertial,
    Joint,
    Limb,
    Link,
    Robot,
    SimOptions,
    ValidationError,
    quat_to_mat,
)
from robots.urdf import EXT
from robots.xmlsafe import RobotFileError, check_root, describe, read_xml

#: Armature (kg m^2, rotor inertia reflected through the gearbox) of a joint that the file does
#: not give one (plain URDF cannot): URDF link inertias of small arms are tiny (1e-5 kg m^2), and
#: without armature a geared motor or joint damping makes the explicit integrators diverge on the
#: first step. 0.1 is the order of MuJoCo Menagerie's geared arm joints (Franka Panda, UR5e: 0.1).
DEFAULT_ARMATURE = 0.1
_MOVING = ("revolute", "continuous")
_TOL = 1e-9
#: Simulation options of a URDF without the casnet extension (URDF says nothing about
#: simulation): MuJoCo's defaults, which its URDF loader gives such a file (timestep 0.002 s,
#: semi-implicit Euler), so ``to_mjcf(from_urdf(f))`` simulates like MuJoCo's compile of ``f``.
#: (The families' 0.01 s RK4 makes stiff published arms with light wrists blow up.)
PLAIN_URDF_OPTIONS = SimOptions(timestep=0.002, integrator="Euler")
#: kg/m^3 for ``inertia_from_geometry`` (MuJoCo's default geom density: water).
GEOMETRY_DENSITY = 1000.0
#: Parts of link names that mark a tool frame / flange / foot: the end-effector candidates.
TIP_NAMES = ("tool", "tcp", "ee_link", "end_effector", "eef", "flange", "grasp", "foot",
             "toe", "fingertip")


def _short(names, n: int = 6) -> str:
    names = list(names)
    more = f", ... ({len(names)} in all)" if len(names) > n else ""
    return ", ".join(repr(x) for x in names[:n]) + more


def _primitive_inertial(g, density: float) -> Inertial | None:
    """Mass properties of a URDF box / cylinder / sphere about its own frame (MuJoCo's
    formulas for those geoms), ``None`` for a mesh or nothing."""
    if g is None:
        return None
    if g.box is not None:
        x, y, z = (float(v) for v in g.box.size)
        m = density * x * y * z
        d = (m * (y * y + z * z) / 12, m * (x * x + z * z) / 12, m * (x * x + y * y) / 12)
    elif g.cylinder is not None:
        r, h = float(g.cylinder.radius), float(g.cylinder.length)
        m = density * math.pi * r * r * h
        it = m * (3 * r * r + h * h) / 12
        d = (it, it, m * r * r / 2)
    elif g.sphere is not None:
        r = float(g.sphere.radius)
        m = density * 4.0 / 3.0 * math.pi * r**3
        d = (0.4 * m * r * r,) * 3
    else:
        return None
    if m <= 0:
        return None
    return Inertial(mass=m, com=(0.0, 0.0, 0.0), inertia=(d[0], d[1], d[2], 0.0, 0.0, 0.0))


def _floats(text: str | None, n: int, what: str, fail) -> tuple[float, ...]:
    try:
        vals = tuple(float(x) for x in (text or "").split())
    except ValueError:
        fail(f"{what} = {text!r} is not a list of numbers")
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        fail(f"{what} = {text!r}: expected {n} finite numbers")
    return vals


def _float_or_none(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


class _UrdfReader:
    def __init__(self, path: Path, root: etree._Element, floating: bool | None, strict: bool,
                 inertia_from_geometry: bool = False, fixed_joints: tuple[str, ...] = ()):
        self.path = path
        self.tree: Path | None = None  # a tree the user allows meshes from (root=)
        self.root = root
        self.strict = strict
        self.floating_arg = floating
        self.from_geometry = inertia_from_geometry
        self.fixed_joints = tuple(fixed_joints)
        self.link_el: dict[str, etree._Element] = {}
        self.joint_el: dict[str, etree._Element] = {}
        self.notes: list[str] = []
        self.tips: dict[str, str] = {}

    def error(self, el: etree._Element | None, message: str):
        if el is None:
            raise RobotFileError(self.path, message)
        raise RobotFileError(self.path, f"{describe(el)}: {message}", line=el.sourceline)

    def check_geometry_values(self) -> None:
        """Sizes of geometry primitives (collision and visual) are finite and not negative
        (zero is left to the readers: a zero-length link may carry a zero-length cylinder)."""
        keys = {"cylinder": ("radius", "length"), "sphere": ("radius",), "capsule":
                ("radius", "length"), "box": ("size",)}
        for el in self.root.iter(*keys):
            for key in keys[el.tag]:
                text = el.get(key)
                if text is None:
                    continue
                vals = [_float_or_none(t) for t in text.split()]
                if not vals or any(v is None or not (math.isfinite(v) and v >= 0) for v in vals):
                    self.error(el, f"{key}={text!r}: sizes must be finite numbers >= 0")

    def _element_of(self, exc: Exception):
        """The first element with an attribute holding the value yourdfpy's message quotes
        (``could not convert string to float: '1,0'``), so the error can say where."""
        if isinstance(exc, KeyError) and exc.args and isinstance(exc.args[0], str):
            # a required attribute is missing: the first element of a kind that has it
            # elsewhere (or a geometry primitive), without it
            key = exc.args[0]
            kinds = {el.tag for el in self.root.iter() if key in el.attrib}
            kinds |= {"cylinder", "sphere", "box", "capsule", "mesh"}
            for el in self.root.iter():
                if el.tag in kinds and key not in el.attrib:
                    return el
            return None
        tag = re.match(r"Unknown tag: (\S+)", str(exc))
        if tag:
            for el in self.root.iter(tag.group(1)):
                return el
        m = re.search(r"'([^']*)'\s*$", str(exc))
        if not m or not m.group(1).strip() or "NoneType" in str(exc):
            # a required child is missing
            need = {"collision": "geometry", "visual": "geometry", "inertial": "mass",
                    "joint": "child", "transmission": "joint", "mimic": None}
            for el in self.root.iter():
                if not isinstance(el.tag, str):
                    continue
                if el.tag == "geometry" and len([c for c in el if isinstance(c.tag, str)]) != 1:
                    return el
                child = need.get(el.tag)
                if child and el.find(child) is None and el.getparent() is not None and (
                        el.tag != "joint" or el.getparent().tag == "robot"):
                    return el
            return None
        bad = m.group(1)
        try:  # the message quotes the value's repr: '\\ufeff1.0' stands for '\ufeff1.0'
            unquoted = ast.literal_eval(f"'{bad}'")
        except (ValueError, SyntaxError):
            unquoted = bad
        for el in self.root.iter():
            if isinstance(el.tag, str) and any(b in v for v in el.attrib.values()
                                               for b in {bad, unquoted} if b):
                return el
        return None

    # --- XML-level checks ---------------------------------------------------------------
    def check_structure(self) -> None:
        if etree.QName(self.root).localname != "robot" or self.root.tag != "robot":
            self.error(self.root, "the root element must be <robot>")
        if not self.root.get("name"):
            self.error(self.root, "<robot> needs a name attribute")
        for el in self.root.findall("link"):
            name = el.get("name")
            if not name:
                self.error(el, "<link> without a name")
            if name in self.link_el:
                self.error(el, f"duplicate link name {name!r}")
            self.link_el[name] = el
            for g in el.iter("geometry"):
                for shape in g:
                    if isinstance(shape.tag, str) and shape.tag == "capsule":
                        # Not URDF; read as the cylinder of the same radius and length.
                        shape.tag = "cylinder"
        known = {el.get("name") for el in self.root.findall("joint")}
        unknown = [n for n in self.fixed_joints if n not in known]
        if unknown:
            self.error(self.root, f"lock / fixed_joints names joints that do not exist: "
                                  f"{unknown}")
        self.default_locks()
        meshes = sorted({el.get("name") for el in self.root.findall("link")
                         if el.find(".//geometry/mesh") is not None})
        if meshes:
            read = "only read for links without <inertial> (inertia_from_geometry)" if \
                self.from_geometry else "not read"
            self.notes.append(
                f"mesh geometry of {len(meshes)} links {read} ({_short(meshes)}): the "
                "dynamics use the links' <inertial>s; the link shape is the model's capsule")
        for el in self.root.findall("joint"):
            name = el.get("name")
            if not name:
                self.error(el, "<joint> without a name")
            if name in self.joint_el:
                self.error(el, f"duplicate joint name {name!r}")
            self.joint_el[name] = el
            jtype = el.get("type")
            if jtype is None:
                self.error(el, "<joint> without a type")
            if name in self.fixed_joints:
                # Read as fixed at its zero position: the user's choice (a gripper's fingers).
                el.set("type", "fixed")
                for sub in el.findall("mimic"):
                    el.remove(sub)
                jtype = "fixed"
            if jtype not in _MOVING + ("fixed", "floating"):
                allowed = ", ".join(_MOVING + ("fixed",))
                self.error(el, f"unsupported joint type {jtype!r}: the model has hinge joints "
                               f"only (URDF {allowed}; 'floating' only from the world link; "
                               f"fixed_joints=[{name!r}] / --fix-joint {name} reads it as "
                               "fixed at 0)")
            for side in ("parent", "child"):
                sub = el.find(side)
                if sub is None or not sub.get("link"):
                    self.error(el, f"<joint> without <{side} link=...>")
                if sub.get("link") not in self.link_el:
                    self.error(sub, f"<{side}> names link {sub.get('link')!r}, which does not "
                                    "exist")
            if el.find("mimic") is not None:
                self.error(el.find("mimic"), f"joint {name!r} mimics joint "
                                             f"{el.find('mimic').get('joint')!r}: mimic joints "
                                             "are not supported (coupled joints need an "
                                             f"equality constraint); fixed_joints=[{name!r}] "
                                             f"/ --fix-joint {name} reads it as fixed at 0")
            if jtype in _MOVING:
                axis = el.find("axis")
                if axis is None:
                    if self.strict:
                        self.error(el, "missing <axis>: URDF would silently default to "
                                       "'1 0 0'; state the axis (or read with strict=False "
                                       "to accept URDF's default)")
                elif axis.get("xyz") is None:
                    self.error(axis, "<axis> without xyz")
                else:
                    v = _floats(
                        axis.get("xyz"), 3, "axis xyz", lambda m, el=axis: self.error(el, m)
                    )
                    if math.sqrt(sum(x * x for x in v)) < 1e-12:
                        self.error(axis, "zero joint axis")

    def default_locks(self) -> None:
        """On a fixed-base robot, lock prismatic joints with a revolute/continuous joint above
        them and none below (gripper fingers) and joints that mimic a locked joint, with a note:
        a reaching policy wants the arm, with the fingers held still."""
        joints = [el for el in self.root.findall("joint") if el.get("name")]
        if self.floating_arg or any(el.get("type") == "floating" for el in joints):
            return
        kids: dict[str, list[etree._Element]] = {}
        for el in joints:
            parent = el.find("parent")
            if parent is not None:
                kids.setdefault(parent.get("link"), []).append(el)

        def below(el) -> list[etree._Element]:
            out, stack = [], [el]
            while stack:
                child = stack.pop().find("child")
                nxt = kids.get(child.get("link") if child is not None else None, [])
                out += nxt
                stack += nxt
            return out

        parent_joint = {el.find("child").get("link"): el for el in joints
                        if el.find("child") is not None}

        def above(el) -> list[etree._Element]:
            out: list[etree._Element] = []
            while True:
                parent = el.find("parent")
                el = parent_joint.get(parent.get("link") if parent is not None else None)
                if el is None or el in out:
                    return out
                out.append(el)

        locked = set(self.fixed_joints)
        # Fingers: at the end of an arm (a revolute joint above, none below).
        fingers = [el.get("name") for el in joints if el.get("type") == "prismatic"
                   and el.get("name") not in locked
                   and not any(j.get("type") in _MOVING for j in below(el))
                   and any(j.get("type") in _MOVING for j in above(el))]
        locked |= set(fingers)
        mimics = []
        changed = True
        while changed:
            changed = False
            for el in joints:
                m = el.find("mimic")
                if m is not None and el.get("name") not in locked and m.get("joint") in locked:
                    locked.add(el.get("name"))
                    mimics.append(el.get("name"))
                    changed = True
        if fingers or mimics:
            self.notes.append(
                "prismatic joints at the end of a fixed-base arm (gripper fingers) and joints "
                "mimicking a locked one locked at 0: "
                f"{_short(fingers + mimics)} (lock=... / --lock names joints to lock)")
        self.fixed_joints = self.fixed_joints + tuple(fingers + mimics)

    def extension(self) -> dict[str, Any]:
        ext = self.root.find(f".//{EXT}robot")
        out: dict[str, Any] = {"joints": {}, "limbs": {}}
        if ext is None:
            return out
        if ext.get("version") != "1":
            self.error(ext, f"unknown casnet extension version {ext.get('version')!r}")

        def fail_on(el):
            return lambda m: self.error(el, m)

        out["family"] = ext.get("family") or "custom"
        out["split"] = ext.get("split")
        tags = ext.get("tags")
        if tags:
            try:
                out["tags"] = json.loads(tags)
            except json.JSONDecodeError as exc:
                self.error(ext, f"tags are not JSON: {exc}")
            if not isinstance(out["tags"], dict):
                self.error(ext, "tags must be a JSON object")
        o = ext.find(EXT + "options")
        if o is not None:
            f = fail_on(o)
            try:
                out["options"] = SimOptions(
                    timestep=_floats(o.get("timestep"), 1, "timestep", f)[0],
                    integrator=o.get("integrator", "RK4"),
                    frame_skip=int(o.get("frame_skip", "1")),
                    gravity=_floats(o.get("gravity", "0 0 -9.81"), 3, "gravity", f),
                    ground=o.get("ground", "false") == "true",
                )
            except ValueError as exc:
                self.error(o, str(exc))
        b = ext.find(EXT + "base")
        if b is not None:
            out["floating"] = b.get("floating") == "true"
            if b.get("joint_name"):
                out["free_joint"] = b.get("joint_name")
            for attr in ("damping", "armature"):
                if b.get(attr) is not None:
                    out["base_" + attr] = _floats(b.get(attr), 1, attr, fail_on(b))[0]
            out["base_pos"] = _floats(b.get("pos", "0 0 0"), 3, "pos", fail_on(b))
        for el in ext.findall(EXT + "limb"):
            out["limbs"][el.get("name")] = _floats(
                el.get("base_quat", "1 0 0 0"), 4, "base_quat", fail_on(el)
            )
        for el in ext.findall(EXT + "joint"):
            f = fail_on(el)
            j: dict[str, Any] = {"armature": _floats(el.get("armature", "0"), 1, "armature", f)[0]}
            j["actuated"] = el.get("actuated", "true") == "true"
            spring = {}
            if el.get("stiffness") is not None:
                spring["stiffness"] = _floats(el.get("stiffness"), 1, "stiffness", f)[0]
                spring["springref"] = _floats(el.get("springref", "0"), 1, "springref", f)[0]
            if el.get("actuatorfrcrange") is not None:
                spring["actuatorfrcrange"] = _floats(el.get("actuatorfrcrange"), 2,
                                                     "actuatorfrcrange", f)
            j["spring"] = spring
            if j["actuated"]:
                j["gear"] = _floats(el.get("gear"), 1, "gear", f)[0]
                j["ctrlrange"] = _floats(el.get("ctrlrange"), 2, "ctrlrange", f)
                servo: dict[str, Any] = {"kind": el.get("kind", "motor")}
                for key in ("kp", "kv", "gain"):
                    if el.get(key) is not None:
                        servo[key] = _floats(el.get(key), 1, key, f)[0]
                if el.get("bias") is not None:
                    servo["bias"] = _floats(el.get("bias"), 3, "bias", f)
                if el.get("forcerange") is not None:
                    servo["forcerange"] = _floats(el.get("forcerange"), 2, "forcerange", f)
                j["servo"] = servo
            out["joints"][el.get("name")] = j
        return out

    def transmissions(self) -> dict[str, float]:
        """joint name -> mechanical reduction, from standard and old-style <transmission>s.

        Transmissions describe ros_control hardware, not dynamics: one that names a single
        joint with one numeric, non-zero reduction sets that actuator's gear (as before);
        any other (several joints, a reduction given as a word, ...) is ignored with a note,
        as are ``<gazebo>`` and ``<ros2_control>`` blocks."""
        out: dict[str, float] = {}
        skipped: list[str] = []
        for tr in self.root.findall("transmission"):
            joints = tr.findall("joint")
            reds = tr.findall("actuator/mechanicalReduction") + tr.findall("mechanicalReduction")
            red: float | None = 1.0
            if reds:
                red = _float_or_none((reds[0].text or "").strip())
            if len(joints) != 1 or len(reds) > 1 or red is None or red == 0 or \
                    not math.isfinite(red):
                skipped.append(tr.get("name") or f"line {tr.sourceline}")
                continue
            out[joints[0].get("name")] = red
        if skipped:
            self.notes.append(f"{len(skipped)} <transmission>s ignored ({_short(skipped)}): "
                              "not one joint with one numeric non-zero mechanicalReduction; "
                              "those joints' actuators come from <limit effort>")
        for tag in ("gazebo", "ros2_control"):
            n = len([el for el in self.root.findall(tag) if el.find(f".//{EXT}robot") is None])
            if n:
                self.notes.append(f"{n} <{tag}> elements ignored (simulator / controller "
                                  "settings, not dynamics)")
        return out

    # --- model --------------------------------------------------------------------------
    def read(self) -> Robot:
        self.check_structure()
        self.check_geometry_values()
        ext = self.extension()
        trans = self.transmissions()
        clean = etree.fromstring(etree.tostring(self.root))
        for g in clean.findall("gazebo") + clean.findall("ros2_control") + clean.findall(
                "transmission"):
            clean.remove(g)
        try:
            model = yourdfpy.URDF.load(
                io.StringIO(etree.tostring(clean, encoding="unicode")),
                build_scene_graph=False,
                build_collision_scene_graph=False,
                load_meshes=False,
                load_collision_meshes=False,
            )
        except Exception as exc:  # yourdfpy raises bare exceptions on bad content
            el = self._element_of(exc)
            if el is not None:
                what = (f"attribute {exc.args[0]!r} is missing" if isinstance(exc, KeyError)
                        else str(exc))
                self.error(el, f"yourdfpy cannot read the URDF here: {what}")
            raise RobotFileError(self.path, f"yourdfpy cannot read the URDF: {exc}") from None
        self.links = {lk.name: lk for lk in model.robot.links}
        self.joints = {j.name: j for j in model.robot.joints}
        self.child_joints: dict[str, list] = {n: [] for n in self.links}
        parent_of: dict[str, str] = {}
        for j in model.robot.joints:  # document order
            if j.child in parent_of:
                self.error(self.joint_el[j.name], f"link {j.child!r} has two parent joints")
            parent_of[j.child] = j.name
            self.child_joints[j.parent].append(j)
        roots = [n for n in self.links if n not in parent_of]
        if len(roots) != 1:
            self.error(self.root, f"expected one root link, found {roots}")
        self.check_acyclic(roots[0])
        options = ext.get("options", PLAIN_URDF_OPTIONS)
        self.ground = options.ground

        root = roots[0]
        base_rot = np.eye(3)
        base_pos = np.zeros(3)
        floating = ext.get("floating", self.floating_arg)
        if self.floating_arg is not None:
            floating = self.floating_arg
        base_link = root
        if root == "world":
            kids = self.child_joints[root]
            if len(kids) == 1 and kids[0].type in ("fixed", "floating"):
                j = kids[0]
                if j.type == "floating":
                    if self.floating_arg is False:
                        self.error(self.joint_el[j.name], "the file says the base floats, but "
                                                          "floating=False was given")
                    floating = True
                elif self.floating_arg:
                    self.error(self.joint_el[j.name], "the base is fixed to the world, but "
                                                      "floating=True was given")
                else:
                    floating = False
                t = self.origin(j)
                base_pos, base_rot = t[:3, 3].copy(), t[:3, :3].copy()
                if floating and np.abs(base_rot - np.eye(3)).max() > 1e-12:
                    self.error(self.joint_el[j.name], "a rotated initial torso pose is not "
                                                      "supported")
                base_link = j.child
            elif floating:
                self.error(self.link_el[root], "a floating base cannot be the world link")
        elif self.floating_arg is None and "floating" not in ext:
            floating = False
        if floating and np.abs(base_rot - np.eye(3)).max() > 1e-12:
            self.error(self.link_el[base_link], "a rotated floating base is not supported")
        if "base_pos" in ext:
            base_pos = np.asarray(ext["base_pos"], dtype=np.float64)
        floating = bool(floating)

        self.fuse(base_link)
        self.check_masses(base_link, floating)
        base_inertial = self.body_inertial(base_link)
        if base_inertial is not None and not floating:
            base_inertial = rotated_inertial(base_inertial, base_rot)
            base_inertial = _welded_base_inertial(base_inertial, base_link, self.notes)
        free_joint = ext.get("free_joint")
        if root == "world" and self.child_joints[root][0].type == "floating":
            free_joint = self.child_joints[root][0].name
        radius, box = self.base_shape(base_link, floating)
        base = Base(floating=floating, pos=tuple(float(x) for x in base_pos),
                    radius=radius, inertial=base_inertial, box=box,
                    name=None if base_link == ("torso" if floating else "base") else base_link,
                    joint_name=free_joint if floating and free_joint != "root" else None,
                    damping=ext.get("base_damping", 0.0) if floating else 0.0,
                    armature=ext.get("base_armature", 0.0) if floating else 0.0)

        limb_joints = self.moving_from[base_link]
        if not limb_joints:
            self.error(self.link_el[base_link], "the base has no limbs: no revolute or "
                                                "continuous joint below it")
        limbs = [self.read_limb(j, t, k, len(limb_joints), floating, base_rot, ext, trans)
                 for k, (j, t) in enumerate(limb_joints)]
        tags = dict(ext.get("tags", {}))
        # (A file written by to_urdf names its tip links after Limb.tip_site: nothing to say.)
        if self.tips and "family" not in ext:
            tags["tip_links"] = dict(self.tips)
            self.notes.append("end effectors at the fixed links " + ", ".join(
                f"{v!r} (limb {k!r})" for k, v in self.tips.items()))
        if self.notes:
            # A file written from an imported robot carries its notes: each once.
            tags["import_notes"] = list(dict.fromkeys([*tags.get("import_notes", []),
                                                       *self.notes]))
        try:
            return Robot(
                name=self.root.get("name"),
                family=ext.get("family", "custom"),
                limbs=tuple(limbs),
                base=base,
                options=options,
                split=ext.get("split"),
                tags=tags,
            )
        except ValidationError as exc:
            msg = f"the file's values are outside the model's ranges: {exc}"
            for name in reversed(re.findall(r"\('([^']+)'\)", exc.field_path)):
                if name in self.link_el:  # say which element holds the value
                    self.error(self.link_el[name], msg)
            raise RobotFileError(self.path, msg) from None

    # --- fixed joints -------------------------------------------------------------------
    def fuse(self, base_link: str) -> None:
        """Group links into rigid bodies as MuJoCo's compiler does with ``fusestatic``: the
        base and each child of a revolute/continuous joint start a body; a link below a fixed
        joint belongs to its parent's body.

        Sets ``body_of[link] = (body link, T (4, 4) from the body frame to the link frame)``,
        ``fused[body] = [(link, T)]`` (the body link first) and ``moving_from[body] =
        [(joint, T (4, 4) from the body frame to the joint frame)]`` in document order.
        """
        self.body_of: dict[str, tuple[str, np.ndarray]] = {base_link: (base_link, np.eye(4))}
        self.fused: dict[str, list[tuple[str, np.ndarray]]] = {base_link: [(base_link,
                                                                             np.eye(4))]}
        self.moving_from: dict[str, list] = {base_link: []}
        stack = [base_link]
        while stack:
            link = stack.pop()
            body, t = self.body_of[link]
            for j in self.child_joints[link]:
                tj = t @ self.origin(j)
                if j.type in _MOVING:
                    self.body_of[j.child] = (j.child, np.eye(4))
                    self.fused[j.child] = [(j.child, np.eye(4))]
                    self.moving_from[j.child] = []
                    self.moving_from[body].append((j, tj))
                elif j.type == "fixed":
                    self.body_of[j.child] = (body, tj)
                    self.fused[body].append((j.child, tj))
                else:
                    self.error(self.joint_el[j.name], f"a {j.type} joint inside the robot is "
                                                      "not supported")
            # Depth first in document order, so limbs keep the file's order.
            stack.extend(reversed([j.child for j in self.child_joints[link]]))
        order = {n: i for i, n in enumerate(self.link_el)}
        for body in self.moving_from:
            self.moving_from[body].sort(key=lambda jt: order[jt[0].child])

    def link_inertial(self, name: str) -> Inertial | None:
        """The link's own mass properties in its frame: its <inertial>, or, for a link without
        one and ``inertia_from_geometry``, the estimate from its primitives."""
        lk = self.links[name]
        if lk.inertial is None and self.from_geometry:
            return self.geometry_inertial(name)
        return self.inertial(name, required=False)

    def body_inertial(self, body: str) -> Inertial | None:
        """Mass properties of a body (its link and every link fused into it), in its frame."""
        out = None
        for name, t in self.fused[body]:
            part = self.link_inertial(name)
            if part is None:
                continue
            part = rotated_inertial(part, t[:3, :3], t[:3, 3])
            out = part if out is None else merge_inertial(out, part)
        return out

    def check_masses(self, base_link: str, floating: bool) -> None:
        bodies = [b for b in self.fused if b != base_link or floating]
        massless = [b for b in bodies if self.body_inertial(b) is None]
        if not massless:
            return
        without = [n for b in massless for n, _ in self.fused[b]
                   if self.links[n].inertial is None]
        hint = ("give them an <inertial>, or estimate it from their collision/visual "
                "primitives with inertia_from_geometry=True (--inertia-from-geometry)")
        if self.from_geometry:
            hint = ("their geometry has no box, cylinder, sphere or mesh to estimate it "
                    "from: give them an <inertial>")
        self.error(self.link_el[massless[0]],
                   f"{len(massless)} moving links have no mass: {_short(massless)} (without "
                   f"<inertial>: {_short(without) if without else 'none'}); {hint}")

    def geometry_inertial(self, name: str) -> Inertial | None:
        """Mass properties of a link from its collision primitives (else its visual ones) at
        density :data:`GEOMETRY_DENSITY`, with MuJoCo's formulas for box, cylinder and sphere
        geoms; ``None`` when it has none (meshes are not read)."""
        lk = self.links[name]
        for kind, items in (("collision", lk.collisions), ("visual", lk.visuals)):
            out = None
            meshes = []
            for c in items:
                part = _primitive_inertial(c.geometry, GEOMETRY_DENSITY)
                if part is None and c.geometry is not None and c.geometry.mesh is not None:
                    part = self.mesh_inertial(name, c.geometry.mesh)
                    meshes.append(Path(c.geometry.mesh.filename).name)
                if part is None:
                    continue
                t = np.eye(4) if c.origin is None else np.asarray(c.origin, dtype=np.float64)
                part = rotated_inertial(part, t[:3, :3], t[:3, 3])
                out = part if out is None else merge_inertial(out, part)
            if out is not None:
                what = "primitives" + (f" and meshes ({_short(meshes, 3)})" if meshes else "")
                self.notes.append(f"link {name!r}: inertia estimated from its {kind} {what} "
                                  f"as solids of {GEOMETRY_DENSITY:g} kg/m^3 "
                                  f"(mass {out.mass:.4g} kg)")
                return out
        return None

    def mesh_inertial(self, name: str, mesh) -> Inertial:
        """A mesh geom's solid at :data:`GEOMETRY_DENSITY`, in the geom's frame (the file is
        read only inside the robot file's folder tree, size-capped: :mod:`robots.meshes`)."""
        from robots.meshes import mesh_inertial, mesh_path

        line = self.link_el[name].sourceline
        target = mesh_path(mesh.filename, self.path, line=line, tree=self.tree)
        return mesh_inertial(target, mesh.scale, GEOMETRY_DENSITY, robot_file=self.path,
                             line=line)

    def check_acyclic(self, root: str) -> None:
        seen = {root}
        stack = [root]
        while stack:
            n = stack.pop()
            for j in self.child_joints[n]:
                if j.child in seen:
                    self.error(self.joint_el[j.name], "the joints form a cycle")
                seen.add(j.child)
                stack.append(j.child)
        missing = set(self.links) - seen
        if missing:
            self.error(self.root, f"links not connected to the root: {sorted(missing)}")

    def origin(self, j) -> np.ndarray:
        return np.eye(4) if j.origin is None else np.asarray(j.origin, dtype=np.float64)

    def inertial(self, name: str, required: bool) -> Inertial | None:
        lk = self.links[name]
        if lk.inertial is None or lk.inertial.mass is None or lk.inertial.mass == 0:
            if required:
                self.error(self.link_el[name], "the link needs an <inertial> with a positive "
                                               "mass")
            return None
        t = np.eye(4) if lk.inertial.origin is None else np.asarray(lk.inertial.origin)
        full = np.eye(3) if lk.inertial.inertia is None else np.asarray(lk.inertial.inertia,
                                                                       dtype=np.float64)
        return rotated_inertial(inertial_of(float(lk.inertial.mass), (0.0, 0.0, 0.0), full),
                        t[:3, :3], t[:3, 3])

    def collisions(self, name: str):
        """[(kind, radius, start (3,), end (3,))] of the link's collision shapes."""
        out = []
        for c in self.links[name].collisions:
            t = np.eye(4) if c.origin is None else np.asarray(c.origin, dtype=np.float64)
            g = c.geometry
            if g is None:
                continue
            if g.cylinder is not None:
                axis = t[:3, 2]
                h = float(g.cylinder.length) / 2.0
                a, b = t[:3, 3] - axis * h, t[:3, 3] + axis * h
                if np.linalg.norm(a) > np.linalg.norm(b):
                    a, b = b, a
                out.append(("cylinder", float(g.cylinder.radius), a, b))
            elif g.sphere is not None:
                out.append(("sphere", float(g.sphere.radius), t[:3, 3], t[:3, 3]))
            elif g.box is not None and np.abs(t[:3, :3] - np.eye(3)).max() < _TOL:
                half = tuple(0.5 * float(x) for x in g.box.size)
                out.append(("box", half, t[:3, 3], t[:3, 3]))
            else:
                kind = "box" if g.box is not None else "mesh"
                out.append((kind, 0.0, t[:3, 3], t[:3, 3]))
        return out

    def base_radius(self, name: str, floating: bool) -> float:
        return self.base_shape(name, floating)[0]

    def base_shape(self, name: str,
                   floating: bool) -> tuple[float, tuple[float, float, float] | None]:
        """(radius, box half extents or None): a sphere, or for a floating base an unrotated
        box, at the base origin."""
        radius = None
        box = None
        for kind, r, a, _ in self.collisions(name):
            centred = np.linalg.norm(a) < _TOL
            if kind == "sphere" and centred and radius is None:
                radius = r
            elif kind == "box" and isinstance(r, tuple) and floating and centred \
                    and radius is None:
                box, radius = r, min(r)
            elif self.ground:
                self.error(self.link_el[name], f"a {kind} collision on the base: with ground "
                                               "contact the torso is one sphere or one "
                                               "unrotated box at its origin")
        if radius is None:
            if self.ground and floating:
                self.error(self.link_el[name], "with ground contact the torso needs a sphere "
                                               "(or unrotated box) collision at its origin")
            radius = Base.radius
        return radius, box

    def read_limb(self, first, t_first: np.ndarray, k: int, n_limbs: int, floating: bool,
                  base_rot: np.ndarray, ext: dict, trans: dict[str, float]) -> Limb:
        # chain: (joint, T from the previous body's frame to the joint frame)
        chain = [(first, t_first)]
        while True:
            body = chain[-1][0].child
            moving = self.moving_from[body]
            if len(moving) > 1:
                self.error(self.link_el[body], f"the chain branches here (joints "
                                               f"{[j.name for j, _ in moving]}): a limb is a "
                                               "serial chain")
            if not moving:
                break
            chain.append(moving[0])
        last = chain[-1][0].child
        tip = self.tip_frame(last)
        limb_name = None
        if tip is not None and tip[0].endswith("_tip") and len(tip[0]) > 4 and \
                tip[0][:-4] not in self.links:
            limb_name = tip[0][:-4]
        if limb_name is None:
            if n_limbs == 1 and not floating:
                limb_name = "arm"
            else:
                limb_name = f"leg{k + 1}" if floating else f"limb{k + 1}"
            while limb_name in self.links:
                limb_name += "_limb"
        tip_point = None if tip is None else tip[1][:3, 3].copy()
        if tip is not None and tip[0] != f"{limb_name}_tip":
            self.tips[limb_name] = tip[0]

        links: list[Link] = []
        last_offset = 0.0
        for i, (j, t) in enumerate(chain):
            if i + 1 < len(chain):
                end = chain[i + 1][1][:3, 3].copy()
            else:
                end, last_offset = self.last_link_end(j.child, tip_point)
            length = float(np.linalg.norm(end))
            # Below a micrometre two joints share a point (spherical wrists): length 0.
            direction = (1.0, 0.0, 0.0) if length < 1e-9 else unit_vector(end / length)
            if length < 1e-9:
                length = 0.0
            inertial = self.body_inertial(j.child)
            links.append(Link(
                name=j.child,
                length=length,
                joint=self.read_joint(j, ext),
                actuator=self.read_actuator(j, ext, trans),
                direction=direction,
                quat=_quat_of(t[:3, :3]),
                radius=self.link_radius(j.child, end),
                inertial=inertial,
            ))
        pos0 = base_rot @ t_first[:3, 3]
        q0 = mat_to_quat(base_rot @ t_first[:3, :3])
        base_quat = ext["limbs"].get(limb_name, IDENTITY_QUAT)
        base_quat = tuple(float(x) for x in base_quat)
        first_quat = quat_mul((base_quat[0], -base_quat[1], -base_quat[2], -base_quat[3]), q0)
        links[0] = dataclasses.replace(links[0], quat=_quat_of(quat_to_mat(first_quat)))
        return Limb(
            name=limb_name,
            links=tuple(links),
            base_pos=tuple(float(x) for x in pos0),
            base_quat=base_quat,
            tip_offset=float(last_offset),
            tip_name=None if tip is None or tip[0] == f"{limb_name}_tip" else tip[0],
        )

    def tip_frame(self, body: str) -> tuple[str, np.ndarray] | None:
        """(link, T) of the end effector among the links fixed to a limb's last body: a link
        named ``"*_tip"``, else one named like a tool frame (:data:`TIP_NAMES`), else the
        fixed leaf link farthest from the joint; ``None`` when nothing is fixed to it."""
        cands = self.fused[body][1:]
        if not cands:
            return None

        def rank(item):
            name, t = item
            low = name.lower()
            score = 2 if low.endswith("_tip") else 1 if any(
                p in low for p in TIP_NAMES) else 0
            leaf = not self.child_joints[name]
            return (score, leaf, float(np.linalg.norm(t[:3, 3])))

        return max(cands, key=rank)

    def read_joint(self, j, ext: dict) -> Joint:
        el = self.joint_el[j.name]
        axis = (1.0, 0.0, 0.0) if j.axis is None else unit_vector(j.axis)
        rng = None
        if j.type == "revolute":
            if j.limit is None:
                self.error(el, "a revolute joint needs <limit lower=... upper=...> (use "
                               "'continuous' for an unlimited joint)")
            # URDF's defaults are 0; equal limits mean "no limit" to MuJoCo's URDF loader too.
            lo = 0.0 if j.limit.lower is None else float(j.limit.lower)
            hi = 0.0 if j.limit.upper is None else float(j.limit.upper)
            if lo > hi:
                self.error(el, f"joint range {(lo, hi)} is empty: lower must be below upper")
            if lo == hi:
                self.notes.append(f"joint {j.name!r}: equal lower and upper limits ({lo:g}): "
                                  "read as unlimited, as MuJoCo does")
            else:
                rng = (lo, hi)
        dyn = j.dynamics
        damping = float(dyn.damping) if dyn is not None and dyn.damping is not None else 0.0
        friction = float(dyn.friction) if dyn is not None and dyn.friction is not None else 0.0
        e = ext["joints"].get(j.name, {})
        armature = e.get("armature", DEFAULT_ARMATURE)
        try:
            return Joint(axis=axis, range=rng, damping=damping, frictionloss=friction,
                         armature=float(armature), **e.get("spring", {}),
                         name=None if j.name == f"{j.child}_joint" else j.name)
        except ValidationError as exc:
            self.error(el, f"casnet extension of joint {j.name!r}: {exc}")

    def read_actuator(self, j, ext: dict, trans: dict[str, float]) -> Actuator | None:
        e = ext["joints"].get(j.name)
        if e is not None:
            if not e["actuated"]:
                return None
            try:
                return Actuator(gear=e["gear"], ctrlrange=e["ctrlrange"], **e["servo"])
            except ValidationError as exc:
                self.error(None, f"casnet extension of joint {j.name!r}: {exc}")
        effort = 0.0
        if j.limit is not None and j.limit.effort is not None:
            effort = abs(float(j.limit.effort))
        if j.name in trans:
            red = trans[j.name]
            lim = effort / abs(red) if effort > 0 else 1.0
            gear, rng = abs(red), (-lim, lim)
            return Actuator(gear=gear, ctrlrange=rng)
        if effort > 0:
            return Actuator(gear=effort, ctrlrange=(-1.0, 1.0))
        return None

    def cylinder(self, name: str):
        for kind, r, a, b in self.collisions(name):
            if kind == "cylinder":
                return r, a, b
        return None

    def last_link_end(self, name: str, tip_point):
        cyl = self.cylinder(name)
        if tip_point is None:
            if cyl is not None:
                return cyl[2], 0.0
            if self.ground:
                self.error(self.link_el[name], "cannot tell the length of the last link: give "
                                               "it a fixed tip link or a cylinder collision")
            mp = self.body_inertial(name)
            com = np.zeros(3) if mp is None else np.asarray(mp.com, dtype=np.float64)
            self.notes.append(f"link {name!r} ends its limb without a fixed tip link: the end "
                              "effector is put at its centre of mass")
            return com, 0.0
        tip_len = float(np.linalg.norm(tip_point))
        if cyl is not None and tip_len > 0:
            end = cyl[2]
            end_len = float(np.linalg.norm(end))
            collinear = np.linalg.norm(np.cross(end, tip_point)) <= 1e-9 * max(tip_len, 1.0)
            if collinear and np.dot(end, tip_point) > 0 and end_len <= tip_len + _TOL:
                return end, max(0.0, tip_len - end_len)
            if self.ground:
                self.error(self.link_el[name], "the tip is not on the extension of the last "
                                               "link's cylinder")
        return tip_point, 0.0

    def link_radius(self, name: str, end: np.ndarray) -> float:
        shapes = self.collisions(name)
        cyl = self.cylinder(name)
        if self.ground:
            if len(shapes) != 1 or cyl is None:
                self.error(self.link_el[name], "with ground contact every link needs exactly "
                                               "one collision cylinder (the model's capsule)")
            _, a, b = cyl
            length = np.linalg.norm(end)
            if np.linalg.norm(a) > 1e-6 * length or np.linalg.norm(b - end) > 1e-6 * length:
                self.error(self.link_el[name], "the collision cylinder does not run from the "
                                               "joint to the link's end")
        return Link.radius if cyl is None else cyl[0]


def _welded_base_inertial(inertial: Inertial, name: str, notes: list[str]) -> Inertial | None:
    """A fixed base's mass properties, or ``None`` (with a note) when the tensor is not valid
    (zero or not positive definite): a body welded to the world never moves, so its inertia
    enters no equation (MuJoCo accepts and ignores it too)."""
    try:
        inertial.validate()
    except ValidationError:
        notes.append(f"base link {name!r}: its inertia {inertial.inertia} is not a valid "
                     "tensor; ignored, as the base is welded to the world")
        return None
    return inertial


def _quat_of(rot: np.ndarray) -> tuple[float, float, float, float]:
    q = mat_to_quat(rot)
    if np.abs(np.asarray(q) - np.asarray(IDENTITY_QUAT)).max() < 1e-14:
        return IDENTITY_QUAT
    return q


def from_urdf(
    path: str | Path,
    *,
    floating: bool | None = None,
    strict: bool = True,
    inertia_from_geometry: bool = False,
    fixed_joints: tuple[str, ...] | list[str] = (),
    lock: tuple[str, ...] | list[str] = (),
    root: str | Path | None = None,
) -> Robot:
    """Read a user's URDF file into the morphology model.

    Supported: a tree whose root is the base (or a ``world`` link joined to the base by a
    ``fixed`` joint, or by a ``floating`` joint for a free torso), each limb a chain of
    ``revolute`` (limited) or ``continuous`` (unlimited) joints. ``fixed`` joints anywhere are
    fused into the parent body as MuJoCo's ``fusestatic`` does (mass, centre of mass and
    inertia combined, frames composed): base frames, sensor frames, flanges, links between two
    joints. The end effector is a link fixed to the last moving link (``"*_tip"``, else one
    named like a tool frame, :data:`TIP_NAMES`, else the farthest; ``tags["tip_links"]``
    names it when it is not ``"<limb>_tip"``), else the last link's collision cylinder end,
    else its centre of mass. Joints at one point give zero-length links. Notes on what was
    skipped or assumed go into ``tags["import_notes"]``. ``yourdfpy`` parses the values
    (origins, axes, limits, dynamics, inertia); the structure, line numbers and extension come
    from a secure parse (:mod:`robots.xmlsafe`).

    Mapping: a joint's origin is the link frame: its translation is the previous link's end
    (link length and direction), its rotation ``Link.quat``; the last link ends at its
    collision cylinder's end with the tip ``tip_offset`` beyond (or, without a cylinder, at the
    tip); ``<dynamics damping friction>`` are damping and frictionloss; inertia is the full
    tensor, rotated into the link frame when ``<inertial><origin rpy>`` is not zero. Without the
    ``casnet`` extension (see the module docstring): armature :data:`DEFAULT_ARMATURE` (0.1 kg
    m^2; URDF has no armature, and without one small arms diverge on the first step); an
    actuator on every joint with ``<limit effort>`` > 0, as ``gear = effort``,
    ``ctrlrange = (-1, 1)``, or, with a ``<transmission>`` of reduction r, ``gear = r``,
    ``ctrlrange = +-effort / r``; options are :data:`PLAIN_URDF_OPTIONS` (MuJoCo's defaults),
    the family ``"custom"``. Velocity limits are
    not represented (the model has none) and are dropped; the tip frame's own orientation is
    dropped (the model's tip frame is its link's). Geometry is only read from ``<collision>``;
    no mesh or other referenced file is opened, except meshes of links without ``<inertial>``
    with ``inertia_from_geometry``.

    Args:
        path: the ``.urdf`` file.
        floating: whether the base floats, for a file that does not say it (URDF has no free
            joint: a ``world`` link with a ``floating`` joint, or the casnet extension, says
            it). ``None``: as the file says, else fixed.
        strict: a ``revolute``/``continuous`` joint without ``<axis>`` is an error (URDF
            silently defaults to ``1 0 0``, which hides mistakes); ``False`` accepts URDF's
            default.
        inertia_from_geometry: a link without ``<inertial>`` gets mass properties from its
            collision (else visual) boxes, cylinders and spheres at :data:`GEOMETRY_DENSITY`
            (MuJoCo's formulas) and its meshes (STL/OBJ/DAE read with trimesh, each as a
            solid of that density, as MuJoCo computes a mesh geom's; only files inside the
            robot file's folder tree, size-capped: :mod:`robots.meshes`); without it, moving
            links without mass are an error naming them. Opt-in, not a default: a mesh at
            water density is a guess (vendors' links are hollow shells of metal and plastic,
            motors inside), which a user should choose knowingly, not meet as a note.
        fixed_joints: names of joints read as ``fixed`` at position 0 (e.g. a gripper's
            prismatic or mimic finger joints).
        lock: the same as ``fixed_joints`` (the name both readers share: locked joints'
            bodies are fused as fixed joints' are). Without naming them, a fixed-base robot's
            prismatic joints with no revolute joint below them (gripper fingers) and joints
            mimicking a locked joint are locked by default, with a note (a prismatic joint
            with a revolute one above it and none below).
        root: a folder enclosing the robot file that mesh paths (read with
            ``inertia_from_geometry``) may reach instead of the file's folder tree (CLI
            ``--root DIR``).

    Raises:
        FileNotFoundError: no such file.
        robots.xmlsafe.RobotFileError (a ValueError): malformed or unsafe XML (line and
            column), unsupported joint types (prismatic, planar, floating inside the tree),
            mimic joints (naming both joints), branching limbs, missing axis (strict), missing
            ``<limit>`` on a revolute joint, moving links without mass (naming them), values
            outside the model's ranges.
    """
    path = Path(path)
    tree = check_root(path, root)
    reader = _UrdfReader(path, read_xml(path), floating, strict, inertia_from_geometry,
                         tuple(fixed_joints) + tuple(lock))
    reader.tree = tree
    return reader.read()


__all__ = ["DEFAULT_ARMATURE", "GEOMETRY_DENSITY", "PLAIN_URDF_OPTIONS", "TIP_NAMES", "from_urdf"]
