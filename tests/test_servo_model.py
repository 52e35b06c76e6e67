"""Joint springs, joint actuator-force limits and servo actuators in the model, the MJCF
writer and the MJCF reader.

References: MuJoCo's compile of the written MJCF (its ``jnt_stiffness``, ``qpos_spring``,
``jnt_actfrcrange``, ``actuator_gainprm``/``biasprm``/``forcerange``) and MuJoCo's own
actuator force (``actuator_force``, ``qfrc_actuator``, ``qfrc_spring``) at a random state,
against the formula :class:`robots.model.Actuator` documents.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from robots.mjcf import to_mjcf
from robots.mjcf_reader import from_mjcf
from robots.model import Actuator, Joint, ValidationError
from robots.samples import servo_arm, servo_quadruped
from robots.xmlsafe import RobotFileError


def model_force(robot, q, qd, ctrl) -> np.ndarray:
    """Generalised actuator + spring force of each hinge by the model's documented formula."""
    out = np.zeros(robot.dof)
    u_i = 0
    for i, lk in enumerate(robot.links):
        f = 0.0
        a = lk.actuator
        if a is not None:
            u = min(max(ctrl[u_i], a.ctrlrange[0]), a.ctrlrange[1])
            u_i += 1
            gain, b = a.gain_bias()
            s = gain * u + b[0] + b[1] * a.gear * q[i] + b[2] * a.gear * qd[i]
            if a.forcerange is not None:
                s = min(max(s, a.forcerange[0]), a.forcerange[1])
            f = a.gear * s
        if lk.joint.actuatorfrcrange is not None:
            f = min(max(f, lk.joint.actuatorfrcrange[0]), lk.joint.actuatorfrcrange[1])
        out[i] = f - lk.joint.stiffness * (q[i] - lk.joint.springref)
    return out


@pytest.mark.parametrize("make", [servo_arm, servo_quadruped])
def test_written_mjcf_gives_mujoco_the_documented_forces(make):
    robot = make()
    m = mujoco.MjModel.from_xml_string(to_mjcf(robot))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    q0, v0 = (7, 6) if robot.base.floating else (0, 0)
    for _ in range(5):
        d.qpos[q0:] = rng.uniform(-1.0, 1.0, robot.dof)
        d.qvel[v0:] = rng.normal(0.0, 3.0, robot.dof)
        d.ctrl[:] = rng.uniform(-5.0, 5.0, m.nu)
        mujoco.mj_forward(m, d)
        ours = model_force(robot, d.qpos[q0:], d.qvel[v0:], d.ctrl)
        theirs = d.qfrc_actuator[v0:] + d.qfrc_spring[v0:]
        np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=1e-12)
    kinds = {lk.actuator.kind for lk in robot.links if lk.actuator is not None}
    assert kinds == {"motor", "position", "velocity", "general"}


def test_mjcf_round_trip_keeps_springs_limits_and_servos(tmp_path):
    for robot in (servo_arm(), servo_arm("Euler", planar=True), servo_quadruped()):
        path = tmp_path / f"{robot.name}.xml"
        path.write_text(to_mjcf(robot))
        back = from_mjcf(path)
        assert [lk.joint for lk in back.links] == [lk.joint for lk in robot.links]
        assert [lk.actuator for lk in back.links] == [lk.actuator for lk in robot.links]


def _arm_xml(joint_attrs: str = "", actuator: str = "") -> str:
    return f"""<mujoco model="a">
  <compiler angle="radian"/>
  <worldbody>
    <body name="base">
      <body name="l1">
        <joint name="j1" type="hinge" axis="0 0 1" {joint_attrs}/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03"/>
      </body>
    </body>
  </worldbody>
  <actuator>{actuator}</actuator>
</mujoco>
"""


def test_reader_maps_vendor_style_actuators(tmp_path):
    cases = [
        # menagerie style: general with gain and bias of a PD servo
        ('<general joint="j1" gainprm="4500" biasprm="0 -4500 -450" biastype="affine" '
         'ctrlrange="-2 2" forcerange="-87 87"/>',
         Actuator(gear=1.0, ctrlrange=(-2.0, 2.0), kind="position", kp=4500.0, kv=450.0,
                  forcerange=(-87.0, 87.0))),
        # a position servo without kv
        ('<position joint="j1" kp="30" ctrlrange="-1 1"/>',
         Actuator(ctrlrange=(-1.0, 1.0), kind="position", kp=30.0)),
        ('<velocity joint="j1" kv="4" gear="2" ctrlrange="-3 3"/>',
         Actuator(gear=2.0, ctrlrange=(-3.0, 3.0), kind="velocity", kv=4.0)),
        # a negative gear: the same forces with a positive one
        ('<general joint="j1" gear="-2" gainprm="3" biastype="affine" biasprm="1 -5 -1" '
         'ctrlrange="-1 1" forcerange="-4 6"/>',
         Actuator(gear=2.0, ctrlrange=(-1.0, 1.0), kind="general", gain=-3.0,
                  bias=(-1.0, -5.0, -1.0), forcerange=(-6.0, 4.0))),
        # a motor with a gain keeps folding the gain into the gear
        ('<general joint="j1" gainprm="5" ctrlrange="-1 1"/>',
         Actuator(gear=5.0, ctrlrange=(-1.0, 1.0))),
    ]
    for xml, want in cases:
        path = tmp_path / "a.xml"
        path.write_text(_arm_xml('stiffness="7" springref="0.2" actuatorfrcrange="-3 4"', xml))
        r = from_mjcf(path)
        assert r.links[0].actuator == want, xml
        assert r.links[0].joint.stiffness == 7.0 and r.links[0].joint.springref == 0.2
        assert r.links[0].joint.actuatorfrcrange == (-3.0, 4.0)
        # same forces as MuJoCo's compile of the original file
        m = mujoco.MjModel.from_xml_path(str(path))
        d = mujoco.MjData(m)
        for q, qd, c in [(0.3, -2.0, 0.7), (-0.8, 1.5, -1.0), (0.1, 0.2, 0.05)]:
            d.qpos[0], d.qvel[0], d.ctrl[0] = q, qd, c
            mujoco.mj_forward(m, d)
            ours = model_force(r, [q], [qd], [c])[0]
            assert ours == pytest.approx(d.qfrc_actuator[0] + d.qfrc_spring[0], abs=1e-12)


@pytest.mark.parametrize("joint_attrs, actuator, message", [
    ("", '<general joint="j1" gaintype="affine" gainprm="1 2 0" ctrlrange="-1 1"/>',
     "only a fixed gain"),
    ("", '<general joint="j1" dyntype="filter" dynprm="0.1" ctrlrange="-1 1"/>',
     "activation dynamics"),
    ('actuatorfrcrange="1 4"', '<motor joint="j1" ctrlrange="-1 1"/>', "must contain 0"),
    ("", '<position joint="j1" kp="3"/>', "control is not limited"),
])
def test_reader_refuses_what_the_model_cannot_simulate(tmp_path, joint_attrs, actuator,
                                                       message):
    path = tmp_path / "a.xml"
    path.write_text(_arm_xml(joint_attrs, actuator))
    with pytest.raises(RobotFileError, match=message):
        from_mjcf(path)


def test_validation_names_the_field():
    bad = [
        (lambda: Actuator(kind="servo"), "kind"),
        (lambda: Actuator(kind="position"), "kp"),  # kp must be > 0
        (lambda: Actuator(kind="velocity", kv=0.0), "kv"),
        (lambda: Actuator(kp=2.0), "kp"),  # a motor has no kp
        (lambda: Actuator(kind="position", kp=1.0, gain=2.0), "gain"),
        (lambda: Actuator(bias=(1.0, 0.0, 0.0)), "bias"),
        (lambda: Actuator(forcerange=(2.0, 1.0)), "forcerange"),
        (lambda: Joint(stiffness=-1.0), "stiffness"),
        (lambda: Joint(springref=math.inf), "springref"),
        (lambda: Joint(actuatorfrcrange=(0.5, 2.0)), "actuatorfrcrange"),
    ]
    for make, field in bad:
        with pytest.raises(ValidationError, match=field):
            make().validate()
    with pytest.raises(ValidationError, match="stiffness"):  # beyond robots.model.LIMITS
        servo_arm().map_links(lambda i, lk: dataclasses.replace(
            lk, joint=dataclasses.replace(lk.joint, stiffness=1e9)) if i == 0 else lk)


def test_torque_limit_of_servos():
    assert Actuator(gear=2.0, ctrlrange=(-1.0, 3.0)).torque_limit == 6.0
    pos = Actuator(gear=2.0, ctrlrange=(-1.0, 3.0), kind="position", kp=10.0)
    assert pos.torque_limit == 60.0  # at q = 0
    assert dataclasses.replace(pos, forcerange=(-5.0, 4.0)).torque_limit == 10.0


def test_urdf_round_trip_keeps_them_in_the_extension_and_notes_say_so(tmp_path):
    from robots.urdf import export_notes, to_urdf
    from robots.urdf_reader import from_urdf

    for robot in (servo_arm(), servo_quadruped()):
        path = tmp_path / f"{robot.name}.urdf"
        path.write_text(to_urdf(robot))
        back = from_urdf(path)
        assert [lk.joint for lk in back.links] == [lk.joint for lk in robot.links]
        assert [lk.actuator for lk in back.links] == [lk.actuator for lk in robot.links]
    notes = export_notes(servo_arm())
    assert len(notes) == 6 and all("casnet extension" in n for n in notes)
    assert any("position actuators" in n and "s0_joint" in n for n in notes)
    assert "dropped" in export_notes(servo_arm(), extension=False)[0]
    assert export_notes(servo_arm().map_links(lambda _, lk: dataclasses.replace(
        lk, joint=Joint(axis=lk.joint.axis), actuator=Actuator()))) == []
