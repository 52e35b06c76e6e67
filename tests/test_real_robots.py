"""Published robot files (tests/data/real, gymnasium's MuJoCo assets) against MuJoCo's compile.

The reference is always MuJoCo itself: its URDF loader for URDF (after removing the meshes that
are not at hand), its MJCF compiler for MJCF (``robots.corpus.mujoco_reference``). Checked:
which files load and which are refused (with file, line and element), kinematics of every link
frame and tool frame within 1e-6 m, ``to_mjcf(read(file))`` simulating like the original over
300 steps (qpos within 1e-6), inertia from geometry against MuJoCo's ``inertiafromgeom``, the
Warp backend and the observation features on arms with zero-length links, and a zero-shot
evaluation of a manipulator policy on imported industrial arms.
"""

from __future__ import annotations

import re
from pathlib import Path

import gymnasium
import mujoco
import numpy as np
import pytest
import torch
from support import trajectory_error

from robots.corpus import (
    joint_ids,
    kinematics_error,
    mujoco_reference,
    random_configurations,
    survey,
)
from robots.io import load_robot
from robots.mjcf import to_mjcf
from robots.model import forward_kinematics
from robots.urdf_reader import from_urdf
from robots.xmlsafe import RobotFileError

REAL = Path(__file__).parent / "data" / "real"
ERD = REAL / "example-robot-data"
DMC = REAL / "dm_control"
GYM = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets"
PANDA_FINGERS = ("panda_finger_joint1", "panda_finger_joint2")

#: Files that load (name -> (DOF, links per limb)).
LOADS = {
    "bolt.urdf": (6, [3, 3]),
    "kinova.urdf": (6, [6]),
    "panda.urdf": (7, [7]),  # its prismatic fingers locked by default
    "solo12.urdf": (12, [3, 3, 3, 3]),
    "ur10_robot.urdf": (6, [6]),
    "ur5_robot.urdf": (6, [6]),
    "xarm7.urdf": (7, [7]),
    "acrobot.xml": (2, [2]),
    "pendulum.xml": (1, [1]),
    "ant.xml": (8, [2, 2, 2, 2]),
    "pusher.xml": (7, [7]),
    "pusher_v5.xml": (7, [7]),
    "reacher.xml": (2, [2]),
}
#: Files refused, with the element the message must name (file:line: <element>: reason).
REFUSED = {
    "half_cheetah.xml": r"half_cheetah\.xml:\d+: <joint name='rootx'>: slide joints",
    "hopper.xml": r"hopper\.xml:\d+: <joint name='rootx'>: slide joints",
    "walker2d.xml": r"walker2d\.xml:\d+: <joint name='rootx'>: slide joints",
    "walker2d_v5.xml": r"walker2d_v5\.xml:\d+: <joint name='rootx'>: slide joints",
    "humanoid.xml": r"humanoid\.xml:\d+: <fixed name='left_hipknee'>: tendons",
    "humanoidstandup.xml": r"humanoidstandup\.xml:\d+: <fixed name='left_hipknee'>: tendons",
    "inverted_pendulum.xml": r"inverted_pendulum\.xml:\d+: <joint name='slider'>: slide",
    "inverted_double_pendulum.xml": r"inverted_double_pendulum\.xml:\d+: <joint "
                                    r"name='slider'>: slide",
    "point.xml": r"point\.xml:\d+: <joint name='ballx'>: slide",
    "swimmer.xml": r"swimmer\.xml:\d+: <option>: fluid forces",
}


@pytest.fixture(scope="module")
def corpus():
    return {Path(e.path).name: e for e in survey([REAL, GYM])}


def test_corpus_loads_or_refuses_with_the_element(corpus):
    assert set(corpus) == set(LOADS) | set(REFUSED)
    for name, (dof, limbs) in LOADS.items():
        e = corpus[name]
        assert e.status == "loads", (name, e.reason)
        assert (e.dof, list(e.limbs)) == (dof, limbs), name
        # Every link frame and chosen tool frame where MuJoCo's compile puts it.
        assert e.kinematics_error is not None and e.kinematics_error < 1e-6, name
        # Exported as MJCF, it compiles to the same body positions as the original; every
        # body, joint and site keeps its name through export (MJCF and URDF) -> read.
        assert e.export_error is not None and e.export_error < 1e-9, name
        assert e.renamed == [], (name, e.renamed)
    for name, pattern in REFUSED.items():
        e = corpus[name]
        assert e.status == "refused", name
        assert re.search(pattern, e.reason), (name, e.reason)


def test_joint_and_body_names_are_the_files_own(corpus):
    """The names the reader keeps are the original file's: each link's joint is MuJoCo's joint
    of that name, moving the body of the link's name (the export keeps them: the test above)."""
    for name in LOADS:
        e = corpus[name]
        robot = load_robot(e.path, **({"strict": False} if name.endswith(".urdf") else {}))
        model = mujoco_reference(e.path, kinematics_only=name.endswith(".urdf"))
        for lk, j in zip(robot.links, joint_ids(robot, model), strict=True):
            assert mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) in (
                lk.joint_name, None), (name, lk.name)
            assert mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY,
                                     model.jnt_bodyid[j]) in (lk.name, None), name


def test_fixed_joints_fuse_tool_frames_and_masses_like_mujoco():
    robot = from_urdf(ERD / "ur5_robot.urdf")
    # The tool flange of the UR description is the end effector, where MuJoCo puts it.
    assert robot.tags["tip_links"] == {"arm": "ee_link"}
    model = mujoco_reference(ERD / "ur5_robot.urdf", balanceinertia=False)
    assert kinematics_error(robot, model, random_configurations(robot, 20, seed=3)) < 1e-9
    # Masses: the fixed links (base, ee_link, tool0) fused into their parents as MuJoCo's
    # fusestatic does; the moving mass equals MuJoCo's.
    first = model.jnt_bodyid[joint_ids(robot, model)[0]]
    moving = model.body_subtreemass[first]
    ours = sum(lk.mass_properties().mass for lk in robot.links)
    assert abs(moving - ours) < 1e-12


def test_panda_loads_with_its_fingers_fixed_and_has_zero_length_links():
    robot = from_urdf(ERD / "panda.urdf", fixed_joints=PANDA_FINGERS)
    assert robot.dof == 7
    assert [lk.length for lk in robot.links].count(0.0) == 2  # joints 1-2 and 5-6 coincide
    assert robot.tags["tip_links"] == {"arm": "panda_hand_tcp"}
    model = mujoco_reference(ERD / "panda.urdf", fixed_joints=PANDA_FINGERS)
    assert kinematics_error(robot, model, random_configurations(robot, 20)) < 1e-9


def test_panda_fingers_are_locked_by_default_as_if_fixed():
    robot = from_urdf(ERD / "panda.urdf")
    for explicit in (from_urdf(ERD / "panda.urdf", lock=PANDA_FINGERS),
                     from_urdf(ERD / "panda.urdf", fixed_joints=PANDA_FINGERS)):
        assert robot.limbs == explicit.limbs and robot.base == explicit.base
    assert any("gripper fingers" in n and "panda_finger_joint1" in n
               for n in robot.tags["import_notes"])
    model = mujoco_reference(ERD / "panda.urdf")  # fingers free at qpos 0 in MuJoCo's compile
    assert kinematics_error(robot, model, random_configurations(robot, 10)) < 1e-9


@pytest.mark.parametrize(
    ("path", "fixed"),
    [
        (ERD / "ur5_robot.urdf", ()),
        (ERD / "ur10_robot.urdf", ()),
        (ERD / "kinova.urdf", ()),
        (ERD / "xarm7.urdf", ()),
        (ERD / "panda.urdf", PANDA_FINGERS),
        (GYM / "reacher.xml", ()),
        (GYM / "pusher.xml", ()),
        (DMC / "acrobot.xml", ()),
        (DMC / "pendulum.xml", ()),
    ],
    ids=lambda x: x.name if isinstance(x, Path) else "",
)
def test_written_mjcf_simulates_like_the_original(path, fixed):
    assert trajectory_error(path, fixed) < 1e-6


def test_scene_objects_and_jointless_bodies(corpus):
    reacher = load_robot(GYM / "reacher.xml")
    assert any("'target'" in n and "scene objects skipped" in n
               for n in reacher.tags["import_notes"])
    pusher = load_robot(GYM / "pusher.xml")
    notes = " ".join(pusher.tags["import_notes"])
    assert "'object', 'goal'" in notes and "'table'" in notes
    ant = load_robot(GYM / "ant.xml")
    assert ant.base.floating and ant.options.ground
    # The hip bodies (no joint) are fused into the torso: its mass is MuJoCo's torso + hips.
    m = mujoco_reference(GYM / "ant.xml")
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
    hips = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in
            ("front_left_leg", "front_right_leg", "back_leg", "right_back_leg")]
    assert abs(ant.base.inertial.mass - m.body_mass[torso] - m.body_mass[hips].sum()) < 1e-12


def test_joint_offset_and_jointless_link_body_match_mujoco(tmp_path):
    xml = """<mujoco model="offsets">
  <worldbody>
    <body name="base">
      <body name="l1" pos="0 0 0.1" euler="0.3 0 0.2">
        <joint name="j1" axis="0 1 0" pos="0 0 0.05" range="-1 1"/>
        <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
        <body name="spacer" pos="0.2 0 0" euler="0 0.5 0">
          <geom type="box" size="0.02 0.02 0.02"/>
          <body name="l2" pos="0.05 0 0">
            <joint name="j2" axis="1 0 1"/>
            <geom type="capsule" fromto="0 0 0 0 0.15 0" size="0.02"/>
            <site name="arm_tip" pos="0 0.17 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator><motor joint="j1" gear="3" ctrlrange="-1 1"/></actuator>
</mujoco>
"""
    path = tmp_path / "offsets.xml"
    path.write_text(xml)
    robot = load_robot(path)
    model = mujoco_reference(path)
    assert kinematics_error(robot, model, random_configurations(robot, 10)) < 1e-12
    data = mujoco.MjData(model)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "arm_tip")
    for q in random_configurations(robot, 5, seed=2):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        assert np.abs(forward_kinematics(robot, q)["arm_tip"][0] - data.site_xpos[site]).max() \
            < 1e-12
    assert trajectory_error(path) < 1e-9


NO_INERTIA = """<robot name="boxes">
  <link name="base"/>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="a"/><axis xyz="0 0 1"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><limit lower="-2" upper="2" effort="10" velocity="1"/>
  </joint>
  <link name="a">
    <collision><origin xyz="0.1 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.03" length="0.2"/></geometry></collision>
  </link>
  <joint name="j2" type="continuous">
    <parent link="a"/><child link="b"/><axis xyz="0 1 0"/><origin xyz="0.2 0 0"/>
    <limit effort="5" velocity="1"/>
  </joint>
  <link name="b">
    <collision><origin xyz="0.05 0.01 0" rpy="0.2 0.1 0.3"/>
      <geometry><box size="0.1 0.04 0.03"/></geometry></collision>
    <collision><origin xyz="0.1 0 0"/><geometry><sphere radius="0.025"/></geometry></collision>
  </link>
  <joint name="tool" type="fixed"><parent link="b"/><child link="tool0"/>
    <origin xyz="0.12 0 0"/></joint>
  <link name="tool0"/>
</robot>
"""


def test_missing_inertials_error_and_inertia_from_geometry(tmp_path):
    path = tmp_path / "boxes.urdf"
    path.write_text(NO_INERTIA)
    with pytest.raises(RobotFileError, match=r"boxes\.urdf:\d+: <link name='a'>: 2 moving "
                                             r"links have no mass: 'a', 'b'.*"
                                             r"--inertia-from-geometry"):
        from_urdf(path)
    robot = from_urdf(path, inertia_from_geometry=True)
    ref = mujoco_reference(path, inertiafromgeom="true", balanceinertia=False)
    for lk in robot.links:
        b = mujoco.mj_name2id(ref, mujoco.mjtObj.mjOBJ_BODY, lk.name)
        mp = lk.mass_properties()
        assert abs(mp.mass - ref.body_mass[b]) < 1e-12 * ref.body_mass[b]
        np.testing.assert_allclose(mp.com, ref.body_ipos[b], atol=1e-12)
        r = np.zeros(9)
        mujoco.mju_quat2Mat(r, ref.body_iquat[b])
        r = r.reshape(3, 3)
        full = r @ np.diag(ref.body_inertia[b]) @ r.T
        np.testing.assert_allclose(mp.matrix(), full, atol=1e-12 * np.abs(full).max())
    assert any("estimated from its collision primitives" in n
               for n in robot.tags["import_notes"])


def test_mimic_joint_refused_by_name(tmp_path):
    text = NO_INERTIA.replace(
        '<limit effort="5" velocity="1"/>',
        '<limit effort="5" velocity="1"/><mimic joint="j1" multiplier="2"/>')
    path = tmp_path / "mimic.urdf"
    path.write_text(text)
    with pytest.raises(RobotFileError, match=r"mimic\.urdf:\d+: <mimic>: joint 'j2' mimics "
                                             r"joint 'j1': mimic joints are not supported"):
        from_urdf(path, inertia_from_geometry=True)
    robot = from_urdf(path, inertia_from_geometry=True, fixed_joints=["j2"])
    assert robot.dof == 1


def _cli(capsys, *argv: str) -> tuple[int, str, str]:
    from casnet_warp import cli

    rc = cli.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_cli_show_with_reader_options(tmp_path, capsys):
    path = tmp_path / "boxes.urdf"
    path.write_text(NO_INERTIA)
    rc, _, err = _cli(capsys, "robots", "show", str(path))
    assert rc == 2 and "have no mass" in err
    rc, out, err = _cli(capsys, "robots", "show", str(path), "--inertia-from-geometry")
    assert rc == 0, err
    assert "note: link 'a': inertia estimated" in out
    out_path = tmp_path / "boxes.xml"
    rc, _, err = _cli(capsys, "robots", "export", str(path), "--inertia-from-geometry", "-o",
                      str(out_path))
    assert rc == 0, err
    assert mujoco.MjModel.from_xml_path(str(out_path)).nu == 2
    rc, out, err = _cli(capsys, "robots", "survey", str(DMC))
    assert rc == 0, err
    assert out.strip().splitlines()[-1].startswith("2 of 2 files load, 0 refused")


def test_warp_backend_and_features_on_imported_arms():
    from casnet_warp.sim.warp_backend import WarpSimulator
    from kinematics.chains import FamilyKinematics

    arms = [load_robot(ERD / "ur5_robot.urdf"),
            load_robot(ERD / "panda.urdf", fixed_joints=PANDA_FINGERS)]
    # Features: the compiled batched kinematics and pytorch-kinematics agree with ours, zero-
    # length links included (1e-6 m: pytorch-kinematics builds its chain offsets in float32,
    # ~2e-8 m here; tests/test_kinematics.py accepts 1e-5 m against MuJoCo).
    fk = FamilyKinematics(arms, [0, 1], dtype=torch.float64)
    q = [random_configurations(r, 1, seed=5)[0] for r in arms]
    qpos = torch.zeros(2, 7, dtype=torch.float64)
    for w, qq in enumerate(q):
        qpos[w, : len(qq)] = torch.as_tensor(qq)
    for res in (fk.forward(qpos), fk.forward_pk(qpos)):
        for w, r in enumerate(arms):
            ref = forward_kinematics(r, q[w])
            for k, lk in enumerate(r.limbs[0].links):
                np.testing.assert_allclose(res.link_pos[w, 0, k].numpy(), ref[lk.name][0],
                                           atol=1e-6)
            np.testing.assert_allclose(res.tip_pos[w, 0].numpy(), ref[r.limbs[0].tip_site][0],
                                       atol=1e-6)
    # The observation layout (the manipulator family's paper features) on these arms.
    from kinematics.features import ObsBuilder

    builder = ObsBuilder(arms, [0, 1], family="manipulator", dtype=torch.float64)
    assert builder.features.external == ("goal", "fingertip")
    goal = torch.tensor([[0.3, 0.2, 0.5], [0.4, -0.1, 0.3]], dtype=torch.float64)
    obs = builder.build(qpos, torch.zeros_like(qpos), goal=goal)
    assert obs.n_links.tolist() == [[6], [7]] and obs.n_limbs.tolist() == [1, 1]
    assert all(bool(torch.isfinite(t).all()) for t in (obs.link, obs.limb, obs.external))
    for w, r in enumerate(arms):  # external = (goal, fingertip where our kinematics put it)
        np.testing.assert_allclose(obs.external[w, :3].numpy(), goal[w].numpy())
        np.testing.assert_allclose(obs.external[w, 3:6].numpy(),
                                   forward_kinematics(r, q[w])[r.limbs[0].tip_site][0], atol=1e-6)
        # the link rows: qpos first, then qvel, then the link length (0 for a spherical wrist)
        np.testing.assert_allclose(obs.link[w, 0, : r.dof, 0].numpy(), q[w], atol=1e-12)
        np.testing.assert_allclose(obs.link[w, 0, : r.dof, 2].numpy(),
                                   [lk.length for lk in r.links], atol=1e-12)
    # The Warp simulator against MuJoCo C on to_mjcf of the same robots (as tests/test_sim_warp
    # does for the families), gravity, limits and damping from the files.
    sim = WarpSimulator(arms, 1, dtype="float64", nlink_max=7)
    rng = np.random.default_rng(0)
    q0 = torch.zeros(2, 7, dtype=torch.float64)
    for w in range(2):
        q0[w, : arms[w].dof] = torch.as_tensor(random_configurations(arms[w], 1, seed=w)[0])
    v0 = torch.zeros_like(q0)
    ctrl = rng.uniform(-0.2, 0.2, (100, 2, sim.nu_max))
    sim.reset(qpos=q0, qvel=v0)
    ours = []
    for t in range(ctrl.shape[0]):
        sim.step(torch.as_tensor(ctrl[t]))
        ours.append(sim.qpos.double().numpy().copy())
    assert sim.bad_worlds() == []
    for w, r in enumerate(arms):
        m = mujoco.MjModel.from_xml_string(to_mjcf(r))
        d = mujoco.MjData(m)
        d.qpos[:] = q0[w, : r.dof].numpy()
        err = 0.0
        for t in range(ctrl.shape[0]):
            d.ctrl[:] = ctrl[t, w, : m.nu]
            for _ in range(r.options.frame_skip):
                mujoco.mj_step(m, d)
            err = max(err, float(np.abs(ours[t][w, : r.dof] - d.qpos).max()))
        assert err < 1e-4, (r.name, err)


@pytest.fixture(scope="module")
def manipulator_run(tmp_path_factory):
    from casnet_warp import TrainConfig, train

    out = tmp_path_factory.mktemp("runs") / "manip"
    return train(TrainConfig(
        family="manipulator", algo="ddpg_her", out=str(out), backend="mujoco",
        worlds_per_robot=1, robots=("Manipulator-v6-00",), total_steps=20, eval_episodes=1,
        eval_splits=("train",), log_formats=("csv",), task={"max_steps": 10},
        hparams={"episode_steps": 10, "batch_size": 16, "updates_per_world_episode": 1.0}))


def test_zero_shot_manipulator_policy_on_imported_industrial_arms(manipulator_run):
    from casnet_warp import evaluate

    ev = evaluate(manipulator_run, [str(ERD / "ur5_robot.urdf"), str(ERD / "xarm7.urdf")],
                  episodes=2, seed=1)
    assert [(r.robot, r.split, r.dof) for r in ev.robots] == [("ur5", "custom", 6),
                                                               ("UF_ROBOT", "custom", 7)]
    for r, f in zip(ev.robots, ("ur5_robot.urdf", "xarm7.urdf"), strict=True):
        # Goals in the arm's own workspace (a configuration within its joint ranges): the
        # final distance is at most the reach of the arm from its base to its tool frame.
        robot = load_robot(ERD / f)
        reach = sum(lk.length for lk in robot.links) + robot.limbs[0].tip_offset
        assert np.all(r.final_distances > 0) and np.all(r.final_distances < 2 * reach)
        assert r.dov_distance is not None and r.dov_distance > 0
        assert r.nearest_train == "Manipulator-v6-00"


def test_cli_eval_robots_flag_and_dov_message(manipulator_run, capsys):
    rc, out, err = _cli(capsys, "eval", str(manipulator_run), "--robots",
                        str(ERD / "panda.urdf"), "--fix-joint", PANDA_FINGERS[0], "--fix-joint",
                        PANDA_FINGERS[1], "--episodes", "1", "--no-save", "--no-progress")
    assert rc == 0, err
    row = next(ln for ln in out.splitlines() if ln.startswith("panda "))
    assert "custom" in row and re.search(r"\d+\.\d{3}$", row)  # the DOV distance column
    # A legged robot cannot be placed among single-arm manipulators: a clear message.
    rc, out, err = _cli(capsys, "eval", str(manipulator_run), "--robots",
                        str(ERD / "solo12.urdf"), "--episodes", "1", "--no-save",
                        "--no-progress")
    assert rc == 2
    assert "robot 'solo' cannot be placed in the manipulator family, so a manipulator policy " \
           "cannot act for it: robot 'solo': a manipulator has one limb, got 4" in err


MESH_ARM = """<mujoco model="mesh_arm">
  <compiler meshdir="meshes"/>
  <asset><mesh name="upper" file="cube.obj" scale="0.05 0.05 0.2"/><mesh file="cube.obj"/></asset>
  <worldbody>
    <body name="base">
      <geom type="mesh" mesh="cube" contype="0" conaffinity="0"/>
      <body name="l1" pos="0 0 0.1">
        <joint name="j1" axis="0 0 1"/>
        <inertial pos="0 0 0.1" mass="1.5" diaginertia="0.02 0.02 0.003"/>
        <geom type="mesh" mesh="upper"/>
        <body name="l2" pos="0 0 0.2" euler="0 1 0">
          <joint name="j2" axis="0 1 0" range="-2 2"/>
          <inertial pos="0.1 0 0" quat="0.9 0.1 0.3 0" mass="0.7" diaginertia="0.004 0.003 0.002"/>
          <geom type="mesh" mesh="upper" pos="0.1 0 0"/>
          <site name="arm_tip" pos="0.2 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""
CUBE_OBJ = "\n".join(
    [f"v {x} {y} {z}" for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)]
    + ["f 1 3 2", "f 2 3 4", "f 5 6 7", "f 6 8 7", "f 1 2 5", "f 2 6 5", "f 3 7 4", "f 4 7 8",
       "f 1 5 3", "f 3 5 7", "f 2 4 6", "f 4 8 6"]) + "\n"


def test_mjcf_meshes_are_not_read_and_not_needed_with_inertials(tmp_path):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "cube.obj").write_text(CUBE_OBJ)
    path = tmp_path / "mesh_arm.xml"
    path.write_text(MESH_ARM)
    robot = load_robot(path)
    assert any("2 mesh files not read ('upper', 'cube')" in n
               for n in robot.tags["import_notes"])
    # The original, meshes read by MuJoCo itself, simulates like the model written back.
    original = mujoco.MjModel.from_xml_path(str(path))
    original.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    ours = mujoco.MjModel.from_xml_string(to_mjcf(robot))
    assert kinematics_error(robot, original, random_configurations(robot, 10)) < 1e-12
    do, dr = mujoco.MjData(ours), mujoco.MjData(original)
    rng = np.random.default_rng(0)
    for _ in range(300):
        tau = rng.normal(0.0, 1.0, 2)
        do.qfrc_applied[:] = dr.qfrc_applied[:] = tau
        mujoco.mj_step(ours, do)
        mujoco.mj_step(original, dr)
    assert np.abs(do.qpos - dr.qpos).max() < 1e-9 and np.abs(do.qpos).max() > 0.1
    # A mesh file outside the folder is refused before anything is read.
    path.write_text(MESH_ARM.replace('meshdir="meshes"', 'meshdir="../elsewhere"'))
    with pytest.raises(RobotFileError, match="leaves the robot file's folder"):
        load_robot(path)


@pytest.mark.parametrize("flag", ["contact", "constraint"])
def test_disabled_contacts_under_a_legged_robot_are_refused(tmp_path, flag):
    text = (GYM / "ant.xml").read_text().replace(
        'integrator="RK4"', f'integrator="RK4"><flag {flag}="disable"/></option><option', 1)
    path = tmp_path / "ant.xml"
    path.write_text(text)
    with pytest.raises(RobotFileError, match=r"ant\.xml:\d+: <option>: contacts are disabled "
                                             "but the robot stands on a ground plane"):
        load_robot(path)
