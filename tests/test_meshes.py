"""Mass properties from mesh files (robots.meshes, URDF ``inertia_from_geometry``) against
MuJoCo's own compile of the same mesh files, on meshes the tests make with trimesh."""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh

from robots import meshes
from robots.geometry import principal_inertial
from robots.meshes import mesh_inertial, mesh_path
from robots.urdf_reader import GEOMETRY_DENSITY, from_urdf
from robots.xmlsafe import RobotFileError


def _box() -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=(0.3, 0.1, 0.05))
    m.apply_translation((0.15, 0.01, 0.02))
    return m


def _two_boxes() -> trimesh.Trimesh:
    """A closed, non-convex mesh: two disjoint boxes."""
    b = trimesh.creation.box(extents=(0.05, 0.05, 0.2))
    b.apply_translation((0.275, 0.01, 0.15))
    return trimesh.util.concatenate([_box(), b])


def _mujoco_mesh_body(folder: Path, file: str, inertia: str | None = None,
                      scale: str = "1 1 1"):
    """(mass, com (3,), tensor (3, 3)) of a body whose only geom is the mesh file, as MuJoCo
    computes it at GEOMETRY_DENSITY."""
    attr = f' inertia="{inertia}"' if inertia else ""
    m = mujoco.MjModel.from_xml_string(
        f'<mujoco><compiler meshdir="{folder}"/><asset><mesh name="m" file="{file}" '
        f'scale="{scale}"{attr}/></asset><worldbody><body><freejoint/><geom type="mesh" '
        f'mesh="m" density="{GEOMETRY_DENSITY}"/></body></worldbody></mujoco>')
    ine = principal_inertial(m.body_mass[1], m.body_ipos[1], m.body_inertia[1], m.body_iquat[1])
    return ine.mass, np.asarray(ine.com), ine.matrix()


def _close(ours, ref, rtol: float) -> None:
    mass, com, tensor = ref
    assert abs(ours.mass - mass) <= rtol * mass
    assert np.abs(np.asarray(ours.com) - com).max() <= rtol * 0.3  # 0.3 m: the mesh's size
    assert np.abs(ours.matrix() - tensor).max() <= rtol * np.abs(tensor).max()


@pytest.mark.parametrize("suffix", ["stl", "obj", "dae"])
def test_box_mesh_matches_mujoco_default_and_the_formula(tmp_path, suffix):
    _box().export(tmp_path / f"box.{suffix}")
    ours = mesh_inertial(tmp_path / f"box.{suffix}", density=GEOMETRY_DENSITY)
    # The box formula: m = rho * V, I = m (b^2 + c^2) / 12 ... about the centre.
    mass = GEOMETRY_DENSITY * 0.3 * 0.1 * 0.05
    diag = mass / 12 * np.array([0.1**2 + 0.05**2, 0.3**2 + 0.05**2, 0.3**2 + 0.1**2])
    # STL/OBJ/DAE store the vertices in single precision (~1e-8 m here).
    _close(ours, (mass, np.array([0.15, 0.01, 0.02]), np.diag(diag)), 1e-6)
    if suffix != "dae":  # MuJoCo reads STL and OBJ (its default mesh inertia, a solid)
        # MuJoCo keeps vertices in float32 too: 1e-6 relative holds (measured ~1.2e-7).
        _close(ours, _mujoco_mesh_body(tmp_path, f"box.{suffix}"), 1e-6)


def test_scaled_non_convex_mesh_matches_mujoco_exact(tmp_path):
    _two_boxes().export(tmp_path / "two.stl")
    ours = mesh_inertial(tmp_path / "two.stl", scale=(2.0, 1.0, 0.5), density=GEOMETRY_DENSITY)
    _close(ours, _mujoco_mesh_body(tmp_path, "two.stl", "exact", "2 1 0.5"), 1e-6)
    # MuJoCo's default ("legacy") is only right for convex meshes: it differs by tens of per
    # cent here, which is why the reference for a non-convex solid is inertia="exact".
    legacy = _mujoco_mesh_body(tmp_path, "two.stl", None, "2 1 0.5")
    assert abs(legacy[0] - ours.mass) > 0.1 * ours.mass


URDF = """<robot name="meshy">
  <link name="world"/>
  <joint name="weld" type="fixed"><parent link="world"/><child link="base_link"/></joint>
  <link name="base_link"/>
  <joint name="j1" type="revolute"><parent link="base_link"/><child link="l1"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="5" velocity="1"/></joint>
  <link name="l1"><visual><origin xyz="0 0 0.1" rpy="0 0 0.5"/>
    <geometry><mesh filename="{ref}" scale="1 1 1"/></geometry></visual></link>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="5"
    velocity="1"/></joint>
  <link name="l2"><collision><geometry><mesh filename="{ref2}"/></geometry></collision></link>
</robot>
"""


def _package(tmp_path: Path) -> Path:
    """A ROS package: meshy_description/{package.xml, urdf/robot.urdf, meshes/*}."""
    pkg = tmp_path / "meshy_description"
    (pkg / "urdf").mkdir(parents=True)
    (pkg / "meshes").mkdir()
    (pkg / "package.xml").write_text("<package><name>meshy_description</name></package>\n")
    _box().export(pkg / "meshes" / "box.stl")
    _two_boxes().export(pkg / "meshes" / "two.obj")
    return pkg


def test_mesh_only_links_get_the_meshes_inertia_as_mujoco_computes_it(tmp_path):
    pkg = _package(tmp_path)
    path = pkg / "urdf" / "robot.urdf"
    path.write_text(URDF.format(ref="package://meshy_description/meshes/box.stl",
                                ref2="../meshes/two.obj"))
    with pytest.raises(RobotFileError, match=r"<link name='l1'>: 2 moving links have no mass.*"
                                             r"inertia_from_geometry=True"):
        from_urdf(path)
    robot = from_urdf(path, inertia_from_geometry=True)
    notes = " | ".join(robot.tags["import_notes"])
    assert "link 'l1': inertia estimated from its visual primitives and meshes ('box.stl')" \
        in notes
    # MuJoCo's compile of the same mesh at the visual's pose (exact solid inertia; the box is
    # convex, where MuJoCo's default agrees as well).
    ref = mujoco.MjModel.from_xml_string(
        f'<mujoco><compiler angle="radian" meshdir="{pkg / "meshes"}"/><asset>'
        '<mesh name="a" file="box.stl" inertia="exact"/>'
        '<mesh name="b" file="two.obj" inertia="exact"/></asset><worldbody>'
        '<body name="l1"><joint type="hinge" axis="0 0 1"/><geom type="mesh" mesh="a" '
        f'density="{GEOMETRY_DENSITY}" pos="0 0 0.1" euler="0 0 0.5"/>'
        '<body name="l2" pos="0.3 0 0"><joint type="hinge" axis="0 1 0"/><geom type="mesh" '
        f'mesh="b" density="{GEOMETRY_DENSITY}"/></body></body></worldbody></mujoco>')
    for lk in robot.links:
        b = mujoco.mj_name2id(ref, mujoco.mjtObj.mjOBJ_BODY, lk.name)
        want = principal_inertial(ref.body_mass[b], ref.body_ipos[b], ref.body_inertia[b],
                                  ref.body_iquat[b])
        _close(lk.inertial, (want.mass, np.asarray(want.com), want.matrix()), 1e-6)


@pytest.mark.parametrize(
    ("ref", "pattern"),
    [
        ("../../outside.stl", "leaves the robot file's folder"),
        ("/etc/passwd.stl", "leaves the robot file's folder"),
        ("package://other_pkg/meshes/box.stl", "no folder named 'other_pkg' holds the robot"),
        ("package://meshy_description/../outside.stl", "leaves the robot file's folder"),
        ("http://example.com/box.stl", "is a URL"),
        ("../meshes/box.ply", r"only \.stl, \.obj, \.dae files are read"),
        ("../meshes/missing.stl", "no such file"),
    ],
)
def test_mesh_references_outside_the_package_or_unreadable_are_refused(tmp_path, ref, pattern):
    pkg = _package(tmp_path)
    (tmp_path / "outside.stl").write_bytes((pkg / "meshes" / "box.stl").read_bytes())
    (pkg / "meshes" / "box.ply").write_text("ply\n")
    path = pkg / "urdf" / "robot.urdf"
    path.write_text(URDF.format(ref=ref, ref2="../meshes/box.stl"))
    with pytest.raises(RobotFileError, match=pattern):
        from_urdf(path, inertia_from_geometry=True)


def test_mesh_size_cap_fifo_and_empty_mesh(tmp_path, monkeypatch):
    pkg = _package(tmp_path)
    path = pkg / "urdf" / "robot.urdf"
    monkeypatch.setattr(meshes, "MAX_MESH_BYTES", 100)
    with pytest.raises(RobotFileError, match="over the 100-byte limit"):
        mesh_path("../meshes/box.stl", path)
    monkeypatch.undo()
    os.mkfifo(pkg / "meshes" / "pipe.stl")
    with pytest.raises(RobotFileError, match="not a regular file"):
        mesh_path("../meshes/pipe.stl", path)
    inside_out = _box()
    inside_out.invert()  # faces pointing in: a negative volume
    inside_out.export(pkg / "meshes" / "inverted.stl")
    with pytest.raises(RobotFileError, match="encloses no volume"):
        mesh_inertial(pkg / "meshes" / "inverted.stl")


def test_root_lets_urdf_meshes_come_from_a_named_tree(tmp_path):
    # No package.xml: "../meshes/box.stl" leaves the file's folder, refused by default; with
    # root= naming the enclosing folder it is read (and the same inertia as from a package).
    pkg = _package(tmp_path)
    (pkg / "package.xml").unlink()
    path = pkg / "urdf" / "robot.urdf"
    path.write_text(URDF.format(ref="../meshes/box.stl", ref2="../meshes/two.obj"))
    with pytest.raises(RobotFileError, match=r"leaves the robot file's folder.*--root DIR"):
        from_urdf(path, inertia_from_geometry=True)
    robot = from_urdf(path, inertia_from_geometry=True, root=pkg)
    (pkg / "package.xml").write_text("<package><name>meshy_description</name></package>\n")
    same = from_urdf(path, inertia_from_geometry=True)
    assert [lk.inertial for lk in robot.links] == [lk.inertial for lk in same.links]
    with pytest.raises(RobotFileError, match=r"leaves the tree root="):
        from_urdf(path, inertia_from_geometry=True, root=pkg / "urdf")
