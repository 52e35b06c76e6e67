"""MJCF (MuJoCo XML) input for the morphology model: :func:`from_mjcf` reads a user's MJCF
file (see its docstring for what is supported and the errors for everything else);
:func:`compiled_text` gives the text it compiles. The writer, whose names and ``<custom>``
entries the reader restores, is :mod:`robots.mjcf`.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
from lxml import etree

from robots.geometry import (
    clean_quat,
    mat_to_quat,
    merge_inertial,
    principal_inertial,
    quat_conj,
    quat_mul,
    rotated_inertial,
    unit_vector,
)
from robots.mjcf import CUSTOM_PREFIX, custom_numeric, custom_text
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
from robots.xmlsafe import RobotFileError, check_root, describe, read_xml, resolve_inside

#: Elements the morphology model cannot represent: tag -> reason.
_UNSUPPORTED_TAGS = {
    "hfield": "height fields are not supported (the ground is a plane)",
    "skin": "skins are not supported",
    "flex": "flexible bodies are not supported",
    "flexcomp": "flexible bodies are not supported",
    "composite": "composite bodies are not supported",
    "plugin": "engine plugins are not supported",
    "extension": "engine plugins are not supported",
    "model": "attached sub-models are not supported",
    "attach": "attached sub-models are not supported",
    "replicate": "<replicate> is not supported: write the bodies out",
}
_UNSUPPORTED_CHILDREN = {
    "tendon": "tendons are not supported",
    "equality": "equality constraints are not supported",
}
_MAX_INCLUDE_DEPTH = 8
_PLACEHOLDER_MESH = "0 0 0 0.01 0 0 0 0.01 0 0 0 0.01"
_TOL = 1e-9


def _tag(el: etree._Element) -> str:
    return etree.QName(el).localname


def _elements(root: etree._Element):
    return root.iter(etree.Element)


class _Source:
    """The parsed document after <include> expansion, with each element's file for messages."""

    def __init__(self, path: Path, root: str | Path | None = None):
        self.path = path
        self.folder = path.resolve().parent
        #: A larger tree the user allows file references to reach (``root=``), or None.
        self.tree = check_root(path, root)
        self.root = read_xml(path)
        self.file_of: dict[etree._Element, Path] = {}
        if _tag(self.root) != "mujoco":
            self.error(self.root, f"the root element is <{_tag(self.root)}>, not <mujoco>")
        self._expand(self.root, path, 0, (path.resolve(),))

    def error(self, el: etree._Element | None, message: str):
        if el is None:
            raise RobotFileError(self.path, message)
        where = self.file_of.get(el, self.path)
        raise RobotFileError(where, f"{describe(el)}: {message}", line=el.sourceline)

    def _expand(self, root: etree._Element, path: Path, depth: int, chain: tuple) -> None:
        for inc in [e for e in _elements(root) if _tag(e) == "include"]:
            ref = inc.get("file")
            if not ref:
                self.error(inc, "<include> without a file attribute")
            target = resolve_inside(self.folder, ref, path=self.file_of.get(inc, path),
                                    line=inc.sourceline, tree=self.tree)
            if depth >= _MAX_INCLUDE_DEPTH or target in chain:
                self.error(inc, f"<include> nesting too deep or circular at {ref!r}")
            sub = read_xml(target)
            if _tag(sub) != "mujoco":
                self.error(inc, f"included file {ref!r} has root <{_tag(sub)}>, not <mujoco>")
            for el in _elements(sub):
                self.file_of[el] = target
            self._expand(sub, target, depth + 1, chain + (target,))
            parent = inc.getparent()
            idx = parent.index(inc)
            parent.remove(inc)
            for k, child in enumerate(list(sub)):
                parent.insert(idx + k, child)

    # --- locked joints ---------------------------------------------------------------
    def _joint_type(self, el: etree._Element) -> str:
        """A <joint>'s type as MuJoCo resolves it: its own attribute, else its class's (the
        element's ``class``, else the nearest body ``childclass``, else ``main``) up the
        <default> nesting, else ``hinge``."""
        if _tag(el) == "freejoint":
            return "free"
        if el.get("type"):
            return el.get("type")
        cls = el.get("class")
        anc = el.getparent()
        while cls is None and anc is not None:
            cls = anc.get("childclass") if _tag(anc) in ("body", "frame") else None
            anc = anc.getparent()
        defaults = {d.get("class", "main"): d for d in _elements(self.root)
                    if _tag(d) == "default"}
        d = defaults.get(cls or "main")
        while d is not None and _tag(d) == "default":
            for child in d:
                if isinstance(child.tag, str) and _tag(child) == "joint" and child.get("type"):
                    return child.get("type")
            d = d.getparent()
        return "hinge"

    def apply_locks(self, lock: tuple[str, ...]) -> list[str]:
        """Lock joints before anything is checked or compiled: each locked ``<joint>`` is
        removed, so its body is fused into its parent at the pose the file gives it (the joint's
        reference position), as a jointless body is; actuators, tendons, equality constraints
        and sensors on locked joints only go with them, and keyframes (whose ``qpos`` would no
        longer fit). Besides ``lock`` (names), a fixed-base robot's slide joints with a hinge
        above them and none below (gripper fingers) are locked by default. Returns the notes."""
        joints = [el for el in _elements(self.root) if _tag(el) in ("joint", "freejoint")
                  and el.getparent() is not None and _tag(el.getparent()) == "body"]
        names = {el.get("name") for el in joints}
        unknown = [n for n in lock if n not in names]
        if unknown:
            self.error(None, f"lock names joints that do not exist: {unknown}")
        floating = any(self._joint_type(el) == "free" for el in joints)
        chosen = [el for el in joints if el.get("name") in lock]
        defaulted = []
        if not floating:
            for el in joints:
                below = [j for j in el.getparent().iter() if isinstance(j.tag, str)
                         and _tag(j) == "joint" and j is not el]
                above = [j for b in el.getparent().iterancestors() if _tag(b) == "body"
                         for j in b if isinstance(j.tag, str) and _tag(j) == "joint"]
                # Fingers: at the end of an arm (a hinge above, none below).
                if self._joint_type(el) == "slide" and el not in chosen and not any(
                        self._joint_type(j) == "hinge" for j in below) and any(
                        self._joint_type(j) == "hinge" for j in above):
                    defaulted.append(el)
        locked = chosen + defaulted
        if not locked:
            return []
        gone = {el.get("name") for el in locked if el.get("name")}
        for el in locked:
            el.getparent().remove(el)
        removed_tendons = set()
        for ten in [e for e in _elements(self.root) if _tag(e) in ("fixed", "spatial")
                    and e.getparent() is not None and _tag(e.getparent()) == "tendon"]:
            refs = [c.get("joint") for c in ten if isinstance(c.tag, str)
                    and _tag(c) == "joint"]
            if refs and all(r in gone for r in refs):
                removed_tendons.add(ten.get("name"))
                ten.getparent().remove(ten)
        dropped: list[str] = []
        for el in list(_elements(self.root)):
            parent = el.getparent()
            ptag = _tag(parent) if parent is not None else ""
            refs = {el.get(a) for a in ("joint", "joint1", "joint2", "tendon", "tendon1",
                                        "tendon2") if el.get(a)}
            if ptag in ("actuator", "equality", "sensor") and refs and refs <= (
                    gone | removed_tendons):
                dropped.append(f"<{_tag(el)}> {el.get('name') or ''}".strip())
                parent.remove(el)
            elif ptag == "keyframe":
                dropped.append("keyframe " + repr(el.get("name") or ""))
                parent.remove(el)
        for el in [e for e in _elements(self.root) if _tag(e) in ("tendon", "equality",
                                                                   "sensor", "keyframe")]:
            if not any(isinstance(c.tag, str) for c in el):
                el.getparent().remove(el)

        def label(el):
            return repr(el.get("name") or f"line {el.sourceline}")

        notes = []
        if chosen:
            notes.append("joints locked at their reference position (bodies fused as fixed): "
                         + ", ".join(label(el) for el in chosen))
        if defaulted:
            notes.append("slide joints at the end of a fixed-base arm (gripper fingers) locked "
                         "at their reference position: "
                         + ", ".join(label(el) for el in defaulted)
                         + " (lock=... / --lock names joints to lock)")
        if dropped:
            notes.append("removed with the locked joints: " + ", ".join(dropped))
        return notes

    def check_supported(self) -> None:
        compiler_dirs = {}
        for el in _elements(self.root):
            tag = _tag(el)
            parent = el.getparent()
            ptag = _tag(parent) if parent is not None else ""
            if tag == "compiler":
                for attr in ("assetdir", "meshdir", "texturedir"):
                    if el.get(attr) is not None:
                        resolve_inside(self.folder, el.get(attr), path=self.path,
                                       line=el.sourceline, tree=self.tree)
                        compiler_dirs[attr] = el.get(attr)
            for attr, value in el.attrib.items():
                if attr.startswith("file"):
                    where = self.file_of.get(el, self.path)
                    resolve_inside(self.folder, value, path=where, line=el.sourceline,
                                   tree=self.tree)
                    for d in compiler_dirs.values():
                        resolve_inside(self.folder, str(Path(d) / value), path=where,
                                       line=el.sourceline, tree=self.tree)
            if tag == "default" or ptag == "default":
                continue  # defaults classes only hold attribute values
            if ptag in _UNSUPPORTED_CHILDREN:
                self.error(el, _UNSUPPORTED_CHILDREN[ptag])
            if ptag == "contact" and tag == "pair":
                self.error(el, "explicit contact pairs are not supported")
            if tag in _UNSUPPORTED_TAGS:
                self.error(el, _UNSUPPORTED_TAGS[tag])
            if tag == "geom" and el.get("type") in ("hfield", "sdf"):
                self.error(el, f"geom type {el.get('type')!r} is not supported")

    def compile_text(self) -> str:
        """The document as MJCF for ``from_xml_string``: file-based textures (visual only) are
        replaced by flat builtin ones, so compiling reads no file."""
        root = etree.fromstring(etree.tostring(self.root))
        for el in _elements(root):
            parent = el.getparent()
            if _tag(el) == "mesh" and parent is not None and _tag(parent) == "asset":
                # A placeholder instead of the file (never read): a small tetrahedron, so mesh
                # geoms compile; bodies whose mass would come from it are refused by the reader.
                name = el.get("name") or Path(el.get("file", "mesh")).stem
                for a in list(el.attrib):
                    if a != "class":
                        del el.attrib[a]
                el.set("name", name)
                el.set("vertex", _PLACEHOLDER_MESH)
            if _tag(el) == "texture" and any(a.startswith("file") for a in el.attrib):
                for a in [a for a in el.attrib if a.startswith("file")]:
                    del el.attrib[a]
                el.set("builtin", "flat")
                el.set("width", el.get("width", "8"))
                el.set("height", el.get("height", "8"))
        # Blank lines for what preceded the root (declaration, comments), so MuJoCo's error
        # messages give the file's line numbers (when no <include> was expanded).
        return "\n" * (self.root.sourceline - 1) + etree.tostring(root, encoding="unicode")

    def body_elements(self) -> list[etree._Element] | None:
        """XML <body> elements in MuJoCo's body order (depth-first, frames are transparent)."""
        out: list[etree._Element] = []

        def walk(el):
            for child in el:
                if not isinstance(child.tag, str):
                    continue
                t = _tag(child)
                if t == "body":
                    out.append(child)
                    walk(child)
                elif t == "frame":
                    walk(child)

        for wb in self.root.iter("worldbody"):
            walk(wb)
        return out


def _inertial_from_body(model, b: int) -> Inertial:
    return principal_inertial(model.body_mass[b], model.body_ipos[b], model.body_inertia[b],
                        model.body_iquat[b])


#: Disabled ``<option><flag>``s with an exact equivalent in the model (what they switch off is
#: read as absent: no gravity, no limits, no friction loss, no damping; contacts only matter
#: with a ground plane, which is refused with them).
_HARMLESS_DISABLE = ("gravity", "limit", "frictionloss", "damper", "spring", "passive",
                     "contact", "constraint", "equality", "warmstart", "sensor", "midphase",
                     "refsafe", "filterparent", "eulerdamp", "nativeccd", "island")
_TIP_NAMES = ("tip", "tool", "tcp", "ee", "end_effector", "grasp", "pinch", "fingertip", "foot")


def _trans(p) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = np.asarray(p, dtype=np.float64)
    return t


def _body_T(model, b: int) -> np.ndarray:
    """Body b's frame in its parent's frame, (4, 4)."""
    t = np.eye(4)
    t[:3, :3] = quat_to_mat(tuple(float(x) for x in model.body_quat[b]))
    t[:3, 3] = model.body_pos[b]
    return t


class _VLink:
    """A link as the model sees it: one hinge body with the jointless bodies below it fused
    in; frame at the joint. ``T`` (4, 4): the frame in its parent link's (or the base's)
    frame; ``geoms``: (geom id, rot (3, 3), pos (3,), owner body); ``sites``: (site id, rot,
    pos); ``fused``: (body id, T in this frame); ``kids``: the next links."""

    def __init__(self, body: int, joint: int | None, t: np.ndarray):
        self.body = body
        self.joint = joint
        self.T = t
        self.inertial: Inertial | None = None
        self.geoms: list = []
        self.sites: list = []
        self.fused: list = []
        self.kids: list[_VLink] = []


class _MjcfReader:
    def __init__(self, src: _Source, model):
        import mujoco

        self.mj = mujoco
        self.src = src
        self.m = model
        bodies = src.body_elements()
        ok = bodies is not None and len(bodies) == model.nbody - 1
        if ok:
            for i, el in enumerate(bodies, start=1):
                nm = el.get("name")
                if nm and nm != self.name(mujoco.mjtObj.mjOBJ_BODY, i):
                    ok = False
                    break
        self.body_el = {i: el for i, el in enumerate(bodies, start=1)} if ok else {}

    # --- helpers ------------------------------------------------------------------------
    def name(self, obj, i: int) -> str | None:
        return self.mj.mj_id2name(self.m, obj, i)

    def body_name(self, b: int) -> str:
        return self.name(self.mj.mjtObj.mjOBJ_BODY, b) or f"body#{b}"

    def fail_body(self, b: int, message: str):
        el = self.body_el.get(b)
        if el is None:
            self.src.error(None, f"body {self.body_name(b)!r}: {message}")
        self.src.error(el, message)

    def fail(self, kind: str, i: int, message: str, owner_body: int | None = None):
        obj = {
            "joint": self.mj.mjtObj.mjOBJ_JOINT,
            "geom": self.mj.mjtObj.mjOBJ_GEOM,
            "site": self.mj.mjtObj.mjOBJ_SITE,
            "actuator": self.mj.mjtObj.mjOBJ_ACTUATOR,
        }[kind]
        nm = self.name(obj, i)
        label = f"{kind} {nm!r}" if nm else f"{kind} #{i}"
        el = None
        if owner_body is not None and owner_body in self.body_el:
            el = self.body_el[owner_body]
            for child in el:
                if isinstance(child.tag, str) and nm and child.get("name") == nm:
                    el = child
                    break
        if kind == "actuator":
            for cand in _elements(self.src.root):
                if cand.getparent() is not None and _tag(cand.getparent()) == "actuator" and \
                        nm and cand.get("name") == nm:
                    el = cand
        if el is None:
            self.src.error(None, f"{label}: {message}")
        self.src.error(el, message if el.get("name") == nm else f"{label}: {message}")

    def children(self, b: int) -> list[int]:
        return [c for c in range(1, self.m.nbody) if self.m.body_parentid[c] == b]

    def joints(self, b: int) -> list[int]:
        a, n = self.m.body_jntadr[b], self.m.body_jntnum[b]
        return list(range(a, a + n))

    def geoms(self, b: int) -> list[int]:
        a, n = self.m.body_geomadr[b], self.m.body_geomnum[b]
        return list(range(a, a + n)) if a >= 0 else []

    def sites(self, b: int) -> list[int]:
        return [s for s in range(self.m.nsite) if self.m.site_bodyid[s] == b]

    def colliding(self, g: int) -> bool:
        return bool(self.m.geom_contype[g] or self.m.geom_conaffinity[g])

    # --- checks on the whole model ------------------------------------------------------
    def check_model(self) -> None:
        m, mj = self.m, self.mj
        counts = {
            "tendons": m.ntendon, "equality constraints": m.neq, "explicit contact pairs":
            m.npair, "flexible bodies": m.nflex, "skins": m.nskin,
            "height fields": m.nhfield, "engine plugins": m.nplugin,
        }
        for what, n in counts.items():
            if n:
                self.src.error(None, f"the model has {n} {what}: not supported")
        integ = {int(mj.mjtIntegrator.mjINT_RK4): "RK4", int(mj.mjtIntegrator.mjINT_EULER): "Euler"}
        if int(m.opt.integrator) not in integ:
            name = mj.mjtIntegrator(int(m.opt.integrator)).name
            self._option_error(f"integrator {name}: only RK4 and Euler are supported")
        self.disabled: set[str] = set()
        if m.opt.disableflags:
            flags = [n.replace("mjDSBL_", "").lower()
                     for n, f in mj.mjtDisableBit.__members__.items()
                     if n != "mjNDISABLE" and m.opt.disableflags & int(f)]
            euler = int(m.opt.integrator) == int(mj.mjtIntegrator.mjINT_EULER)
            bad = [f for f in flags if f not in _HARMLESS_DISABLE
                   or (f == "eulerdamp" and euler)]
            if bad:
                self._option_error(f"disabled flags {bad}: the model cannot switch these off "
                                   "(it always simulates limits, friction loss, actuation, "
                                   "control clamping, ...)")
            self.disabled = set(flags)
        allowed_enable = int(mj.mjtEnableBit.mjENBL_ENERGY)
        if m.opt.enableflags & ~allowed_enable:
            flags = [n.replace("mjENBL_", "").lower()
                     for n, f in mj.mjtEnableBit.__members__.items()
                     if n != "mjNENABLE" and m.opt.enableflags & int(f) & ~allowed_enable]
            self._option_error(f"enabled flags {flags} are not supported")
        if np.any(m.opt.wind) or m.opt.density or m.opt.viscosity:
            self._option_error("fluid forces (wind, density, viscosity) are not supported")
        if np.any(m.body_gravcomp):
            b = int(np.flatnonzero(m.body_gravcomp)[0])
            self.fail_body(b, "gravity compensation is not supported")

    def check_meshes(self, bodies: list[int]) -> None:
        """Mesh files are never read (compile_text puts placeholders in): fine for bodies with
        an explicit <inertial>; a body whose mass MuJoCo would infer from a mesh is refused."""
        m, mj = self.m, self.mj
        if not m.nmesh:
            return
        comp = [e for e in _elements(self.src.root) if _tag(e) == "compiler"]
        from_geom = next((e.get("inertiafromgeom") for e in reversed(comp)
                          if e.get("inertiafromgeom") is not None), "auto")
        mesh_t = int(mj.mjtGeom.mjGEOM_MESH)
        for b in bodies:
            meshes = [g for g in self.geoms(b) if int(m.geom_type[g]) == mesh_t]
            if not meshes or from_geom == "false" or m.body_weldid[b] == 0:  # 0: static
                continue
            el = self.body_el.get(b)
            explicit = el is not None and any(
                isinstance(c.tag, str) and _tag(c) == "inertial" for c in el)
            if from_geom == "true" or not explicit:
                self.fail_body(b, "the body's mass and inertia would come from its mesh geoms, "
                                  "and mesh files are not read: give the body an <inertial>")
        names = [self.name(mj.mjtObj.mjOBJ_MESH, i) or f"mesh#{i}" for i in range(m.nmesh)]
        self.notes.append(f"{m.nmesh} mesh files not read ({', '.join(map(repr, names[:6]))}"
                          f"{', ...' if len(names) > 6 else ''}): the dynamics use the bodies' "
                          "<inertial>s, the link shapes are the model's capsules")

    def _option_error(self, message: str):
        el = next((e for e in _elements(self.src.root) if _tag(e) == "option"), None)
        self.src.error(el, message)

    # --- structure ----------------------------------------------------------------------
    def subtree(self, b: int) -> list[int]:
        out, stack = [], [b]
        while stack:
            c = stack.pop()
            out.append(c)
            stack.extend(self.children(c))
        return out

    def robot_roots(self, roots: list[int]) -> list[int]:
        """The world's child bodies that make up the robot; the others (targets, objects,
        tables: no actuated joint below them, or no joint at all when nothing is actuated) are
        scene objects, skipped with a note."""
        m = self.m
        actuated = {int(m.actuator_trnid[a, 0]) for a in range(m.nu)
                    if int(m.actuator_trntype[a]) == int(self.mj.mjtTrn.mjTRN_JOINT)}

        def has(b, test):
            return any(test(c) for c in self.subtree(b))

        act = [b for b in roots if has(b, lambda c: any(j in actuated for j in self.joints(c)))]
        robot = act or [b for b in roots if has(b, lambda c: m.body_jntnum[c] > 0)]
        scene = [b for b in roots if b not in robot]
        if scene:
            self.notes.append("scene objects skipped (not part of the robot): " + ", ".join(
                repr(self.body_name(b)) for b in scene))
        return robot

    def read(self, path: Path, notes: list[str] | tuple[str, ...] = ()) -> Robot:
        m, mj = self.m, self.mj
        self.notes: list[str] = list(notes)
        self.check_model()
        roots = self.robot_roots(self.children(0))
        if not roots:
            self.src.error(None, "no robot found: the world has no moving body")
        self.check_meshes([c for r in roots for c in self.subtree(r)])
        free_t = int(mj.mjtJoint.mjJNT_FREE)
        hinge_t = int(mj.mjtJoint.mjJNT_HINGE)
        floating = len(roots) == 1 and self.joint_types(roots[0]) == [free_t]
        ground = self.read_world(floating)
        base_rot = np.eye(3)
        base_body = 0
        base_v = _VLink(0, None, np.eye(4))
        if floating:
            base_body = roots[0]
            base_v = _VLink(base_body, None, np.eye(4))
            self.collect(base_body, np.eye(4), base_v)
            base = self.read_floating_base(base_v, ground)
        elif len(roots) == 1 and self.joint_types(roots[0]) == []:
            base_body = roots[0]
            base_v = _VLink(base_body, None, np.eye(4))
            self.collect(base_body, np.eye(4), base_v)
            base, base_rot = self.read_fixed_base(base_v, ground)
        else:
            for b in roots:
                types = self.joint_types(b)
                if types and types[0] != hinge_t:
                    self.check_joints(b)
                    self.fail_body(b, "the world holds several bodies: expected one robot, "
                                      "either a base body or hinge-jointed limbs")
                if not types:
                    self.fail_body(b, "the world holds several robot bodies: expected one "
                                      "robot, either a base body or hinge-jointed limbs")
            base = Base(floating=False, pos=(0.0, 0.0, 0.0))
            base_v.kids = [self.make_vlink(b, _body_T(m, b)) for b in roots]
        if not base_v.kids:
            self.fail_body(base_body, "the base has no limbs")
        act_of = self.read_actuators()
        limbs = []
        for k, v in enumerate(base_v.kids):
            limbs.append(self.read_limb(v, k, len(base_v.kids), base, base_v, base_rot,
                                        ground, act_of))
        custom = self.read_custom()
        gravity = tuple(float(x) for x in m.opt.gravity)
        if "gravity" in self.disabled:
            gravity = (0.0, 0.0, 0.0)
        if self.disabled:
            self.notes.append(f"disabled option flags {sorted(self.disabled)}: read as the "
                              "equivalent model (no gravity / no limits / no friction loss / "
                              "no damping as they say; the model has no other contacts)")
        options = SimOptions(
            timestep=float(m.opt.timestep),
            integrator="RK4" if int(m.opt.integrator) == int(mj.mjtIntegrator.mjINT_RK4)
            else "Euler",
            frame_skip=custom["frame_skip"],
            gravity=gravity,
            ground=ground,
        )
        name = self.src.root.get("model") or path.stem
        tags = dict(custom["tags"])
        if self.notes:
            # A file written from an imported robot carries its notes: each once.
            tags["import_notes"] = list(dict.fromkeys([*tags.get("import_notes", []),
                                                       *self.notes]))
        try:
            return Robot(
                name=name,
                family=custom["family"],
                limbs=tuple(limbs),
                base=base,
                options=options,
                split=custom["split"],
                tags=tags,
            )
        except ValidationError as exc:
            msg = f"the file's values are outside the model's ranges: {exc}"
            if ".options." in exc.field_path:  # <option>, or the frame skip's <numeric>
                key = exc.field_path.rsplit(".", 1)[-1]
                for el in self.src.root.iter("numeric", "option"):
                    if el.get("name") == CUSTOM_PREFIX + key or (
                            el.tag == "option" and key in el.attrib):
                        self.src.error(el, msg)
            for name in reversed(re.findall(r"\('([^']+)'\)", exc.field_path)):
                for el in self.src.root.iter("body"):  # say which element holds the value
                    if el.get("name") == name:
                        self.src.error(el, msg)
            self.src.error(None, msg)
            raise  # unreachable

    def joint_types(self, b: int) -> list[int]:
        return [int(self.m.jnt_type[j]) for j in self.joints(b)]

    def check_joints(self, b: int) -> None:
        """Fail unless body b has exactly one hinge joint."""
        mj = self.mj
        if self.joint_types(b) == [int(mj.mjtJoint.mjJNT_HINGE)]:
            return
        if not self.joints(b):
            self.fail_body(b, "a body without a joint inside a limb is not supported "
                              "(every link is driven by exactly one hinge)")
        for j in self.joints(b):
            if int(self.m.jnt_type[j]) != int(mj.mjtJoint.mjJNT_HINGE):
                jt = mj.mjtJoint(int(self.m.jnt_type[j])).name.replace("mjJNT_", "").lower()
                self.fail("joint", j, f"{jt} joints are not supported (only hinge)",
                          owner_body=b)
        names = [self.name(mj.mjtObj.mjOBJ_JOINT, j) or f"joint#{j}" for j in self.joints(b)]
        # MuJoCo turns the body by each joint in turn about its own anchor, all in the body's
        # frame: a chain whose links between the joints have no mass. The model gives every
        # hinge a link of positive mass (and MuJoCo refuses a massless moving body written as
        # a body of its own), and splitting the body's mass between such links would change
        # its dynamics: refused, pointing at lock.
        self.fail_body(b, f"more than one joint in a body is not supported ({len(names)} "
                          f"joints: {names}): the model drives each link, of positive mass, by "
                          "one hinge, and this body would need massless links between its "
                          "joints; lock=[...] / --lock JOINT... keeps one of them")

    def collect(self, b: int, t: np.ndarray, into: _VLink) -> None:
        """Put body b's mass, geoms and sites into ``into`` (b's frame is ``t`` (4, 4) in
        into's frame), with every jointless body below it fused in the same way (MuJoCo's
        ``fusestatic``); jointed bodies below become ``into.kids``."""
        m = self.m
        if m.body_mass[b] > 0:
            part = rotated_inertial(_inertial_from_body(m, b), t[:3, :3], t[:3, 3])
            into.inertial = part if into.inertial is None else merge_inertial(into.inertial,
                                                                                part)
        for g in self.geoms(b):
            rot = t[:3, :3] @ quat_to_mat(tuple(m.geom_quat[g]))
            into.geoms.append((g, rot, t[:3, :3] @ m.geom_pos[g] + t[:3, 3], b))
        for s in self.sites(b):
            rot = t[:3, :3] @ quat_to_mat(tuple(m.site_quat[s]))
            into.sites.append((s, rot, t[:3, :3] @ m.site_pos[s] + t[:3, 3]))
        for c in self.children(b):
            tc = t @ _body_T(m, c)
            if m.body_jntnum[c] == 0:
                into.fused.append((c, tc))
                self.collect(c, tc, into)
            else:
                into.kids.append(self.make_vlink(c, tc))

    def make_vlink(self, b: int, t_parent: np.ndarray) -> _VLink:
        """The link of body b (one hinge), its frame at the joint: a joint offset from the body
        origin moves the link frame there (the body rotates about that point)."""
        self.check_joints(b)
        j = self.joints(b)[0]
        p = np.array(self.m.jnt_pos[j], dtype=np.float64)
        v = _VLink(b, j, t_parent @ _trans(p))
        self.collect(b, _trans(-p), v)
        return v

    def read_world(self, floating: bool) -> bool:
        m, mj = self.m, self.mj
        ground = False
        skipped = []
        for g in self.geoms(0):
            if not self.colliding(g):
                continue
            z = quat_to_mat(tuple(m.geom_quat[g]))[:, 2]
            plane = int(m.geom_type[g]) == int(mj.mjtGeom.mjGEOM_PLANE)
            level = abs(m.geom_pos[g][2]) <= _TOL and np.abs(z - [0, 0, 1]).max() <= _TOL
            if not (floating and plane and level) or ground:
                skipped.append(self.name(mj.mjtObj.mjOBJ_GEOM, g) or f"geom#{g}")
                continue
            ground = True
        if skipped:
            why = ("the model's fixed-base robots have no contacts" if not floating else
                   "the model's only world geometry is one ground plane at z = 0")
            self.notes.append(f"world geometry skipped ({why}): "
                              + ", ".join(repr(x) for x in skipped))
        if ground and {"contact", "constraint"} & self.disabled:
            self._option_error("contacts are disabled but the robot stands on a ground "
                               "plane: not supported")
        return ground

    def read_floating_base(self, v: _VLink, ground: bool) -> Base:
        m, mj = self.m, self.mj
        b = v.body
        if clean_quat(m.body_quat[b]) != IDENTITY_QUAT:
            self.fail_body(b, "a rotated floating torso is not supported: the model's torso "
                              "frame starts aligned with the world")
        j = self.joints(b)[0]
        d = m.jnt_dofadr[j]
        if np.any(m.dof_frictionloss[d:d + 6]) and not {"frictionloss", "constraint"} & \
                self.disabled:
            self.fail("joint", j, "friction loss on the free joint is not supported",
                      owner_body=b)
        # Damping and armature: one value on the free joint's 6 dofs (a joint attribute is a
        # scalar), kept as Base.damping / Base.armature and simulated by every backend.
        damping, armature = (float(m.dof_damping[d]), float(m.dof_armature[d]))
        if np.any(m.dof_damping[d:d + 6] != damping) or \
                np.any(m.dof_armature[d:d + 6] != armature):  # not from a file: no attribute
            self.fail("joint", j, "different damping or armature on the free joint's dofs is "
                                  "not supported", owner_body=b)
        if {"damper", "passive"} & self.disabled:
            damping = 0.0
        if damping or armature:
            self.notes.append(f"free joint {self.name(mj.mjtObj.mjOBJ_JOINT, j) or ''!r}: "
                              f"damping {damping:g} and armature {armature:g} on its 6 dofs, "
                              "as MuJoCo applies them (kept on the floating base)")
        radius, box = self.base_shape(v, ground, floating=True)
        body, joint = self.name(mj.mjtObj.mjOBJ_BODY, b), self.name(mj.mjtObj.mjOBJ_JOINT, j)
        return Base(floating=True, pos=tuple(float(x) for x in m.body_pos[b]), radius=radius,
                    inertial=v.inertial, box=box, name=None if body == "torso" else body,
                    joint_name=None if joint == "root" else joint, damping=damping,
                    armature=armature)

    def read_fixed_base(self, v: _VLink, ground: bool):
        m = self.m
        rot = quat_to_mat(tuple(m.body_quat[v.body]))
        radius = self.base_radius(v, ground, floating=False)
        inertial = v.inertial
        if inertial is not None and not np.all(np.abs(rot - np.eye(3)) < 1e-15):
            inertial = rotated_inertial(inertial, rot)
        if inertial is not None:
            try:
                inertial.validate()
            except ValidationError:
                # Welded to the world, the base never moves: MuJoCo compiles and ignores a
                # zero (or otherwise invalid) tensor there, and so does the model.
                self.notes.append(f"base body {self.body_name(v.body)!r}: its inertia "
                                  f"{inertial.inertia} is not a valid tensor; ignored, as the "
                                  "base is welded to the world")
                inertial = None
        body = self.name(self.mj.mjtObj.mjOBJ_BODY, v.body)
        base = Base(floating=False, pos=tuple(float(x) for x in m.body_pos[v.body]),
                    radius=radius, inertial=inertial, name=None if body == "base" else body)
        return base, rot

    def base_radius(self, v: _VLink, ground: bool, floating: bool) -> float:
        return self.base_shape(v, ground, floating)[0]

    def base_shape(self, v: _VLink, ground: bool,
                   floating: bool) -> tuple[float, tuple[float, float, float] | None]:
        """(radius, box half extents or None) of the torso: a sphere, or for a floating
        torso an axis-aligned box, centred at the body origin."""
        m, mj = self.m, self.mj
        radius = None
        box = None
        dropped = []
        for g, rot, p, _ in v.geoms:
            gtype = int(m.geom_type[g])
            is_sphere = gtype == int(mj.mjtGeom.mjGEOM_SPHERE)
            is_box = gtype == int(mj.mjtGeom.mjGEOM_BOX)
            centred = np.abs(p).max() < _TOL
            aligned = np.abs(np.asarray(rot) - np.eye(3)).max() < _TOL
            if is_sphere and centred and radius is None:
                radius = float(m.geom_size[g][0])
            elif is_box and floating and centred and aligned and radius is None:
                box = tuple(float(x) for x in m.geom_size[g][:3])
                radius = min(box)
            elif ground and self.colliding(g):
                dropped.append(self.name(mj.mjtObj.mjOBJ_GEOM, g) or f"geom#{g}")
        if dropped:
            self.notes.append("torso collision geoms not simulated (the model's torso is one "
                              "sphere or box at its origin): "
                              + ", ".join(repr(x) for x in dropped))
        if radius is None:
            if ground and floating:
                self.fail_body(v.body, "with a ground plane the torso needs a sphere (or an "
                                       "unrotated box) geom at its origin (the model's torso "
                                       "shape)")
            radius = Base.radius
        return radius, box

    def read_actuators(self) -> dict[str, tuple[int, Actuator]]:
        """joint name -> (actuator id, Actuator)."""
        m, mj = self.m, self.mj
        out: dict[str, tuple[int, Actuator]] = {}
        for a in range(m.nu):
            if int(m.actuator_trntype[a]) != int(mj.mjtTrn.mjTRN_JOINT):
                self.fail("actuator", a, "only actuators on a joint are supported")
            j = int(m.actuator_trnid[a, 0])
            if int(m.jnt_type[j]) != int(mj.mjtJoint.mjJNT_HINGE):
                self.fail("actuator", a, "an actuator on a non-hinge joint is not supported")
            if int(m.actuator_dyntype[a]) != int(mj.mjtDyn.mjDYN_NONE):
                self.fail("actuator", a, "actuator activation dynamics are not supported "
                                         "(the model's motor is torque = gear * ctrl)")
            if int(m.actuator_gaintype[a]) != int(mj.mjtGain.mjGAIN_FIXED) or \
                    np.any(m.actuator_gainprm[a, 1:]):
                self.fail("actuator", a, "only a fixed gain is supported (gaintype fixed, "
                                         "gainprm[1:] zero)")
            btype = int(m.actuator_biastype[a])
            bias = np.asarray(m.actuator_biasprm[a], dtype=np.float64)
            if btype == int(mj.mjtBias.mjBIAS_NONE):
                bias = np.zeros_like(bias)
            elif btype != int(mj.mjtBias.mjBIAS_AFFINE):
                self.fail("actuator", a, "only an affine bias (biastype affine or none) is "
                                         "supported")
            elif np.any(bias[3:]):
                self.fail("actuator", a, "biasprm[3:] is not supported (MuJoCo's affine "
                                         "bias uses biasprm[0:3])")
            if not m.actuator_ctrllimited[a]:
                self.fail("actuator", a, "control is not limited: the model clamps control "
                                         "to ctrlrange, give ctrlrange")
            for extra in ("actuator_armature", "actuator_damping"):
                if hasattr(m, extra) and np.any(getattr(m, extra)[a]):
                    self.fail("actuator", a, f"{extra.split('_')[1]} on an actuator is not "
                                             "supported: put it on the joint")
            jname = self.name(mj.mjtObj.mjOBJ_JOINT, j) or f"joint#{j}"
            if jname in out:
                self.fail("actuator", a, f"a second actuator on joint {jname!r} is not "
                                         "supported")
            try:
                act = self._actuator(a, bias[:3])
            except ValidationError as e:
                self.fail("actuator", a, str(e))
            out[jname] = (a, act)
        return out

    def _actuator(self, a: int, bias: np.ndarray) -> Actuator:
        """The model's Actuator of MuJoCo actuator ``a`` (fixed gain, affine bias ``bias``
        (3,), joint transmission): a motor (gain folded into gear) when it has no bias and no
        force range, else a position / velocity servo where the gain and bias have that form,
        else a general actuator. A negative gear is turned positive (a motor's control range
        flips; otherwise gain, bias[0] and the force range change sign, the same forces)."""
        m = self.m
        g0 = float(m.actuator_gainprm[a, 0])
        gear = float(m.actuator_gear[a, 0])
        lo, hi = (float(x) for x in m.actuator_ctrlrange[a])
        frc = None
        if m.actuator_forcelimited[a]:
            frc = tuple(float(x) for x in m.actuator_forcerange[a])
        b0, b1, b2 = (float(x) for x in bias)
        if gear == 0 or g0 == 0 and not np.any(bias):
            self.fail("actuator", a, "gear * gain is zero")
        if frc is None and not np.any(bias):
            gear *= g0
            if gear < 0:  # torque = g * c = (-g) * (-c): the same motor
                gear, lo, hi = -gear, -hi, -lo
            return Actuator(gear=gear, ctrlrange=(lo, hi))
        if gear < 0:
            # gear * (g0 u + b0 + b1 gear q + b2 gear qd) with gear -> -gear
            gear, g0, b0 = -gear, -g0, -b0
            frc = None if frc is None else (-frc[1], -frc[0])
        if b0 == 0 and g0 > 0 and b1 == -g0 and b2 <= 0:
            return Actuator(gear=gear, ctrlrange=(lo, hi), kind="position", kp=g0, kv=-b2,
                            forcerange=frc)
        if b0 == 0 and b1 == 0 and g0 > 0 and b2 == -g0:
            return Actuator(gear=gear, ctrlrange=(lo, hi), kind="velocity", kv=g0,
                            forcerange=frc)
        if not np.any(bias) and g0 == 1.0:
            return Actuator(gear=gear, ctrlrange=(lo, hi), forcerange=frc)
        return Actuator(gear=gear, ctrlrange=(lo, hi), kind="general", gain=g0,
                        bias=(b0, b1, b2), forcerange=frc)

    def read_limb(self, root: _VLink, k: int, n_limbs: int, base: Base, base_v: _VLink,
                  base_rot: np.ndarray, ground: bool, act_of) -> Limb:
        m, mj = self.m, self.mj
        chain = [root]
        while True:
            v = chain[-1]
            if len(v.kids) > 1:
                self.fail_body(v.body, f"the chain branches here (child bodies "
                                       f"{[self.body_name(c.body) for c in v.kids]}): a limb "
                                       "is a serial chain")
            if not v.kids:
                break
            chain.append(v.kids[0])
        last = chain[-1]
        # The tip: a site named "*_tip", else the only site, else the farthest jointless body
        # fused into the last link, else a site named like a tool frame.
        sites = last.sites
        tip = None
        named = [s for s in sites if (self.name(mj.mjtObj.mjOBJ_SITE, s[0]) or "").endswith("_tip")]
        if named:
            tip = named[0]
        elif len(sites) == 1:
            tip = sites[0]
        limb_name = None
        if tip is not None:
            sname = self.name(mj.mjtObj.mjOBJ_SITE, tip[0]) or ""
            if sname.endswith("_tip") and len(sname) > 4:
                limb_name = sname[:-4]
        if limb_name is None:
            if n_limbs == 1 and not base.floating:
                limb_name = "arm"
            else:
                limb_name = f"leg{k + 1}" if base.floating else f"limb{k + 1}"
            taken = {self.body_name(b) for b in range(m.nbody)}
            while limb_name in taken:  # a body of that name (dm_control's reacher: 'arm')
                limb_name += "_limb"
        tip_point = None
        if tip is not None:
            # Only the position: the model's tip frame has its link's orientation.
            tip_point = np.array(tip[2], dtype=np.float64)
        elif last.fused:
            tip_point = np.array(max(last.fused, key=lambda bt: np.linalg.norm(bt[1][:3, 3]))[1]
                                 [:3, 3], dtype=np.float64)
        else:
            tools = [s for s in sites if any(p in (self.name(mj.mjtObj.mjOBJ_SITE, s[0]) or "")
                                             .lower() for p in _TIP_NAMES)]
            if tools:
                tip_point = np.array(tools[0][2], dtype=np.float64)

        links: list[Link] = []
        last_offset = 0.0
        for i, v in enumerate(chain):
            j = v.joint
            jname = self.name(mj.mjtObj.mjOBJ_JOINT, j) or f"joint#{j}"
            joint = self.read_joint(j, v.body)
            if i + 1 < len(chain):
                end = np.array(chain[i + 1].T[:3, 3], dtype=np.float64)
            else:
                end, last_offset = self.last_link_end(v, tip_point, ground)
            length = float(np.linalg.norm(end))
            direction = (1.0, 0.0, 0.0) if length < 1e-9 else unit_vector(end / length)
            if length < 1e-9:
                length = 0.0
            radius = self.link_radius(v, end, ground)
            if v.inertial is None:
                self.fail_body(v.body, "the link has no mass")
            quat = mat_to_quat(v.T[:3, :3]) if np.abs(v.T[:3, :3] - np.eye(3)).max() > 0 \
                else IDENTITY_QUAT
            if i > 0 and np.abs(v.T[:3, :3] - quat_to_mat(tuple(m.body_quat[v.body]))).max() \
                    < 1e-15:
                quat = tuple(float(x) for x in m.body_quat[v.body])  # as written, exactly
            name = self.name(mj.mjtObj.mjOBJ_BODY, v.body) or f"{limb_name}_link{i}"
            file_jname = self.name(mj.mjtObj.mjOBJ_JOINT, j)
            if file_jname and file_jname != f"{name}_joint":  # keep the file's joint name
                joint = dataclasses.replace(joint, name=file_jname)
            act = act_of.get(jname)
            links.append(Link(
                name=name,
                length=length,
                joint=joint,
                actuator=None if act is None else act[1],
                direction=direction,
                quat=clean_quat(quat),
                radius=radius,
                inertial=v.inertial,
            ))
        # Limb frame: position on the base; orientation split by a "<limb>_mount" site if any.
        pos0 = base_rot @ np.asarray(root.T[:3, 3], dtype=np.float64)
        q_root = tuple(float(x) for x in m.body_quat[root.body]) if np.abs(
            root.T[:3, :3] - quat_to_mat(tuple(m.body_quat[root.body]))).max() < 1e-15 \
            else mat_to_quat(root.T[:3, :3])
        q0 = quat_mul(mat_to_quat(base_rot), q_root)
        base_quat: tuple[float, ...] = IDENTITY_QUAT
        for s, srot, spos in base_v.sites:
            if self.name(mj.mjtObj.mjOBJ_SITE, s) == f"{limb_name}_mount" and \
                    np.abs(spos - root.T[:3, 3]).max() < _TOL:
                sq = tuple(float(x) for x in m.site_quat[s])
                if np.abs(srot - quat_to_mat(sq)).max() > 1e-15:  # on a fused body
                    sq = mat_to_quat(srot)
                base_quat = clean_quat(quat_mul(mat_to_quat(base_rot), sq))
        first_quat = clean_quat(quat_mul(quat_conj(base_quat), q0))
        links[0] = dataclasses.replace(links[0], quat=first_quat)
        tip_name = None
        if tip is not None:
            sname = self.name(mj.mjtObj.mjOBJ_SITE, tip[0])
            if sname and sname != f"{limb_name}_tip":  # keep the file's site name
                tip_name = sname
        return Limb(
            name=limb_name,
            links=tuple(links),
            base_pos=tuple(float(x) for x in pos0),
            base_quat=base_quat,
            tip_offset=float(last_offset),
            tip_name=tip_name,
        )

    def read_joint(self, j: int, b: int) -> Joint:
        m = self.m
        if m.qpos0[m.jnt_qposadr[j]] != 0:
            self.fail("joint", j, "a joint reference angle (ref) other than 0 is not "
                                  "supported", owner_body=b)
        no_spring = bool({"spring", "passive"} & self.disabled)
        if hasattr(m, "jnt_stiffnesspoly") and np.any(m.jnt_stiffnesspoly[j]) \
                and not no_spring:
            self.fail("joint", j, "nonlinear joint stiffness (stiffnesspoly) is not "
                                  "supported", owner_body=b)
        stiffness = 0.0 if no_spring else float(m.jnt_stiffness[j])
        springref = float(m.qpos_spring[m.jnt_qposadr[j]]) if stiffness else 0.0
        d = m.jnt_dofadr[j]
        if hasattr(m, "dof_dampingpoly") and np.any(m.dof_dampingpoly[d]):
            self.fail("joint", j, "nonlinear damping is not supported", owner_body=b)
        frc = None
        if hasattr(m, "jnt_actfrclimited") and m.jnt_actfrclimited[j]:
            frc = tuple(float(x) for x in m.jnt_actfrcrange[j])
            if not frc[0] <= 0.0 <= frc[1] or not frc[0] < frc[1]:
                self.fail("joint", j, f"actuatorfrcrange {frc} must contain 0 and have "
                                      "lower < upper", owner_body=b)
        rng = None
        no_limit = {"limit", "constraint"} & self.disabled
        if m.jnt_limited[j] and not no_limit:
            lo, hi = (float(x) for x in m.jnt_range[j])
            rng = (lo, hi)
        damping = float(m.dof_damping[d])
        if {"damper", "passive"} & self.disabled:
            damping = 0.0
        friction = float(m.dof_frictionloss[d])
        if {"frictionloss", "constraint"} & self.disabled:
            friction = 0.0
        return Joint(
            axis=unit_vector(m.jnt_axis[j]),
            range=rng,
            damping=damping,
            frictionloss=friction,
            armature=float(m.dof_armature[d]),
            stiffness=stiffness,
            springref=springref,
            actuatorfrcrange=frc,
        )

    def capsule(self, v: _VLink):
        """(geom id, start, end) of the link's first capsule/cylinder geom (its own body's
        first), in the link frame, or None."""
        m, mj = self.m, self.mj
        for g, rot, p, _ in v.geoms:
            if int(m.geom_type[g]) in (int(mj.mjtGeom.mjGEOM_CAPSULE),
                                       int(mj.mjtGeom.mjGEOM_CYLINDER)):
                axis = rot[:, 2]
                p = np.asarray(p, dtype=np.float64)
                a, c = p - axis * m.geom_size[g][1], p + axis * m.geom_size[g][1]
                if np.linalg.norm(a) > np.linalg.norm(c):
                    a, c = c, a
                return g, a, c
        return None

    def last_link_end(self, v: _VLink, tip_point, ground: bool):
        """(end of the last link (3,), tip_offset)."""
        cap = self.capsule(v)
        if tip_point is None:
            if cap is None:
                if ground or v.inertial is None:
                    self.fail_body(v.body, "cannot tell the length of the last link: give it "
                                           "a tip site or a capsule geom")
                self.notes.append(f"body {self.body_name(v.body)!r} ends its limb without a "
                                  "tip site or capsule: the end effector is put at its centre "
                                  "of mass")
                return np.asarray(v.inertial.com, dtype=np.float64), 0.0
            return cap[2], 0.0
        tip_len = float(np.linalg.norm(tip_point))
        if cap is not None and tip_len > 0:
            _, start, end = cap
            end_len = float(np.linalg.norm(end))
            collinear = np.linalg.norm(np.cross(end, tip_point)) <= 1e-9 * max(tip_len, 1.0)
            if collinear and np.dot(end, tip_point) > 0 and end_len <= tip_len + _TOL:
                return end, max(0.0, tip_len - end_len)
            if ground:
                self.fail_body(v.body, "the tip site is not on the extension of the last "
                                       "link's capsule: the model puts the end effector on "
                                       "the link's line")
        return tip_point, 0.0

    def link_radius(self, v: _VLink, end: np.ndarray, ground: bool) -> float:
        m, mj = self.m, self.mj
        cap = self.capsule(v)
        b = v.body
        if ground:
            dropped = []
            for g, _, _, owner in v.geoms:
                if self.colliding(g) and (cap is None or g != cap[0]):
                    if owner != b:
                        dropped.append(self.name(mj.mjtObj.mjOBJ_GEOM, g) or f"geom#{g}")
                        continue
                    self.fail("geom", g, "with a ground plane only one colliding capsule per "
                                         "link is supported (the model's link shape)",
                              owner_body=b)
            if dropped:
                self.notes.append(f"collision geoms of bodies fused into link "
                                  f"{self.body_name(b)!r} not simulated: "
                                  + ", ".join(repr(x) for x in dropped))
            if cap is None:
                self.fail_body(b, "with a ground plane every link needs a capsule geom")
            g, start, stop = cap
            if int(m.geom_type[g]) != int(mj.mjtGeom.mjGEOM_CAPSULE):
                self.fail("geom", g, "with a ground plane link geoms must be capsules",
                          owner_body=b)
            length = np.linalg.norm(end)
            if np.linalg.norm(start) > 1e-6 * length or np.linalg.norm(
                    stop - end) > 1e-6 * length:
                self.fail("geom", g, "the capsule does not run from the joint to the link's "
                                     "end: the model's link shape is that capsule",
                          owner_body=b)
        if cap is None:
            for g, _, p, _ in v.geoms:
                if int(m.geom_type[g]) == int(mj.mjtGeom.mjGEOM_SPHERE) and \
                        np.abs(p).max() < _TOL:
                    return float(m.geom_size[g][0])
            return Link.radius
        return float(m.geom_size[cap[0]][0])

    def read_custom(self) -> dict[str, Any]:
        m = self.m
        fs = custom_numeric(m, CUSTOM_PREFIX + "frame_skip")
        frame_skip = 1
        if fs is not None:
            if fs.size != 1 or not np.isfinite(fs[0]) or fs[0] != int(fs[0]) or fs[0] < 1:
                self.src.error(None, f"custom numeric {CUSTOM_PREFIX}frame_skip must be one "
                                     f"integer >= 1, got {fs.tolist()}")
            frame_skip = int(fs[0])
        family = custom_text(m, CUSTOM_PREFIX + "family") or "custom"
        split = custom_text(m, CUSTOM_PREFIX + "split")
        if split not in (None, "train", "test"):
            self.src.error(None, f"custom text {CUSTOM_PREFIX}split must be 'train' or "
                                 f"'test', got {split!r}")
        tags_text = custom_text(m, CUSTOM_PREFIX + "tags")
        tags: dict[str, Any] = {}
        if tags_text:
            try:
                tags = json.loads(tags_text)
            except json.JSONDecodeError as exc:
                self.src.error(None, f"custom text {CUSTOM_PREFIX}tags is not JSON: {exc}")
            if not isinstance(tags, dict):
                self.src.error(None, f"custom text {CUSTOM_PREFIX}tags must be a JSON object")
        return {"frame_skip": frame_skip, "family": family, "split": split, "tags": tags}


def from_mjcf(path: str | Path, *, lock: tuple[str, ...] | list[str] = (),
              root: str | Path | None = None) -> Robot:
    """Read a user's MJCF file into the morphology model.

    Supported: a serial arm (fixed base: a jointless base body, or hinge-jointed bodies straight
    on the world) or a legged robot (one torso body with a free joint), every limb a chain of
    bodies each with exactly one hinge joint (a joint offset from its body origin moves the
    link frame to the joint); bodies without a joint are fused into their parent (mass and
    inertia combined, as MuJoCo's ``fusestatic``); on those joints, with ``ctrlrange``,
    motors, position and velocity servos and ``general`` actuators with a fixed gain and an
    affine (or no) bias, optionally with a ``forcerange``
    (:class:`robots.model.Actuator`); joint springs (``stiffness``, ``springref``) and
    ``actuatorfrcrange``; an optional horizontal ground
    plane at z = 0 under a floating robot. The world's other children that carry no actuated
    joint (targets, objects) and other world geometry (tables, a floor under a fixed base) are
    scene objects: skipped, named in ``tags["import_notes"]``, as are disabled option flags
    that have an exact equivalent (no gravity, no limits, ...). Everything MuJoCo resolves is
    taken from the compiled
    model (``<default>`` classes, ``euler``/``axisangle``/``xyaxes`` orientations, ``angle``
    units, ``<frame>``, inertia inferred from geoms): body masses and inertias come from
    ``body_mass/ipos/inertia/iquat`` as full tensors in the body frame (so every link gets an
    explicit ``Link.inertial``).

    Mapping: link length and direction = the vector to the child body; for the last link, to
    the end of its capsule/cylinder geom, the limb's tip (a site named ``"<limb>_tip"``, the
    body's only site, or the farthest jointless body fused into it, else a site named like a
    tool frame; without any, the link's centre of mass) lying
    ``tip_offset`` beyond it (a tip site's own orientation is dropped: the model's tip frame is
    its link's); ``Link.quat`` = the body's orientation; joint
    axis/range/damping/frictionloss/armature from the compiled joint. A hinge without an
    ``axis`` gets MJCF's documented default ``0 0 1``, as in MuJoCo itself (unlike URDF, see
    :func:`robots.urdf_reader.from_urdf`). Limb names come from ``"<limb>_tip"`` sites, else
    ``"arm"`` / ``"legN"`` / ``"limbN"``; a ``"<limb>_mount"`` site on the base restores the
    split between ``Limb.base_quat`` and the first ``Link.quat`` (without it the whole
    orientation goes to the link). ``<custom>`` entries written by :func:`to_mjcf` restore
    frame skip, family, split and tags; otherwise frame skip is 1 and the family ``"custom"``.

    Contacts: the model's semantics are "robot geoms collide with the ground only". With a
    ground plane every colliding link geom must be the link's capsule from joint to end and the
    torso's a sphere at its origin; without ground geometry has no effect on the model and only
    sets the radius (a link without a capsule gets the default radius). Contact parameters
    (friction, solref, ...) and self-collision settings are not carried over.

    Refused, each with an error naming the element (tag, name, file and line) and the reason:
    slide/ball joints, several joints in one body, branching limbs, joint ``ref``, nonlinear
    stiffness or damping (``stiffnesspoly``/``dampingpoly``),
    tendons, equality constraints, explicit contact pairs, moving bodies whose mass would come
    from mesh geoms, height fields, flex/skin/composite, plugins, other integrators than
    RK4/Euler, disabled option flags without an equivalent (``clampctrl``, ``actuation``, ...),
    fluid forces, actuators that are not on a hinge, have activation dynamics, a gain that
    is not fixed, a bias that is not affine, actuator armature/damping, or no ``ctrlrange``.

    Security: the file is parsed by :mod:`robots.xmlsafe` (no entity declarations, no DTD, no
    network). ``<include>`` is expanded here, only for files inside the robot file's folder;
    any other file reference (textures included) must stay inside the folder too, and none of
    those files is opened: textures are visual only and compiled as flat placeholders, meshes
    as small placeholder tetrahedra (the dynamics use the bodies' explicit ``<inertial>``s; a
    body whose mass would come from a mesh is refused; a note names the meshes), height
    fields are refused. MuJoCo compiles the resulting string, so it opens no file.
    ``root`` (CLI ``--root DIR``): a folder enclosing the robot file that file references may
    reach instead of the file's own folder (a vendor's ``meshdir="../meshes"``, an include
    from a sibling folder); the user names it, the default stays the file's folder.

    Raises:
        FileNotFoundError: no such file.
        robots.xmlsafe.RobotFileError (a ValueError): anything listed above.
    """
    import mujoco


    path = Path(path)
    src = _Source(path, root)
    lock_notes = src.apply_locks(tuple(lock))
    src.check_supported()
    try:
        model = mujoco.MjModel.from_xml_string(src.compile_text())
    except ValueError as exc:
        msg = str(exc).strip().replace("\n", " ")
        # MuJoCo's XML errors give the line ("Line number=106"; the compile text keeps the
        # file's lines where no <include> was expanded)
        at = re.search(r"[Ll]ine(?: number)?\s*[=:]?\s*(\d+)", msg)
        line = int(at.group(1)) if at and not src.file_of else None
        raise RobotFileError(path, f"MuJoCo cannot compile the model: {msg}",
                             line=line) from None
    return _MjcfReader(src, model).read(path, lock_notes)


def compiled_text(path: str | Path, root: str | Path | None = None) -> str:
    """The MJCF text of the file at ``path`` as :func:`from_mjcf` compiles it (includes
    expanded, no file read by MuJoCo: meshes and textures replaced by placeholders)."""
    return _Source(Path(path), root).compile_text()


__all__ = ["compiled_text", "from_mjcf"]
