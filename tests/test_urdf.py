"""URDF writer, and every registered robot through both writers: its MJCF compiles, its URDF
loads in yourdfpy and pytorch-kinematics, and pytorch-kinematics' forward kinematics of the URDF
equals MuJoCo's mj_kinematics on the MJCF; read(write(robot)) gives the robot back."""

from __future__ import annotations

import dataclasses
import io
import math
import zlib

import mujoco
import numpy as np
import pytest
import torch
import yourdfpy
from lxml import etree

from robots import registry
from robots.io import robot_differences
from robots.mjcf import to_mjcf
from robots.mjcf_reader import from_mjcf
from robots.samples import SAMPLES, planar_reacher, quadruped, spatial_arm
from robots.urdf import NS, to_urdf
from robots.urdf_reader import from_urdf

FK_TOL = 1e-6  # pytorch-kinematics builds joint offsets from rpy in float32


def _pk_chain(urdf: str):
    import pytorch_kinematics as pk

    return pk.build_chain_from_urdf(urdf).to(dtype=torch.float64)


def _random_q(robot, rng) -> np.ndarray:
    lo = np.array([lk.joint.range[0] if lk.joint.range else -math.pi for lk in robot.links])
    hi = np.array([lk.joint.range[1] if lk.joint.range else math.pi for lk in robot.links])
    return rng.uniform(lo, hi)


def check_urdf_against_mjcf(
    robot, n_samples: int = 3, seed: int = 0, mjcf: str | None = None, urdf: str | None = None
) -> float:
    """Compile the MJCF, load the URDF in yourdfpy and pytorch-kinematics, and compare
    pytorch-kinematics' FK (float64) with MuJoCo's for every body and tip site at random joint
    angles within range. Returns the largest position error (m)."""
    model = mujoco.MjModel.from_xml_string(mjcf or to_mjcf(robot))
    data = mujoco.MjData(model)
    urdf = urdf or to_urdf(robot)
    loaded = yourdfpy.URDF.load(io.StringIO(urdf), build_scene_graph=False, load_meshes=False)
    assert {j.name for j in loaded.robot.joints if j.type != "fixed"} == {
        f"{lk.name}_joint" for lk in robot.links
    }
    chain = _pk_chain(urdf)
    assert chain.get_joint_parameter_names() == [f"{lk.name}_joint" for lk in robot.links]
    base = "torso" if robot.base.floating else "base"
    # The URDF root is the base at the origin; in the MJCF it starts at base.pos (identity).
    offset = np.asarray(robot.base.pos, dtype=np.float64)
    off = 7 if robot.base.floating else 0
    rng = np.random.default_rng(seed)
    q = np.stack([_random_q(robot, rng) for _ in range(n_samples)])
    frames = chain.forward_kinematics(torch.from_numpy(q))
    worst = 0.0
    for s in range(n_samples):
        data.qpos[off:] = q[s]
        mujoco.mj_kinematics(model, data)
        targets = [(lk.name, data.body(lk.name)) for lk in robot.links] + [
            (base, data.body(base))
        ] + [(lb.tip_site, data.site(lb.tip_site)) for lb in robot.limbs]
        for name, ref in targets:
            mat = frames[name].get_matrix()[s].numpy()
            err_p = np.abs(mat[:3, 3] + offset - ref.xpos).max()
            err_r = np.abs(mat[:3, :3] - ref.xmat.reshape(3, 3)).max()
            assert err_p < FK_TOL and err_r < FK_TOL, (robot.name, name, err_p, err_r)
            worst = max(worst, err_p)
    return worst


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_sample_robots_urdf_fk_matches_mujoco(name):
    assert check_urdf_against_mjcf(SAMPLES[name](), n_samples=5) < FK_TOL


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_yourdfpy_forward_kinematics_matches_mujoco(name):
    """A second URDF implementation: yourdfpy's scene graph, at one random configuration."""
    robot = SAMPLES[name]()
    urdf = yourdfpy.URDF.load(io.StringIO(to_urdf(robot)), load_meshes=False)
    model = mujoco.MjModel.from_xml_string(to_mjcf(robot))
    data = mujoco.MjData(model)
    q = _random_q(robot, np.random.default_rng(5))
    data.qpos[7 if robot.base.floating else 0 :] = q
    mujoco.mj_kinematics(model, data)
    urdf.update_cfg({f"{lk.name}_joint": v for lk, v in zip(robot.links, q, strict=True)})
    for lk in robot.links:
        t = urdf.get_transform(lk.name)
        np.testing.assert_allclose(t[:3, 3] + robot.base.pos, data.body(lk.name).xpos, atol=1e-12)
        np.testing.assert_allclose(t[:3, :3], data.body(lk.name).xmat.reshape(3, 3), atol=1e-12)


def test_urdf_structure_and_values():
    robot = spatial_arm()
    root = etree.fromstring(to_urdf(robot).encode())
    links = {el.get("name"): el for el in root.findall("link")}
    assert set(links) == {"base", "arm_tip"} | {lk.name for lk in robot.links}
    joints = {el.get("name"): el for el in root.findall("joint")}
    for lk in robot.links:
        j = joints[f"{lk.name}_joint"]
        assert j.get("type") == "revolute"
        lim = j.find("limit")
        assert (float(lim.get("lower")), float(lim.get("upper"))) == lk.joint.range
        effort = 0.0 if lk.actuator is None else lk.actuator.torque_limit
        assert float(lim.get("effort")) == effort
        dyn = j.find("dynamics")
        assert float(dyn.get("damping")) == lk.joint.damping
        assert float(dyn.get("friction")) == lk.joint.frictionloss
        inertia = links[lk.name].find("inertial/inertia")
        i6 = [float(inertia.get(k)) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")]
        assert i6 == list(lk.mass_properties().inertia)
        cyl = links[lk.name].find("collision/geometry/cylinder")
        assert float(cyl.get("radius")) == lk.radius and float(cyl.get("length")) == lk.length
    assert joints["arm_tip_joint"].get("type") == "fixed"
    reductions = {
        tr.find("joint").get("name"): float(tr.find("actuator/mechanicalReduction").text)
        for tr in root.findall("transmission")
    }
    assert reductions == {f"{lk.name}_joint": lk.actuator.gear for lk in robot.links
                          if lk.actuator is not None}
    ext = root.find(f"gazebo/{{{NS}}}robot")
    assert ext.get("family") == "manipulator" and ext.get("split") == "test"
    arm = {el.get("name"): el for el in ext.findall(f"{{{NS}}}joint")}
    assert arm["seg3_joint"].get("actuated") == "false"
    assert float(arm["seg2_joint"].get("armature")) == robot.links[2].joint.armature


def test_unlimited_joint_is_continuous_and_floating_root_is_torso():
    reacher = etree.fromstring(to_urdf(planar_reacher()).encode())
    types = [j.get("type") for j in reacher.findall("joint")]
    assert types == ["continuous", "revolute", "revolute", "fixed"]
    crawler = etree.fromstring(to_urdf(quadruped()).encode())
    children = {j.find("child").get("link") for j in crawler.findall("joint")}
    roots = [lk.get("name") for lk in crawler.findall("link") if lk.get("name") not in children]
    assert roots == ["torso"]


def test_pytorch_kinematics_parses_our_urdf_silently(capfd):
    for make in SAMPLES.values():
        _pk_chain(to_urdf(make()))
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_plain_urdf_loses_only_what_the_extension_carries(tmp_path):
    """Without the extension the reader falls back to URDF's own content; everything that is
    standard URDF must survive, and only the extension's fields may differ."""
    carried = ("family", "split", "tags", "options.", "base.pos", "joint.armature",
               "actuator.ctrlrange", "actuator.gear")
    for make in SAMPLES.values():
        robot = make()
        path = tmp_path / f"{robot.name}.urdf"
        path.write_text(to_urdf(robot, extension=False))
        back = from_urdf(path, floating=robot.base.floating)
        diffs = robot_differences(robot, back)
        assert diffs, "the extension would be pointless"
        assert all(any(c in d for c in carried) for d in diffs), diffs


def test_tip_link_name_clash_is_an_error():
    robot = planar_reacher()
    limb = robot.limbs[0]
    links = limb.links[:-1] + (dataclasses.replace(limb.links[-1], name="arm_tip"),)
    bad = robot.replace(limbs=(dataclasses.replace(limb, links=links),))
    with pytest.raises(ValueError, match="tip link name 'arm_tip' of limb 'arm' clashes"):
        to_urdf(bad)


# --- every registered robot --------------------------------------------------------------------

FAMILY_SIZES = {"reacher": 18, "crawler": 56, "manipulator": 270}
ALL_NAMES = registry.names()


def test_registry_covers_every_family_member():
    for fam, n in FAMILY_SIZES.items():
        assert len(registry.family(fam).robots) == n
    assert len(ALL_NAMES) == sum(FAMILY_SIZES.values())


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("family")


@pytest.mark.parametrize("name", ALL_NAMES)
def test_family_member_files(name, scratch):
    """MJCF compiles, URDF loads in yourdfpy and pytorch-kinematics, FK agrees with MuJoCo, and
    reading each file back gives the robot (each text is written once and reused)."""
    robot = registry.get(name)
    texts = {".xml": to_mjcf(robot), ".urdf": to_urdf(robot)}
    check_urdf_against_mjcf(
        robot, n_samples=2, seed=zlib.crc32(name.encode()), mjcf=texts[".xml"],
        urdf=texts[".urdf"],
    )
    for suffix, reader in ((".xml", from_mjcf), (".urdf", from_urdf)):
        path = scratch / f"{name}{suffix}"
        path.write_text(texts[suffix])
        back = reader(path)
        assert robot_differences(robot, back, split_quats=True) == [], suffix
