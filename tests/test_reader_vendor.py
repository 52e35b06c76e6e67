"""What vendors' robot files contain beyond the model, read as MuJoCo reads them: a base welded
to the world with a zero or missing inertia, locked joints (gripper fingers by default, any
joint by name), ROS elements that describe no dynamics. References: MuJoCo's own compile of the
same file (kinematics, masses, 300-step trajectories)."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
from support import cli_run, trajectory_error

from robots.corpus import joint_ids, kinematics_error, mujoco_reference, random_configurations
from robots.io import load_robot
from robots.mjcf_reader import from_mjcf
from robots.urdf_reader import from_urdf
from robots.xmlsafe import RobotFileError

INERTIA = '<inertia ixx="{0}" iyy="{0}" izz="{0}" ixy="0" ixz="0" iyz="0"/>'
LIMIT = '<limit lower="-1.5" upper="1.5" effort="10" velocity="1"/>'


def _link(name: str, mass: float = 1.0, com: str = "0.1 0 0", inertia: float = 0.01) -> str:
    return (f'<link name="{name}"><inertial><origin xyz="{com}"/><mass value="{mass}"/>'
            f'{INERTIA.format(inertia)}</inertial></link>')


def _joint(name: str, parent: str, child: str, xyz: str = "0 0 0", axis: str = "0 1 0",
           kind: str = "revolute", extra: str = "") -> str:
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/>'
            f'<child link="{child}"/><origin xyz="{xyz}"/><axis xyz="{axis}"/>{LIMIT}{extra}'
            "</joint>")


def _arm_urdf(base: str, extra: str = "") -> str:
    return (
        '<robot name="arm">\n<link name="world"/>\n'
        '<joint name="weld" type="fixed"><parent link="world"/><child link="base_link"/>'
        '<origin xyz="0 0 0.3"/></joint>\n'
        f"{base}\n"
        + _joint("j1", "base_link", "l1", axis="0 0 1") + "\n" + _link("l1") + "\n"
        + _joint("j2", "l1", "l2", xyz="0.2 0 0") + "\n" + _link("l2") + "\n"
        + _joint("j3", "l2", "l3", xyz="0.2 0 0") + "\n" + _link("l3") + "\n"
        + extra + "\n</robot>\n"
    )


ZERO_BASE = (f'<link name="base_link"><inertial><mass value="2"/>{INERTIA.format(0)}'
             "</inertial></link>")


@pytest.mark.parametrize("base", [ZERO_BASE, '<link name="base_link"/>'],
                         ids=["zero tensor", "no inertial"])
def test_urdf_welded_base_without_valid_inertia_simulates_like_mujoco(tmp_path, base):
    path = tmp_path / "arm.urdf"
    path.write_text(_arm_urdf(base))
    robot = from_urdf(path)
    assert robot.base.inertial is None and not robot.base.floating
    if base == ZERO_BASE:
        assert any("welded to the world" in n for n in robot.tags["import_notes"])
    assert trajectory_error(path) < 1e-9


def test_mjcf_welded_base_with_zero_inertia_simulates_like_mujoco(tmp_path):
    path = tmp_path / "arm.xml"
    path.write_text(
        '<mujoco model="arm"><worldbody><body name="base" pos="0 0 0.3">'
        '<inertial pos="0 0 0" mass="2" diaginertia="0 0 0"/>'
        '<body name="l1"><joint name="j1" axis="0 0 1"/>'
        '<geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>'
        '<body name="l2" pos="0.2 0 0"><joint name="j2" axis="0 1 0"/>'
        '<geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/><site name="tip" '
        'pos="0.2 0 0"/></body></body></body></worldbody><actuator>'
        '<motor joint="j1" ctrlrange="-1 1" ctrllimited="true"/>'
        '<motor joint="j2" ctrlrange="-1 1" ctrllimited="true"/></actuator></mujoco>')
    robot = from_mjcf(path)
    assert robot.base.inertial is None
    assert any("welded to the world" in n for n in robot.tags["import_notes"])
    assert trajectory_error(path) < 1e-9


def test_ros_elements_that_describe_no_dynamics_are_ignored_with_a_note(tmp_path):
    ros = (
        '<transmission name="t1"><type>transmission_interface/SimpleTransmission</type>'
        '<joint name="j1"><hardwareInterface>hardware_interface/EffortJointInterface'
        '</hardwareInterface></joint><actuator name="m1"><mechanicalReduction>one'
        "</mechanicalReduction></actuator></transmission>\n"
        '<transmission name="t2"><type>transmission_interface/DifferentialTransmission</type>'
        '<joint name="j2"/><joint name="j3"/><actuator name="m2"/></transmission>\n'
        '<ros2_control name="hw" type="system"><hardware><plugin>mock_components/GenericSystem'
        '</plugin></hardware><joint name="j1"><command_interface name="position"/></joint>'
        "</ros2_control>\n"
        '<gazebo><plugin name="ros" filename="libgazebo_ros_control.so"/></gazebo>\n')
    path = tmp_path / "arm.urdf"
    path.write_text(_arm_urdf(ZERO_BASE, ros))
    robot = from_urdf(path)
    notes = " | ".join(robot.tags["import_notes"])
    assert "2 <transmission>s ignored ('t1', 't2')" in notes
    assert "1 <ros2_control> elements ignored" in notes and "1 <gazebo> elements ignored" in notes
    # Without a usable transmission the actuators come from <limit effort>, as without any.
    plain = tmp_path / "plain.urdf"
    plain.write_text(_arm_urdf(ZERO_BASE))
    assert [lk.actuator for lk in robot.links] == [lk.actuator for lk in from_urdf(plain).links]
    assert all(lk.actuator.gear == 10.0 for lk in robot.links)


def _gripper_urdf() -> str:
    fingers = (
        _joint("finger_left", "l3", "left", xyz="0.2 0.02 0", axis="0 1 0", kind="prismatic")
        + _link("left", 0.1, "0 0 0", 1e-4)
        + _joint("finger_right", "l3", "right", xyz="0.2 -0.02 0", axis="0 -1 0",
                 kind="prismatic", extra='<mimic joint="finger_left"/>')
        + _link("right", 0.1, "0 0 0", 1e-4)
    )
    return _arm_urdf(ZERO_BASE, fingers)


def test_urdf_gripper_fingers_locked_by_default_like_mujoco(tmp_path):
    path = tmp_path / "gripper.urdf"
    path.write_text(_gripper_urdf())
    robot = from_urdf(path)
    assert robot.dof == 3
    assert any("gripper fingers" in n and "'finger_left', 'finger_right'" in n
               for n in robot.tags["import_notes"])
    model = mujoco_reference(path)  # the fingers are slide joints at qpos 0 there
    assert kinematics_error(robot, model, random_configurations(robot, 10)) < 1e-12
    first = model.jnt_bodyid[joint_ids(robot, model)[0]]
    assert abs(model.body_subtreemass[first] - sum(
        lk.mass_properties().mass for lk in robot.links)) < 1e-12
    # The last link carries the fingers' mass, fused as fixed joints are.
    assert abs(robot.links[-1].mass_properties().mass - 1.2) < 1e-12
    assert trajectory_error(path, fixed=("finger_left", "finger_right")) < 1e-9


def test_urdf_lock_any_joint(tmp_path):
    path = tmp_path / "arm.urdf"
    path.write_text(_arm_urdf(ZERO_BASE))
    robot = load_robot(path, lock=("j2",))
    assert [lk.name for lk in robot.links] == ["l1", "l3"]
    model = mujoco_reference(path)
    assert kinematics_error(robot, model, random_configurations(robot, 10)) < 1e-12
    assert trajectory_error(path, fixed=("j2",)) < 1e-9
    with pytest.raises(RobotFileError, match=r"lock / fixed_joints names joints that do not "
                                             r"exist: \['nope'\]"):
        load_robot(path, lock=("nope",))


GRIPPER_MJCF = """<mujoco model="gripper">
  <default><default class="finger"><joint type="slide" range="0 0.04"/></default></default>
  <worldbody>
    <body name="base" pos="0 0 0.3">
      <inertial pos="0 0 0" mass="2" diaginertia="0.01 0.01 0.01"/>
      <body name="l1"><joint name="j1" axis="0 0 1"/>
        <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
        <body name="l2" pos="0.2 0 0"><joint name="j2" axis="0 1 0"/>
          <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
          <body name="hand" pos="0.2 0 0">
            <inertial pos="0 0 0" mass="0.5" diaginertia="0.001 0.001 0.001"/>
            <site name="grip" pos="0.05 0 0"/>
            <body name="left" pos="0.05 0.02 0"><joint name="f1" class="finger" axis="0 1 0"/>
              <geom type="box" size="0.01 0.01 0.02" mass="0.1"/></body>
            <body name="right" pos="0.05 -0.02 0"><joint name="f2" class="finger" axis="0 -1 0"/>
              <geom type="box" size="0.01 0.01 0.02" mass="0.1"/></body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon><fixed name="split"><joint joint="f1" coef="0.5"/><joint joint="f2" coef="0.5"/>
  </fixed></tendon>
  <equality><joint joint1="f1" joint2="f2"/></equality>
  <actuator>
    <motor joint="j1" ctrlrange="-1 1" ctrllimited="true"/>
    <motor joint="j2" ctrlrange="-1 1" ctrllimited="true"/>
    <general name="hand_act" tendon="split" ctrlrange="0 255" gainprm="0.01"/>
  </actuator>
  <keyframe><key name="home" qpos="0 0 0.02 0.02"/></keyframe>
</mujoco>
"""


def test_mjcf_gripper_fingers_locked_by_default_like_mujoco(tmp_path):
    path = tmp_path / "gripper.xml"
    path.write_text(GRIPPER_MJCF)
    robot = from_mjcf(path)
    assert robot.dof == 2 and robot.nu == 2
    notes = " | ".join(robot.tags["import_notes"])
    assert "gripper fingers" in notes and "'f1', 'f2'" in notes
    assert "<general> hand_act" in notes and "keyframe 'home'" in notes
    model = mujoco.MjModel.from_xml_string(GRIPPER_MJCF)  # MuJoCo's compile, fingers at 0
    assert kinematics_error(robot, model, random_configurations(robot, 10)) < 1e-12
    first = model.jnt_bodyid[joint_ids(robot, model)[0]]
    assert abs(model.body_subtreemass[first] - sum(
        lk.mass_properties().mass for lk in robot.links)) < 1e-12
    # The tip: the hand's only site, through the fused hand.
    data = mujoco.MjData(model)
    q = random_configurations(robot, 1, seed=4)[0]
    data.qpos[:2] = q
    mujoco.mj_kinematics(model, data)
    from robots.model import forward_kinematics

    tip = forward_kinematics(robot, q)[robot.limbs[0].tip_site][0]
    assert np.abs(tip - data.site_xpos[0]).max() < 1e-12


def test_mjcf_lock_a_hinge_by_name(tmp_path):
    path = tmp_path / "gripper.xml"
    path.write_text(GRIPPER_MJCF)
    robot = load_robot(path, lock=["j2"])
    assert [lk.name for lk in robot.links] == ["l1"]
    model = mujoco.MjModel.from_xml_string(GRIPPER_MJCF)
    assert kinematics_error(robot, model, random_configurations(robot, 10)) < 1e-12
    with pytest.raises(RobotFileError, match=r"lock names joints that do not exist: \['x'\]"):
        load_robot(path, lock=["x"])


def test_cli_lock(capsys, tmp_path):
    path = tmp_path / "arm.urdf"
    path.write_text(_arm_urdf(ZERO_BASE))
    rc, out, _ = cli_run(capsys, "robots", "show", str(path), "--lock", "j2", "j3")
    assert rc == 0
    assert "DOF 1," in out
    out_file = tmp_path / "out.xml"
    rc, _, _ = cli_run(capsys, "robots", "export", str(path), "--lock", "j3", "-o", str(out_file))
    assert rc == 0 and from_mjcf(out_file).dof == 2


def test_a_slider_alone_is_not_a_finger():
    bad = Path(__file__).parent / "data" / "bad"
    with pytest.raises(RobotFileError, match="unsupported joint type 'prismatic'"):
        from_urdf(bad / "prismatic.urdf")
    with pytest.raises(RobotFileError, match="slide joints"):
        from_mjcf(bad / "slide.xml")


def _quadruped_mjcf(free_extra: str = "", default_joint: str = 'damping="1" armature="0.1"',
                    meshdir: str = "") -> str:
    legs = []
    for name, x, y in (("FL", 0.2, 0.1), ("FR", 0.2, -0.1), ("RL", -0.2, 0.1),
                       ("RR", -0.2, -0.1)):
        legs.append(
            f'<body name="{name}_hip" pos="{x} {y} 0">'
            f'<inertial pos="0 0 0" mass="0.5" diaginertia="0.001 0.001 0.001"/>'
            f'<joint name="{name}_hip_joint" axis="1 0 0" range="-0.8 0.8"/>'
            f'<body name="{name}_thigh" pos="0 {0.05 if y > 0 else -0.05} 0">'
            f'<inertial pos="0 0 -0.1" mass="1" diaginertia="0.01 0.01 0.002"/>'
            f'<joint name="{name}_thigh_joint" axis="0 1 0" range="-1 2"/>'
            f'<geom type="capsule" fromto="0 0 0 0 0 -0.2" size="0.02"/>'
            f'<site name="{name}_foot" pos="0 0 -0.2"/></body></body>')
    acts = "".join(f'<motor joint="{n}_{p}_joint" ctrlrange="-20 20"/>'
                   for n in ("FL", "FR", "RL", "RR") for p in ("hip", "thigh"))
    compiler = f'<compiler meshdir="{meshdir}"/>' if meshdir else ""
    return (f'<mujoco model="dog">{compiler}<option timestep="0.002"/>'
            f'<default><default class="dog"><joint {default_joint}/></default></default>'
            '<worldbody><body name="base_link" pos="0 0 0.5" childclass="dog">'
            '<inertial pos="0.01 0 0" mass="8" diaginertia="0.1 0.2 0.25"/>'
            f'<joint name="floating_base_joint" type="free" {free_extra}/>'
            '<geom type="sphere" size="0.1"/>'
            + "".join(legs) + f"</body></worldbody><actuator>{acts}</actuator></mujoco>")


def _floating_trajectory_error(path: Path, steps: int = 300) -> float:
    """Max |qpos| difference (free joint and hinges) between MuJoCo on the original file and
    on to_mjcf(read(file)) under the same random controls, from the same random state,
    contacts off (no ground here)."""
    from robots.mjcf import to_mjcf

    robot = load_robot(path)
    ref = mujoco.MjModel.from_xml_string(path.read_text())
    ours = mujoco.MjModel.from_xml_string(to_mjcf(robot))
    assert (ref.nq, ref.nv, ref.nu) == (ours.nq, ours.nv, ours.nu)
    dr, do = mujoco.MjData(ref), mujoco.MjData(ours)
    rng = np.random.default_rng(0)
    q0 = ref.qpos0.copy()
    q0[7:] = random_configurations(robot, 1, seed=1)[0]
    v0 = rng.normal(0.0, 1.0, ref.nv)
    for d in (dr, do):
        d.qpos[:] = q0
        d.qvel[:] = v0
    err = 0.0
    for t in range(steps):
        if t % 50 == 0:  # controls held for 0.1 s
            u = rng.uniform(-20, 20, ref.nu)
        dr.ctrl[:] = u
        do.ctrl[:] = u
        mujoco.mj_step(ref, dr)
        mujoco.mj_step(ours, do)
        err = max(err, float(np.abs(dr.qpos - do.qpos).max()))
    assert np.abs(do.qpos[7:] - q0[7:]).max() > 0.05  # it moved
    return err


def test_mjcf_free_joint_damping_and_armature_from_a_childclass(tmp_path):
    # Unitree's B2/B2W: <joint damping armature> in a childclass default that the torso's
    # free joint inherits too; MuJoCo applies both on the free joint's 6 dofs.
    path = tmp_path / "dog.xml"
    path.write_text(_quadruped_mjcf())
    robot = from_mjcf(path)
    assert (robot.base.damping, robot.base.armature) == (1.0, 0.1)
    assert all((lk.joint.damping, lk.joint.armature) == (1.0, 0.1) for lk in robot.links)
    assert any("free joint 'floating_base_joint': damping 1 and armature 0.1" in n
               for n in robot.tags["import_notes"])
    ref = mujoco.MjModel.from_xml_string(path.read_text())
    assert np.all(ref.dof_damping[:6] == 1.0) and np.all(ref.dof_armature[:6] == 0.1)
    assert _floating_trajectory_error(path) < 1e-9
    # Without them on the free joint the motion differs (the test can fail).
    bare = tmp_path / "bare.xml"
    bare.write_text(_quadruped_mjcf(free_extra='damping="0" armature="0"'))
    assert (from_mjcf(bare).base.damping, from_mjcf(bare).base.armature) == (0.0, 0.0)
    import dataclasses

    from robots.mjcf import to_mjcf
    dropped = dataclasses.replace(robot, base=dataclasses.replace(robot.base, damping=0.0,
                                                                  armature=0.0))
    m1 = mujoco.MjModel.from_xml_string(to_mjcf(robot))
    m0 = mujoco.MjModel.from_xml_string(to_mjcf(dropped))
    d1, d0 = mujoco.MjData(m1), mujoco.MjData(m0)
    for d in (d1, d0):
        d.qvel[:6] = 1.0
    for _ in range(100):
        mujoco.mj_step(m1, d1)
        mujoco.mj_step(m0, d0)
    assert np.abs(d1.qpos[:7] - d0.qpos[:7]).max() > 1e-2
    # Both writers keep them: MJCF and URDF (casnet extension) round trips.
    from robots.io import robot_differences, save_robot

    for suffix, fmt in ((".xml", "mjcf"), (".urdf", "urdf")):
        again = load_robot(save_robot(robot, tmp_path / f"again{suffix}", fmt))
        assert (again.base.damping, again.base.armature) == (1.0, 0.1), fmt
        assert robot_differences(robot, again, tags=False) == [], fmt
    assert robot_differences(robot, dropped, tags=False) == ["base.damping: 1.0 != 0.0",
                                                             "base.armature: 0.1 != 0.0"]


def test_free_joint_friction_loss_is_still_refused(tmp_path):
    path = tmp_path / "dog.xml"
    path.write_text(_quadruped_mjcf(free_extra='frictionloss="0.5"'))
    with pytest.raises(RobotFileError, match="friction loss on the free joint"):
        from_mjcf(path)


def test_root_names_the_tree_a_robot_file_may_reach(tmp_path, capsys):
    # unitree_ros's b2_description_mujoco/xml/b2.xml: meshdir="../meshes" leaves the file's
    # folder. Refused by default (pointing at root=); read when the user names the tree.
    xml = tmp_path / "pkg" / "xml"
    xml.mkdir(parents=True)
    (tmp_path / "pkg" / "meshes").mkdir()
    path = xml / "dog.xml"
    path.write_text(_quadruped_mjcf(meshdir="../meshes"))
    with pytest.raises(RobotFileError, match=r"leaves the robot file's folder .*: refused; "
                                             r"root=DIR \(--root DIR\)"):
        load_robot(path)
    robot = load_robot(path, root=tmp_path / "pkg")
    assert robot.dof == 8 and robot.base.damping == 1.0
    assert from_mjcf(path, root=tmp_path).dof == 8
    with pytest.raises(RobotFileError, match="not inside root"):
        load_robot(path, root=tmp_path / "pkg" / "meshes")
    # The tree bounds the references too: leaving it is refused.
    far = xml / "far.xml"
    far.write_text(_quadruped_mjcf(meshdir="../../../elsewhere"))
    with pytest.raises(RobotFileError, match=r"leaves the tree root="):
        load_robot(far, root=tmp_path / "pkg")
    rc, out, _ = cli_run(capsys, "robots", "show", str(path), "--root", str(tmp_path / "pkg"))
    assert rc == 0 and "DOF 8," in out


TWO_HINGE_ARM = """<mujoco model="wrist">
  <worldbody>
    <body name="base" pos="0 0 0.3">
      <inertial pos="0 0 0" mass="2" diaginertia="0.01 0.01 0.01"/>
      <body name="l1"><joint name="j1" axis="0 0 1"/>
        <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
        <body name="l2" pos="0.2 0 0">
          <joint name="j2a" axis="0 1 0"/><joint name="j2b" pos="0.01 0 0" axis="1 0 0"/>
          <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
          <site name="tip" pos="0.2 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="j1" ctrlrange="-1 1"/><motor joint="j2a" ctrlrange="-1 1"/>
    <motor joint="j2b" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
"""


@pytest.mark.parametrize("keep", ["j2a", "j2b"])
def test_several_joints_in_one_body_refused_and_read_with_one_locked(tmp_path, keep):
    # MuJoCo turns the body by j2a, then by j2b about its own anchor, in the body's frame: a
    # chain whose link between the two has no mass, which the model (positive mass per link)
    # cannot hold exactly. Refused, naming the joints; with one locked the body is a link.
    path = tmp_path / "wrist.xml"
    path.write_text(TWO_HINGE_ARM)
    with pytest.raises(RobotFileError, match=r"<body name='l2'>: more than one joint in a body "
                                             r"is not supported \(2 joints: \['j2a', 'j2b'\]\).*"
                                             r"massless links.*--lock"):
        from_mjcf(path)
    locked = "j2b" if keep == "j2a" else "j2a"
    robot = from_mjcf(path, lock=[locked])
    assert [lk.joint_name for lk in robot.links] == ["j1", keep]
    assert any("joints locked" in n and repr(locked) in n for n in robot.tags["import_notes"])
    # Reference: MuJoCo's compile of the file without the locked joint and its motor.
    ref_path = tmp_path / "ref.xml"
    text = TWO_HINGE_ARM
    for el in (f'<joint name="{locked}"', f'<motor joint="{locked}"'):
        start = text.index(el)
        text = text[:start] + text[text.index("/>", start) + 2:]
    ref_path.write_text(text)
    ref = mujoco.MjModel.from_xml_string(text)
    assert ref.njnt == 2
    assert kinematics_error(robot, ref, random_configurations(robot, 10)) < 1e-12
    # The locked read is the reference file's robot (notes aside), whose to_mjcf follows
    # MuJoCo's compile of that file over 300 steps of random torques.
    assert robot.replace(tags={}) == from_mjcf(ref_path).replace(tags={})
    assert trajectory_error(ref_path) < 1e-9
