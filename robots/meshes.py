"""Mass properties of mesh files (STL, OBJ, DAE, as trimesh reads them), for robot files whose
links have only mesh geometry and no ``<inertial>``.

Only files inside the robot file's folder tree are opened. That tree is the robot file's folder,
or, when the robot file sits in a ROS package (an enclosing folder, up to
:data:`PACKAGE_LEVELS` levels up, holds a ``package.xml``: ``pkg/urdf/robot.urdf`` beside
``pkg/meshes/``), that package's folder. A relative path (or ``file://``) must stay inside it; a
``package://NAME/rest`` URI is read only when ``NAME`` is an enclosing folder of the robot file
(``NAME/rest``; the package's own tree).
Anything else (a path that leaves that tree, another URL scheme, a link, a FIFO, a file over
:data:`MAX_MESH_BYTES`) is refused with an error naming the file and the reference.

The mesh is treated as a solid of uniform density bounded by its triangles (trimesh's
``mass_properties``: the divergence theorem over the faces), which is what MuJoCo computes for a
closed mesh geom by default. The same file compiled by MuJoCo (``<mesh file=...>``, geom
``density``) gives the same mass, centre and tensor to ~1e-9 relative (MuJoCo stores mesh
vertices in single precision); see tests/test_meshes.py.
"""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path

import numpy as np

from robots.geometry import inertial_of
from robots.model import Inertial
from robots.xmlsafe import RobotFileError, resolve_inside

#: Largest mesh file read (bytes): vendors' meshes are kilobytes to a few megabytes.
MAX_MESH_BYTES = 32 * 1024 * 1024
#: Suffixes read (trimesh's loaders for these; DAE through pycollada).
MESH_SUFFIXES = (".stl", ".obj", ".dae")

#: How far up from the robot file a ``package.xml`` makes the enclosing folder its tree.
PACKAGE_LEVELS = 3

_PACKAGE_RE = re.compile(r"^package://([^/]+)/(.*)$")
_FILE_RE = re.compile(r"^file://")


def mesh_path(ref: str, robot_file: str | Path, line: int | None = None,
              tree: Path | None = None) -> Path:
    """The mesh file a URDF ``<mesh filename>`` names, inside the robot file's folder tree (see
    the module docstring), or inside ``tree`` for a relative path when the user named one
    (``root=``, ``--root DIR``). Raises :class:`RobotFileError` otherwise."""
    robot_file = Path(robot_file)
    folder = robot_file.resolve().parent
    m = _PACKAGE_RE.match(ref)
    if re.match(r"^[A-Za-z][A-Za-z0-9+.-]*://", ref) and not m and not _FILE_RE.match(ref):
        raise RobotFileError(robot_file, f"mesh {ref!r} is a URL: only files in the robot "
                                         "file's folder tree are read", line=line)
    if m:
        name, rest = m.groups()
        root = next((p for p in (folder, *folder.parents) if p.name == name), None)
        if root is None:
            raise RobotFileError(robot_file, f"mesh {ref!r}: no folder named {name!r} holds the "
                                             "robot file, so the package is not at hand",
                                 line=line)
        target = resolve_inside(root, rest, path=robot_file, line=line)
    elif tree is not None:  # the tree the user named
        target = resolve_inside(folder, _FILE_RE.sub("", ref), path=robot_file, line=line,
                                tree=tree)
    else:
        pkg = next((p for p in (folder, *folder.parents)[:PACKAGE_LEVELS + 1]
                    if (p / "package.xml").is_file()), folder)
        rel = os.path.relpath(folder / _FILE_RE.sub("", ref), pkg)
        target = resolve_inside(pkg, rel, path=robot_file, line=line)
    if target.suffix.lower() not in MESH_SUFFIXES:
        raise RobotFileError(robot_file, f"mesh {ref!r}: only {', '.join(MESH_SUFFIXES)} files "
                                         "are read", line=line)
    try:
        st = os.lstat(target)
    except OSError:
        raise RobotFileError(robot_file, f"mesh {ref!r}: no such file {str(target)!r}",
                             line=line) from None
    if not stat.S_ISREG(st.st_mode):
        raise RobotFileError(robot_file, f"mesh {ref!r}: not a regular file", line=line)
    if st.st_size > MAX_MESH_BYTES:
        raise RobotFileError(robot_file, f"mesh {ref!r}: {st.st_size} bytes, over the "
                                         f"{MAX_MESH_BYTES}-byte limit", line=line)
    return target


def mesh_inertial(path: Path, scale=None, density: float = 1000.0, *,
                  robot_file: str | Path | None = None, line: int | None = None) -> Inertial:
    """Mass properties (in the mesh's frame) of the solid the mesh file bounds, at ``density``
    (kg/m^3), after scaling its vertices by ``scale`` ((3,) or a number; ``None``: 1).

    Raises:
        RobotFileError: trimesh cannot read the file, or it encloses no volume.
    """
    import trimesh

    where = robot_file if robot_file is not None else path
    try:
        with open(path, "rb") as fh:
            mesh = trimesh.load(fh, file_type=path.suffix.lower()[1:], force="mesh",
                                process=False)
    except Exception as exc:  # trimesh raises many kinds on bad content
        raise RobotFileError(where, f"mesh {path.name!r}: trimesh cannot read it: {exc}",
                             line=line) from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise RobotFileError(where, f"mesh {path.name!r}: no triangles", line=line)
    if scale is not None:
        mesh.apply_scale(np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,)))
    mesh.density = float(density)
    props = mesh.mass_properties
    volume = float(props["volume"])
    if not volume > 0 or not np.isfinite(volume):
        raise RobotFileError(where, f"mesh {path.name!r}: encloses no volume ({volume:g} m^3; "
                                    "open or inside-out faces), so it gives no inertia",
                             line=line)
    return inertial_of(float(props["mass"]), props["center_mass"], props["inertia"])


__all__ = ["MAX_MESH_BYTES", "MESH_SUFFIXES", "PACKAGE_LEVELS", "mesh_inertial", "mesh_path"]
