"""Robot files: load and save MJCF / URDF, and compare robots read back from a file.

``load_robot(path)`` dispatches on the suffix (``.xml`` / ``.mjcf``:
:func:`robots.mjcf_reader.from_mjcf`; ``.urdf``: :func:`robots.urdf_reader.from_urdf`);
``save_robot(robot, path, format)`` writes either.

Equality after a round trip. A file holds decimal numbers and a compiled model re-derives some
of them (MuJoCo normalises quaternions and axes, stores inertia as principal moments plus a
frame; URDF stores orientations as roll-pitch-yaw), so ``read(write(robot))`` equals ``robot``
up to floating-point rounding, not bit for bit. It is also normalised: a reader returns every
link with its explicit mass properties (``Link.inertial``), because the file holds those and not
the density they came from. :func:`robot_differences` compares two robots in that normalised
form, within a tolerance:

* names, family, split, options, base (floating, body and free-joint names, position, radius,
  mass properties), limbs (name, tip site name, attachment position, tip offset), links (name,
  joint name, length, direction, radius, joint, actuator);
* mass properties via ``Link.mass_properties()`` (so ``inertial=None`` at a density equals the
  explicit tensor it implies); ``Link.density`` itself is not compared;
* orientations as rotation matrices (``q`` and ``-q`` are one rotation), the first link of a
  limb as the composed ``Limb.base_quat * Link.quat`` (the physics depends only on that; the
  writers also keep the split, and ``split_quats=True`` checks it);
* tags after a JSON round trip (tuples become lists) unless ``tags=False``.
"""

from __future__ import annotations

import json
import os
import stat
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from robots.geometry import quat_mul
from robots.model import Inertial, Robot, quat_to_mat
from robots.xmlwrite import tags_json

# The MJCF and URDF modules are imported by format, where a file is read or written: URDF
# loads yourdfpy and trimesh, which an MJCF user never needs.

MJCF_SUFFIXES = (".xml", ".mjcf")
URDF_SUFFIXES = (".urdf",)
FORMATS = ("mjcf", "urdf")


def format_of(path: str | Path) -> str:
    """``"mjcf"`` or ``"urdf"`` from a file name's suffix."""
    suffix = Path(path).suffix.lower()
    if suffix in MJCF_SUFFIXES:
        return "mjcf"
    if suffix in URDF_SUFFIXES:
        return "urdf"
    raise ValueError(
        f"cannot tell the robot file format of {str(path)!r} from its suffix {suffix!r}: "
        f"use {', '.join(MJCF_SUFFIXES)} for MJCF or {', '.join(URDF_SUFFIXES)} for URDF"
    )


def load_robot(path: str | Path, **options: Any) -> Robot:
    """Read a robot file (MJCF or URDF, by suffix) into the morphology model.

    ``options`` go to the reader: for URDF those of :func:`robots.urdf_reader.from_urdf`
    (``floating``, ``strict``, ``inertia_from_geometry``, ``fixed_joints``, ``lock``); MJCF
    takes ``lock`` (joint names, :func:`robots.mjcf_reader.from_mjcf`), ``root`` (both
    formats: a folder enclosing the file that its file references may reach) and
    ``inertia_from_geometry`` (no effect: MuJoCo already infers the mass of a body without
    ``<inertial>`` from its geoms) and none of the others.

    Raises:
        FileNotFoundError: no such file.
        ValueError: unknown suffix, or the file is malformed / unsafe / not representable
            (:class:`robots.xmlsafe.RobotFileError`), or an option the format does not take.
    """
    from robots.xmlsafe import check_regular

    fmt = format_of(path)
    check_regular(path)  # a directory or FIFO is named as such, not "not found"
    if fmt == "mjcf":
        from robots.mjcf_reader import from_mjcf

        other = sorted(k for k, v in options.items() if k not in ("inertia_from_geometry",
                                                                    "lock", "root")
                       and v not in (None, (), [], False))
        if other:
            raise ValueError(f"options {other} apply to URDF files only, not to {path}")
        return from_mjcf(path, lock=tuple(options.get("lock") or ()),
                         root=options.get("root"))
    from robots.urdf_reader import from_urdf

    return from_urdf(path, **options)


def robot_to_string(robot: Robot, format: str) -> str:
    """The robot as MJCF or URDF text (``format``: ``"mjcf"`` or ``"urdf"``)."""
    if format == "mjcf":
        from robots.mjcf import to_mjcf

        return to_mjcf(robot)
    if format == "urdf":
        from robots.urdf import to_urdf

        return to_urdf(robot)
    raise ValueError(f"unknown robot file format {format!r}: use one of {', '.join(FORMATS)}")


def save_robot(robot: Robot, path: str | Path, format: str | None = None) -> Path:
    """Write ``robot`` to ``path`` as MJCF or URDF (``format`` defaults to the suffix's).

    The file is written atomically (a temporary file beside it, then renamed; removed again
    if writing fails). A target that exists and is not a regular file (a symbolic link, a
    device such as ``/dev/full``, a FIFO, a directory) is refused with a ValueError.
    """
    path = Path(path)
    fmt = format_of(path) if format is None else format
    text = robot_to_string(robot, fmt)
    _check_target(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.lexists(tmp):
            os.unlink(tmp)
        raise
    return path


def _check_target(path: Path) -> None:
    """Refuse to replace anything but a regular file: as root, replacing ``/dev/full`` would
    delete the device node; a symbolic link would be replaced, not followed."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    if stat.S_ISREG(st.st_mode):
        return
    kind = ("a symbolic link" if stat.S_ISLNK(st.st_mode) else
            "a directory" if stat.S_ISDIR(st.st_mode) else
            "a FIFO" if stat.S_ISFIFO(st.st_mode) else
            "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else
            "not a regular file")
    raise ValueError(f"output {path} is {kind}, not a regular file: refused (it would be "
                     "replaced); give the path of a file to write")


# --- comparison --------------------------------------------------------------------------------


class _Diff:
    def __init__(self, rtol: float, atol: float):
        self.rtol, self.atol = rtol, atol
        self.out: list[str] = []

    def eq(self, path: str, a: Any, b: Any) -> None:
        if a != b:
            self.out.append(f"{path}: {a!r} != {b!r}")

    def num(self, path: str, a, b, atol: float | None = None) -> None:
        atol = self.atol if atol is None else atol
        if a is None or b is None:
            if (a is None) != (b is None):
                self.out.append(f"{path}: {a!r} != {b!r}")
            return
        xa = np.atleast_1d(np.asarray(a, dtype=np.float64))
        xb = np.atleast_1d(np.asarray(b, dtype=np.float64))
        if xa.shape != xb.shape or not bool(
            np.all(np.abs(xa - xb) <= atol + self.rtol * np.maximum(np.abs(xa), np.abs(xb)))
        ):
            self.out.append(f"{path}: {a!r} != {b!r}")

    def rot(self, path: str, qa, qb) -> None:
        ra, rb = quat_to_mat(tuple(qa)), quat_to_mat(tuple(qb))
        err = float(np.abs(ra - rb).max())
        if err > self.atol + self.rtol:
            self.out.append(f"{path}: rotations differ by {err:.3g} ({qa!r} vs {qb!r})")

    def inertial(self, path: str, a: Inertial | None, b: Inertial | None) -> None:
        if a is None or b is None:
            if (a is None) != (b is None):
                self.out.append(f"{path}: {a!r} != {b!r}")
            return
        self.num(f"{path}.mass", a.mass, b.mass)
        self.num(f"{path}.com", a.com, b.com)
        scale = max(abs(x) for x in a.inertia + b.inertia)
        self.num(f"{path}.inertia", a.inertia, b.inertia, atol=self.atol + self.rtol * scale)


def _json_norm(tags: dict[str, Any]) -> Any:
    return json.loads(tags_json(tags))


def robot_differences(
    a: Robot,
    b: Robot,
    *,
    rtol: float = 1e-9,
    atol: float = 1e-12,
    tags: bool = True,
    split_quats: bool = False,
) -> list[str]:
    """Differences between two robots in the normalised form described in the module docstring.

    Returns:
        One line per differing field (``"limbs[0].links[1].length: 0.1 != 0.2"``); empty when
        the robots are the same.
    """
    d = _Diff(rtol, atol)
    d.eq("name", a.name, b.name)
    d.eq("family", a.family, b.family)
    d.eq("split", a.split, b.split)
    if tags:
        d.eq("tags", _json_norm(a.tags), _json_norm(b.tags))
    oa, ob = a.options, b.options
    d.num("options.timestep", oa.timestep, ob.timestep)
    d.eq("options.integrator", oa.integrator, ob.integrator)
    d.eq("options.frame_skip", oa.frame_skip, ob.frame_skip)
    d.num("options.gravity", oa.gravity, ob.gravity)
    d.eq("options.ground", oa.ground, ob.ground)
    d.eq("base.floating", a.base.floating, b.base.floating)
    d.eq("base.body_name", a.base.body_name, b.base.body_name)
    if a.base.floating and b.base.floating:
        d.eq("base.free_joint_name", a.base.free_joint_name, b.base.free_joint_name)
    d.num("base.pos", a.base.pos, b.base.pos)
    d.num("base.damping", a.base.damping, b.base.damping)
    d.num("base.armature", a.base.armature, b.base.armature)
    d.num("base.radius", a.base.radius, b.base.radius)
    d.eq("base.box is None", a.base.box is None, b.base.box is None)
    if a.base.box is not None and b.base.box is not None:
        d.num("base.box", a.base.box, b.base.box)
    d.inertial("base.inertial", a.base.inertial, b.base.inertial)
    d.eq("len(limbs)", len(a.limbs), len(b.limbs))
    for i, (la, lb) in enumerate(zip(a.limbs, b.limbs, strict=False)):
        p = f"limbs[{i}]"
        d.eq(f"{p}.name", la.name, lb.name)
        d.eq(f"{p}.tip_site", la.tip_site, lb.tip_site)
        d.num(f"{p}.base_pos", la.base_pos, lb.base_pos)
        d.num(f"{p}.tip_offset", la.tip_offset, lb.tip_offset, atol=max(atol, 1e-12))
        if split_quats:
            d.rot(f"{p}.base_quat", la.base_quat, lb.base_quat)
        d.eq(f"len({p}.links)", len(la.links), len(lb.links))
        for k, (ka, kb) in enumerate(zip(la.links, lb.links, strict=False)):
            q = f"{p}.links[{k}]"
            d.eq(f"{q}.name", ka.name, kb.name)
            d.eq(f"{q}.joint_name", ka.joint_name, kb.joint_name)
            d.num(f"{q}.length", ka.length, kb.length)
            d.num(f"{q}.direction", ka.direction, kb.direction)
            d.num(f"{q}.radius", ka.radius, kb.radius)
            if k == 0 and not split_quats:
                d.rot(
                    f"{q}.quat (with base_quat)",
                    quat_mul(la.base_quat, ka.quat),
                    quat_mul(lb.base_quat, kb.quat),
                )
            else:
                d.rot(f"{q}.quat", ka.quat, kb.quat)
            ja, jb = ka.joint, kb.joint
            d.num(f"{q}.joint.axis", ja.axis, jb.axis)
            d.num(f"{q}.joint.range", ja.range, jb.range)
            d.num(f"{q}.joint.damping", ja.damping, jb.damping)
            d.num(f"{q}.joint.frictionloss", ja.frictionloss, jb.frictionloss)
            d.num(f"{q}.joint.armature", ja.armature, jb.armature)
            d.num(f"{q}.joint.stiffness", ja.stiffness, jb.stiffness)
            d.num(f"{q}.joint.springref", ja.springref, jb.springref)
            d.num(f"{q}.joint.actuatorfrcrange", ja.actuatorfrcrange, jb.actuatorfrcrange)
            if (ka.actuator is None) != (kb.actuator is None):
                d.eq(f"{q}.actuator", ka.actuator, kb.actuator)
            elif ka.actuator is not None:
                aa, ab = ka.actuator, kb.actuator
                d.num(f"{q}.actuator.gear", aa.gear, ab.gear)
                d.num(f"{q}.actuator.ctrlrange", aa.ctrlrange, ab.ctrlrange)
                d.eq(f"{q}.actuator.kind", aa.kind, ab.kind)
                for key in ("kp", "kv", "gain", "bias", "forcerange"):
                    d.num(f"{q}.actuator.{key}", getattr(aa, key), getattr(ab, key))
            d.inertial(f"{q}.inertial", ka.mass_properties(), kb.mass_properties())
    return d.out


def same_robot(a: Robot, b: Robot, **kwargs: Any) -> bool:
    """``not robot_differences(a, b, **kwargs)``."""
    return not robot_differences(a, b, **kwargs)


__all__ = [
    "FORMATS",
    "format_of",
    "load_robot",
    "robot_differences",
    "robot_to_string",
    "same_robot",
    "save_robot",
]
