"""MJCF writer: compiles, names, parameters and kinematics checked against MuJoCo C.

The sample robots (a planar reacher, a 3-D arm with alternating axes, a floating-base
quadruped) are built from the model directly in :mod:`robots.samples`.
"""

from __future__ import annotations

import json
import re

import mujoco
import numpy as np
import pytest

from robots.mjcf import custom_numeric, custom_text, to_mjcf
from robots.model import (
    Actuator,
    Robot,
    axis_angle_quat,
    forward_kinematics,
    quat_to_mat,
)
from robots.samples import SAMPLES, planar_reacher, quadruped, spatial_arm


def compile_mjcf(xml: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(xml)


def mujoco_frames(model: mujoco.MjModel, robot: Robot, q: np.ndarray) -> dict:
    """MuJoCo's world poses of every link body and tip site at hinge angles q."""
    data = mujoco.MjData(model)
    off = 7 if robot.base.floating else 0
    data.qpos[off:] = q
    mujoco.mj_kinematics(model, data)
    out = {}
    for link in robot.links:
        b = data.body(link.name)
        out[link.name] = (b.xpos.copy(), b.xmat.reshape(3, 3).copy())
    for limb in robot.limbs:
        s = data.site(limb.tip_site)
        out[limb.tip_site] = (s.xpos.copy(), s.xmat.reshape(3, 3).copy())
    return out


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_compiles_with_conventional_names_and_order(name):
    robot = SAMPLES[name]()
    model = compile_mjcf(to_mjcf(robot))
    off = 7 if robot.base.floating else 0
    base = "torso" if robot.base.floating else "base"
    assert model.nq == off + robot.dof and model.nu == robot.nu
    assert model.body(base).id == 1
    if robot.base.floating:
        assert model.joint("root").type == mujoco.mjtJoint.mjJNT_FREE
    else:
        assert model.body(base).jntnum == 0
    # Joint and actuator order follows Robot.links.
    for k, link in enumerate(robot.links):
        j = model.joint(f"{link.name}_joint")
        assert j.type == mujoco.mjtJoint.mjJNT_HINGE
        assert j.qposadr[0] == off + k
        assert model.body(link.name).id == j.bodyid[0]
        assert model.geom(f"{link.name}_geom").bodyid[0] == model.body(link.name).id
    motors = [lk.name for lk in robot.links if lk.actuator is not None]
    for a, lname in enumerate(motors):
        assert model.actuator(f"{lname}_motor").id == a
        assert model.actuator_trnid[a, 0] == model.joint(f"{lname}_joint").id
    for limb in robot.limbs:
        assert model.site(limb.tip_site).bodyid[0] == model.body(limb.links[-1].name).id


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_parameters_reach_mujoco(name):
    robot = SAMPLES[name]()
    model = compile_mjcf(to_mjcf(robot))
    o = robot.options
    assert model.opt.timestep == o.timestep
    integ = {"RK4": mujoco.mjtIntegrator.mjINT_RK4, "Euler": mujoco.mjtIntegrator.mjINT_EULER}
    assert model.opt.integrator == integ[o.integrator]
    np.testing.assert_array_equal(model.opt.gravity, o.gravity)
    assert model.opt.disableflags == 0
    for link in robot.links:
        j = model.joint(f"{link.name}_joint")
        np.testing.assert_allclose(j.axis, link.joint.axis, rtol=0, atol=1e-15)
        assert bool(j.limited[0]) == link.joint.limited
        if link.joint.limited:
            np.testing.assert_array_equal(j.range, link.joint.range)
        assert model.dof_damping[j.dofadr[0]] == link.joint.damping
        assert model.dof_frictionloss[j.dofadr[0]] == link.joint.frictionloss
        assert model.dof_armature[j.dofadr[0]] == link.joint.armature
        g = model.geom(f"{link.name}_geom")
        assert g.type == mujoco.mjtGeom.mjGEOM_CAPSULE and g.size[0] == link.radius
        np.testing.assert_allclose(2 * g.size[1], link.length, rtol=1e-14)
        if link.actuator is not None:
            a = model.actuator(f"{link.name}_motor")
            assert a.gear[0] == link.actuator.gear and bool(a.ctrllimited[0])
            np.testing.assert_array_equal(a.ctrlrange, link.actuator.ctrlrange)
            assert a.gaintype == mujoco.mjtGain.mjGAIN_FIXED and a.gainprm[0] == 1.0
            assert a.biastype == mujoco.mjtBias.mjBIAS_NONE
    # Metadata in <custom>.
    assert custom_numeric(model, "casnet_frame_skip").tolist() == [o.frame_skip]
    assert custom_text(model, "casnet_family") == robot.family
    assert json.loads(custom_text(model, "casnet_tags")) == robot.tags
    assert custom_text(model, "casnet_split") == robot.split


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_forward_kinematics_matches_mujoco(name):
    robot = SAMPLES[name]()
    model = compile_mjcf(to_mjcf(robot))
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(-2.0, 2.0, robot.dof)
        ours = forward_kinematics(robot, q)
        ref = mujoco_frames(model, robot, q)
        for key, (p, r) in ref.items():
            np.testing.assert_allclose(ours[key][0], p, rtol=0, atol=1e-12, err_msg=key)
            np.testing.assert_allclose(ours[key][1], r, rtol=0, atol=1e-12, err_msg=key)


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_explicit_inertia_equals_mujoco_capsule_inference(name):
    """Strip the explicit <inertial> of every link and let MuJoCo infer it from the capsule
    geom at the link's density: masses, centres and full tensors (off-diagonal order included,
    the arm's skewed links have all three products of inertia) must agree."""
    robot = SAMPLES[name]()
    xml = to_mjcf(robot)
    model = compile_mjcf(xml)
    inferred = xml.replace('inertiafromgeom="false"', 'inertiafromgeom="true"')
    for link in robot.links:
        body_start = inferred.index(f'<body name="{link.name}"')
        head, tail = inferred[:body_start], inferred[body_start:]
        tail = re.sub(r"<inertial [^>]*/>", "", tail, count=1)
        tail = tail.replace(
            f'name="{link.name}_geom" ', f'name="{link.name}_geom" density="{link.density!r}" ', 1
        )
        inferred = head + tail
    assert inferred.count("<inertial") == (1 if robot.base.inertial is not None else 0)
    ref = compile_mjcf(inferred)
    for link in robot.links:
        mine, theirs = model.body(link.name), ref.body(link.name)
        np.testing.assert_allclose(mine.mass, theirs.mass, rtol=1e-12)
        np.testing.assert_allclose(mine.ipos, theirs.ipos, rtol=0, atol=1e-14)
        full_mine = _full_inertia(mine)
        full_ref = _full_inertia(theirs)
        np.testing.assert_allclose(full_mine, full_ref, rtol=0, atol=1e-12 * np.abs(full_ref).max())
    if name == "arm":  # the test would not see a swapped ixy/ixz/iyz order without these
        for seg in ("seg1", "seg2", "seg4"):
            assert np.abs(_full_inertia(model.body(seg))[[0, 0, 1], [1, 2, 2]]).max() > 1e-6


def _full_inertia(body) -> np.ndarray:
    r = quat_to_mat(body.iquat)
    return r @ np.diag(body.inertia) @ r.T


def test_disable_flags():
    robot = spatial_arm()
    model = compile_mjcf(to_mjcf(robot, disable=("limit", "frictionloss")))
    bits = mujoco.mjtDisableBit
    assert model.opt.disableflags == int(bits.mjDSBL_LIMIT) | int(bits.mjDSBL_FRICTIONLOSS)
    with pytest.raises(ValueError, match="unknown MJCF option flag 'limits'"):
        to_mjcf(robot, disable=("limits",))


def test_no_contacts_without_ground_even_when_links_overlap():
    robot = planar_reacher(4)
    model = compile_mjcf(to_mjcf(robot))
    data = mujoco.MjData(model)
    data.qpos[:] = [0.0, 2.9, 2.9, 2.9]  # folds the chain back onto itself
    mujoco.mj_forward(model, data)
    assert data.ncon == 0
    # Positive control: with contacts allowed the same pose does collide.
    colliding = to_mjcf(robot).replace('contype="0" conaffinity="0"', 'contype="1" conaffinity="1"')
    model2 = compile_mjcf(colliding)
    data2 = mujoco.MjData(model2)
    data2.qpos[:] = data.qpos
    mujoco.mj_forward(model2, data2)
    assert data2.ncon > 0


def test_crawler_touches_floor_only():
    robot = quadruped()
    model = compile_mjcf(to_mjcf(robot))
    data = mujoco.MjData(model)
    floor = model.geom("floor").id
    # Fold the legs inward so that they cross below the torso, then let it fall.
    seen = 0
    for _ in range(150):
        data.ctrl[:] = 1.0
        mujoco.mj_step(model, data)
        for c in data.contact[: data.ncon]:
            assert floor in (c.geom1, c.geom2), (c.geom1, c.geom2)
            seen += 1
    assert seen > 0


def test_writer_rejects_tags_that_are_not_json():
    robot = planar_reacher().replace(tags={"f": object()})
    with pytest.raises(ValueError, match="JSON"):
        to_mjcf(robot)


# --- reading back what the writer wrote ------------------------------------------------------


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_read_write_round_trip(name, tmp_path):
    from robots.io import robot_differences
    from robots.mjcf_reader import from_mjcf

    robot = SAMPLES[name]()
    path = tmp_path / "robot.xml"
    path.write_text(to_mjcf(robot))
    back = from_mjcf(path)
    assert robot_differences(robot, back, split_quats=True) == []
    # What a file stores exactly comes back exactly.
    assert (back.name, back.family, back.split, back.options) == (
        robot.name, robot.family, robot.split, robot.options)
    assert back.tags == json.loads(json.dumps(robot.tags))
    for a, b in zip(robot.links, back.links, strict=True):
        assert (a.name, a.joint.range, a.joint.damping, a.joint.frictionloss) == (
            b.name, b.joint.range, b.joint.damping, b.joint.frictionloss)
        assert a.actuator == b.actuator and a.radius == b.radius
        assert b.inertial is not None  # readers return explicit mass properties
    for a, b in zip(robot.limbs, back.limbs, strict=True):
        assert a.name == b.name and a.base_pos == b.base_pos
        # The "<limb>_mount" site restores the split of the first body's orientation.
        np.testing.assert_allclose(quat_to_mat(a.base_quat), quat_to_mat(b.base_quat), atol=1e-15)


def test_without_mount_site_the_orientation_goes_to_the_first_link(tmp_path):
    from robots.io import robot_differences
    from robots.mjcf_reader import from_mjcf

    robot = quadruped()
    xml = re.sub(r'\s*<site name="leg\d_mount"[^>]*/>', "", to_mjcf(robot))
    path = tmp_path / "robot.xml"
    path.write_text(xml)
    back = from_mjcf(path)
    assert all(lb.base_quat == (1.0, 0.0, 0.0, 0.0) for lb in back.limbs)
    assert robot_differences(robot, back) == []  # the composed orientation is the same
    assert robot_differences(robot, back, split_quats=True) != []


@pytest.mark.parametrize(
    "change",
    [
        "name", "family", "split", "tags", "timestep", "frame_skip", "gravity", "ground",
        "base_pos", "limb_name", "base_pos_limb", "tip_offset", "length", "direction", "quat",
        "radius", "axis", "range", "unlimited", "damping", "frictionloss", "armature", "gear",
        "ctrlrange", "passive", "density", "link_count",
    ],
)
def test_robot_differences_sees_every_field(change):
    """The comparison the round-trip tests rely on notices a change in each field."""
    import dataclasses as dc

    from robots.io import robot_differences

    robot = spatial_arm()
    limb = robot.limbs[0]
    lk = limb.links[2]

    def with_link(**kw):
        links = limb.links[:2] + (dc.replace(lk, **kw),) + limb.links[3:]
        return robot.replace(limbs=(dc.replace(limb, links=links),))

    def with_joint(**kw):
        return with_link(joint=dc.replace(lk.joint, **kw))

    changed = {
        "name": lambda: robot.replace(name="other"),
        "family": lambda: robot.replace(family="custom"),
        "split": lambda: robot.replace(split="train"),
        "tags": lambda: robot.replace(tags={"a": 1}),
        "timestep": lambda: robot.replace(options=dc.replace(robot.options, timestep=0.0051)),
        "frame_skip": lambda: robot.replace(options=dc.replace(robot.options, frame_skip=2)),
        "gravity": lambda: robot.replace(options=dc.replace(robot.options, gravity=(0, 0, -1))),
        "ground": lambda: robot.replace(options=dc.replace(robot.options, ground=True)),
        "base_pos": lambda: robot.replace(base=dc.replace(robot.base, pos=(0.1, -0.2, 0.31))),
        "limb_name": lambda: robot.replace(limbs=(dc.replace(limb, name="hand"),)),
        "base_pos_limb": lambda: robot.replace(limbs=(dc.replace(limb, base_pos=(0, 0, 0.11)),)),
        "tip_offset": lambda: robot.replace(limbs=(dc.replace(limb, tip_offset=0.021),)),
        "length": lambda: with_link(length=lk.length * (1 + 1e-7)),
        "direction": lambda: with_link(direction=(0.8, 0.6, 0.0)),
        "quat": lambda: with_link(quat=axis_angle_quat((0, 0, 1), 1e-6)),
        "radius": lambda: with_link(radius=0.031),
        "axis": lambda: with_joint(axis=(0.0, 0.0, 1.0)),
        "range": lambda: with_joint(range=(lk.joint.range[0], 1.4)),
        "unlimited": lambda: with_joint(range=None),
        "damping": lambda: with_joint(damping=lk.joint.damping + 1e-6),
        "frictionloss": lambda: with_joint(frictionloss=lk.joint.frictionloss * 1.01),
        "armature": lambda: with_joint(armature=0.3),
        "gear": lambda: with_link(actuator=Actuator(gear=1.0, ctrlrange=lk.actuator.ctrlrange)),
        "ctrlrange": lambda: with_link(actuator=Actuator(lk.actuator.gear, (-1.0, 1.0))),
        "passive": lambda: with_link(actuator=None),
        "density": lambda: with_link(density=lk.density * 1.001),
        "link_count": lambda: robot.replace(limbs=(dc.replace(limb, links=limb.links[:4]),)),
    }[change]()
    assert robot_differences(robot, robot) == []
    assert robot_differences(robot, changed) != []
