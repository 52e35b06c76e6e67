"""Forward kinematics and cascade features, checked against MuJoCo C on the same states
(models compiled from the MJCF writer, an independent path from the URDF the chains use) and
against values assembled by hand from the robot model."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch

from kinematics.chains import (
    FamilyKinematics,
    chain_from_file,
    quat_to_rotmat,
    robot_chain,
    rotmat_to_quat,
)
from kinematics.features import (
    FEATURE_SETS,
    FeatureSet,
    ObsBuilder,
    check_limb_order,
)
from robots import registry
from robots.mjcf import to_mjcf
from robots.model import Limb, Robot

TOL = 1e-5  # m, the acceptance tolerance between our kinematics and MuJoCo's

ROBOTS = [
    "Reacher-v10",
    "Reacher-v21",
    "Reacher-v52",
    "Reacher-v62",
    "Manipulator-v5-00",
    "Manipulator-v6-81",
    "Manipulator-v7-03",
    "Quadruped-v11",
    "Quadruped-v53",
    "Hexapod-v14",
    "Hexapod-v55",
]


def _mj(robot: Robot):
    m = mujoco.MjModel.from_xml_string(to_mjcf(robot))
    return m, mujoco.MjData(m)


def _random_states(robots, wr, rng, nq_max):
    """Random padded qpos with a non-trivial torso pose for floating robots, and the MuJoCo
    data evaluated at each state."""
    qpos = np.zeros((len(wr), nq_max))
    datas = []
    for w, ri in enumerate(wr):
        r = robots[ri]
        m, d = _mj(r)
        q = rng.uniform(-2.5, 2.5, m.nq)
        if r.base.floating:
            q[:3] = rng.normal(size=3)
            quat = rng.normal(size=4)
            q[3:7] = quat / np.linalg.norm(quat)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        qpos[w, : m.nq] = q
        datas.append((r, m, d))
    return qpos, datas


def _body(m, name):
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)


def _site(m, name):
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)


@pytest.fixture(scope="module")
def family():
    robots = [registry.get(n) for n in ROBOTS]
    wr = [i for i in range(len(robots)) for _ in range(2)]
    nq_max = max(r.dof + (7 if r.base.floating else 0) for r in robots)
    return robots, wr, nq_max


@pytest.mark.parametrize("method", ["compiled", "pk"])
def test_fk_matches_mujoco_bodies_and_sites(family, method):
    robots, wr, nq_max = family
    rng = np.random.default_rng(0)
    qpos, datas = _random_states(robots, wr, rng, nq_max)
    kin = FamilyKinematics(robots, wr, dtype=torch.float64)
    fn = kin.forward if method == "compiled" else kin.forward_pk
    res = fn(torch.tensor(qpos))
    worst = 0.0
    for w, (r, m, d) in enumerate(datas):
        for li, limb in enumerate(r.limbs):
            for ki, lk in enumerate(limb.links):
                b = _body(m, lk.name)
                worst = max(worst, np.abs(res.link_pos[w, li, ki].numpy() - d.xpos[b]).max())
                rot = res.link_rot[w, li, ki].numpy().reshape(-1)
                assert np.abs(rot - d.xmat[b]).max() < 1e-5
                # Link end: the next body's origin, or Link.end mapped by MuJoCo's frame.
                end_ref = d.xpos[b] + d.xmat[b].reshape(3, 3) @ lk.end
                if ki + 1 < limb.dof:
                    assert np.allclose(end_ref, d.xpos[_body(m, limb.links[ki + 1].name)],
                                       atol=1e-9)
                worst = max(worst, np.abs(res.link_end[w, li, ki].numpy() - end_ref).max())
            s = _site(m, limb.tip_site)
            worst = max(worst, np.abs(res.tip_pos[w, li].numpy() - d.site_xpos[s]).max())
        # padding stays zero
        assert np.all(res.link_pos[w, r.n_legs:].numpy() == 0)
        for li, limb in enumerate(r.limbs):
            assert np.all(res.link_pos[w, li, limb.dof:].numpy() == 0)
    assert worst < TOL, worst


def test_fk_float32_within_tolerance_and_world_subset(family):
    robots, wr, nq_max = family
    rng = np.random.default_rng(1)
    qpos, datas = _random_states(robots, wr, rng, nq_max)
    kin = FamilyKinematics(robots, wr, dtype=torch.float32)
    sel = torch.tensor([1, 4, 15, 20])
    res = kin.forward(torch.tensor(qpos)[sel], worlds=sel)
    for i, w in enumerate(sel.tolist()):
        r, m, d = datas[w]
        for li, limb in enumerate(r.limbs):
            s = _site(m, limb.tip_site)
            assert np.abs(res.tip_pos[i, li].numpy() - d.site_xpos[s]).max() < TOL


def test_chain_joint_order_and_cache():
    r = registry.get("Hexapod-v53")
    c1 = robot_chain(r)
    c2 = robot_chain(r)
    assert c1 is c2
    assert c1.get_joint_parameter_names() == [f"{lk.name}_joint" for lk in r.links]


def test_quaternion_round_trip():
    rng = np.random.default_rng(3)
    q = torch.tensor(rng.normal(size=(64, 4)))
    q = q / q.norm(dim=-1, keepdim=True)
    q = torch.where(q[:, :1] < 0, -q, q)
    m = quat_to_rotmat(q)
    ref = np.stack([_quat_mat(x) for x in q.numpy()])
    assert np.abs(m.numpy() - ref).max() < 1e-12
    assert torch.allclose(rotmat_to_quat(m), q, atol=1e-10)


def _quat_mat(q):
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, q)
    return out.reshape(3, 3)


def _base_frame(d, m, r, p):
    """World point p in the robot's base frame (MuJoCo's torso/base body)."""
    b = _body(m, "torso" if r.base.floating else "base")
    return d.xmat[b].reshape(3, 3).T @ (p - d.xpos[b])


@pytest.mark.parametrize("features", ["paper", "rich"])
def test_features_match_mujoco_and_model(family, features):
    robots, wr, nq_max = family
    rng = np.random.default_rng(2)
    qpos, datas = _random_states(robots, wr, rng, nq_max)
    nv_max = max(r.dof + (6 if r.base.floating else 0) for r in robots)
    qvel = rng.normal(size=(len(wr), nv_max))
    for fam in ("reacher", "manipulator", "crawler"):
        idx = [i for i, r in enumerate(robots) if r.family == fam]
        rs = [robots[i] for i in idx]
        sub_wr = [idx.index(ri) for ri in wr if ri in idx]
        rows = [w for w, ri in enumerate(wr) if ri in idx]
        b = ObsBuilder(rs, sub_wr, features, dtype=torch.float64)
        fs = b.features
        g = b.goal_dim
        goal = torch.tensor(rng.normal(size=(len(rows), g))) if g else None
        obs = b.build(torch.tensor(qpos[rows]), torch.tensor(qvel[rows]), goal=goal)
        # The same observation from the simulator's tip sites (MuJoCo's site_xpos here)
        sites = torch.zeros(len(rows), b.max_limbs, 3, dtype=torch.float64)
        for i, w in enumerate(rows):
            r, m, d = datas[w]
            for li, limb in enumerate(r.limbs):
                sites[i, li] = torch.tensor(d.site_xpos[_site(m, limb.tip_site)])
        obs_sites = b.build(torch.tensor(qpos[rows]), torch.tensor(qvel[rows]), goal=goal,
                            site_xpos=sites)
        for f in ("link", "limb", "external"):
            assert torch.allclose(getattr(obs_sites, f), getattr(obs, f), atol=TOL), f
        assert obs.link.shape == (len(rows), b.max_limbs, b.max_links, fs.link_dim())
        assert obs.depth == fs.depth
        for i, w in enumerate(rows):
            r, m, d = datas[w]
            assert obs.n_limbs[i] == r.n_legs
            off_q, off_v = (7, 6) if r.base.floating else (0, 0)
            j = 0
            for li, limb in enumerate(r.limbs):
                assert obs.n_links[i, li] == limb.dof
                for ki, lk in enumerate(limb.links):
                    want = _link_row(fs, r, m, d, lk, li, ki, limb,
                                     qpos[w, off_q + j], qvel[w, off_v + j])
                    assert np.allclose(obs.link[i, li, ki].numpy(), want, atol=TOL), (
                        r.name, lk.name, obs.link[i, li, ki].numpy(), want)
                    j += 1
                assert np.all(obs.link[i, li, limb.dof:].numpy() == 0)
                want_limb = []
                com = np.asarray(r.base.inertial.com) if r.base.inertial else np.zeros(3)
                for n in fs.limb:
                    if n == "base_loc":
                        want_limb.extend((np.asarray(limb.base_pos) - com)[:2])
                    elif n == "tip":
                        want_limb.extend(_base_frame(d, m, r, d.site_xpos[_site(m,
                                                                             limb.tip_site)]))
                assert np.allclose(obs.limb[i, li].numpy(), want_limb, atol=TOL)
            assert np.all(obs.link[i, r.n_legs:].numpy() == 0)
            want_ext = []
            tip = d.site_xpos[_site(m, r.limbs[0].tip_site)][:g] if g else None
            for n in fs.external:
                if n == "goal":
                    want_ext.extend(goal[i].numpy())
                elif n == "fingertip":
                    want_ext.extend(tip)
                elif n == "goal_delta":
                    want_ext.extend(goal[i].numpy() - tip)
                elif n == "torso_height":
                    want_ext.append(qpos[w, 2])
                elif n == "torso_quat":
                    want_ext.extend(qpos[w, 3:7])
                elif n == "torso_linvel":
                    want_ext.extend(qvel[w, :3])
                elif n == "torso_angvel":
                    want_ext.extend(qvel[w, 3:6])
            assert np.allclose(obs.external[i].numpy(), want_ext, atol=TOL)


def _link_row(fs, r, m, d, lk, li, ki, limb, q, v):
    row = []
    jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{lk.name}_joint")
    for n in fs.link:
        if n == "qpos":
            row.append(q)
        elif n == "qvel":
            row.append(v)
        elif n == "sincos":
            row.extend([math.sin(q), math.cos(q)])
        elif n == "length":
            row.append(lk.length)
        elif n == "range":
            row.extend(m.jnt_range[jid] if m.jnt_limited[jid] else (-math.pi, math.pi))
        elif n == "axis":
            row.extend(_axis_at_zero(r, lk.name))
        elif n == "damping_norm":
            row.append(m.dof_damping[m.jnt_dofadr[jid]] / 30.0)
        elif n == "frictionloss_norm":
            row.append(m.dof_frictionloss[m.jnt_dofadr[jid]] / 10.0)
        elif n == "gear_norm":
            aid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{lk.name}_motor")
            row.append(m.actuator_gear[aid, 0] / 80.0)
        elif n == "link_end":
            b = _body(m, lk.name)
            end = d.xpos[b] + d.xmat[b].reshape(3, 3) @ lk.end
            row.extend(_base_frame(d, m, r, end))
        else:
            raise AssertionError(f"test does not know feature {n}")
    return np.asarray(row)


_AXES: dict[str, dict[str, np.ndarray]] = {}


def _axis_at_zero(r: Robot, link_name: str) -> np.ndarray:
    """MuJoCo's joint axis (xaxis) at q = 0 with the base at the identity pose."""
    if r.name not in _AXES:
        m, d = _mj(r)
        d.qpos[:] = 0
        if r.base.floating:
            d.qpos[3] = 1.0
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        _AXES[r.name] = {
            lk.name: d.xaxis[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT,
                                               f"{lk.name}_joint")].copy()
            for lk in r.links
        }
    return _AXES[r.name][link_name]


def test_paper_feature_sets_are_the_papers():
    assert FEATURE_SETS["reacher"]["paper"].link == ("qpos", "qvel", "length")
    assert FEATURE_SETS["reacher"]["paper"].external == ("goal",)
    c = FEATURE_SETS["crawler"]["paper"]
    assert c.link == ("length", "range", "axis", "qpos") and c.link_dim() == 7
    assert c.limb == ("base_loc",) and c.depth == 2
    mp = FEATURE_SETS["manipulator"]["paper"]
    assert mp.link_dim() == 9 and mp.external[0] == "goal"


def test_flatten_layout_by_hand():
    rs = [registry.get("Quadruped-v11"), registry.get("Hexapod-v14")]
    b = ObsBuilder(rs, [0, 1], "paper", dtype=torch.float64)
    rng = np.random.default_rng(5)
    qpos = torch.tensor(rng.normal(size=(2, 7 + rs[1].dof)))
    qvel = torch.tensor(rng.normal(size=(2, 6 + rs[1].dof)))
    obs = b.build(qpos, qvel)
    flat = b.flatten(obs)
    for w, r in enumerate(rs):
        want = list(obs.external[w].numpy())
        for li, limb in enumerate(r.limbs):
            want.extend(obs.limb[w, li].numpy())
            for ki in range(limb.dof):
                want.extend(obs.link[w, li, ki].numpy())
        assert int(b.flat_dim[w]) == len(want)
        assert np.array_equal(flat[w, : len(want)].numpy(), np.asarray(want))
        assert np.all(flat[w, len(want):].numpy() == 0)


def test_limb_order_rule():
    for name in registry.names(family="crawler"):
        assert check_limb_order(registry.get(name)), name
    r = registry.get("Quadruped-v10")
    # counter-clockwise: leg1, leg4, leg3, leg2
    ccw = r.replace(limbs=(r.limbs[0], r.limbs[3], r.limbs[2], r.limbs[1]))
    assert not check_limb_order(ccw)
    with pytest.raises(ValueError, match="clockwise"):
        ObsBuilder([ccw], [0])
    # any rotation of a clockwise order is clockwise (the family picks the first leg)
    rot = r.replace(limbs=r.limbs[1:] + r.limbs[:1])
    assert check_limb_order(rot)


def test_relabel_rewrites_goal_columns():
    r = registry.get("Manipulator-v5-00")
    b = ObsBuilder([r], [0], "rich", dtype=torch.float64)
    q = torch.tensor([[0.1, -0.2, 0.3, 0.4, -0.5]])
    goal = torch.tensor([[0.3, 0.2, 0.5]])
    obs = b.build(q, torch.zeros(1, 5), goal=goal)
    new = torch.tensor([[-0.1, 0.4, 0.2]])
    re = b.relabel(obs, new)
    direct = b.build(q, torch.zeros(1, 5), goal=new)
    assert torch.allclose(re.external, direct.external)
    assert torch.equal(re.link, obs.link)


def test_bad_inputs_are_named():
    r = registry.get("Reacher-v21")
    with pytest.raises(ValueError, match="unknown link feature 'foo'"):
        FeatureSet(link=("foo",))
    with pytest.raises(KeyError, match="no feature set 'nope'"):
        ObsBuilder([r], [0], "nope")
    b = ObsBuilder([r], [0])
    with pytest.raises(ValueError, match=r"goal must have shape \(1, 2\)"):
        b.build(torch.zeros(1, 2), torch.zeros(1, 2))
    passive = r.replace(limbs=(Limb("arm", (r.links[0].__class__(
        name="l0", length=0.1, actuator=None),)),))
    with pytest.raises(ValueError, match="passive joint"):
        ObsBuilder([passive], [0])


USER_ARM = """
<mujoco model="user_arm">
  <compiler angle="degree"/>
  <worldbody>
    <body name="base" pos="0.1 -0.2 0.3">
      <geom type="sphere" size="0.05"/>
      <body name="shoulder" euler="0 0 30">
        <joint name="j0" type="hinge" axis="0 0 1"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.25" size="0.03"/>
        <body name="upper" pos="0 0 0.25" euler="0 -90 0">
          <joint name="j1" type="hinge" axis="0 1 0" range="-90 90"/>
          <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03"/>
          <body name="fore" pos="0.3 0 0" axisangle="1 0 0 20">
            <joint name="j2" type="hinge" axis="0 1 0" range="-120 120"/>
            <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.025"/>
            <site name="arm_tip" pos="0.23 0 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="j0" gear="10" ctrlrange="-1 1"/>
    <motor joint="j1" gear="10" ctrlrange="-1 1"/>
    <motor joint="j2" gear="10" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
"""


def test_user_mjcf_robot_goes_through_the_model_and_urdf(tmp_path):
    path = tmp_path / "user_arm.xml"
    path.write_text(USER_ARM)
    robot, chain = chain_from_file(path)
    assert chain.get_joint_parameter_names() == [lk.joint_name for lk in robot.links]
    m = mujoco.MjModel.from_xml_string(USER_ARM)  # the user's own file, not our writer's
    d = mujoco.MjData(m)
    kin = FamilyKinematics([robot], [0, 0, 0], dtype=torch.float64)
    rng = np.random.default_rng(8)
    q = rng.uniform(-1.5, 1.5, (3, 3))
    res = kin.forward(torch.tensor(q))
    for w in range(3):
        d.qpos[:] = q[w]
        mujoco.mj_kinematics(m, d)
        tip = d.site_xpos[_site(m, "arm_tip")]
        assert np.abs(res.tip_pos[w, 0].numpy() - tip).max() < TOL
        for ki, body in enumerate(["shoulder", "upper", "fore"]):
            assert np.abs(res.link_pos[w, 0, ki].numpy() - d.xpos[_body(m, body)]).max() < TOL
