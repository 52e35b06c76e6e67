"""Readers on users' files: hand-written MJCF/URDF robots in tests/data (checked against MuJoCo
C and pytorch-kinematics on the original file), unsupported content, malformed and unsafe
files. The unsafe-file tests put a FIFO "tripwire" outside the robot's folder: any attempt to
open it for reading, by Python, libxml2 or MuJoCo, is recorded."""

from __future__ import annotations

import math
import os
import threading
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch
from lxml import etree

from robots.io import load_robot, robot_differences, save_robot
from robots.mjcf import to_mjcf
from robots.mjcf_reader import from_mjcf
from robots.model import (
    axis_angle_quat,
    capsule_inertial,
    forward_kinematics,
    quat_to_mat,
    sphere_inertial,
)
from robots.urdf_reader import DEFAULT_ARMATURE, from_urdf
from robots.xmlsafe import RobotFileError

DATA = Path(__file__).parent / "data"
BAD = DATA / "bad"


# --- helpers -------------------------------------------------------------------------------


def random_q(robot, rng) -> np.ndarray:
    lo = np.array([lk.joint.range[0] if lk.joint.range else -math.pi for lk in robot.links])
    hi = np.array([lk.joint.range[1] if lk.joint.range else math.pi for lk in robot.links])
    return rng.uniform(lo, hi)


def mujoco_dynamics(model, qpos, qvel, ctrl=None):
    """(mass matrix (nv, nv), bias forces (nv,), passive forces (nv,), actuator forces (nv,))."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    data.qvel[:] = qvel
    if ctrl is not None:
        data.ctrl[:] = ctrl
    mujoco.mj_forward(model, data)
    m = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, m)
    return m, data.qfrc_bias.copy(), data.qfrc_passive.copy(), data.qfrc_actuator.copy()


def assert_same_dynamics(original, rewritten, robot, rng, with_ctrl=True):
    """The original file's model and the MJCF written from the read robot agree on the mass
    matrix, bias (gravity + Coriolis), passive (damping) and actuator forces."""
    assert original.nv == rewritten.nv
    off = 7 if robot.base.floating else 0
    for _ in range(4):
        q = np.concatenate([np.array([*robot.base.pos, 1, 0, 0, 0])[:off], random_q(robot, rng)])
        if off:
            q[3:7] = np.array(axis_angle_quat(rng.normal(size=3), rng.uniform(0, 1)))
        qv = rng.normal(size=original.nv)
        ctrl = rng.uniform(-1, 1, original.nu) if with_ctrl else None
        a = mujoco_dynamics(original, q, qv, ctrl)
        b = mujoco_dynamics(rewritten, q, qv, ctrl)
        for name, x, y in zip(("M", "bias", "passive", "actuator"), a, b, strict=True):
            if not with_ctrl and name == "actuator":
                continue
            np.testing.assert_allclose(y, x, rtol=1e-9, atol=1e-10, err_msg=name)


def assert_fk_matches_mujoco(robot, model, rng, site_of=None, body_of=None):
    """robots.model.forward_kinematics of the read robot equals MuJoCo's mj_kinematics on the
    original file for every link body (position and orientation) and every tip."""
    off = 7 if robot.base.floating else 0
    data = mujoco.MjData(model)
    for _ in range(5):
        q = random_q(robot, rng)
        data.qpos[off:] = q
        mujoco.mj_kinematics(model, data)
        ours = forward_kinematics(robot, q)
        for link in robot.links:
            b = data.body((body_of or {}).get(link.name, link.name))
            np.testing.assert_allclose(ours[link.name][0], b.xpos, atol=1e-12)
            np.testing.assert_allclose(ours[link.name][1], b.xmat.reshape(3, 3), atol=1e-12)
        for limb in robot.limbs:
            ref = (site_of or {}).get(limb.name)
            if ref is not None:
                np.testing.assert_allclose(ours[limb.tip_site][0], data.site(ref).xpos,
                                           atol=1e-12)


# --- hand-written MJCF -----------------------------------------------------------------------


def test_hand_written_mjcf_arm_structure_and_numbers():
    robot = from_mjcf(DATA / "arm.xml")
    assert robot.name == "pedestal_arm" and robot.family == "custom" and robot.split is None
    assert not robot.base.floating and robot.base.pos == (0.5, -0.25, 0.2)
    assert robot.options.timestep == 0.002 and robot.options.integrator == "Euler"
    assert robot.options.frame_skip == 1 and not robot.options.ground
    (limb,) = robot.limbs
    assert limb.name == "arm" and limb.base_pos == pytest.approx((0, 0, 0.05), abs=1e-15)
    assert [lk.name for lk in limb.links] == ["upper_yaw", "upper_arm", "forearm", "hand"]
    np.testing.assert_allclose([lk.length for lk in limb.links], [0.3, 0.35, 0.3, 0.1])
    assert limb.tip_offset == pytest.approx(0.02, abs=1e-12)
    dirs = [(0, 0, 1), (1, 0, 0), (1, 0, 0), (1, 0, 0)]
    axes = [(0, 0, 1), (0, 1, 0), (0, 1, 0), (1, 0, 0)]
    for lk, d, ax in zip(limb.links, dirs, axes, strict=True):
        np.testing.assert_allclose(lk.direction, d, atol=1e-15)
        np.testing.assert_allclose(lk.joint.axis, ax, atol=1e-15)
    deg = math.pi / 180
    ranges = [(-170 * deg, 170 * deg), (-90 * deg, 90 * deg), (-150 * deg, 10 * deg), None]
    for lk, r in zip(limb.links, ranges, strict=True):
        if r is None:
            assert lk.joint.range is None
        else:
            np.testing.assert_allclose(lk.joint.range, r, rtol=1e-12)
    assert [lk.joint.damping for lk in limb.links] == [0.5, 0.5, 0.5, 0.1]
    assert [lk.joint.frictionloss for lk in limb.links] == [0.0, 0.0, 0.0, 0.05]
    assert [lk.joint.armature for lk in limb.links] == [0.01] * 4
    acts = [lk.actuator for lk in limb.links]
    assert acts[3] is None  # the wrist is passive
    assert [(a.gear, a.ctrlrange) for a in acts[:3]] == [
        (40.0, (-2.0, 2.0)),
        (60.0, (-1.0, 1.0)),
        (50.0, (-1.5, 1.0)),  # general actuator: gain 25 x gear 2
    ]
    assert [lk.radius for lk in limb.links] == [0.03, 0.03, 0.03, 0.02]
    # Orientations from euler="0 0 90" and euler="90 0 0" (degrees).
    np.testing.assert_allclose(
        quat_to_mat(limb.links[1].quat), quat_to_mat(axis_angle_quat((0, 0, 1), math.pi / 2)),
        atol=1e-15,
    )
    np.testing.assert_allclose(
        quat_to_mat(limb.links[3].quat), quat_to_mat(axis_angle_quat((1, 0, 0), math.pi / 2)),
        atol=1e-15,
    )
    # Inertia MuJoCo inferred from each capsule at density 800, against the closed form.
    for lk in limb.links:
        ref = capsule_inertial(lk.length, lk.radius, 800.0, lk.direction)
        got = lk.mass_properties()
        assert got.mass == pytest.approx(ref.mass, rel=1e-12)
        np.testing.assert_allclose(got.com, ref.com, atol=1e-15)
        np.testing.assert_allclose(got.inertia, ref.inertia, rtol=1e-9, atol=1e-15)
    # The pedestal cylinder (r 0.08, half-height 0.1) at density 800.
    assert robot.base.inertial.mass == pytest.approx(800 * math.pi * 0.08**2 * 0.2, rel=1e-12)


def test_hand_written_mjcf_arm_kinematics_and_dynamics_match_the_file():
    rng = np.random.default_rng(1)
    robot = from_mjcf(DATA / "arm.xml")
    original = mujoco.MjModel.from_xml_path(str(DATA / "arm.xml"))
    assert_fk_matches_mujoco(robot, original, rng, site_of={"arm": "fingertip"})
    rewritten = mujoco.MjModel.from_xml_string(to_mjcf(robot))
    assert_same_dynamics(original, rewritten, robot, rng)


def test_hand_written_mjcf_legged_structure_and_numbers():
    robot = from_mjcf(DATA / "legged.xml")
    assert robot.name == "tripod"
    assert robot.base.floating and robot.base.pos == (0.0, 0.0, 0.6) and robot.base.radius == 0.2
    torso = sphere_inertial(0.2, density=5.0)
    assert robot.base.inertial.mass == pytest.approx(torso.mass, rel=1e-12)
    np.testing.assert_allclose(robot.base.inertial.inertia, torso.inertia, rtol=1e-12)
    o = robot.options
    assert (o.timestep, o.integrator, o.ground) == (0.005, "RK4", True)
    assert [lb.name for lb in robot.limbs] == ["front", "left", "leg3"]
    assert robot.n_legs == 3 and robot.dof == 6 and robot.nu == 5
    lengths = [[lk.length for lk in lb.links] for lb in robot.limbs]
    np.testing.assert_allclose(lengths, [[0.25, 0.4], [0.25, 0.4], [0.3, 0.35]], rtol=1e-14)
    np.testing.assert_allclose([lb.tip_offset for lb in robot.limbs], [0.05, 0, 0], atol=1e-12)
    angles = [0.0, 2 * math.pi / 3, -2 * math.pi / 3]
    for lb, ang in zip(robot.limbs, angles, strict=True):
        np.testing.assert_allclose(
            lb.base_pos, (0.2 * math.cos(ang), 0.2 * math.sin(ang), 0.0), atol=1e-15
        )
        hip, knee = lb.links
        np.testing.assert_allclose(
            quat_to_mat(hip.quat), quat_to_mat(axis_angle_quat((0, 0, 1), ang)), atol=1e-15
        )
        np.testing.assert_allclose(
            quat_to_mat(knee.quat), quat_to_mat(axis_angle_quat((0, 1, 0), 0.6)), atol=1e-15
        )
        assert hip.joint.axis == (0.0, 0.0, 1.0) and hip.joint.range == (-0.5, 0.5)
        assert knee.joint.axis == (0.0, 1.0, 0.0) and knee.joint.range == (0.2, 1.5)
        for lk in lb.links:
            assert (lk.joint.damping, lk.joint.armature) == (1.0, 0.5)
            ref = capsule_inertial(lk.length, lk.radius, 5.0, lk.direction)
            np.testing.assert_allclose(
                lk.mass_properties().inertia, ref.inertia, rtol=1e-9, atol=1e-15
            )
    assert [lk.radius for lk in robot.links] == [0.05, 0.04] * 3
    gears = [None if lk.actuator is None else lk.actuator.gear for lk in robot.links]
    assert gears == [30.0, 30.0, 30.0, 30.0, 20.0, None]


def test_hand_written_mjcf_legged_kinematics_and_dynamics_match_the_file():
    rng = np.random.default_rng(2)
    robot = from_mjcf(DATA / "legged.xml")
    original = mujoco.MjModel.from_xml_path(str(DATA / "legged.xml"))
    assert_fk_matches_mujoco(
        robot, original, rng, site_of={"front": "front_tip", "left": "left_tip"}
    )
    rewritten = mujoco.MjModel.from_xml_string(to_mjcf(robot))
    assert_same_dynamics(original, rewritten, robot, rng)
    # The leg without a tip site ends where its capsule ends.
    data = mujoco.MjData(original)
    mujoco.mj_kinematics(original, data)
    g = data.geom(int(original.body("right_shin").geomadr[0]))
    ends = [g.xpos + s * g.xmat.reshape(3, 3)[:, 2] * original.geom_size[g.id][1] for s in (1, -1)]
    body = data.body("right_shin").xpos
    cap_end = max(ends, key=lambda e: np.linalg.norm(e - body))
    tip = forward_kinematics(robot, np.zeros(robot.dof))["leg3_tip"][0]
    np.testing.assert_allclose(tip, cap_end, atol=1e-12)


# --- hand-written URDF -----------------------------------------------------------------------


def _pk_frames(urdf_text: str, joint_names: list[str], q: np.ndarray) -> dict:
    import pytorch_kinematics as pk

    chain = pk.build_chain_from_urdf(urdf_text).to(dtype=torch.float64)
    order = chain.get_joint_parameter_names()
    qd = dict(zip(joint_names, q, strict=True))
    th = torch.tensor([[qd[n] for n in order]], dtype=torch.float64)
    return {k: v.get_matrix()[0].numpy() for k, v in chain.forward_kinematics(th).items()}


def test_hand_written_urdf_arm_structure_and_numbers():
    robot = from_urdf(DATA / "arm.urdf")
    assert robot.name == "bench_arm" and robot.family == "custom"
    assert not robot.base.floating
    np.testing.assert_allclose(robot.base.pos, (0.2, 0.1, 0.75))
    (limb,) = robot.limbs
    assert limb.name == "tool"  # from the end link "tool_tip"; the camera frame is ignored
    assert [lk.name for lk in limb.links] == ["turret", "upper", "fore", "wrist", "flange"]
    np.testing.assert_allclose([lk.length for lk in limb.links], [0.12, 0.4, 0.3, 0.08, 0.04])
    assert limb.tip_offset == pytest.approx(0.03, abs=1e-12)
    np.testing.assert_allclose(limb.links[3].joint.axis, (0, 0.6, 0.8), atol=1e-15)
    assert limb.links[4].joint.range is None  # continuous
    np.testing.assert_allclose(limb.links[2].joint.range, (-2.5, 0.3))
    assert [lk.joint.damping for lk in limb.links] == [2.0, 3.0, 1.5, 0.0, 0.1]
    assert [lk.joint.frictionloss for lk in limb.links] == [0.5, 0.0, 0.2, 0.0, 0.0]
    assert all(lk.joint.armature == DEFAULT_ARMATURE for lk in limb.links)  # not in URDF
    acts = [(lk.actuator.gear, lk.actuator.ctrlrange) if lk.actuator else None
            for lk in limb.links]
    assert acts == [
        (100.0, (-0.8, 0.8)),  # effort 80 through a reduction of 100
        (80.0, (-1.5, 1.5)),
        (60.0, (-1.0, 1.0)),  # no transmission: gear = effort
        (20.0, (-1.0, 1.0)),
        None,  # continuous joint without effort: passive
    ]
    assert [lk.radius for lk in limb.links] == [0.05, 0.04, 0.03, 0.025, 0.02]
    # The world->base rotation (yaw 90 deg) goes into the first link's frame.
    np.testing.assert_allclose(
        quat_to_mat(limb.links[0].quat), quat_to_mat(axis_angle_quat((0, 0, 1), math.pi / 2)),
        atol=1e-15,
    )
    # The upper link's inertia, hand-rotated from its <inertial> rpy frame.
    r = _rpy(0.1, -0.2, 0.05)
    i_local = np.array([[0.002, 0.0004, -0.0002], [0.0004, 0.03, 0.0001],
                        [-0.0002, 0.0001, 0.031]])
    np.testing.assert_allclose(limb.links[1].mass_properties().matrix(), r @ i_local @ r.T,
                               atol=1e-15)


def _rpy(r, p, y) -> np.ndarray:
    cx, sx, cy, sy, cz, sz = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), \
        math.sin(y)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def test_hand_written_urdf_arm_kinematics_and_dynamics_match_the_file():
    rng = np.random.default_rng(3)
    robot = from_urdf(DATA / "arm.urdf")
    text = (DATA / "arm.urdf").read_text()
    # Kinematics against pytorch-kinematics on the original file (its root is the world link).
    for _ in range(5):
        q = random_q(robot, rng)
        ref = _pk_frames(text, ["j1", "j2", "j3", "j4", "j5"], q)
        ours = forward_kinematics(robot, q)
        for lk in robot.links:
            np.testing.assert_allclose(ours[lk.name][0], ref[lk.name][:3, 3], atol=1e-6)
            np.testing.assert_allclose(ours[lk.name][1], ref[lk.name][:3, :3], atol=1e-6)
        np.testing.assert_allclose(ours["tool_tip"][0], ref["tool_tip"][:3, 3], atol=1e-6)
    # Dynamics against MuJoCo's own URDF import of the original file (no actuators there).
    original = mujoco.MjModel.from_xml_string(text)
    # URDF cannot say armature; ours is the documented default, MuJoCo's import has none.
    original.dof_armature[:] = DEFAULT_ARMATURE
    rewritten = mujoco.MjModel.from_xml_string(to_mjcf(robot))
    assert_same_dynamics(original, rewritten, robot, rng, with_ctrl=False)


def test_hand_written_urdf_legged_structure_kinematics_and_dynamics():
    rng = np.random.default_rng(4)
    robot = from_urdf(DATA / "legged.urdf")
    assert robot.base.floating and robot.base.pos == (0.0, 0.0, 0.55)
    assert robot.base.radius == 0.2 and robot.base.inertial.mass == 5.0
    assert robot.base.inertial.inertia == (0.05, 0.06, 0.08, 0.001, 0.0, 0.0)
    assert [lb.name for lb in robot.limbs] == ["fl", "rl", "leg3", "leg4"]
    np.testing.assert_allclose(
        [[lk.length for lk in lb.links] for lb in robot.limbs],
        [[0.22, 0.35], [0.23, 0.34], [0.24, 0.33], [0.25, 0.32]],
        rtol=1e-14,
    )
    np.testing.assert_allclose([lb.tip_offset for lb in robot.limbs], [0.02] * 4, atol=1e-12)
    assert all(lk.actuator is not None for lk in robot.links)
    assert [lk.actuator.gear for lk in robot.links] == [25.0, 18.0] * 4
    original = mujoco.MjModel.from_xml_string((DATA / "legged.urdf").read_text())
    assert original.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert_fk_matches_mujoco(robot, original, rng)
    original.dof_armature[6:] = DEFAULT_ARMATURE  # hinges only; the free joint has none
    rewritten = mujoco.MjModel.from_xml_string(to_mjcf(robot))
    assert_same_dynamics(original, rewritten, robot, rng, with_ctrl=False)


def test_urdf_floating_argument():
    arm = from_urdf(DATA / "arm.urdf")
    assert not arm.base.floating
    with pytest.raises(RobotFileError, match="fixed to the world, but floating=True"):
        from_urdf(DATA / "arm.urdf", floating=True)
    with pytest.raises(RobotFileError, match="floats, but floating=False"):
        from_urdf(DATA / "legged.urdf", floating=False)


def test_load_robot_dispatches_on_suffix(tmp_path):
    assert load_robot(DATA / "arm.xml").name == "pedestal_arm"
    assert load_robot(DATA / "arm.urdf").name == "bench_arm"
    with pytest.raises(ValueError, match="suffix '.txt'"):
        load_robot(tmp_path / "robot.txt")
    with pytest.raises(FileNotFoundError):
        load_robot(tmp_path / "missing.xml")


def test_hand_written_files_survive_a_round_trip(tmp_path):
    for name in ("arm.xml", "legged.xml", "arm.urdf", "legged.urdf"):
        robot = load_robot(DATA / name)
        for suffix in (".xml", ".urdf"):
            out = save_robot(robot, tmp_path / f"{Path(name).stem}{suffix}")
            again = load_robot(out)
            assert robot_differences(robot, again, split_quats=True) == [], (name, suffix)


# --- unsupported content ---------------------------------------------------------------------

ARM_BODY = """
    <body name="l1" pos="0 0 0">
      <joint name="j1" axis="0 0 1"/>
      <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.01"/>
      {inner}
      <site name="arm_tip" pos="0.1 0 0"/>
    </body>"""


def _mjcf(tmp_path: Path, body: str, extra: str = "", head: str = "") -> Path:
    p = tmp_path / "robot.xml"
    p.write_text(
        f'<mujoco model="t">\n{head}\n  <worldbody>{body}\n  </worldbody>\n{extra}\n</mujoco>\n'
    )
    return p


SLIDE_INNER = ('<body name="l2" pos="0.1 0 0"><joint name="s" type="slide"/><geom size="0.01"/>'
               '<body name="l3"><joint name="h"/><geom size="0.01"/></body></body>')

UNSUPPORTED_MJCF = {
    "slide joint": (
        # (a hinge below the slide: a gripper-like slide at the end is locked by default)
        ARM_BODY.format(inner=SLIDE_INNER),
        "", "", r"<joint name='s'>.*slide joints are not supported",
    ),
    "ball joint": (
        ARM_BODY.format(inner='<body name="l2" pos="0.1 0 0"><joint name="b" type="ball"/>'
                              '<geom size="0.01"/></body>'),
        "", "", r"<joint name='b'>.*ball joints are not supported",
    ),
    "two joints in a body": (
        ARM_BODY.format(inner='<body name="l2" pos="0.1 0 0"><joint name="a"/>'
                              '<joint name="b" axis="0 1 0"/><geom size="0.01"/></body>'),
        "", "", r"<body name='l2'>.*more than one joint",
    ),
    "branching limb": (
        ARM_BODY.format(inner='<body name="l2" pos="0.1 0 0"><joint name="a"/>'
                              '<geom size="0.01"/></body><body name="l3" pos="0.1 0 0">'
                              '<joint name="b"/><geom size="0.01"/></body>'),
        "", "", r"<body name='l1'>.*branches",
    ),
    "tendon": (
        ARM_BODY.format(inner=""),
        '<tendon><fixed name="tf"><joint joint="j1" coef="1"/></fixed></tendon>', "",
        r"<fixed name='tf'>.*tendons are not supported",
    ),
    "equality": (
        ARM_BODY.format(inner=""),
        '<equality><joint name="eq" joint1="j1"/></equality>', "",
        r"<joint name='eq'>.*equality constraints",
    ),
    "mass from a mesh": (
        ARM_BODY.format(inner='<body name="l2" pos="0.1 0 0"><joint name="a"/>'
                              '<geom type="mesh" mesh="m"/></body>'),
        '<asset><mesh name="m" file="part.stl"/></asset>', "",
        r"<body name='l2'>.*mass and inertia would come from its mesh geoms",
    ),
    "implicit integrator": (
        ARM_BODY.format(inner=""), "", '<option integrator="implicitfast"/>',
        r"<option>.*integrator mjINT_IMPLICITFAST",
    ),
    "disabled control clamping": (
        ARM_BODY.format(inner=""), "", '<option><flag clampctrl="disable"/></option>',
        r"disabled flags \['clampctrl'\]",
    ),
    "affine gain": (
        ARM_BODY.format(inner=""),
        '<actuator><general name="servo" joint="j1" gaintype="affine" gainprm="1 2 0" '
        'ctrlrange="-1 1"/></actuator>', "",
        r"<general name='servo'>.*fixed gain",
    ),
    "unlimited control": (
        ARM_BODY.format(inner=""),
        '<actuator><motor name="free_motor" joint="j1" ctrllimited="false"/></actuator>', "",
        r"<motor name='free_motor'>.*not limited",
    ),
    "actuatorfrcrange without 0": (
        ARM_BODY.format(inner='<body name="l2" pos="0.1 0 0"><joint name="spring" '
                              'actuatorfrcrange="1 4"/><geom size="0.01"/></body>'),
        "", "", r"<joint name='spring'>.*actuatorfrcrange .* must contain 0",
    ),
}


@pytest.mark.parametrize("case", sorted(UNSUPPORTED_MJCF))
def test_unsupported_mjcf_content_names_the_element(tmp_path, case):
    body, extra, head, pattern = UNSUPPORTED_MJCF[case]
    path = _mjcf(tmp_path, body, extra, head)
    with pytest.raises(RobotFileError, match=pattern) as info:
        from_mjcf(path)
    assert str(path) in str(info.value)
    assert info.value.line is not None  # the message points at a line of the file


def test_slide_joint_data_file():
    with pytest.raises(RobotFileError, match=r"slide\.xml:5: <joint name='rail'>: slide joints"):
        from_mjcf(BAD / "slide.xml")


def test_prismatic_urdf_is_unsupported():
    with pytest.raises(RobotFileError, match=r"prismatic\.urdf:7: <joint name='rail'>: "
                                             r"unsupported joint type 'prismatic'"):
        from_urdf(BAD / "prismatic.urdf")


def test_missing_urdf_axis_is_an_error_unless_not_strict():
    with pytest.raises(RobotFileError, match=r"missing_axis\.urdf:8: <joint name='j1'>: missing "
                                             r"<axis>: URDF would silently default to '1 0 0'"):
        from_urdf(BAD / "missing_axis.urdf")
    robot = from_urdf(BAD / "missing_axis.urdf", strict=False)
    assert robot.links[0].joint.axis == (1.0, 0.0, 0.0)


def test_mjcf_hinge_without_axis_uses_mjcf_default():
    robot = from_mjcf(DATA / "arm.xml")  # joint "yaw" has no axis attribute
    assert robot.links[0].joint.axis == (0.0, 0.0, 1.0)


def test_malformed_xml_names_line_and_column():
    with pytest.raises(RobotFileError, match=r"malformed\.xml:6:\d+: malformed XML: Opening and "
                                             r"ending tag mismatch: geom"):
        from_mjcf(BAD / "malformed.xml")
    with pytest.raises(RobotFileError, match=r"malformed\.urdf:11:\d+: malformed XML"):
        from_urdf(BAD / "malformed.urdf")


def test_entity_declarations_are_refused_with_their_line():
    with pytest.raises(RobotFileError, match=r"xxe\.xml:3: the document declares an XML entity "
                                             r"\(<!ENTITY secret"):
        from_mjcf(BAD / "xxe.xml")
    with pytest.raises(RobotFileError, match=r"xxe\.urdf:3: .*<!ENTITY secret"):
        from_urdf(BAD / "xxe.urdf")


def test_include_outside_the_folder_is_refused():
    with pytest.raises(RobotFileError, match=r"'\.\./arm\.xml' leaves the robot file's folder"):
        from_mjcf(BAD / "include_outside.xml")


# --- security: nothing outside the robot's folder is ever opened -----------------------------


class Tripwire:
    """A FIFO: a writer thread blocks on opening it until someone opens it for reading, so
    ``opened`` tells whether anything (Python, libxml2, MuJoCo) tried to read the file."""

    def __init__(self, path: Path):
        self.path = path
        os.mkfifo(path)
        self.opened = threading.Event()
        self._thread = threading.Thread(target=self._writer, daemon=True)
        self._thread.start()

    def _writer(self):
        try:
            with open(self.path, "w") as f:
                self.opened.set()
                f.write("TOP-SECRET\n")
        except OSError:
            pass

    def close(self) -> bool:
        """Release the writer; returns whether the file had been opened."""
        was_opened = self.opened.is_set()
        fd = os.open(self.path, os.O_RDONLY | os.O_NONBLOCK)
        self._thread.join(timeout=5)
        os.close(fd)
        return was_opened


@pytest.fixture
def tripwire(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    wire = Tripwire(outside / "secret.txt")
    yield wire
    wire.close()


def test_tripwire_detects_a_read(tripwire):
    with open(tripwire.path) as f:
        assert f.read() == "TOP-SECRET\n"
    assert tripwire.opened.wait(5)


def test_tripwire_detects_a_naive_parser(tmp_path, tripwire):
    """Positive control: an XML parser that resolves external entities does read the file, so
    the tests below would notice if ours did."""
    folder = tmp_path / "robot"
    folder.mkdir()
    p = folder / "xxe.xml"
    p.write_text(f'<!DOCTYPE r [<!ENTITY s SYSTEM "{tripwire.path.as_uri()}">]><r>&s;</r>')
    naive = etree.XMLParser(resolve_entities=True, load_dtd=True, no_network=True)
    root = etree.parse(str(p), naive).getroot()
    assert root.text == "TOP-SECRET\n"
    assert tripwire.opened.is_set()


def _unsafe_files(folder: Path, secret: Path) -> dict[str, Path]:
    rel = os.path.relpath(secret, folder)
    files = {
        "mjcf external entity": (
            "robot.xml",
            f'<?xml version="1.0"?>\n<!DOCTYPE mujoco [<!ENTITY s SYSTEM "{secret.as_uri()}">]>\n'
            f'<mujoco model="&s;"><worldbody/></mujoco>\n',
        ),
        "mjcf parameter entity": (
            "robot.xml",
            f'<!DOCTYPE mujoco [<!ENTITY % p SYSTEM "{secret}"> %p;]>\n<mujoco/>\n',
        ),
        "mjcf external dtd": (
            "robot.xml",
            f'<!DOCTYPE mujoco SYSTEM "{secret}">\n<mujoco/>\n',
        ),
        "mjcf include relative": ("robot.xml", f'<mujoco><include file="{rel}"/></mujoco>'),
        "mjcf include absolute": ("robot.xml", f'<mujoco><include file="{secret}"/></mujoco>'),
        "mjcf include symlink": ("robot.xml", '<mujoco><include file="link.xml"/></mujoco>'),
        "mjcf texture": (
            "robot.xml",
            f'<mujoco><asset><texture name="t" type="2d" file="{rel}"/></asset>'
            f"<worldbody/></mujoco>",
        ),
        "mjcf texture dir": (
            "robot.xml",
            f'<mujoco><compiler texturedir="{os.path.dirname(rel)}"/><asset>'
            f'<texture name="t" type="2d" file="secret.txt"/></asset><worldbody/></mujoco>',
        ),
        "mjcf mesh": (
            "robot.xml",
            f'<mujoco><asset><mesh name="m" file="{secret}"/></asset><worldbody/></mujoco>',
        ),
        "urdf external entity": (
            "robot.urdf",
            f'<?xml version="1.0"?>\n<!DOCTYPE robot [<!ENTITY s SYSTEM "{rel}">]>\n'
            f'<robot name="&s;"><link name="base"/></robot>\n',
        ),
        "urdf mesh": (
            "robot.urdf",
            f'<robot name="r"><link name="base"><visual><geometry><mesh filename="{secret}"/>'
            f"</geometry></visual><collision><geometry><mesh filename="
            f'"{secret.as_uri()}"/></geometry></collision></link></robot>',
        ),
    }
    return files


@pytest.mark.parametrize(
    "case",
    [
        "mjcf external entity",
        "mjcf parameter entity",
        "mjcf external dtd",
        "mjcf include relative",
        "mjcf include absolute",
        "mjcf include symlink",
        "mjcf texture",
        "mjcf texture dir",
        "mjcf mesh",
        "urdf external entity",
        "urdf mesh",
    ],
)
def test_no_file_outside_the_folder_is_opened(tmp_path, tripwire, case):
    folder = tmp_path / "robot"
    folder.mkdir()
    (folder / "link.xml").symlink_to(tripwire.path)
    name, text = _unsafe_files(folder, tripwire.path)[case]
    path = folder / name
    path.write_text(text)
    with pytest.raises((RobotFileError, ValueError)) as info:
        load_robot(path)
    assert "TOP-SECRET" not in str(info.value)
    assert not tripwire.opened.is_set(), f"{case}: the file outside the folder was opened"
    expected = {
        "entity": "XML entity",
        "dtd": "external DTD",
        "include": "leaves the robot file's folder",
        "texture": "leaves the robot file's folder",
        "mesh": "leaves the robot file's folder" if case.startswith("mjcf") else "",
    }
    key = next(k for k in expected if k in case)
    assert expected[key] in str(info.value)


def test_include_inside_the_folder_is_expanded(tmp_path):
    folder = tmp_path / "robot"
    (folder / "parts").mkdir(parents=True)
    (folder / "parts" / "arm.xml").write_text(
        "<mujoco><worldbody>" + ARM_BODY.format(inner="") + "</worldbody></mujoco>"
    )
    (folder / "robot.xml").write_text(
        '<mujoco model="inc"><include file="parts/arm.xml"/></mujoco>'
    )
    robot = from_mjcf(folder / "robot.xml")
    assert [lk.name for lk in robot.links] == ["l1"] and robot.limbs[0].name == "arm"


def test_texture_inside_the_folder_is_accepted_but_not_read(tmp_path):
    folder = tmp_path / "robot"
    folder.mkdir()
    wire = Tripwire(folder / "wood.png")
    try:
        _mjcf(folder, ARM_BODY.format(inner=""),
              extra='<asset><texture name="wood" type="2d" file="wood.png"/>'
                    '<material name="m" texture="wood"/></asset>')
        robot = from_mjcf(folder / "robot.xml")
        assert robot.dof == 1
    finally:
        assert not wire.close()


def test_errors_inside_an_included_file_name_that_file(tmp_path):
    folder = tmp_path / "robot"
    (folder / "parts").mkdir(parents=True)
    (folder / "parts" / "arm.xml").write_text(
        "<mujoco>\n<worldbody>\n"
        + ARM_BODY.format(inner=SLIDE_INNER)
        + "\n</worldbody>\n</mujoco>\n"
    )
    (folder / "robot.xml").write_text('<mujoco model="inc">\n<include file="parts/arm.xml"/>\n'
                                      "</mujoco>\n")
    with pytest.raises(RobotFileError, match=r"parts/arm\.xml:\d+: <joint name='s'>: slide"):
        from_mjcf(folder / "robot.xml")


def test_mujoco_compile_errors_keep_the_file_line(tmp_path):
    path = tmp_path / "robot.xml"
    path.write_text(
        '<?xml version="1.0"?>\n<!-- a comment\n over two lines -->\n<mujoco model="e">\n'
        "  <worldbody>\n    <body name=\"a\">\n      <joint name=\"j\"/>\n"
        '      <geom type="capsule" size="abc" fromto="0 0 0 1 0 0"/>\n'
        "    </body>\n  </worldbody>\n</mujoco>\n"
    )
    with pytest.raises(RobotFileError, match=r"MuJoCo cannot compile the model: .*'size'.*"
                                             r"line 8"):
        from_mjcf(path)
